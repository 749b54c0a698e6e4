"""The Cranfield assembly benchmark, modelled parametrically (build123d) from `shared/cranfield.md`.

Every part is built in its own frame (millimetres inside the kernel, as build123d works); the
designed placements are in metres in the frame of the bottom face plate, which lies flat with its
lower face on z = 0 and gravity along -z. The remake's figures overlap the pendulum hub (R45) with the
separator (its edge 40 mm from the shaft axis); we resolve it with a smaller hub (D76 by default,
`hub_diameter`), which still leaves a 6 mm wall around the pendulum's square hole.

Parts and their frames:
- face plate: profile in x-y, 30 thick along +z; shaft hole at (0, 20), square holes at (+-54, -55),
  round holes at (+-84.16, 104.38); every hole chamfered 3 mm on both faces.
- round peg / square peg / shaft: axis +z from z = 0 to 90 (end, collar or square middle, end).
- separator: 240 along x, 70 along y (centred), 30 along z; the +y long edge's corners chamfered.
- pendulum: hub about the origin, 30 thick along +z, rod along +y to y = 160, end pin along +y.
- pendulum head: disc about +z, 20 thick, blind hole from its z = 0 face.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from .model import PartFeatures, Pose

if TYPE_CHECKING:  # build123d's types, for annotations only
    from collections.abc import Callable

    from build123d import BuildPart, Edge, Part


@dataclass(frozen=True)
class CranfieldDims:
    """The benchmark's figures (mm, as in cranfield.md); `clearance` is the radial clearance of the
    pegs in their holes and of the separator on the square collars, `shaft_clearance` that of the
    shaft in the plates and of the pendulum's square hole on the shaft."""

    thickness: float = 30.0
    clearance: float = 1.0
    shaft_clearance: float = 1.5
    chamfer: float = 3.0
    bar_corner_chamfer: float = 10.0
    round_end: float = 30.0
    round_collar: float = 40.0
    square_end: float = 30.0
    square_collar: float = 40.0
    shaft_end: float = 40.0
    shaft_square: float = 45.0
    square_corner: float = 5.0
    separator_length: float = 240.0
    separator_width: float = 70.0
    separator_pitch: float = 108.0
    separator_corner_chamfer: float = 15.0
    hub_diameter: float = 76.0
    rod_width: float = 30.0
    rod_length: float = 160.0
    pin_diameter: float = 20.0
    pin_length: float = 13.0
    head_diameter: float = 60.0
    head_thickness: float = 20.0
    head_hole_depth: float = 15.0
    head_countersink: float = 3.0
    shaft_hole_at: tuple[float, float] = (0.0, 20.0)
    square_holes_at: tuple[float, float] = (54.0, -55.0)
    round_holes_at: tuple[float, float] = (84.16, 104.38)
    arch_radii: tuple[float, float] = (100.0, 150.0)
    half_width: float = 124.0

    @property
    def round_hole(self) -> float:
        return self.round_end + 2 * self.clearance

    @property
    def square_hole(self) -> float:
        return self.square_end + 2 * self.clearance

    @property
    def shaft_hole(self) -> float:
        return self.shaft_end + 2 * self.shaft_clearance

    @property
    def separator_hole(self) -> float:
        return self.square_collar + 2 * self.clearance

    @property
    def pendulum_hole(self) -> float:
        return self.shaft_square + 2 * self.shaft_clearance


# ----------------------------------------------------------------------------------------- parts


def _built(bp: BuildPart) -> Part:
    """The part a builder made (build123d types it as optional)."""
    return _part(bp.part)


def _part(shape: object) -> Part:
    from build123d import Part

    assert isinstance(shape, Part), f"expected a Part, got {type(shape).__name__}"
    return shape


def _chamfer_hole_edges(
    part: Part, dims: CranfieldDims, z_faces: tuple[float, float], keep_outline: bool = True
) -> Part:
    """Chamfer every inner (hole) edge lying on the planar faces z = z_faces."""
    from build123d import Axis as BAxis
    from build123d import chamfer

    edges: list[Edge] = []
    for face in part.faces().filter_by(BAxis.Z):
        z = face.center().Z
        if min(abs(z - zf) for zf in z_faces) > 1e-6:
            continue
        for wire in face.inner_wires():
            edges.extend(wire.edges())
    return _part(chamfer(edges, dims.chamfer)) if edges else part


