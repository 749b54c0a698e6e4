"""The seed paper's experiment on the Cranfield assembly: noisy observations of every part, corrected
along the sequence, judged against the designed poses.

Observations follow `shared/cranfield.md` exactly: R_obs = from_euler("xyz", angles) * R_true with the
three (mean, std) pairs assigned at random to x, y, z, p_obs = p_true + noise, the base exact. The draws
depend only on the seed, so two methods run with one seed see the same observations.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np

from cadloc.cad.model import PartFeatures, Pose

from .correction import PlanCache
from .evaluation import PoseError, pose_error
from .frames import compose, inverse
from .model import Assembly, Correction, Observation
from .noise import NoiseModel, noise_model
from .options import CorrectionOptions
from .parts import PartGeometry
from .plan import AssemblyPlan, compile_plan, correct_planned
from .types import Line, Method

RIGHT_POSITION = 1e-3  # m: a placement within this (and RIGHT_ANGLE) of the truth used the right features
RIGHT_ANGLE = 1e-2  # rad; wrong features are off by centimetres or tens of degrees
CONFIDENT = 0.9
RELIABILITY_BINS = (0.0, 0.5, 0.7, 0.9, 0.99, 1.0000001)


@dataclass(frozen=True)
class ExperimentConfig:
    """`noise`: the simulated level; `told`: the model the solver is given ("matched": the same,
    "zero-mean": the zero-mean model of the same spread); `method`: "ours" or "nearest"."""

    runs: int = 100
    seed: int = 0
    noise: str = "table1"
    told: Literal["matched", "zero-mean"] = "matched"
    method: Method = "ours"
    workers: int = 1


Instance = tuple[str, str, Pose]  # (instance name, product, designed world pose)
Sequence_ = Sequence[tuple[str, tuple[str, ...]]]
Record = dict[str, dict[str, Any]]  # per run: per part, its errors before and after, confidence, status


def cranfield_assembly_doc(instances: Sequence[Instance], sequence: Sequence_, base: str = "plate_bottom") -> Assembly:
    return Assembly("cranfield", {n: p for n, p, _ in instances}, base, tuple(sequence))


def draw_observations(
    instances: Sequence[Instance], base: str, noise: str, seed: int, runs: int
) -> list[dict[str, Observation]]:
    """`runs` observation sets (by instance; the base exact), reproducible from the seed."""
    model = noise_model(noise)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(runs):
        e, dp = model.sample(rng, len(instances))
        obs = {}
        for i, (name, _, pose) in enumerate(instances):
            if name == base:
                obs[name] = Observation(pose)
            else:
                obs[name] = Observation(Pose(pose.position + dp[i], (e[i] * pose.rotation).as_quat()))
        out.append(obs)
    return out


@dataclass
class _Worker:
    plan: AssemblyPlan
    instances: list[Instance]
    geometry: PlanCache


_WORKER: list[_Worker] = []  # the plan of this process (a pool worker's, or the caller's)


def _init_worker(plan: bytes, instances: list[Instance]) -> None:
    _WORKER[:] = [_Worker(AssemblyPlan.from_bytes(plan), instances, PlanCache())]


def _one_run(obs: dict[str, Observation]) -> Record:
    w = _WORKER[0]
    corr = correct_planned(w.plan, obs)
    features = {ref: g.features for ref, g in w.plan.geometries.items()}
    return _judge(w.plan.assembly, features, w.instances, obs, corr, w.geometry)


def _judge(
    asm: Assembly,
    features: Mapping[str, PartFeatures],
    instances: Sequence[Instance],
    obs: Mapping[str, Observation],
    corr: Correction,
    cache: PlanCache,
) -> Record:
    truth = {n: p for n, _, p in instances}
    out: Record = {}
    for name, part in asm.parts.items():
        if name == asm.base:
            continue
        geom = cache.get(features[part])
        t0 = asm.targets(name)[0]
        true_rel = compose(inverse(truth[t0]), truth[name])
        before = pose_error(obs[name].pose, truth[name], geom)
        pc = corr.parts[name]
        rec: dict[str, Any] = {
            "before": (before.position, before.angle, before.rpy.tolist()),
            "confidence": pc.confidence,
            "status": pc.status,
        }
        if pc.pose is None or pc.relative_pose is None:
            rec.update(after=None, right=False)
        else:
            after = relative_error(pc, corr.parts[t0], true_rel, geom, cache.get(features[asm.parts[t0]]))
            rec["after"] = (after.position, after.angle, after.rpy.tolist())
            rec["right"] = bool(after.position < RIGHT_POSITION and after.angle < RIGHT_ANGLE)
        out[name] = rec
    return out


class _Posed(Protocol):
    """A corrected pose and its free spin line (a PartCorrection, or what a benchmark makes of a solver's)."""

    @property
    def pose(self) -> Pose | None: ...

    @property
    def spin_axis(self) -> Line | None: ...


def relative_error(
    pc: _Posed, target_pc: _Posed, true_rel: Pose, geom: PartGeometry, target_geom: PartGeometry
) -> PoseError:
    """The error of a part's pose relative to its target, modulo both parts' symmetries and free spins:
    the target's frame may be any of its symmetric twins, and what rides on a freely turning target is
    judged only in what the target's mates fix."""
    assert pc.pose is not None and target_pc.pose is not None
    best: PoseError | None = None
    c = target_geom.sym_center
    for i in range(len(target_geom.sym_rotations)):
        s = target_geom.sym_rotations[i]
        frame = compose(target_pc.pose, Pose(c - s.apply(c), s.as_quat()))
        to_target = inverse(frame)
        axes: list[Line] = [a for a in (pc.spin_axis, target_pc.spin_axis) if a is not None]
        if target_geom.sym_axis is not None:
            axes.append((frame.rotation.apply(c) + frame.position, frame.rotation.apply(target_geom.sym_axis)))
        axes = [(to_target.rotation.apply(q) + to_target.position, to_target.rotation.apply(u)) for q, u in axes]
        err = pose_error(compose(to_target, pc.pose), true_rel, geom, axes)
        if best is None or _size(err) < _size(best):
            best = err
    assert best is not None
    return best


def _size(err: PoseError) -> float:
    return err.position / RIGHT_POSITION + err.angle / RIGHT_ANGLE


def run_experiment(
    features: Mapping[str, PartFeatures],
    instances: Sequence[Instance],
    sequence: Sequence_,
    config: ExperimentConfig,
    progress: Callable[[], object] | None = None,
) -> dict[str, Any]:
    """Run the experiment; `features` by product name, `instances` (name, product, designed Pose),
    `sequence` (part, targets). Returns the contract's document plus per-run records under "runs_data"
    (left out of the JSON output by the CLI unless asked)."""
    base = "plate_bottom"
    model = noise_model(config.noise)
    told = model if config.told == "matched" else model.zero_mean()
    options = CorrectionOptions(noise=told, method=config.method)
    observations = draw_observations(instances, base, config.noise, config.seed, config.runs)
    plan = compile_plan(cranfield_assembly_doc(instances, sequence, base), features, options).to_bytes()
    records = []
    if config.workers > 1:
        with ProcessPoolExecutor(config.workers, initializer=_init_worker, initargs=(plan, list(instances))) as pool:
            for rec in pool.map(_one_run, observations, chunksize=max(1, config.runs // (8 * config.workers))):
                records.append(rec)
                if progress:
                    progress()
    else:
        _init_worker(plan, list(instances))
        for obs in observations:
            records.append(_one_run(obs))
            if progress:
                progress()
    return summarise(records, config, model, told)


def _stats(values: Sequence[float]) -> dict[str, float | None]:
    v = np.asarray(values, float)
    if not len(v):
        return {"median": None, "p95": None, "max": None}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)), "max": float(v.max())}


