"""A simulation in a child process: a hung doStep is killed, a crash is reported, the rows kept.

In-process, ``max_wall_time`` is checked before every step, which ends a run of slow steps but
not a doStep that never returns (a ctypes call cannot be interrupted), and an FMU that corrupts
the interpreter (pythonfmu after fmi2Fatal, docs/fmi-findings.md) takes the host down with it.
:func:`simulate_isolated` runs the same master in a fresh interpreter (``python -c``: no FMU
state inherited) that streams its rows to the parent (or to a CSV file, ``stream_to``) at every
progress report (every 1 % of simulated time) and at least every ``flush_interval`` seconds. The parent kills the child when it has not finished ``grace`` seconds
after the budget ran out, and keeps the rows it received.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from multiprocessing.connection import Connection as Pipe
from typing import Any

from .errors import ConfigurationError, MasterError
from .master import Master
from .result import Result, make_samples
from .system import Component, Connection, System

STARTUP_TIMEOUT_S = 120.0  # a fresh interpreter importing numpy/fmpy on a loaded machine


def simulate_isolated(system: System, *, max_wall_time: float | None = None, grace: float = 2.0,
                      progress=None, stream_to=None, stop=None, **options: Any) -> Result:
    """:func:`cosim.simulate` in a child process; same options, same :class:`Result` and errors.

    The system and options are checked here first (a :class:`ConfigurationError` comes from this
    process, before any FMU is instantiated). ``max_wall_time`` is the child's budget; the parent
    kills the child ``grace`` seconds after it and raises :class:`MasterError` with status
    'timeout'. A child that dies (a segfault in an FMU) gives status 'crash'. In both cases
    ``err.result`` holds the rows streamed before (up to the last progress report).
    ``progress(t, stop_time)`` is called here, at every report (at least every
    ``flush_interval`` s of wall clock and every 1 % of simulated time).

    ``stream_to``: a CSV path the child writes the rows to as it makes them (a
    :class:`cosim.CsvSink`; nothing but counters and events comes to this process, so its memory
    stays bounded; ``Result.samples`` is then empty and ``Result.n_rows`` counts the rows). A child
    killed or crashed leaves the rows it flushed (at most ``flush_interval`` s of work is lost).
    ``stop``: a :class:`cosim.StopRequest`; once requested the child is asked to stop at its next
    step boundary (status 'interrupted', its rows kept) and killed if it has not within ``grace`` s.
    """
    if not isinstance(grace, (int, float)) or isinstance(grace, bool) or not grace > 0:
        raise ConfigurationError("grace", grace, "must be a number of seconds > 0")
    if progress is not None and not callable(progress):
        raise ConfigurationError("progress", progress, "must be callable(t, stop_time)")
    if stop is not None and not hasattr(stop, "requested"):
        raise ConfigurationError("stop", stop, "must have a `requested` attribute (e.g. cosim.StopRequest())")
    check = Master(system, max_wall_time=max_wall_time, **options)  # reads model descriptions only
    names, t_stop = check.record_names, check.t_stop
    if stream_to is not None:
        stream_to = os.fspath(stream_to)

    plain = ([(c.name, str(c.fmu_path), dict(c.parameters)) for c in system.components],
             [(c.src_comp, c.src_var, c.dst_comp, c.dst_var, c.factor, c.offset) for c in system.connections], system.name)
    down_r, down_w = os.pipe()   # parent -> child: the job
    up_r, up_w = os.pipe()       # child -> parent: progress rows, the result
    wall0 = time.perf_counter()
    # a fresh interpreter started with -c (not multiprocessing's spawn, which re-imports the
    # caller's __main__ and fails in a script without the `if __name__ == "__main__"` guard)
    # the child's temporary files (FMU extraction folders) go to a folder of ours, removed at the
    # end: a killed child cannot clean up after itself
    scratch = tempfile.mkdtemp(prefix="cosim_isolated_")
    proc = subprocess.Popen([sys.executable, "-c", _BOOT, str(down_r), str(up_w), json.dumps(sys.path)],
                            pass_fds=(down_r, up_w), stdin=subprocess.DEVNULL, env={**os.environ, "TMPDIR": scratch})
    os.close(down_r)
    os.close(up_w)
    receiver = Pipe(up_r, True, False)
    job = Pipe(down_w, False, True)
    try:
        job.send((plain, options, max_wall_time, stream_to))
    except OSError:
        pass  # the child is already gone: reported below
    rows: list = []
    events: list = []
    last_t = check.t0
    counters = [0, 0, 0]  # steps, rollbacks, rows at the last report
    started = False
    stop_sent_at = None
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    try:
        while True:
            if stop is not None and stop.requested and stop_sent_at is None:
                stop_sent_at = time.monotonic()
                try:
                    job.send(("stop", getattr(stop, "reason", None) or "stop requested"))
                except OSError:
                    pass
            if stop_sent_at is not None and time.monotonic() > stop_sent_at + grace:
                _kill(proc)  # asked to stop and did not within grace: a step that does not return
                raise MasterError(f"interrupted ({getattr(stop, 'reason', None) or 'stop requested'}) at t ~ "
                                  f"{last_t!r} s of {t_stop!r} s; the simulation process did not stop within "
                                  f"{grace} s and was killed", status="interrupted", time=last_t,
                                  result=_partial(names, rows, events, "interrupted", wall0, counters, last_t))
            try:
                ready = receiver.poll(min(max(deadline - time.monotonic(), 0.0), 0.1))
            except KeyboardInterrupt:  # Ctrl-C (where the parent waits): stop the child, keep what it sent
                _kill(proc)
                raise MasterError(f"interrupted (Ctrl-C) at t ~ {last_t!r} s of {t_stop!r} s; the simulation process "
                                  "was stopped; rows up to the last progress report kept", status="interrupted",
                                  time=last_t, result=_partial(names, rows, events, "interrupted", wall0,
                                                               counters, last_t)) from None
            if ready:
                try:
                    msg = receiver.recv()
                except (EOFError, OSError):
                    break  # the child is gone without a last word
                kind = msg[0]
                if kind == "started":
                    started = True
                    deadline = time.monotonic() + (max_wall_time + grace if max_wall_time else float("inf"))
                elif kind == "rows":
                    _, last_t, new_rows, new_events, counters[0], counters[1], counters[2] = msg
                    rows += new_rows
                    events += new_events
                    if progress is not None:
                        try:
                            progress(last_t, t_stop)
                        except Exception as exc:  # as in-process: the run ends, the rows are kept
                            _kill(proc)
                            raise MasterError(f"stopped by {type(exc).__name__}: {exc} at t ~ {last_t!r} s",
                                              status="exception", time=last_t,
                                              result=_partial(names, rows, events, "exception", wall0,
                                                              counters, last_t)) from exc
                elif kind == "done":
                    return _whole(msg[1], names, rows, stream_to)
                elif kind == "failed":
                    info, result = msg[1], msg[2]
                    err = MasterError(info.pop("message"), **info)
                    err.result = _whole(result, names, rows, stream_to)
                    raise err
                elif kind == "config":  # pragma: no cover - the check above refuses these first
                    raise ConfigurationError(*msg[1])
                elif kind == "exception":
                    raise MasterError(f"the simulation process failed: {msg[1]}", status="exception", time=last_t,
                                      result=_partial(names, rows, events, "exception", wall0, counters, last_t))
            elif time.monotonic() > deadline:
                _kill(proc)
                partial = _partial(names, rows, events, "timeout", wall0, counters, last_t)
                if not started:  # pragma: no cover - an interpreter that cannot even import cosim
                    raise MasterError(f"the simulation process did not start within {STARTUP_TIMEOUT_S} s and was "
                                      "killed", status="timeout", time=last_t, result=partial)
                raise MasterError(
                    f"wall-clock budget max_wall_time = {max_wall_time} s used up and the running step did not "
                    f"return within {grace} s more (a doStep that never returns): the simulation process was "
                    f"killed at t ~ {last_t!r} s of {t_stop!r} s; rows up to the last progress report kept",
                    status="timeout", time=last_t, result=partial)
            elif proc.poll() is not None:
                break
        try:
            code = proc.wait(5.0)
        except subprocess.TimeoutExpired:  # pragma: no cover - closed its pipe but lives on
            _kill(proc)
            code = proc.returncode
        how = (f"signal {signal.Signals(-code).name}" if code is not None and code < 0 and -code in
               signal.Signals._value2member_map_ else f"exit status {code}")
        partial = _partial(names, rows, events, "crash", wall0, counters, last_t)
        raise MasterError(f"the simulation process died ({how}) after t ~ {last_t!r} s of {t_stop!r} s; rows up "
                          "to the last progress report kept", status="crash", time=last_t, result=partial)
    finally:
        if proc.poll() is None:
            _kill(proc)
        job.close()
        receiver.close()
        shutil.rmtree(scratch, ignore_errors=True)


def _kill(proc) -> None:
    proc.kill()
    proc.wait()


def _whole(result, names, rows, stream_to):
    """The child's result (its rows went to the sink) with the rows it sent here, if it sent any."""
    if result is not None and stream_to is None:
        result.samples = make_samples(names, rows)
    return result


