"""Assembly STEP files with known mates, built with cadquery (mm), for the sequence-inference tests.

Every fit is zero clearance: the rods, pins, bolt shanks and the holes they go through all have a 5 mm
radius (threads not modelled), as a fastener drawn at its nominal size is. Every part's placement and
every expected mount follows from the construction below:

- `rod_brackets`: a 200 x 100 x 10 plate (top at z = 10); two L-brackets (a 40 x 60 x 8 flange on the plate,
  located by three R5 holes lined up with the plate's, an 8 thick 60 high wall) with their walls at x in [-64,
  -56] and [56, 64]; a rod (R5, 144 long) along x at z = 55 through R5 holes in both walls; an M10 nut (8
  thick) on each end of the rod against the wall's outer face, the rod's ends flush with the nuts' outer
  faces. With `collars`, the rod carries two R8 collars 30 long whose outer faces bear on the walls' inner
  faces (x = -56 and 56): a plain rod has no face that seats it along its axis.
- `bolted`: the plate with three R5 holes, one bracket whose flange has three R5 holes over them, three
  bolts (hex head 5 thick on the flange, R5 shank 26 long through flange and plate) and a nut under the
  plate on each, the shank's end flush with the nut's lower face. With `nested`, each bolt and its nut are
  one `fastener` sub-assembly instanced three times.
- `side_pin`: a frame (the plate with a 20 x 40 x 40 wall standing on it, one solid) with an R5 hole along x
  through the wall at z = 30, and a headed pin (R8 head 4 thick, R5 shank 20 long) in that hole, its head
  against the wall's +x face: held from the side.
- `nut_under_plate`: the plate and a nut against its underside, nothing through either.
"""

from __future__ import annotations

import math
from pathlib import Path

R = 5.0  # the one fit radius (mm)
NUT_AF = 16.0  # across flats
NUT_T = 8.0
HEAD_T = 5.0
PLATE_T = 10.0
FLANGE_T = 8.0
WALL_T = 8.0
COLLAR_R, COLLAR_T = 8.0, 30.0
ROD_Z = 55.0  # the rod's axis height (mm)
FLANGE_HOLES = ((18.0, -20.0), (18.0, 20.0), (32.0, 0.0))  # in a bracket's frame (mm): no shift maps two onto two
BOLTED_AT = -50.0  # x of the bolted bracket's frame (mm)
BOLT_XY = tuple((BOLTED_AT + x, y) for x, y in FLANGE_HOLES)  # where the bolts go through the plate (mm)


def _cq():
    import cadquery as cq

    return cq


def plate(holes: tuple[tuple[float, float], ...] = ()):
    cq = _cq()
    wp = cq.Workplane("XY").box(200, 100, PLATE_T, centered=(True, True, False))
    if holes:
        wp = wp.faces(">Z").workplane(origin=(0, 0, PLATE_T)).pushPoints(list(holes)).hole(2 * R)
    return wp


def bracket(flange_holes: tuple[tuple[float, float], ...] = FLANGE_HOLES):
    """An L-bracket in its own frame: flange x in [0, 40], y in [-30, 30], z in [0, 8]; wall x in [0, 8]
    up to z = 60, with an R5 hole along x at z = ROD_Z - PLATE_T; flange holes at (x, y) in its frame."""
    cq = _cq()
    flange = cq.Workplane("XY").box(40, 60, FLANGE_T, centered=(False, True, False))
    wall = cq.Workplane("XY").box(WALL_T, 60, 60, centered=(False, True, False))
    body = flange.union(wall)
    hole = cq.Workplane("YZ").circle(R).extrude(WALL_T).translate((0, 0, ROD_Z - PLATE_T))
    body = body.cut(hole)
    for x, y in flange_holes:
        body = body.cut(cq.Workplane("XY").circle(R).extrude(FLANGE_T).translate((x, y, 0)))
    return body


def nut():
    """A hex nut: z in [0, 8], an R5 hole along z."""
    cq = _cq()
    return (
        cq.Workplane("XY").polygon(6, NUT_AF / math.cos(math.pi / 6)).extrude(NUT_T).faces(">Z").workplane().hole(2 * R)
    )


def bolt(shank: float):
    """A hex bolt: head z in [0, 5], R5 shank z in [-shank, 0]."""
    cq = _cq()
    head = cq.Workplane("XY").polygon(6, NUT_AF / math.cos(math.pi / 6)).extrude(HEAD_T)
    return head.union(cq.Workplane("XY").circle(R).extrude(-shank))


