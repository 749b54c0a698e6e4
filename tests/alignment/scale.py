"""Generated assemblies of any size for the scale test and benchmark (mm in build123d, metres after).

One base plate carries stations on a grid, 300 mm apart. A station is a chain three levels deep, nine
instances (the collared pin of `builders.py`, and a long plate and bracket made here):

    base -> pin_a1, pin_b1 (collared pins in the base's holes at x -+80)
         -> plate1 (200 x 80 x 10, holes at x -+30 and -+80) on both pins' collars, its -+80 holes over them
         -> pin_a2, pin_b2 in plate1's -+30 holes
         -> plate2 on their collars, its -+30 holes over them
         -> pin_a3, pin_b3 in plate2's -+80 holes
         -> bracket (200 x 20 x 5, holes at -+80) on their collars

The holes are 50 mm apart or more, so that Table-1 noise (about 17 mm typical) rarely puts a pin into
the wrong one.

An assembly of n instances is the base and the first n - 1 instances of the stations in that order (the
last station may be cut short). Every designed pose follows from the construction.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cadloc.alignment.model import Assembly
from cadloc.cad.model import PartFeatures, Pose

from .builders import collared_pin, features, pose

STATION = 9  # instances per station
PITCH = 300.0  # mm between stations
OUTER, INNER = 80.0, 30.0  # mm: the hole pairs, at x -+ these

# (name, product, (x, y, z) in mm in the station's frame, targets)
_STATION = (
    ("pin_a1", "pin", (-OUTER, 0.0, 0.0), ("base",)),
    ("pin_b1", "pin", (OUTER, 0.0, 0.0), ("base",)),
    ("plate1", "plate", (0.0, 0.0, 12.0), ("pin_a1", "pin_b1")),
    ("pin_a2", "pin", (-INNER, 0.0, 12.0), ("plate1",)),
    ("pin_b2", "pin", (INNER, 0.0, 12.0), ("plate1",)),
    ("plate2", "plate", (0.0, 0.0, 24.0), ("pin_a2", "pin_b2")),
    ("pin_a3", "pin", (-OUTER, 0.0, 24.0), ("plate2",)),
    ("pin_b3", "pin", (OUTER, 0.0, 24.0), ("plate2",)),
    ("bracket", "bracket", (0.0, 0.0, 36.0), ("pin_a3", "pin_b3")),
)


def stations_for(n_instances: int) -> int:
    return max(1, math.ceil((n_instances - 1) / STATION))


def _grid(stations: int) -> tuple[int, list[tuple[float, float]]]:
    k = math.ceil(math.sqrt(stations))
    return k, [(PITCH * (i % k) - PITCH * (k - 1) / 2, PITCH * (i // k) - PITCH * (k - 1) / 2) for i in range(stations)]


def _holed_box(length: float, width: float, height: float, holes: list[tuple[float, float]], d: float):
    from build123d import Align, Box, BuildPart, Cylinder, Locations, Mode

    with BuildPart() as p:
        Box(length, width, height, align=(Align.CENTER, Align.CENTER, Align.MIN))
        with Locations(*[(x, y, 0) for x, y in holes]):
            Cylinder(d / 2, height, align=(Align.CENTER, Align.CENTER, Align.MIN), mode=Mode.SUBTRACT)
    return p.part


def base_shape(stations: int):
    """The base: k x k stations' worth of plate, 10 mm thick, a D8 hole pair per station."""
    k, centres = _grid(stations)
    holes = [(x + dx, y) for x, y in centres for dx in (-OUTER, OUTER)]
    return _holed_box(PITCH * k, PITCH * k, 10, holes, 8.0)


def plate_shape():
    """200 x 80 x 10 with D8 holes at x -+30 and -+80."""
    return _holed_box(200, 80, 10, [(-OUTER, 0), (-INNER, 0), (INNER, 0), (OUTER, 0)], 8.0)


def bracket_shape():
    """200 x 20 x 5 with D8.2 holes at x -+80."""
    return _holed_box(200, 20, 5, [(-OUTER, 0), (OUTER, 0)], 8.2)


def scale_features(n_instances: int, tmp_dir: Path) -> dict[str, PartFeatures]:
    """Features (with meshes) of the base sized for n instances, the pin, the plate and the bracket,
    by product name (the kernel runs here)."""
    stations = stations_for(n_instances)
    shapes = {
        f"base{stations}": base_shape(stations),
        "pin": collared_pin(),
        "plate": plate_shape(),
        "bracket": bracket_shape(),
    }
    return {name: features(shape, name, tmp_dir) for name, shape in shapes.items()}


def scale_layout(n_instances: int) -> tuple[list[tuple[str, str, Pose]], list[tuple[str, tuple[str, ...]]]]:
    """The designed instances (name, product, world pose) and the sequence of an n-instance assembly."""
    stations = stations_for(n_instances)
    _, centres = _grid(stations)
    instances = [("base", f"base{stations}", Pose.identity())]
    sequence: list[tuple[str, tuple[str, ...]]] = []
    for s, (cx, cy) in enumerate(centres):
        for name, product, (x, y, z), onto in _STATION:
            if len(instances) == n_instances:
                break
            instances.append((f"s{s}_{name}", product, pose(cx + x, cy + y, z)))
            sequence.append((f"s{s}_{name}", tuple(t if t == "base" else f"s{s}_{t}" for t in onto)))
    return instances, sequence


def scale_assembly(n_instances: int) -> Assembly:
    """The Assembly document (parts by product name, as `scale_features` names them)."""
    instances, sequence = scale_layout(n_instances)
    return Assembly(f"scale-{n_instances}", {n: p for n, p, _ in instances}, "base", tuple(sequence))


def relative_errors(assembly: Assembly, instances, correction) -> dict[str, tuple[float, float]]:
    """Per instance: (position m, angle rad) error of the corrected pose relative to its first target,
    against the design, modulo the free spins of round parts (pins spin; plates and brackets do not)."""
    truth = {n: p for n, _, p in instances}
    out = {}
    for name, onto in assembly.sequence:
        pc, tc = correction.parts[name], correction.parts[onto[0]]
        if pc.pose is None or tc.pose is None:
            out[name] = (math.inf, math.inf)
            continue
        # compare in the world, the target taken as corrected: the design's offset from the target
        want = truth[name].position - truth[onto[0]].position + tc.pose.position
        err_p = float(np.linalg.norm(pc.pose.position - want))
        up = pc.pose.rotation.apply([0.0, 0.0, 1.0])
        err_a = float(np.arccos(np.clip(up @ truth[name].rotation.apply([0.0, 0.0, 1.0]), -1, 1)))
        out[name] = (err_p, err_a)
    return out
