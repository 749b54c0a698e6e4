"""Passive single-receiver RF localization (the seed's hybrid angle + delay method).

A receiver at R sees the emitter's line-of-sight bearing theta0 and, for each singly reflected path,
its bearing theta1 and its extra length dr over line of sight (c * delay). Casting theta1 into the map
of reflecting objects gives the distance d from R to the reflection point; with delta the angle between
the two bearings the emitter lies at range
    r = (2 dr d - dr^2) / (2 (dr - d (1 - cos delta)))
along theta0. Each path's range variance is propagated from the bearing and delay noise (numerical
Jacobian, the cast included); paths combine with inverse-variance weights, and near-degenerate ones
(reflected and line-of-sight directions nearly parallel, the denominator near zero) are dropped by a
gate on their relative range spread. Bearings are counter-clockwise from +x, in radians; lengths in m.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import FloatArray
from .errors import RFGeometryError

C = 299_792_458.0
MAX_RELATIVE_SIGMA = 0.25  # the degeneracy gate: a path whose sigma_r / r exceeds this is not used


def range_from_path(d: float, dr: float, delta: float) -> float:
    """The emitter's range from the reflection distance d, extra length dr and the angle delta."""
    den = 2 * (dr - d * (1 - np.cos(delta)))
    return (2 * dr * d - dr * dr) / den if den != 0 else np.inf


def cast_segments(origin: FloatArray, bearing: float, segments: FloatArray) -> float:
    """Distance along `bearing` from `origin` to the nearest of `segments` (k, 2, 2); inf if none."""
    if len(segments) == 0:
        return np.inf
    u = np.array([np.cos(bearing), np.sin(bearing)])
    a, b = segments[:, 0], segments[:, 1]
    e = b - a
    den = u[0] * e[:, 1] - u[1] * e[:, 0]
    w = a - origin
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / den
        s = (w[:, 0] * u[1] - w[:, 1] * u[0]) / den
    ok = (np.abs(den) > 1e-12) & (t > 1e-9) & (s >= 0) & (s <= 1)
    return float(t[ok].min()) if ok.any() else np.inf


@dataclass(frozen=True)
class PathEstimate:
    position: FloatArray | None
    range: float
    sigma: float
    weight: float
    used: bool
    degenerate: bool = False
    reason: str = ""


@dataclass(frozen=True)
class RFFix:
    position: FloatArray
    covariance: FloatArray
    paths: list[PathEstimate]
    degenerate: bool = False  # True when no path passed the gates: the best estimate from all of them


Cast = Callable[[float], float]


def _path(
    rx: FloatArray,
    u0: FloatArray,
    los: float,
    th1: float,
    dr: float,
    cast: Cast,
    sig: FloatArray,
    angle_sigma: float,
    max_relative_sigma: float,
) -> PathEstimate:
    def est(theta0: float, theta1: float, dr_: float) -> float:
        d = cast(theta1)
        return range_from_path(d, dr_, theta1 - theta0) if np.isfinite(d) else np.nan

    r = est(los, th1, dr)
    if not np.isfinite(r) or r <= 0:
        reason = "no reflector on the bearing" if not np.isfinite(cast(th1)) else "no positive range"
        return PathEstimate(None, float(r) if np.isfinite(r) else np.inf, np.inf, 0.0, False, True, reason)
    # propagated spread: central differences over (theta0, theta1, dr), the cast included
    grad = []
    for k, h in enumerate((1e-5, 1e-5, 1e-4 * max(dr, 1e-3))):
        lo, hi = [los, th1, dr], [los, th1, dr]
        lo[k] -= h
        hi[k] += h
        grad.append((est(*hi) - est(*lo)) / (2 * h))
    g = np.array(grad)
    var = float(np.sum((g * sig) ** 2)) if np.isfinite(g).all() else np.inf
    s = math.sqrt(var)
    ok = math.isfinite(s) and s <= max_relative_sigma * r
    reason = "" if ok else "near-degenerate geometry: the range is too sensitive to noise"
    if ok and not _smooth_cast(cast, th1, 2 * angle_sigma):
        ok, reason = False, "the reflected bearing is near a reflector's edge: the reflection point is ambiguous"
    return PathEstimate(rx + r * u0, float(r), float(s), 0.0, bool(ok), not ok, reason)