def _partial(names, rows, events, status, wall0, counters, last_t=None) -> Result:
    res = Result(samples=make_samples(names, rows), events=list(events), status=status, steps=counters[0],
                 rollbacks=counters[1], n_rows=counters[2], last_time=last_t if counters[2] else None)
    res.wall_time_s = time.perf_counter() - wall0
    return res


_BOOT = ("import json, sys; sys.path[:] = json.loads(sys.argv[3]); "
         "from cosim.isolated import _child; _child(int(sys.argv[1]), int(sys.argv[2]))")


def _child(fd_in: int, fd_out: int) -> None:  # pragma: no cover - runs in the child
    from .master import StopRequest
    from .result import CsvSink

    # Ctrl-C and SIGTERM are the parent's to handle (it asks this process to stop over the pipe and
    # keeps the rows); a parent that dies without doing so (SIGKILL) must not leave this process
    # running, hung FMU or not
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # a closed terminal: the parent stops this process
    parent = os.getppid()

    def orphan_watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(3)

    threading.Thread(target=orphan_watch, name="cosim-orphan-watch", daemon=True).start()
    job = Pipe(fd_in, True, False)
    plain, options, max_wall_time, stream_to = job.recv()
    stop = StopRequest()

    def listen():  # the parent's ("stop", reason)
        try:
            while True:
                msg = job.recv()
                if msg[0] == "stop":
                    stop.request(msg[1])
        except (EOFError, OSError):
            pass

    threading.Thread(target=listen, name="cosim-stop-listener", daemon=True).start()
    # SIGTERM sent to this process itself (a whole process group stopped): stop cleanly too
    signal.signal(signal.SIGTERM, lambda signum, frame: stop.request("SIGTERM"))
    conn = Pipe(fd_out, False, True)
    comps, conns, name = plain
    system = System(tuple(Component(n, p, params) for n, p, params in comps),
                    tuple(Connection(*c) for c in conns), name)
    holder: list = []

    class Report:
        """The master's sink: rows to the CSV file (or to the parent), counters and events to the parent."""

        def __init__(self, csv):
            self.csv, self.sent_events, self.rows = csv, 0, 0

        def write(self, rows):
            master = holder[0]
            if self.csv is not None:
                self.csv.write(rows)
            self.rows += len(rows)
            evs = master.result.events
            conn.send(("rows", rows[-1][0], [] if self.csv is not None else rows, evs[self.sent_events:],
                       master.result.steps, master.result.rollbacks, self.rows))
            self.sent_events = len(evs)

    csv = None
    try:
        master = Master(system, max_wall_time=max_wall_time, **options)  # checked: the columns
        if stream_to is not None:
            csv = CsvSink(stream_to, master.record_names)
        master = Master(system, max_wall_time=max_wall_time, sink=Report(csv), keep_samples=False, stop=stop,
                        **options)
        holder.append(master)
        conn.send(("started",))
        try:
            result = master.run()
        except MasterError as e:
            if csv is not None:
                try:
                    csv.close()
                except OSError:
                    pass  # the run's own error (a full disk, say) is the message
            info = dict(message=_bare_message(e), status=e.status, component=e.component, function=e.function,
                        time=e.time, log=list(e.log))
            conn.send(("failed", info, e.result))
        else:
            if csv is not None:
                csv.close()
            conn.send(("done", result))
    except ConfigurationError as e:  # e.g. a file changed since the parent's check
        conn.send(("config", (e.field, e.value, e.allowed)))
    except BaseException as e:
        conn.send(("exception", f"{type(e).__name__}: {e}"))
    finally:
        conn.close()
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:
                pass
        os._exit(0)  # no interpreter teardown: after an fmi2Fatal pythonfmu can crash it (docs/fmi-findings.md)


def _bare_message(err: MasterError) -> str:
    """The message without the FMU's words MasterError adds again from ``log``."""
    return err.message
