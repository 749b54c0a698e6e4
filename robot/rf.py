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

from dataclasses import dataclass

import numpy as np

from .errors import RFGeometryError

C = 299_792_458.0
MAX_RELATIVE_SIGMA = 0.25  # the degeneracy gate: a path whose sigma_r / r exceeds this is not used


def range_from_path(d: float, dr: float, delta: float) -> float:
    """The emitter's range from the reflection distance d, extra length dr and the angle delta."""
    den = 2 * (dr - d * (1 - np.cos(delta)))
    return (2 * dr * d - dr * dr) / den if den != 0 else np.inf


def cast_segments(origin: np.ndarray, bearing: float, segments: np.ndarray) -> float:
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
    position: np.ndarray | None
    range: float
    sigma: float
    weight: float
    used: bool
    reason: str = ""


@dataclass(frozen=True)
class RFFix:
    position: np.ndarray
    covariance: np.ndarray
    paths: list[PathEstimate]


def localize(
    receiver,
    los_bearing: float,
    paths: list[dict],
    cast,
    angle_sigma: float = np.deg2rad(0.5),
    length_sigma: float = 0.05,
    max_relative_sigma: float = MAX_RELATIVE_SIGMA,
) -> RFFix:
    """Emitter position and covariance. `paths`: dicts with "bearing" and "path_difference" (m);
    `cast(bearing)` gives the reflection distance d along a bearing (inf if nothing is hit)."""
    rx = np.asarray(receiver, float)
    u0 = np.array([np.cos(los_bearing), np.sin(los_bearing)])
    n0 = np.array([-u0[1], u0[0]])
    sig = np.array([angle_sigma, angle_sigma, length_sigma])
    out: list[PathEstimate] = []

    def est(theta0, theta1, dr):
        d = cast(theta1)
        return range_from_path(d, dr, theta1 - theta0) if np.isfinite(d) else np.nan

    for p in paths:
        th1, dr = float(p["bearing"]), float(p["path_difference"])
        r = est(los_bearing, th1, dr)
        if not np.isfinite(r) or r <= 0:
            out.append(
                PathEstimate(
                    None,
                    float(r) if np.isfinite(r) else np.inf,
                    np.inf,
                    0.0,
                    False,
                    "no reflector on the bearing" if not np.isfinite(cast(th1)) else "no positive range",
                )
            )
            continue
        # propagated spread: central differences over (theta0, theta1, dr), the cast included
        grad = []
        for k, h in enumerate((1e-5, 1e-5, 1e-4 * max(dr, 1e-3))):
            args = [los_bearing, th1, dr]
            lo, hi = list(args), list(args)
            lo[k] -= h
            hi[k] += h
            grad.append((est(*hi) - est(*lo)) / (2 * h))
        grad = np.array(grad)
        var = float(np.sum((grad * sig) ** 2)) if np.isfinite(grad).all() else np.inf
        s = np.sqrt(var)
        ok = np.isfinite(s) and s / r <= max_relative_sigma
        reason = "" if ok else "near-degenerate geometry: the range is too sensitive to noise"
        if ok and not _smooth_cast(cast, th1, 2 * angle_sigma):
            ok, reason = False, "the reflected bearing is near a reflector's edge: the reflection point is ambiguous"
        out.append(
            PathEstimate(rx + r * u0, float(r), float(s), 1.0 / var if ok and var > 0 else 0.0, bool(ok), reason)
        )
    w = np.array([p.weight for p in out])
    if not len(out) or w.sum() <= 0:
        raise RFGeometryError(
            "No reflected path gives a usable range: every one is degenerate or misses the reflectors."
        )
    r = float(sum(p.weight * p.range for p in out if p.weight > 0) / w.sum())
    var_r = 1.0 / w.sum()
    cov = var_r * np.outer(u0, u0) + (r * angle_sigma) ** 2 * np.outer(n0, n0)
    w = w / w.sum()
    out = [
        PathEstimate(p.position, p.range, p.sigma, float(wi), p.used, p.reason) for p, wi in zip(out, w, strict=True)
    ]
    return RFFix(rx + r * u0, cov, out)