def _combine(paths: list[PathEstimate], keep: list[bool]) -> tuple[float, float, list[float]]:
    """Inverse-variance weights over the kept paths (exact ones, of zero variance, share the weight)."""
    var = np.array([p.sigma**2 if k else np.inf for p, k in zip(paths, keep, strict=True)])
    exact = np.array(keep, bool) & np.isfinite(var) & (var == 0)
    if np.any(exact):
        w = np.where(exact, 1.0, 0.0)
        var_r = 0.0
    else:
        with np.errstate(divide="ignore"):
            w = np.where(np.isfinite(var) & (var > 0), 1.0 / var, 0.0)
        var_r = 1.0 / w.sum() if w.sum() > 0 else np.inf
    if w.sum() <= 0:  # only infinite variances: the plain mean of the ranges, with no confidence
        w = np.array([1.0 if k else 0.0 for k in keep])
        var_r = np.inf
    w = w / w.sum()
    r = float(sum(wi * p.range for wi, p in zip(w, paths, strict=True) if wi > 0))
    return r, float(var_r), [float(v) for v in w]


def localize(
    receiver: FloatArray,
    los_bearing: float,
    paths: list[dict[str, float]],
    cast: Cast,
    angle_sigma: float = np.deg2rad(0.5),
    length_sigma: float = 0.05,
    max_relative_sigma: float = MAX_RELATIVE_SIGMA,
) -> RFFix:
    """Emitter position and covariance. `paths`: dicts with "bearing" and "path_difference" (m);
    `cast(bearing)` gives the reflection distance d along a bearing (inf if nothing is hit).

    Paths that pass the gates are combined by inverse variance. When none passes but some give a range,
    the answer is still the best estimate, from all of those, with its honest (large) covariance, every
    path marked `degenerate`. Only when no path gives a range at all (no reflector hit, no positive
    root) is it an RFGeometryError."""
    rx = np.asarray(receiver, float)
    u0 = np.array([math.cos(los_bearing), math.sin(los_bearing)])
    n0 = np.array([-u0[1], u0[0]])
    sig = np.array([angle_sigma, angle_sigma, length_sigma])
    out = [
        _path(
            rx,
            u0,
            los_bearing,
            float(p["bearing"]),
            float(p["path_difference"]),
            cast,
            sig,
            angle_sigma,
            max_relative_sigma,
        )
        for p in paths
    ]
    used = [p.used for p in out]
    degenerate = not any(used)
    if degenerate:
        used = [p.position is not None for p in out]
        if not any(used):
            reasons = sorted({p.reason for p in out})
            raise RFGeometryError(f"No reflected path gives a range ({'; '.join(reasons)}).")
    r, var_r, w = _combine(out, used)
    if not math.isfinite(var_r):  # no path has a finite spread: say so with the largest finite number
        var_r = 1e300
    cov = var_r * np.outer(u0, u0) + (r * angle_sigma) ** 2 * np.outer(n0, n0)
    out = [
        PathEstimate(p.position, p.range, p.sigma, wi, u, p.degenerate, p.reason)
        for p, wi, u in zip(out, w, used, strict=True)
    ]
    return RFFix(rx + r * u0, cov, out, degenerate)


def _smooth_cast(cast: Cast, bearing: float, spread: float, tol: float = 0.05) -> bool:
    """Whether the reflection distance varies smoothly over +-spread about the bearing (the same
    reflecting face), judged by how far the midpoint strays from the chord."""
    if spread <= 0:
        return True
    d0, lo, hi = cast(bearing), cast(bearing - spread), cast(bearing + spread)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return False
    return bool(abs(0.5 * (lo + hi) - d0) <= tol * d0 and abs(hi - lo) <= 4 * spread * d0 + tol * d0)


MAX_PATHS = 1000
MAX_REFLECTORS = 100_000


