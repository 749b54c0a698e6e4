"""The contract's Assembly, Poses and Correction documents as frozen dataclasses, with validation.

Poses are world-frame `cadloc.cad.model.Pose` (metres, unit quaternion x, y, z, w).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cadloc.cad.model import Pose

from .errors import InvalidAssembly, InvalidPose, UnknownInstance
from .types import MateKind, Status

QUAT_NORM_TOLERANCE = 1e-3  # |q| within 1 +- this is normalised; further off is rejected


def parse_pose(d: Any, where: str) -> Pose:
    """A contract Pose from JSON-like data; NaN, wrong shapes and non-unit quaternions are rejected.

    A quaternion whose norm is within QUAT_NORM_TOLERANCE of 1 is normalised."""
    if not isinstance(d, dict) or "position" not in d or "orientation" not in d:
        raise InvalidPose(f"{where}: a pose needs 'position' [x, y, z] and 'orientation' [qx, qy, qz, qw].")
    try:
        p = np.asarray(d["position"], dtype=float)
        q = np.asarray(d["orientation"], dtype=float)
    except (TypeError, ValueError):
        raise InvalidPose(f"{where}: position and orientation must be lists of numbers.") from None
    if p.shape != (3,) or q.shape != (4,):
        raise InvalidPose(f"{where}: position needs 3 numbers and orientation 4 (qx, qy, qz, qw).")
    if not (np.isfinite(p).all() and np.isfinite(q).all()):
        raise InvalidPose(f"{where}: the pose contains NaN or infinite values.")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > QUAT_NORM_TOLERANCE:
        raise InvalidPose(
            f"{where}: the orientation quaternion has norm {n:.6g}, not 1 (within {QUAT_NORM_TOLERANCE:g})."
        )
    return Pose(p, q / n)


@dataclass(frozen=True)
class Assembly:
    """Instances -> part ids, the base (held accurately at `base_pose`), gravity (unit, world) and the
    sequence: (instance, targets) pairs, the relative pose of an instance being in its first target's
    frame. `designed`: optional designed relative poses (instance -> Pose in its first target's frame),
    tested as the first hypothesis when present (an assembly STEP carries them)."""

    name: str
    parts: dict[str, str]
    base: str
    sequence: tuple[tuple[str, tuple[str, ...]], ...]
    base_pose: Pose = field(default_factory=Pose.identity)
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    designed: dict[str, Pose] = field(default_factory=dict)

    def __post_init__(self) -> None:
        g = np.asarray(self.gravity, dtype=float).reshape(3)
        object.__setattr__(self, "gravity", g / np.linalg.norm(g))

    def targets(self, instance: str) -> tuple[str, ...]:
        for part, onto in self.sequence:
            if part == instance:
                return onto
        return ()

    @classmethod
    def from_dict(cls, d: Any) -> Assembly:
        """Parse and check the contract's Assembly document (graph checks are in `graph.order`)."""
        if not isinstance(d, dict):
            raise InvalidAssembly("The assembly must be a JSON object.")
        for key in ("parts", "base", "sequence"):
            if key not in d:
                raise InvalidAssembly(f"The assembly has no '{key}'.")
        parts = d["parts"]
        if (
            not isinstance(parts, dict)
            or not parts
            or not all(isinstance(k, str) and isinstance(v, str) for k, v in parts.items())
        ):
            raise InvalidAssembly("'parts' must map instance names to part ids or STEP file names.")
        base = d["base"]
        if base not in parts:
            raise UnknownInstance(f"The base '{base}' is not one of the assembly's instances.")
        seq = []
        if not isinstance(d["sequence"], list):
            raise InvalidAssembly('\'sequence\' must be a list of {"part", "onto"} entries.')
        for i, e in enumerate(d["sequence"]):
            if not isinstance(e, dict) or "part" not in e or "onto" not in e:
                raise InvalidAssembly(f"Sequence entry {i} needs 'part' and 'onto'.")
            onto = e["onto"] if isinstance(e["onto"], list) else [e["onto"]]
            if not onto or not all(isinstance(o, str) for o in onto) or not isinstance(e["part"], str):
                raise InvalidAssembly(
                    f"Sequence entry {i}: 'part' is an instance name and 'onto' one or a non-empty list of them."
                )
            seq.append((e["part"], tuple(onto)))
        gravity = d.get("gravity", [0.0, 0.0, -1.0])
        g = np.asarray(gravity, dtype=float) if isinstance(gravity, list) else np.zeros(0)
        if g.shape != (3,) or not np.isfinite(g).all() or np.linalg.norm(g) < 1e-9:
            raise InvalidAssembly("'gravity' must be a non-zero vector [gx, gy, gz].")
        base_pose = parse_pose(d["base_pose"], "base_pose") if d.get("base_pose") else Pose.identity()
        designed = {k: parse_pose(v, f"designed pose of '{k}'") for k, v in (d.get("designed") or {}).items()}
        return cls(str(d.get("name", "assembly")), dict(parts), base, tuple(seq), base_pose, g, designed)

    def to_dict(self) -> dict[str, Any]:
        d = {
            "name": self.name,
            "parts": dict(self.parts),
            "base": self.base,
            "base_pose": self.base_pose.to_dict(),
            "gravity": self.gravity.tolist(),
            "sequence": [{"part": p, "onto": list(o) if len(o) > 1 else o[0]} for p, o in self.sequence],
        }
        if self.designed:
            d["designed"] = {k: v.to_dict() for k, v in self.designed.items()}
        return d


@dataclass(frozen=True)
class Observation:
    """An observed world pose; `covariance` (6, 6) over (position m, rotation vector rad) or None."""

    pose: Pose
    covariance: np.ndarray | None = None
    stamp: float | None = None


def parse_poses(d: Any, assembly: Assembly | None = None) -> dict[str, Observation]:
    """The contract's Poses document -> observations by instance (unknown instances rejected)."""
    if not isinstance(d, dict) or not isinstance(d.get("poses"), dict):
        raise InvalidPose('The poses document must be {"poses": {"<instance>": Pose, ...}}.')
    out = {}
    for name, v in d["poses"].items():
        if assembly is not None and name not in assembly.parts:
            raise UnknownInstance(f"A pose is given for '{name}', which is not an instance of the assembly.")
        where = f"pose of '{name}'"
        if isinstance(v, dict) and "pose" in v:
            pose = parse_pose(v["pose"], where)
            cov = v.get("covariance")
            if cov is not None:
                c = np.asarray(cov, dtype=float)
                if c.shape != (6, 6) or not np.isfinite(c).all():
                    raise InvalidPose(f"{where}: the covariance must be a finite 6x6 matrix.")
                c = 0.5 * (c + c.T)
                if np.linalg.eigvalsh(c).min() <= 0:
                    raise InvalidPose(f"{where}: the covariance must be positive definite.")
                cov = c
            stamp = v.get("stamp")
            out[name] = Observation(pose, cov, None if stamp is None else float(stamp))
        else:
            out[name] = Observation(parse_pose(v, where))
    return out


@dataclass(frozen=True)
class Constraint:
    """One mate: `kind` plane (contact), flush, hole (round, coaxial), polygon; the part's feature and
    the target instance's feature."""

    kind: MateKind
    feature: str
    target_instance: str
    target_feature: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "feature": self.feature,
            "target_instance": self.target_instance,
            "target_feature": self.target_feature,
        }


