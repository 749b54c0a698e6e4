"""An Assembly seeded from an assembly STEP's instances: their designed placements become the designed
relative poses (tested first), and, unless given, the sequence is read off the mates at those poses.

A part mounts onto the parts that constrain it at those placements (`mounting`: fits and face contacts
of any direction, gravity ordering the candidates and deciding support); the base is the part with the
largest volume unless named.
"""

from __future__ import annotations

import numpy as np

from cadloc.cad.model import PartFeatures
from cadloc.cad.step_import import unique_names

from .errors import UnknownInstance
from .frames import compose, inverse
from .mates import Placed
from .model import Assembly
from .mounting import infer_sequence
from .parts import PartGeometry


def assembly_from_parts(
    parts: list[PartFeatures],
    base: str | None = None,
    sequence: list[tuple[str, tuple[str, ...]]] | None = None,
    gravity: tuple[float, float, float] = (0.0, 0.0, -1.0),
    max_clearance: float = 2e-3,
    name: str = "assembly",
) -> Assembly:
    """The Assembly of the instances in `parts` (features with their placements), by instance name."""
    names = _unique_names(parts)
    by_name = dict(zip(names, parts, strict=True))
    if base is not None and base not in by_name:
        raise UnknownInstance(f"The base '{base}' is not an instance of the assembly ({', '.join(names)}).")
    up = -np.asarray(gravity, float) / np.linalg.norm(gravity)
    placed = {n: Placed(n, PartGeometry(p), p.placement.rotation, p.placement.position) for n, p in by_name.items()}
    if base is None:
        base = max(
            names,
            key=lambda n: (by_name[n].mass.volume, -float(placed[n].to_world(by_name[n].mass.center_of_mass) @ up)),
        )
    if sequence is None:
        sequence = infer_sequence(placed, base, up, max_clearance)
    designed = {}
    for part, onto in sequence:
        designed[part] = compose(inverse(by_name[onto[0]].placement), by_name[part].placement)
    return Assembly(
        name, {n: p.id for n, p in by_name.items()}, base, tuple(sequence), by_name[base].placement, -up, designed
    )


def _unique_names(parts: list[PartFeatures]) -> list[str]:
    """Instance names, unique in file order by the rule of `cad.step_import.unique_names` (the reader
    already applies it; features assembled from several files may still repeat a name)."""
    return unique_names([p.name for p in parts])