def rod(length: float, collar_gap: float | None = None):
    """A rod along z, z in [0, length]; with `collar_gap`, an R8 collar 30 long each side of the middle,
    their outer faces `collar_gap` apart (they then bear on the brackets' inner faces)."""
    cq = _cq()
    body = cq.Workplane("XY").circle(R).extrude(length)
    if collar_gap is not None:
        for z0 in (length / 2 - collar_gap / 2, length / 2 + collar_gap / 2 - COLLAR_T):
            body = body.union(cq.Workplane("XY").circle(COLLAR_R).extrude(COLLAR_T).translate((0, 0, z0)))
    return body


def headed_pin():
    """A pin along z: an R8 head z in [0, 4], an R5 shank z in [-20, 0]."""
    cq = _cq()
    return cq.Workplane("XY").circle(8).extrude(4).union(cq.Workplane("XY").circle(R).extrude(-20))


def _loc(x: float = 0, y: float = 0, z: float = 0, axis: tuple[float, float, float] = (0, 0, 1), angle: float = 0):
    cq = _cq()
    return cq.Location(cq.Vector(x, y, z), cq.Vector(*axis), angle)


def rod_brackets(collars: bool = False):
    cq = _cq()
    a = cq.Assembly(name="rod_collars" if collars else "rod_brackets")
    holes = [(-64 + x, y) for x, y in FLANGE_HOLES] + [(64 - x, -y) for x, y in FLANGE_HOLES]
    a.add(plate(tuple(holes)), name="plate")
    b = bracket()
    a.add(b, name="bracket_left", loc=_loc(-64, 0, PLATE_T))
    a.add(b, name="bracket_right", loc=_loc(64, 0, PLATE_T, angle=180))
    length = 2 * (64 + NUT_T)
    # the rod's z axis turned onto world x, starting at x = -72
    a.add(
        rod(length, 2 * 56.0 if collars else None),
        name="rod",
        loc=_loc(-64 - NUT_T, 0, ROD_Z, axis=(0, 1, 0), angle=90),
    )
    n = nut()
    a.add(n, name="nut_left", loc=_loc(-64, 0, ROD_Z, axis=(0, 1, 0), angle=-90))  # z -> -x, face on x = -64
    a.add(n, name="nut_right", loc=_loc(64, 0, ROD_Z, axis=(0, 1, 0), angle=90))  # z -> +x, face on x = 64
    return a


def bolted(nested: bool = False):
    cq = _cq()
    a = cq.Assembly(name="bolted_subassemblies" if nested else "bolted")
    a.add(plate(BOLT_XY), name="plate")
    a.add(bracket(), name="bracket", loc=_loc(BOLTED_AT, 0, PLATE_T))
    shank = FLANGE_T + PLATE_T + NUT_T
    top = PLATE_T + FLANGE_T
    b, n = bolt(shank), nut()
    if nested:
        fastener = cq.Assembly(name="fastener")
        fastener.add(b, name="bolt")
        fastener.add(n, name="nut", loc=_loc(0, 0, -(FLANGE_T + PLATE_T + NUT_T)))
        for i, (x, y) in enumerate(BOLT_XY, 1):
            a.add(fastener, name=f"fastener{i}", loc=_loc(x, y, top))
        return a
    for i, (x, y) in enumerate(BOLT_XY, 1):
        a.add(b, name=f"bolt{i}", loc=_loc(x, y, top))
        a.add(n, name=f"nut{i}", loc=_loc(x, y, -NUT_T))
    return a


def side_pin():
    cq = _cq()
    a = cq.Assembly(name="side_pin")
    wall = cq.Workplane("XY").box(20, 40, 40, centered=(True, True, False)).translate((0, 0, PLATE_T))
    frame = plate().union(wall)
    frame = frame.cut(cq.Workplane("YZ").circle(R).extrude(20).translate((-10, 0, PLATE_T + 20)))
    a.add(frame, name="frame")
    # the pin's z axis onto world +x: its head on the wall's +x face (x = 10), the shank in the hole
    a.add(headed_pin(), name="pin", loc=_loc(10, 0, PLATE_T + 20, axis=(0, 1, 0), angle=90))
    return a


def write(assembly, path: Path) -> Path:
    """Write a cadquery Assembly to a STEP file (its names on the instances)."""
    assembly.save(str(path), exportType="STEP")
    return path


def nut_under_plate():
    """The plate with a nut pressed against its underside and nothing through it: held from above only."""
    cq = _cq()
    a = cq.Assembly(name="nut_alone")
    a.add(plate(), name="plate")
    a.add(nut(), name="nut", loc=_loc(0, 0, -NUT_T))
    return a
