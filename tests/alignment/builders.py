"""Small parts with known mates for the alignment tests (mm in build123d, features in metres).

- `base_plate`: 100 x 60 x 10, top face at z = 10; round through holes and square through holes at
  given (x, y) centres, and blind holes (10 deep from the top, the plate 20 thick then).
- `collared_pin`: a D7.8 shank 10 long (z 0..10), a D12 collar 2 long, an upper D7.8 shank 8 long.
- `bracket`: 80 x 20 x 5 with round holes at given x positions and diameters.
- `square_peg`: a 10 x 10 end 10 long under a 14 x 14 collar 3 long.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cadloc.alignment.mates import Placed
from cadloc.alignment.model import Observation
from cadloc.alignment.parts import PartGeometry
from cadloc.cad.features import ExtractOptions, extract_step_bytes
from cadloc.cad.model import Pose
from cadloc.cad.step_export import write_step

MM = 1e-3


def features(shape, name: str, tmp_dir):
    path = write_step(tmp_dir / f"{name}.step", {name: shape.wrapped})
    [pf] = extract_step_bytes(path.read_bytes(), path.name, ExtractOptions(mesh=True))
    return pf


def base_plate(round_holes=(), square_holes=(), blind=(), thickness=10.0, hole_d=8.0, square=10.4):
    from build123d import Align, Box, BuildPart, Cylinder, Locations, Mode

    with BuildPart() as p:
        Box(100, 60, thickness, align=(Align.CENTER, Align.CENTER, Align.MIN))
        for x, y in round_holes:
            with Locations((x, y, 0)):
                Cylinder(hole_d / 2, thickness, align=(Align.CENTER, Align.CENTER, Align.MIN), mode=Mode.SUBTRACT)
        for x, y in square_holes:
            with Locations((x, y, 0)):
                Box(square, square, thickness, align=(Align.CENTER, Align.CENTER, Align.MIN), mode=Mode.SUBTRACT)
        for (x, y), d in blind:
            with Locations((x, y, thickness - 10)):
                Cylinder(d / 2, 10, align=(Align.CENTER, Align.CENTER, Align.MIN), mode=Mode.SUBTRACT)
    return p.part


def collared_pin(d=7.8):
    from build123d import Align, BuildPart, Cylinder, Locations

    with BuildPart() as p:
        Cylinder(d / 2, 10, align=(Align.CENTER, Align.CENTER, Align.MIN))
        with Locations((0, 0, 10)):
            Cylinder(6, 2, align=(Align.CENTER, Align.CENTER, Align.MIN))
        with Locations((0, 0, 12)):
            Cylinder(d / 2, 8, align=(Align.CENTER, Align.CENTER, Align.MIN))
    return p.part


def plain_pin(d=7.8, length=20.0):
    from build123d import Align, Cylinder

    return Cylinder(d / 2, length, align=(Align.CENTER, Align.CENTER, Align.MIN))


def bracket(holes=((-30.0, 8.2), (30.0, 8.2))):
    from build123d import Align, Box, BuildPart, Cylinder, Locations, Mode

    with BuildPart() as p:
        Box(80, 20, 5, align=(Align.CENTER, Align.CENTER, Align.MIN))
        for x, d in holes:
            with Locations((x, 0, 0)):
                Cylinder(d / 2, 5, align=(Align.CENTER, Align.CENTER, Align.MIN), mode=Mode.SUBTRACT)
    return p.part


def square_peg():
    from build123d import Align, Box, BuildPart, Locations

    with BuildPart() as p:
        Box(10, 10, 10, align=(Align.CENTER, Align.CENTER, Align.MIN))
        with Locations((0, 0, 10)):
            Box(14, 14, 3, align=(Align.CENTER, Align.CENTER, Align.MIN))
    return p.part


def pose(x=0.0, y=0.0, z=0.0, rot: Rotation | None = None) -> Pose:
    """A pose from millimetres."""
    return Pose(np.array([x, y, z]) * MM, (rot or Rotation.identity()).as_quat())


def observe(true: Pose, dp_mm=(0.0, 0.0, 0.0), rot: Rotation | None = None) -> Observation:
    """An observation of `true`: R_obs = rot * R_true (world frame), p_obs = p_true + dp."""
    r = (rot or Rotation.identity()) * true.rotation
    return Observation(Pose(true.position + np.asarray(dp_mm) * MM, r.as_quat()))


def placed(name: str, pf, p: Pose) -> Placed:
    return Placed(name, PartGeometry(pf), p.rotation, p.position)
