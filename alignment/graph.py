"""The assembly sequence graph: validation and the order in which parts are placed."""

from __future__ import annotations

from graphlib import CycleError, TopologicalSorter

from .errors import BaseMounted, CyclicSequence, InvalidAssembly, NoPathToBase, UnknownInstance
from .model import Assembly


def placement_order(assembly: Assembly) -> list[str]:
    """Instances in an order where every part comes after all its targets, the base first.

    Raises UnknownInstance, BaseMounted, CyclicSequence, NoPathToBase or InvalidAssembly (an instance
    listed twice) with a sentence naming the culprit."""
    seen: set[str] = set()
    for part, onto in assembly.sequence:
        for name in (part, *onto):
            if name not in assembly.parts:
                raise UnknownInstance(f"The sequence names '{name}', which is not an instance of the assembly.")
        if part == assembly.base:
            raise BaseMounted(
                f"The base '{part}' is held by the fixture and cannot be mounted onto "
                f"{', '.join(repr(o) for o in onto)}."
            )
        if part in seen:
            raise InvalidAssembly(f"'{part}' appears twice in the sequence; list all its targets in one entry.")
        if part in onto:
            raise CyclicSequence(f"'{part}' is mounted onto itself.")
        seen.add(part)
    graph = {part: set(onto) for part, onto in assembly.sequence}
    graph.setdefault(assembly.base, set())
    try:
        order = list(TopologicalSorter(graph).static_order())
    except CycleError as e:
        cycle = " -> ".join(e.args[1]) if len(e.args) > 1 else "?"
        raise CyclicSequence(f"The sequence has a cycle: {cycle}.") from None
    reached = {assembly.base}
    for name in order:
        if name in graph and graph[name] and graph[name] <= reached:
            reached.add(name)
    for name in assembly.parts:
        if name not in reached:
            raise NoPathToBase(f"'{name}' has no path to the base '{assembly.base}' through the sequence.")
    # stable order: the base, then the sequence's own order where it is already topological
    pos = {name: i for i, name in enumerate(order)}
    result = [assembly.base]
    pending = [p for p, _ in assembly.sequence]
    placed = {assembly.base}
    while pending:
        for p in pending:
            if set(assembly.targets(p)) <= placed:
                result.append(p)
                placed.add(p)
                pending.remove(p)
                break
        else:  # pragma: no cover - the topological sort above already excludes this
            pending.sort(key=pos.__getitem__)
            result.extend(pending)
            break
    return result
