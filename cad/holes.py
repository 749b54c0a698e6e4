"""Round holes: chains of coaxial concave full cylinders and cones (bore, counterbores, countersinks,
drill points), through or blind, with one opening per open end."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .model import Axis, Counterbore, Countersink, Opening
from .revolution import Segment


class Probe(Protocol):
    def crosses(self, start: np.ndarray, end: np.ndarray) -> bool: ...


@dataclass(frozen=True)
class HoleCandidate:
    """A round hole before it gets its id: the contract's fields plus the segments it is made of."""

    axis: Axis
    radius: float
    depth: float
    through: bool
    openings: tuple[Opening, ...]
    segments: tuple[Segment, ...]


def chains(segments: list[Segment], tol: float) -> list[list[Segment]]:
    """Group segments of one axis line into chains that touch end to end along the axis."""
    out: list[list[Segment]] = []
    for s in sorted(segments, key=lambda s: (s.t0, s.t1)):
        if out and s.t0 <= max(x.t1 for x in out[-1]) + tol:
            out[-1].append(s)
        else:
            out.append([s])
    return out


def probe_offset(radius: float) -> float:
    """How far either side of a feature's end to probe for material (m)."""
    return min(2e-4, 0.05 * radius) + 2e-6


def material_beyond(
    probe: Probe, point: np.ndarray, direction: np.ndarray, eps: float, start_in_material: bool
) -> bool:
    """Is there material just beyond `point` along `direction`, given what is just before it?"""
    return probe.crosses(point - eps * direction, point + eps * direction) != start_in_material


def round_holes(segments: list[Segment], probe: Probe, tol: float) -> list[HoleCandidate]:
    """Round holes from revolution segments; `probe` tells where the part's boundary is."""
    concave = [s for s in segments if s.concave and s.full]
    by_line: dict[int, list[Segment]] = {}
    for s in concave:
        by_line.setdefault(s.line, []).append(s)
    holes = []
    for line_segments in by_line.values():
        for chain in chains(line_segments, tol):
            hole = _hole_from_chain(chain, probe, tol)
            if hole is not None:
                holes.append(hole)
    return holes


def _hole_from_chain(chain: list[Segment], probe: Probe, tol: float) -> HoleCandidate | None:
    cylinders = [s for s in chain if s.kind == "cylinder"]
    if not cylinders:
        return None
    bore = min(cylinders, key=lambda s: (round(s.radius / tol), -s.length))
    d, p0 = bore.axis_dir, bore.axis_point
    t_lo = min(s.t0 for s in chain)
    t_hi = max(s.t1 for s in chain)
    eps = probe_offset(bore.radius)
    open_hi = not material_beyond(probe, p0 + t_hi * d, d, eps, False)
    open_lo = not material_beyond(probe, p0 + t_lo * d, -d, eps, False)
    if not (open_hi or open_lo):
        return None  # an enclosed void, not a hole
    openings = []
    if open_hi:
        openings.append(_opening(chain, bore, t_hi, +1, tol))
    if open_lo:
        openings.append(_opening(chain, bore, t_lo, -1, tol))
    if open_hi and open_lo:
        depth = t_hi - t_lo
    else:
        # Blind: to the bottom of the last cylinder; a drill point's cone is not depth.
        cyl_lo = min(s.t0 for s in cylinders)
        cyl_hi = max(s.t1 for s in cylinders)
        depth = (t_hi - cyl_lo) if open_hi else (cyl_hi - t_lo)
    first = openings[0]
    return HoleCandidate(
        Axis(first.point, first.direction),
        bore.radius,
        float(depth),
        open_hi and open_lo,
        tuple(openings),
        tuple(chain),
    )


def _opening(chain: list[Segment], bore: Segment, t_end: float, sense: int, tol: float) -> Opening:
    d, p0 = bore.axis_dir, bore.axis_point
    if sense > 0:
        beyond = [s for s in chain if s.t0 >= bore.t1 - tol and s is not bore]
        at_mouth = [s for s in beyond if abs(s.t1 - t_end) < tol]
    else:
        beyond = [s for s in chain if s.t1 <= bore.t0 + tol and s is not bore]
        at_mouth = [s for s in beyond if abs(s.t0 - t_end) < tol]
    counterbore = None
    wider = [s for s in beyond if s.kind == "cylinder" and s.radius > bore.radius + tol]
    if wider:
        cb = max(wider, key=lambda s: s.radius)
        shoulder = cb.t0 if sense > 0 else cb.t1
        counterbore = Counterbore(cb.radius, float(abs(t_end - shoulder)))
    countersink = None
    cones = [s for s in at_mouth if s.kind == "cone"]
    if cones:
        cs = cones[0]
        r_mouth = cs.r1 if sense > 0 else cs.r0
        r_inner = cs.r0 if sense > 0 else cs.r1
        if r_mouth > r_inner + tol:
            half = float(np.arctan2(r_mouth - r_inner, cs.length))
            countersink = Countersink(r_mouth, 2.0 * half, cs.length)
    return Opening(p0 + t_end * d, sense * d, counterbore, countersink)