@dataclass(frozen=True)
class PartCorrection:
    """The correction of one instance (see the contract). `spin_axis`: the world axis (point, direction)
    about which the pose is free, when `free` has "spin"; `log_likelihood` of the chosen hypothesis."""

    status: Status
    pose: Pose | None
    relative_pose: Pose | None
    residual: dict[str, float] | None
    constraints: tuple[Constraint, ...]
    confidence: float
    free: tuple[str, ...]
    alternative: dict[str, object] | None
    spin_axis: tuple[np.ndarray, np.ndarray] | None = None
    hypotheses: int = 0
    reason: str | None = None

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "status": self.status,
            "pose": self.pose.to_dict() if self.pose else None,
            "relative_pose": self.relative_pose.to_dict() if self.relative_pose else None,
            "residual": self.residual,
            "constraints": [c.to_dict() for c in self.constraints],
            "confidence": self.confidence,
            "free": list(self.free),
            "alternative": self.alternative,
            "hypotheses": self.hypotheses,
        }
        if self.spin_axis is not None:
            d["spin_axis"] = {"point": self.spin_axis[0].tolist(), "direction": self.spin_axis[1].tolist()}
        if self.reason:
            d["reason"] = self.reason
        return d


@dataclass(frozen=True)
class Correction:
    """Corrections by instance, in the order they were placed."""

    parts: dict[str, PartCorrection]

    def to_dict(self) -> dict[str, Any]:
        return {"parts": {k: v.to_dict() for k, v in self.parts.items()}}
