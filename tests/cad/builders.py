"""Parts with known features for the tests, and a helper to run them through STEP and back."""

from __future__ import annotations

from pathlib import Path

from cadloc.cad.features import ExtractOptions, extract_step_bytes
from cadloc.cad.model import PartFeatures
from cadloc.cad.step_export import write_step

PLATE = (100.0, 60.0, 20.0)  # mm, centred on the origin: z from -10 to 10


def to_step(tmp_path: Path, shape, name: str = "part", unit: str = "mm", instances=None) -> Path:
    """Write a build123d part (or a kernel shape) to STEP; `instances` as in `write_step`."""
    wrapped = getattr(shape, "wrapped", shape)
    products = shape if isinstance(shape, dict) else {name: wrapped}
    products = {k: getattr(v, "wrapped", v) for k, v in products.items()}
    return write_step(tmp_path / f"{name}.step", products, instances, unit=unit)


def features_of(tmp_path: Path, shape, name: str = "part", unit: str = "mm", mesh: bool = False) -> PartFeatures:
    path = to_step(tmp_path, shape, name, unit)
    parts = extract_step_bytes(path.read_bytes(), path.name, ExtractOptions(mesh=mesh))
    assert len(parts) == 1
    return parts[0]


def plate_with_holes():
    """A 100 x 60 x 20 plate with one of each round hole kind, a boss and a square hole and pocket.

    - through hole D10 at (-35, 0)
    - counterbored through hole D8, counterbore D14 x 5 deep at (35, 0)
    - countersunk blind hole D6, 12 deep, countersink D12 at 90 degrees at (0, 18)
    - plain blind hole D8, 8 deep at (0, -18)
    - boss D12, 15 tall on the top face at (0, 0)
    - square through-hole 10 x 10 at (-35, 20), square pocket 12 x 8, 6 deep at (35, -20)
    """
    from build123d import Align, Box, BuildPart, CounterBoreHole, CounterSinkHole, Cylinder, Hole, Locations, Mode

    w, h, t = PLATE
    with BuildPart() as p:
        Box(w, h, t)
        with Locations((-35, 0, t / 2)):
            Hole(5)
        with Locations((35, 0, t / 2)):
            CounterBoreHole(4, 7, 5)
        with Locations((0, 18, t / 2)):
            CounterSinkHole(3, 6, 12, counter_sink_angle=90)
        with Locations((0, -18, t / 2)):
            Hole(4, depth=8)
        with Locations((0, 0, t / 2)):
            Cylinder(6, 15, align=(Align.CENTER, Align.CENTER, Align.MIN))
        with Locations((-35, 20, 0)):
            Box(10, 10, t, mode=Mode.SUBTRACT)
        with Locations((35, -20, t / 2 - 3)):
            Box(12, 8, 6, mode=Mode.SUBTRACT)
    return p.part
