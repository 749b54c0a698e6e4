"""The compiled assembly plan: everything a correction needs that does not depend on the observation,
built once per assembly and reused by every correction of it.

An `AssemblyPlan` holds the assembly, its placement order, each part's geometry arrays (planes with
their regions, axis features, symmetry) and collision shape (samples, boxes, distance grid, the mesh
arrays), and the hypothesis tables of `compile` by configuration (filled as configurations are met: `compile_plan`
fills those of the designed configuration when the assembly has designed poses). It is plain data:
`pickle` and `to_bytes` / `from_bytes` carry it to another process or into a store, and `key` names
its content (the assembly, the features and the options).

    plan = compile_plan(assembly, features, CorrectionOptions())
    correction = correct_planned(plan, observations)
    corrections = correct_planned_many(plan, [observations_1, observations_2])
"""

from __future__ import annotations

import hashlib
import json
import pickle
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import fields, is_dataclass

import numpy as np

from cadloc.cad.model import PartFeatures, Pose

from .compile import Configuration, PartTable, compile_table
from .errors import InvalidAssembly, UnknownPart
from .feasibility import CollisionShape
from .graph import placement_order
from .model import Assembly, Correction, Observation
from .options import CorrectionOptions
from .parts import PartGeometry

PLAN_VERSION = "plan-2"  # changes whenever the plan's content or its meaning changes


def _code_version() -> str:
    """A stamp of the code a plan is made and read by (this package and the features model): a plan
    stored by other code is compiled again, never unpickled into classes that may have changed."""
    from pathlib import Path

    from cadloc.cad import model

    h = hashlib.sha256(PLAN_VERSION.encode())
    here = Path(__file__).parent
    for p in [*sorted(here.glob("*.py")), Path(model.__file__)]:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:32]


CODE_VERSION = _code_version()


class StalePlan(InvalidAssembly):
    """Plan bytes made by another version of the code: compile the plan again."""


class AssemblyPlan:
    """A compiled assembly (see the module docstring). Build it with `compile_plan`."""

    def __init__(
        self,
        assembly: Assembly,
        geometries: dict[str, PartGeometry],
        shapes: dict[str, CollisionShape],
        options: CorrectionOptions,
        key: str,
    ) -> None:
        self.assembly = assembly
        self.order = placement_order(assembly)
        self._targets: dict[str, tuple[str, ...]] = {}
        for inst, onto in assembly.sequence:  # the first entry of an instance, as `Assembly.targets`
            self._targets.setdefault(inst, tuple(onto))
        self.geometries = geometries
        self.shapes = shapes
        self.options = options
        self.key = key
        self.tables: dict[tuple[object, ...], PartTable] = {}

    def targets(self, instance: str) -> tuple[str, ...]:
        """`Assembly.targets` by a dict (the assembly's is a search of its sequence)."""
        found = self._targets.get(instance)
        return found if found is not None else self.assembly.targets(instance)

    def geometry(self, instance: str) -> PartGeometry:
        return self.geometries[self.assembly.parts[instance]]

    def shape(self, instance: str) -> CollisionShape:
        return self.shapes[self.assembly.parts[instance]]

    def table(
        self,
        config: Configuration,
        geom: PartGeometry,
        designed: Pose | None,
        observed: tuple[object, np.ndarray] | None = None,
    ) -> PartTable:
        """The hypothesis table of a part in this configuration, compiled on first use and kept (unless
        the configuration's hypotheses depend on the observation: then `observed`, in the anchor frame)."""
        if config.key is None:
            return compile_table(geom, config.view, config.groups, designed, self.options.max_clearance, observed)
        t = self.tables.get(config.key)
        if t is None:
            t = compile_table(geom, config.view, config.groups, designed, self.options.max_clearance)
            self.tables[config.key] = t
        return t

    def to_bytes(self) -> bytes:
        """The plan as bytes for a store or another process: the code stamp (`CODE_VERSION`, 32 ASCII
        bytes) then the zlib-compressed pickle."""
        return CODE_VERSION.encode() + zlib.compress(pickle.dumps(self, protocol=pickle.HIGHEST_PROTOCOL), 1)

    @classmethod
    def from_bytes(cls, data: bytes) -> AssemblyPlan:
        """A plan back from `to_bytes`; StalePlan if the bytes were made by other code (they are not
        unpickled then), InvalidAssembly if they are not a plan."""
        stamp = data[: len(CODE_VERSION)]
        if stamp != CODE_VERSION.encode():
            raise StalePlan(
                f"The compiled plan was made by other code ({stamp[:12]!r}, not {CODE_VERSION[:12]!r}): "
                "compile it again."
            )
        try:
            plan = pickle.loads(zlib.decompress(data[len(CODE_VERSION) :]))
        except Exception as e:  # noqa: BLE001 - any unpickling failure means the bytes are not a plan
            raise InvalidAssembly(f"These bytes are not a compiled plan ({type(e).__name__}).") from None
        if not isinstance(plan, cls):
            raise InvalidAssembly("These bytes are not a compiled plan.")
        return plan