def face_plate(dims: CranfieldDims = CranfieldDims()) -> Part:
    """One face plate (top and bottom are the same part)."""
    from build123d import Axis as BAxis
    from build123d import (
        Box,
        BuildPart,
        BuildSketch,
        Circle,
        Cylinder,
        Locations,
        Mode,
        Rectangle,
        add,
        chamfer,
        extrude,
    )

    t = dims.thickness
    cx, cy = dims.shaft_hole_at
    r_in, r_out = dims.arch_radii
    neck_top = cy + r_in + 10.0
    with BuildSketch() as arch:
        with Locations((cx, cy)):
            Circle(r_out)
            Circle(r_in, mode=Mode.SUBTRACT)
        with Locations((0, cy + r_out / 2)):
            Rectangle(2 * dims.half_width, r_out, mode=Mode.INTERSECT)
    with BuildSketch() as sk:
        add(arch.sketch)
        with Locations((0, -55)):
            Rectangle(240, 70)
        with Locations((0, (-20 + neck_top) / 2)):
            Rectangle(80, neck_top + 20)
    with BuildPart() as bp:
        extrude(sk.sketch, t)
        # lower bar corners
        corner_edges = [
            e
            for e in bp.edges().filter_by(BAxis.Z)
            if abs(abs(e.center().X) - 120) < 1e-6 and abs(e.center().Y + 90) < 1e-6
        ]
        chamfer(corner_edges, dims.bar_corner_chamfer)
        with Locations((cx, cy, t / 2)):
            Cylinder(dims.shaft_hole / 2, t, mode=Mode.SUBTRACT)
        for sx in (-1, 1):
            with Locations((sx * dims.round_holes_at[0], dims.round_holes_at[1], t / 2)):
                Cylinder(dims.round_hole / 2, t, mode=Mode.SUBTRACT)
            with Locations((sx * dims.square_holes_at[0], dims.square_holes_at[1], t / 2)):
                Box(dims.square_hole, dims.square_hole, t, mode=Mode.SUBTRACT)
    return _chamfer_hole_edges(_built(bp), dims, (0.0, t))


def _stack(sections: list[tuple[Callable[[], object], float]]) -> Part:
    """Stack prisms along +z: each section is (sketch builder, length)."""
    from build123d import BuildPart, BuildSketch, extrude
    from build123d import Plane as BPlane

    with BuildPart() as bp:
        z = 0.0
        for make, length in sections:
            with BuildSketch(BPlane.XY.offset(z)) as sk:
                make()
            extrude(sk.sketch, length)
            z += length
    return _built(bp)


def _circle(d: float) -> Callable[[], object]:
    from build123d import Circle

    return lambda: Circle(d / 2)


def _square(a: float, r: float = 0.0) -> Callable[[], object]:
    from build123d import Rectangle, RectangleRounded

    return (lambda: RectangleRounded(a, a, r)) if r > 0 else (lambda: Rectangle(a, a))


def round_peg(dims: CranfieldDims = CranfieldDims()) -> Part:
    return _stack(
        [(_circle(dims.round_end), 30.0), (_circle(dims.round_collar), 30.0), (_circle(dims.round_end), 30.0)]
    )


def square_peg(dims: CranfieldDims = CranfieldDims()) -> Part:
    return _stack(
        [(_square(dims.square_end), 30.0), (_square(dims.square_collar), 30.0), (_square(dims.square_end), 30.0)]
    )


def shaft(dims: CranfieldDims = CranfieldDims()) -> Part:
    return _stack(
        [
            (_circle(dims.shaft_end), 30.0),
            (_square(dims.shaft_square, dims.square_corner), 30.0),
            (_circle(dims.shaft_end), 30.0),
        ]
    )