def wilson(k: int, n: int, z: float = 1.959963984540054) -> list[float]:
    """The Wilson score interval (95% by default) for k successes in n trials."""
    if n == 0:
        return [0.0, 1.0]
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return [max(0.0, c - h), min(1.0, c + h)]


def summarise(records: list[Record], config: ExperimentConfig, model: NoiseModel, told: NoiseModel) -> dict[str, Any]:
    names = list(records[0]) if records else []
    parts = {}
    all_right, all_conf = [], []
    for name in names:
        rs = [r[name] for r in records]
        right = [r["right"] for r in rs]
        conf = [r["confidence"] for r in rs]
        cw = [c >= CONFIDENT and not ok for c, ok in zip(conf, right, strict=True)]
        after = [r["after"] for r in rs if r["right"]]
        parts[name] = {
            "correct_rate": float(np.mean(right)),
            "confident_wrong_rate": float(np.mean(cw)),
            "correct_rate_95": wilson(sum(right), len(right)),
            "before": {"position": _stats([r["before"][0] for r in rs]), "angle": _stats([r["before"][1] for r in rs])},
            "after": {"position": _stats([a[0] for a in after]), "angle": _stats([a[1] for a in after])},
        }
        all_right += right
        all_conf += conf
    n, k = len(all_right), int(sum(all_right))
    cw = sum(c >= CONFIDENT and not ok for c, ok in zip(all_conf, all_right, strict=True))
    exact = [
        max(r[nm]["after"][0] for nm in names if r[nm]["right"]) for r in records if any(r[nm]["right"] for nm in names)
    ]
    exact_a = [
        max(r[nm]["after"][1] for nm in names if r[nm]["right"]) for r in records if any(r[nm]["right"] for nm in names)
    ]
    return {
        "runs": len(records),
        "seed": config.seed,
        "method": config.method,
        "noise": {**model.to_dict(), "told": told.to_dict()},
        "parts": parts,
        "overall": {
            "correct_rate": k / n if n else 0.0,
            "confident_wrong_rate": cw / n if n else 0.0,
            "correct_rate_95": wilson(k, n),
            "confident_wrong_rate_95": wilson(cw, n),
            "placements": n,
            "max_error_right": {"position": max(exact, default=None), "angle": max(exact_a, default=None)},
            "reliability": reliability(all_conf, all_right),
        },
        "runs_data": records,
    }


def reliability(confidences: Sequence[float], rights: Sequence[bool]) -> list[dict[str, Any]]:
    """Of the placements given a confidence in each bin, how many were right."""
    conf, right = np.asarray(confidences, float), np.asarray(rights, bool)
    out = []
    for lo, hi in itertools.pairwise(RELIABILITY_BINS):
        sel = (conf >= lo) & (conf < hi)
        n = int(sel.sum())
        out.append(
            {
                "bin": [lo, min(hi, 1.0)],
                "placements": n,
                "mean_confidence": float(conf[sel].mean()) if n else None,
                "right_rate": float(right[sel].mean()) if n else None,
                "right_rate_95": wilson(int(right[sel].sum()), n) if n else None,
            }
        )
    return out


def default_workers() -> int:
    return max(1, min(4, os.cpu_count() or 1))