def _smooth_cast(cast, bearing: float, spread: float, tol: float = 0.05) -> bool:
    """Whether the reflection distance varies smoothly over +-spread about the bearing (the same
    reflecting face), judged by how far the midpoint strays from the chord."""
    if spread <= 0:
        return True
    d0, lo, hi = cast(bearing), cast(bearing - spread), cast(bearing + spread)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return False
    return abs(0.5 * (lo + hi) - d0) <= tol * d0 and abs(hi - lo) <= 4 * spread * d0 + tol * d0


def parse_request(req: dict, grid=None) -> dict:
    """Check a contract rf/localize request; returns the arguments of `localize` (cast from segments)."""
    from .errors import InvalidMeasurement

    def fin(v, what):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise InvalidMeasurement(f"'{what}' must be a finite number, not {v!r}.")
        return float(v)

    rec = req.get("receiver")
    if not isinstance(rec, list) or len(rec) != 2:
        raise InvalidMeasurement("'receiver' must be [x, y].")
    receiver = np.array([fin(v, "receiver") for v in rec])
    los = fin(req.get("los_bearing"), "los_bearing")
    paths = req.get("paths")
    if not isinstance(paths, list) or not paths:
        raise InvalidMeasurement("'paths' must be a non-empty list of reflected paths.")
    parsed = []
    for i, p in enumerate(paths):
        if not isinstance(p, dict) or "bearing" not in p:
            raise InvalidMeasurement(f"path {i} needs 'bearing' and 'delay' or 'path_difference'.")
        if "path_difference" in p:
            dr = fin(p["path_difference"], f"paths[{i}].path_difference")
        elif "delay" in p:
            dr = C * fin(p["delay"], f"paths[{i}].delay")
        else:
            raise InvalidMeasurement(f"path {i} needs 'delay' (s) or 'path_difference' (m).")
        parsed.append({"bearing": fin(p["bearing"], f"paths[{i}].bearing"), "path_difference": dr})
    refl = req.get("reflectors")
    if refl is None and grid is None:
        raise InvalidMeasurement("'reflectors' (segments [[x1, y1], [x2, y2]]) or a map is needed.")
    if refl is not None:
        seg = np.asarray(refl, float) if isinstance(refl, list) else np.zeros(0)
        if seg.ndim != 3 or seg.shape[1:] != (2, 2) or not np.isfinite(seg).all():
            raise InvalidMeasurement("'reflectors' must be a list of segments [[x1, y1], [x2, y2]].")
        cast = lambda b: cast_segments(receiver, b, seg)  # noqa: E731
    else:
        cast = lambda b: grid.cast(receiver, b)  # noqa: E731
    kw = {}
    if req.get("angle_sigma") is not None:
        kw["angle_sigma"] = fin(req["angle_sigma"], "angle_sigma")
    if req.get("path_difference_sigma") is not None:
        kw["length_sigma"] = fin(req["path_difference_sigma"], "path_difference_sigma")
    elif req.get("delay_sigma") is not None:
        kw["length_sigma"] = C * fin(req["delay_sigma"], "delay_sigma")
    return {"receiver": receiver, "los_bearing": los, "paths": parsed, "cast": cast, **kw}


def fix_to_dict(fix: RFFix) -> dict:
    return {
        "position": fix.position.tolist(),
        "covariance": fix.covariance.tolist(),
        "paths": [
            {
                "position": None if p.position is None else p.position.tolist(),
                "range": p.range,
                "sigma": p.sigma,
                "weight": p.weight,
                "used": p.used,
                **({"reason": p.reason} if p.reason else {}),
            }
            for p in fix.paths
        ],
    }
