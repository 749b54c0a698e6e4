"""Assemblies, observed Poses and Corrections (world frame, metres, radians)."""

from __future__ import annotations

import math
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import Discriminator, Field, Tag, field_validator

from .common import Finite, Id, Matrix6, Name, Pose, Request, Response, Time, Vec3, one_or_many, step_files_body

Instance = Name

FROM_STEP_BODY = step_files_body(
    "AssemblyStepFile", "one assembly STEP file (AP203/AP214/AP242) with two or more parts", max_items=1
)
"""The request body of POST /v1/assemblies/from-step (streamed by `service.uploads`, not by a model)."""
GRAVITY_NORM = (0.1, 100.0)  # a direction, or m/s^2


class SequenceEntry(Request):
    """`part` mounts onto `onto` (one instance or several; its relative pose is in the first one's frame)."""

    part: Instance
    onto: Instance | Annotated[list[Instance], Field(min_length=1)]


class Assembly(Request):
    """Instances mapped to part ids, the base instance (held accurately), gravity and the sequence."""

    name: Name = "assembly"
    parts: dict[Instance, Id] = Field(description="instance name -> part id")
    base: Instance
    base_pose: Pose | None = None
    gravity: Vec3 | None = Field(default=None, description="world gravity; its norm must be 0.1 to 100")
    sequence: list[SequenceEntry]
    designed: dict[Instance, Pose] | None = Field(
        default=None, description="designed relative poses, tested first (an assembly STEP carries them)"
    )

    @field_validator("gravity")
    @classmethod
    def _gravity(cls, g: list[float] | None) -> list[float] | None:
        if g is None:
            return g
        n = math.sqrt(sum(x * x for x in g))
        lo, hi = GRAVITY_NORM
        if not lo <= n <= hi:
            raise ValueError(f"gravity must have a norm between {lo:g} and {hi:g} (a direction, or m/s^2), not {n:g}")
        return g


class StoredAssembly(Response):
    """A stored assembly: the Assembly as the service read it (gravity unit, base pose explicit) and its id."""

    id: Id
    name: str
    parts: dict[str, str]
    base: str
    base_pose: Pose
    gravity: Vec3
    sequence: list[dict[str, Any]]
    designed: dict[str, Pose] | None = None
    created: datetime | None = None


class AssemblySummary(Response):
    id: Id
    name: str
    instances: int
    created: datetime | None = None


class AssemblyList(Response):
    items: list[AssemblySummary]
    next: str | None


class ObservedPose(Request):
    """An observed pose with its 6x6 covariance over (position m, rotation vector rad) and a stamp (s)."""

    pose: Pose
    covariance: Matrix6 | None = None
    stamp: Time | None = None


def _pose_kind(v: Any) -> str:
    observed = "pose" in v if isinstance(v, dict) else isinstance(v, ObservedPose)
    return "~observed" if observed else "~pose"


AnyPose = Annotated[
    Annotated[Pose, Tag("~pose")] | Annotated[ObservedPose, Tag("~observed")], Discriminator(_pose_kind)
]


class Poses(Request):
    """Observed world poses by instance; an instance left out is "unobserved"."""

    poses: dict[Instance, AnyPose]


PosesBody = Annotated[Annotated[Poses, Tag("~one")] | Annotated[list[Poses], Tag("~many")], Discriminator(one_or_many)]


class Residual(Response):
    position: Finite = Field(description="m, observed vs corrected")
    angle: Finite = Field(description="rad")


class Constraint(Response):
    kind: str
    feature: str
    target_instance: str
    target_feature: str


class SpinAxis(Response):
    point: Vec3
    direction: Vec3


class Alternative(Response):
    """The runner-up hypothesis and its score (reported whenever its probability could exceed 1e-7)."""

    pose: Pose
    log_likelihood: Finite | None = None
    probability: Finite | None = None
    constraints: list[Constraint] = []
    free: list[str] = []


class PartCorrection(Response):
    status: Literal["corrected", "low_confidence", "infeasible", "unobserved"]
    pose: Pose | None
    relative_pose: Pose | None
    residual: Residual | None
    constraints: list[Constraint]
    confidence: Annotated[float, Field(ge=0.0, le=1.0)]
    free: list[str]
    alternative: Alternative | None
    hypotheses: int | None = None
    spin_axis: SpinAxis | None = None
    reason: str | None = None


class Correction(Response):
    """Corrected poses by instance, in placement order; `id` names the stored record."""

    id: str | None = Field(default=None, description="the stored correction's id")
    parts: dict[str, PartCorrection]


class CorrectionRecord(Response):
    """A stored correction: the request (Poses) and its result (Correction)."""

    id: str
    created: datetime | None = None
    request: Poses
    result: Correction


class CorrectionHistory(Response):
    corrections: list[CorrectionRecord]