def compile_plan(
    assembly: Assembly,
    features: Mapping[str, PartFeatures],
    options: CorrectionOptions | None = None,
) -> AssemblyPlan:
    """Compile an assembly: validate its sequence, precompute every part's arrays and collision shape,
    and, when every instance has a designed pose, the hypothesis tables of the designed configuration.

    `features` maps the assembly's part references to features (with meshes, for the collision tests)."""
    options = options or CorrectionOptions()
    placement_order(assembly)
    for inst, ref in assembly.parts.items():
        if ref not in features:
            raise UnknownPart(f"Instance '{inst}' names part '{ref}', whose features are not available.")
    refs = sorted(set(assembly.parts.values()))
    geometries = {ref: _geometry(features[ref]) for ref in refs}
    shapes = {ref: CollisionShape(geometries[ref]) for ref in refs}
    for shape in shapes.values():  # the distance grids too: a worker that reads the plan need not build them
        if shape.has_mesh:
            shape.bound()
    plan = AssemblyPlan(assembly, geometries, shapes, options, plan_key(assembly, features, options))
    if options.method == "ours" and all(i in assembly.designed for i in plan.order[1:]) and len(plan.order) > 1:
        from .correction import correct_planned

        correct_planned(plan, designed_observations(assembly))
    return plan


def _geometry(features: PartFeatures) -> PartGeometry:
    g = PartGeometry(features)
    _ = g.regions, g.radius, g.surface_samples  # computed here, carried by the plan
    return g


def designed_observations(assembly: Assembly) -> dict[str, Observation]:
    """Exact observations at the designed poses (the base at `base_pose`)."""
    from .frames import compose

    world = {assembly.base: assembly.base_pose}
    for inst in placement_order(assembly)[1:]:
        onto = assembly.targets(inst)
        world[inst] = compose(world[onto[0]], assembly.designed[inst])
    return {name: Observation(pose) for name, pose in world.items()}


def plan_key(
    assembly: Assembly,
    features: Mapping[str, PartFeatures],
    options: CorrectionOptions,
    digest: Callable[[PartFeatures], str] | None = None,
) -> str:
    """A content key: changes when the assembly, the features it uses or the options change.
    `digest` (default `features_digest`) may be a cached form of it."""
    digest = digest or features_digest
    h = hashlib.sha256(PLAN_VERSION.encode())
    h.update(json.dumps(assembly.to_dict(), sort_keys=True).encode())
    for ref in sorted(set(assembly.parts.values())):
        h.update(ref.encode())
        h.update((digest(features[ref]) if ref in features else "-").encode())
    h.update(json.dumps(options.to_dict(), sort_keys=True).encode())
    return h.hexdigest()


def features_digest(features: PartFeatures) -> str:
    """A content digest of a part's features (arrays by their bytes)."""
    h = hashlib.sha256()
    _digest(features, h)
    return h.hexdigest()


def _digest(x: object, h: hashlib._Hash) -> None:
    if isinstance(x, np.ndarray):
        h.update(str(x.shape).encode())
        h.update(np.ascontiguousarray(x, dtype=np.float64 if x.dtype.kind == "f" else x.dtype).tobytes())
    elif is_dataclass(x) and not isinstance(x, type):
        h.update(type(x).__name__.encode())
        for f in fields(x):
            _digest(getattr(x, f.name), h)
    elif isinstance(x, tuple | list):
        h.update(b"[")
        for v in x:
            _digest(v, h)
        h.update(b"]")
    else:
        h.update(repr(x).encode())


def correct_planned(plan: AssemblyPlan, observations: Mapping[str, Observation]) -> Correction:
    """Correct one set of observations (world poses by instance) with a compiled plan."""
    from .correction import correct_planned as run

    return run(plan, observations)


def correct_planned_many(plan: AssemblyPlan, many: Sequence[Mapping[str, Observation]]) -> list[Correction]:
    """Correct several sets of observations (several frames of a camera) with one plan."""
    from .correction import correct_planned as run

    return [run(plan, obs) for obs in many]