def separator(dims: CranfieldDims = CranfieldDims()) -> Part:
    from build123d import Axis as BAxis
    from build123d import Box, BuildPart, Locations, Mode, chamfer

    L, W, t = dims.separator_length, dims.separator_width, dims.thickness
    with BuildPart() as bp:
        with Locations((0, 0, t / 2)):
            Box(L, W, t)
        corners = [
            e
            for e in bp.edges().filter_by(BAxis.Z)
            if abs(e.center().Y - W / 2) < 1e-6 and abs(abs(e.center().X) - L / 2) < 1e-6
        ]
        chamfer(corners, dims.separator_corner_chamfer)
        for sx in (-1, 1):
            with Locations((sx * dims.separator_pitch / 2, 0, t / 2)):
                Box(dims.separator_hole, dims.separator_hole, t, mode=Mode.SUBTRACT)
    return _chamfer_hole_edges(_built(bp), dims, (0.0, t))


def pendulum(dims: CranfieldDims = CranfieldDims()) -> Part:
    from build123d import (
        Box,
        BuildPart,
        BuildSketch,
        Cylinder,
        Locations,
        Mode,
        RectangleRounded,
        Rot,
        extrude,
    )
    from build123d import Plane as BPlane

    t = dims.thickness
    with BuildPart() as bp:
        with Locations((0, 0, t / 2)):
            Cylinder(dims.hub_diameter / 2, t)
        with Locations((0, dims.rod_length / 2, t / 2)):
            Box(dims.rod_width, dims.rod_length, t)
        with BuildSketch(BPlane.XY) as sk:
            RectangleRounded(dims.pendulum_hole, dims.pendulum_hole, dims.square_corner)
        extrude(sk.sketch, t, mode=Mode.SUBTRACT)
        with Locations((0, dims.rod_length + dims.pin_length / 2, t / 2)):
            with Locations(Rot(90, 0, 0)):
                Cylinder(dims.pin_diameter / 2, dims.pin_length)
    return _built(bp)


def pendulum_head(dims: CranfieldDims = CranfieldDims()) -> Part:
    from build123d import Align, BuildPart, Cylinder, Mode, chamfer

    with BuildPart() as bp:
        Cylinder(dims.head_diameter / 2, dims.head_thickness, align=(Align.CENTER, Align.CENTER, Align.MIN))
        Cylinder(
            dims.pin_diameter / 2,
            dims.head_hole_depth,
            align=(Align.CENTER, Align.CENTER, Align.MIN),
            mode=Mode.SUBTRACT,
        )
    part = _built(bp)
    rim = [
        e
        for e in part.edges()
        if abs(e.center().Z) < 1e-6 and e.geom_type.name == "CIRCLE" and abs(e.radius - dims.pin_diameter / 2) < 1e-6
    ]
    return _part(chamfer(rim, dims.head_countersink))


# -------------------------------------------------------------------------------------- assembly


@dataclass(frozen=True)
class CranfieldAssembly:
    """The products (kernel shapes, mm), the designed instances (name, product, placement in m), the
    assembly sequence (part onto target(s)), and the base instance."""

    products: dict[str, object]
    instances: list[tuple[str, str, Pose]]
    sequence: list[tuple[str, tuple[str, ...]]]
    base: str = "plate_bottom"
    dims: CranfieldDims = field(default_factory=CranfieldDims)

    def placement(self, name: str) -> Pose:
        return next(p for n, _, p in self.instances if n == name)


def _pose(x: float, y: float, z: float, rot: Rotation | None = None) -> Pose:
    q = (rot or Rotation.identity()).as_quat()
    return Pose(np.array([x, y, z]) * 1e-3, q)