def parse_request(req: Any, grid: Any = None) -> dict[str, Any]:
    """Check a contract rf/localize request; returns the arguments of `localize` (cast from segments,
    or into the grid map when the request gives none)."""
    from .errors import InvalidMeasurement
    from .measurements import num

    if not isinstance(req, dict):
        raise InvalidMeasurement("An RF request must be a JSON object.")
    rec = req.get("receiver")
    if not isinstance(rec, list) or len(rec) != 2:
        raise InvalidMeasurement("'receiver' must be [x, y].")
    receiver = np.array([num(v, "receiver", None) for v in rec])
    los = num(req.get("los_bearing"), "los_bearing", None, 1e3)
    paths = req.get("paths")
    if not isinstance(paths, list) or not 0 < len(paths) <= MAX_PATHS:
        raise InvalidMeasurement(f"'paths' must be a non-empty list of at most {MAX_PATHS} reflected paths.")
    parsed = []
    for i, p in enumerate(paths):
        if not isinstance(p, dict) or "bearing" not in p:
            raise InvalidMeasurement(f"path {i} needs 'bearing' and 'delay' or 'path_difference'.")
        if "path_difference" in p:
            dr = num(p["path_difference"], f"paths[{i}].path_difference", None)
        elif "delay" in p:
            dr = C * num(p["delay"], f"paths[{i}].delay", None, 1.0)
        else:
            raise InvalidMeasurement(f"path {i} needs 'delay' (s) or 'path_difference' (m).")
        parsed.append({"bearing": num(p["bearing"], f"paths[{i}].bearing", None, 1e3), "path_difference": dr})
    refl = req.get("reflectors")
    if refl is None and grid is None:
        raise InvalidMeasurement("'reflectors' (segments [[x1, y1], [x2, y2]]) or a map is needed.")
    cast: Cast
    if refl is not None:
        ok = isinstance(refl, list) and 0 < len(refl) <= MAX_REFLECTORS
        try:
            seg = (
                np.array([[[num(v, "reflectors", None) for v in pt] for pt in s_] for s_ in refl], dtype=float)
                if ok
                else np.zeros(0)
            )
        except (InvalidMeasurement, TypeError, ValueError):
            seg = np.zeros(0)
        if seg.ndim != 3 or seg.shape[1:] != (2, 2):
            raise InvalidMeasurement("'reflectors' must be a non-empty list of segments [[x1, y1], [x2, y2]].")

        def cast(b: float) -> float:
            return cast_segments(receiver, b, seg)

    else:

        def cast(b: float) -> float:
            return float(grid.cast(receiver, b))

    kw: dict[str, float] = {}
    if req.get("angle_sigma") is not None:
        kw["angle_sigma"] = num(req["angle_sigma"], "angle_sigma", None, 10.0)
    if req.get("path_difference_sigma") is not None:
        kw["length_sigma"] = num(req["path_difference_sigma"], "path_difference_sigma", None)
    elif req.get("delay_sigma") is not None:
        kw["length_sigma"] = C * num(req["delay_sigma"], "delay_sigma", None, 1.0)
    if any(v < 0 for v in kw.values()):
        raise InvalidMeasurement("The sigmas must not be negative.")
    return {"receiver": receiver, "los_bearing": los, "paths": parsed, "cast": cast, **kw}


def _json_float(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def fix_to_dict(fix: RFFix) -> dict[str, Any]:
    """The contract's RF answer; `degenerate` (overall and per path) says a path failed the gates, and
    a non-finite range or spread is null."""
    return {
        "position": fix.position.tolist(),
        "covariance": fix.covariance.tolist(),
        "degenerate": fix.degenerate,
        "paths": [
            {
                "position": None if p.position is None else p.position.tolist(),
                "range": _json_float(p.range),
                "sigma": _json_float(p.sigma),
                "weight": p.weight,
                "used": p.used,
                "degenerate": p.degenerate,
                **({"reason": p.reason} if p.reason else {}),
            }
            for p in fix.paths
        ],
    }
