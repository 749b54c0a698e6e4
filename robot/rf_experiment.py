"""The seed paper's Figure 4 for the single-receiver RF method: relative distance error sigma_r / R
against angle noise (0 to 1.5 degrees) for delay noise 0 to 0.5 pixel, on 270 x 270 pixel maps from the
Markov-chain generator, each point beside the linearised Cramer-Rao bound.

Lengths are in pixels (the map's unit), so sigma_r / R is unitless. Geometries (map, receiver, emitter
with line of sight, one reflection point seen from both) are drawn once from the seed and reused for
every noise level; the noise then perturbs both bearings and the path difference. The method's gate
drops near-degenerate paths; the table gives sigma_r / R over the kept runs, with the median and the
interquartile range of |r - R| / R beside it, the kept share, and the bound (the RMS over runs of the
propagated sigma_r / R, i.e. the inverse-function linearisation of the same noise).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import FloatArray
from .errors import RFGeometryError
from .grid import Grid, markov_map
from .rf import localize

ANGLES_DEG = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5)
DELAYS_PX = (0.0, 0.1, 0.25, 0.5)


@dataclass(frozen=True)
class Geometry:
    grid: Grid
    receiver: FloatArray
    emitter: FloatArray
    los: float
    bearing: float
    path_difference: float


def draw_geometries(n: int, seed: int, size: int = 270, maps: int = 20) -> list[Geometry]:
    rng = np.random.default_rng(seed)
    grids = [Grid(markov_map((size, size), rng)) for _ in range(maps)]
    out: list[Geometry] = []
    attempts = 0
    while len(out) < n:
        attempts += 1
        if attempts > 1000 * n:
            raise RuntimeError("the maps leave no room for a receiver, an emitter and a reflection")
        g = grids[len(out) % maps]
        rec = rng.uniform(0.2 * size, 0.8 * size, 2)
        if g.occupied_at(rec[None])[0]:
            continue
        los = rng.uniform(-np.pi, np.pi)
        r = rng.uniform(20, 100)
        if g.cast(rec, los) <= r:
            continue
        em = rec + r * np.array([np.cos(los), np.sin(los)])
        th1 = los + rng.choice([-1, 1]) * rng.uniform(np.deg2rad(20), np.deg2rad(160))
        d = g.cast(rec, th1)
        if not np.isfinite(d) or d > 2 * size:
            continue
        u1 = np.array([np.cos(th1), np.sin(th1)])
        to_em = em - (rec + d * u1)
        back = em - (rec + (d - 1e-6) * u1)  # just off the wall, for the line of sight
        if g.cast(rec + (d - 1e-6) * u1, np.arctan2(back[1], back[0])) < np.linalg.norm(back):
            continue
        out.append(Geometry(g, rec, em, los, th1, float(np.linalg.norm(to_em) + d - r)))
    return out


def run_point(
    geoms: list[Geometry], angle_sigma: float, length_sigma: float, rng: np.random.Generator
) -> dict[str, Any]:
    rel: list[float] = []
    bound: list[float] = []
    kept = 0
    a_sig = max(angle_sigma, 1e-6)  # the gate's propagation needs a non-zero spread
    l_sig = max(length_sigma, 1e-4)
    for g in geoms:
        th0 = g.los + angle_sigma * rng.standard_normal()
        th1 = g.bearing + angle_sigma * rng.standard_normal()
        dr = g.path_difference + length_sigma * rng.standard_normal()
        R = np.linalg.norm(g.emitter - g.receiver)
        cast = _caster(g)
        try:
            fix = localize(g.receiver, th0, [{"bearing": th1, "path_difference": dr}], cast, a_sig, l_sig)
        except RFGeometryError:
            continue
        if fix.degenerate:  # the gates drop it: an honest answer, but not one the figure counts
            continue
        kept += 1
        r = float(np.linalg.norm(fix.position - g.receiver))
        rel.append(float((r - R) / R))
        bound.append(float(fix.paths[0].sigma / R))
    rels = np.asarray(rel)
    a = np.abs(rels)
    return {
        "angle_sigma_deg": float(np.degrees(angle_sigma)),
        "delay_sigma_px": float(length_sigma),
        "runs": len(geoms),
        "kept": kept,
        "sigma_r_over_R": float(rels.std()) if len(rels) else None,
        "median_abs": float(np.median(a)) if len(a) else None,
        "iqr_abs": [float(np.percentile(a, 25)), float(np.percentile(a, 75))] if len(a) else None,
        "max_abs": float(a.max()) if len(a) else None,
        "bound": float(np.sqrt(np.mean(np.square(bound)))) if bound else None,
    }


def _caster(g: Geometry) -> Callable[[float], float]:
    def cast(b: float) -> float:
        return float(g.grid.cast(g.receiver, b))

    return cast


def run_rf_experiment(
    runs: int = 10000,
    seed: int = 0,
    angles_deg: Sequence[float] = ANGLES_DEG,
    delays_px: Sequence[float] = DELAYS_PX,
    progress: Callable[[], Any] | None = None,
) -> dict[str, Any]:
    geoms = draw_geometries(runs, seed)
    rng = np.random.default_rng(seed + 1)
    points = []
    for dl in delays_px:
        for ad in angles_deg:
            points.append(run_point(geoms, np.deg2rad(ad), dl, rng))
            if progress:
                progress()
    return {"runs": runs, "seed": seed, "map": [270, 270], "points": points}