def cranfield_layout(
    dims: CranfieldDims = CranfieldDims(),
) -> tuple[list[tuple[str, str, Pose]], list[tuple[str, tuple[str, ...]]]]:
    """The designed instances (name, product, placement in m) and the assembly sequence (part onto
    targets), without building any geometry (no kernel)."""
    t = dims.thickness
    cx, cy = dims.shaft_hole_at
    rx, ry = dims.round_holes_at
    sx, sy = dims.square_holes_at
    rod_end_y = cy + dims.rod_length
    instances = [
        ("plate_bottom", "face_plate", _pose(0, 0, 0)),
        ("round_peg_left", "round_peg", _pose(-rx, ry, 0)),
        ("round_peg_right", "round_peg", _pose(rx, ry, 0)),
        ("square_peg_left", "square_peg", _pose(-sx, sy, 0)),
        ("square_peg_right", "square_peg", _pose(sx, sy, 0)),
        ("separator", "separator", _pose(0, sy, t)),
        ("shaft", "shaft", _pose(cx, cy, 0)),
        ("pendulum", "pendulum", _pose(cx, cy, t)),
        ("plate_top", "face_plate", _pose(0, 0, 2 * t)),
        ("pendulum_head", "pendulum_head", _pose(cx, rod_end_y, 1.5 * t, Rotation.from_euler("x", -90, degrees=True))),
    ]
    sequence = [
        ("round_peg_left", ("plate_bottom",)),
        ("round_peg_right", ("plate_bottom",)),
        ("square_peg_left", ("plate_bottom",)),
        ("square_peg_right", ("plate_bottom",)),
        ("separator", ("plate_bottom", "square_peg_left", "square_peg_right")),
        ("shaft", ("plate_bottom",)),
        ("pendulum", ("shaft", "plate_bottom")),
        ("plate_top", ("shaft", "round_peg_left", "round_peg_right", "square_peg_left", "square_peg_right")),
        ("pendulum_head", ("pendulum",)),
    ]
    return instances, sequence


def cranfield_assembly(dims: CranfieldDims = CranfieldDims()) -> CranfieldAssembly:
    """Build every part and place it as designed."""
    products = {
        "face_plate": face_plate(dims).wrapped,
        "round_peg": round_peg(dims).wrapped,
        "square_peg": square_peg(dims).wrapped,
        "shaft": shaft(dims).wrapped,
        "separator": separator(dims).wrapped,
        "pendulum": pendulum(dims).wrapped,
        "pendulum_head": pendulum_head(dims).wrapped,
    }
    instances, sequence = cranfield_layout(dims)
    return CranfieldAssembly(products, instances, sequence, "plate_bottom", dims)


def write_cranfield(out_dir: str | Path, dims: CranfieldDims = CranfieldDims()) -> dict[str, Path]:
    """Write the assembly STEP (`cranfield_assembly.step`) and one STEP per product into `out_dir`.

    Returns the written paths by product name, plus "assembly".
    """
    from .step_export import write_step

    out = Path(out_dir)
    asm = cranfield_assembly(dims)
    paths = {
        "assembly": write_step(out / "cranfield_assembly.step", asm.products, asm.instances, assembly_name="cranfield")
    }
    for name, shape in asm.products.items():
        paths[name] = write_step(out / f"{name}.step", {name: shape})
    return paths


def cranfield_features(dims: CranfieldDims = CranfieldDims(), timeout: float = 300.0) -> dict[str, PartFeatures]:
    """Features (with meshes) of every Cranfield product, read back from the STEP files they are
    written to, by product name. The kernel runs in a child process (`sandbox`)."""
    from .sandbox import run_in_child

    features: dict[str, PartFeatures] = run_in_child({"task": "cranfield", "dims": dims}, "cranfield", timeout)
    return features


def cranfield_step_files(dims: CranfieldDims = CranfieldDims(), timeout: float = 300.0) -> dict[str, bytes]:
    """The STEP bytes of every Cranfield product (and "assembly"), written in a child process."""
    from .sandbox import run_in_child

    files: dict[str, bytes] = run_in_child({"task": "cranfield_files", "dims": dims}, "cranfield", timeout)
    return files


def _cranfield_files_task(dims: CranfieldDims) -> dict[str, bytes]:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        return {name: path.read_bytes() for name, path in write_cranfield(tmp, dims).items()}


def _cranfield_task(dims: CranfieldDims) -> dict[str, PartFeatures]:
    """Child-process side of `cranfield_features`."""
    import tempfile

    from .features import ExtractOptions, extract_step_bytes

    with tempfile.TemporaryDirectory() as tmp:
        paths = write_cranfield(tmp, dims)
        out = {}
        for name, path in paths.items():
            if name != "assembly":
                [pf] = extract_step_bytes(path.read_bytes(), path.name, ExtractOptions(mesh=True))
                out[name] = pf
    return out
