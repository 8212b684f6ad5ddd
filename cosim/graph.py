"""Exchange order at a communication point that respects direct feedthrough.

Nodes are the observed outputs and the connected inputs; edges run from an output to the inputs it
drives (connections) and from an input to the outputs of the same FMU that depend on it directly
(``ModelStructure/Outputs/Unknown@dependencies``; an absent attribute means "depends on every
input", FMI 2.0 section 2.2.8). A topological order in levels gives alternating waves: even levels
get outputs, odd levels set inputs. A cycle is an algebraic loop: the master cannot solve it and
says which variables form it.
"""
from __future__ import annotations

from collections import defaultdict
from typing import Iterable, Mapping, Sequence

from .errors import AlgebraicLoopError

Node = tuple[str, str, str]  # ("get" | "set", component, variable)


def exchange_waves(feedthrough: Mapping[str, Mapping[str, Iterable[str]]],
                   connections: Sequence[tuple[str, str, str, str]],
                   observed: Mapping[str, Iterable[str]]) -> list[list[Node]]:
    """Levels of the exchange graph.

    ``feedthrough[comp][output]`` = inputs the output depends on; ``connections`` = (src_comp,
    src_var, dst_comp, dst_var); ``observed[comp]`` = outputs to read (connected, recorded or event
    outputs). Returns waves; wave 2k holds ``("get", comp, var)`` nodes, wave 2k+1 ``("set", ...)``.
    Raises :class:`AlgebraicLoopError` naming a cycle.
    """
    nodes: list[Node] = []
    succ: dict[Node, list[Node]] = defaultdict(list)
    npred: dict[Node, int] = defaultdict(int)
    for comp, outs in observed.items():
        for o in outs:
            nodes.append(("get", comp, o))
    driven = defaultdict(set)
    for sc, sv, dc, dv in connections:
        src, dst = ("get", sc, sv), ("set", dc, dv)
        if src not in nodes:
            nodes.append(src)
        nodes.append(dst)
        succ[src].append(dst)
        npred[dst] += 1
        driven[dc].add(dv)
    for node in list(nodes):
        kind, comp, var = node
        if kind != "get":
            continue
        for i in feedthrough[comp].get(var, ()):
            if i in driven[comp]:
                pred = ("set", comp, i)
                succ[pred].append(node)
                npred[node] += 1
    level = {}
    frontier = [n for n in nodes if npred[n] == 0]
    waves: list[list[Node]] = []
    remaining = dict(npred)
    depth = 0
    while frontier:
        for n in frontier:
            level[n] = depth
        nxt = []
        for n in frontier:
            for m in succ[n]:
                remaining[m] -= 1
                if remaining[m] == 0:
                    nxt.append(m)
        waves.append(frontier)
        frontier = nxt
        depth += 1
    if len(level) < len(set(nodes)):
        raise AlgebraicLoopError(_find_cycle([n for n in nodes if n not in level], succ))
    # levels alternate get/set: every set has exactly one predecessor (a get), so by induction gets
    # sit on even levels and sets on odd ones
    return waves


def _find_cycle(candidates: list[Node], succ) -> list[str]:
    cand = set(candidates)
    color: dict[Node, int] = {}
    stack: list[Node] = []

    def dfs(n):
        color[n] = 1
        stack.append(n)
        for m in succ[n]:
            if m not in cand:
                continue
            if color.get(m) == 1:
                return stack[stack.index(m):]
            if m not in color:
                found = dfs(m)
                if found:
                    return found
        stack.pop()
        color[n] = 2
        return None

    for n in candidates:
        if n not in color:
            cyc = dfs(n)
            if cyc:
                return [f"{c}.{v}" for _, c, v in cyc]
    return [f"{c}.{v}" for _, c, v in candidates]  # pragma: no cover - unreachable for a real cycle
