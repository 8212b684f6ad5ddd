"""A simulation in a child process: a hung doStep is killed, a crash is reported, the rows kept.

In-process, ``max_wall_time`` is checked before every step, which ends a run of slow steps but
not a doStep that never returns (a ctypes call cannot be interrupted), and an FMU that corrupts
the interpreter (pythonfmu after fmi2Fatal, FMI-FIELD-NOTES) takes the host down with it.
:func:`simulate_isolated` runs the same master in a fresh interpreter (``python -c``: no FMU
state inherited) that streams its rows to the parent at every progress report (about every
1 % of simulated time). The parent kills the child when it has not finished ``grace`` seconds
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
                      progress=None, **options: Any) -> Result:
    """:func:`cosim.simulate` in a child process; same options, same :class:`Result` and errors.

    The system and options are checked here first (a :class:`ConfigurationError` comes from this
    process, before any FMU is instantiated). ``max_wall_time`` is the child's budget; the parent
    kills the child ``grace`` seconds after it and raises :class:`MasterError` with status
    'timeout'. A child that dies (a segfault in an FMU) gives status 'crash'. In both cases
    ``err.result`` holds the rows streamed before (up to the last progress report).
    ``progress(t, stop_time)`` is called here, at every report.
    """
    if not isinstance(grace, (int, float)) or isinstance(grace, bool) or not grace > 0:
        raise ConfigurationError("grace", grace, "must be a number of seconds > 0")
    if progress is not None and not callable(progress):
        raise ConfigurationError("progress", progress, "must be callable(t, stop_time)")
    check = Master(system, max_wall_time=max_wall_time, **options)  # reads model descriptions only
    names, t_stop = check.record_names, check.t_stop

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
        job.send((plain, options, max_wall_time))
    except OSError:
        pass  # the child is already gone: reported below
    job.close()
    rows: list = []
    events: list = []
    last_t = check.t0
    counters = [0, 0]  # steps, rollbacks at the last report
    started = False
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    try:
        while True:
            try:
                ready = receiver.poll(min(max(deadline - time.monotonic(), 0.0), 0.25))
            except KeyboardInterrupt:  # Ctrl-C (where the parent waits): stop the child, keep what it sent
                _kill(proc)
                raise MasterError(f"interrupted (Ctrl-C) at t ~ {last_t!r} s of {t_stop!r} s; the simulation process "
                                  "was stopped; rows up to the last progress report kept", status="interrupted",
                                  time=last_t, result=_partial(names, rows, events, "interrupted", wall0,
                                                               counters)) from None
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
                    _, last_t, new_rows, new_events, counters[0], counters[1] = msg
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
                                                              counters)) from exc
                elif kind == "done":
                    return msg[1]
                elif kind == "failed":
                    info, result = msg[1], msg[2]
                    err = MasterError(info.pop("message"), **info)
                    err.result = result
                    raise err
                elif kind == "config":  # pragma: no cover - the check above refuses these first
                    raise ConfigurationError(*msg[1])
                elif kind == "exception":
                    raise MasterError(f"the simulation process failed: {msg[1]}", status="exception", time=last_t,
                                      result=_partial(names, rows, events, "exception", wall0, counters))
            elif time.monotonic() > deadline:
                _kill(proc)
                partial = _partial(names, rows, events, "timeout", wall0, counters)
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
        partial = _partial(names, rows, events, "crash", wall0, counters)
        raise MasterError(f"the simulation process died ({how}) after t ~ {last_t!r} s of {t_stop!r} s; rows up "
                          "to the last progress report kept", status="crash", time=last_t, result=partial)
    finally:
        if proc.poll() is None:
            _kill(proc)
        receiver.close()
        shutil.rmtree(scratch, ignore_errors=True)


def _kill(proc) -> None:
    proc.kill()
    proc.wait()


def _partial(names, rows, events, status, wall0, counters) -> Result:
    res = Result(samples=make_samples(names, rows), events=list(events), status=status, steps=counters[0],
                 rollbacks=counters[1])
    res.wall_time_s = time.perf_counter() - wall0
    return res


_BOOT = ("import json, sys; sys.path[:] = json.loads(sys.argv[3]); "
         "from cosim.isolated import _child; _child(int(sys.argv[1]), int(sys.argv[2]))")


def _child(fd_in: int, fd_out: int) -> None:  # pragma: no cover - runs in the child
    # Ctrl-C is the parent's to handle (it stops this process and keeps the rows); a parent that
    # dies without doing so (SIGKILL) must not leave this process running, hung FMU or not
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = os.getppid()

    def orphan_watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(3)

    threading.Thread(target=orphan_watch, name="cosim-orphan-watch", daemon=True).start()
    with Pipe(fd_in, True, False) as job:
        plain, options, max_wall_time = job.recv()
    conn = Pipe(fd_out, False, True)
    comps, conns, name = plain
    system = System(tuple(Component(n, p, params) for n, p, params in comps),
                    tuple(Connection(*c) for c in conns), name)
    sent = [0, 0]
    holder: list = []

    def report(t, stop):
        master = holder[0]
        rows, evs = master.rows, master.result.events
        conn.send(("rows", t, rows[sent[0]:], evs[sent[1]:], master.result.steps, master.result.rollbacks))
        sent[0], sent[1] = len(rows), len(evs)

    try:
        master = Master(system, max_wall_time=max_wall_time, progress=report, **options)
        holder.append(master)
        conn.send(("started",))
        try:
            result = master.run()
        except MasterError as e:
            info = dict(message=_bare_message(e), status=e.status, component=e.component, function=e.function,
                        time=e.time, log=list(e.log))
            conn.send(("failed", info, e.result))
        else:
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
        os._exit(0)  # no interpreter teardown: after an fmi2Fatal pythonfmu can crash it (FMI-FIELD-NOTES)


def _bare_message(err: MasterError) -> str:
    """The message without the ' | last FMU log: ...' suffix MasterError adds again from ``log``."""
    text = str(err)
    return text.split(" | last FMU log: ", 1)[0] if err.log else text
