"""Surface and volume integrals of B-rep faces in numpy, from each face's boundary in its parameter space.

Each face is a parametric surface S(u, v) over a domain D of the (u, v) plane bounded by the face's
pcurves. By Green's theorem, for any integrand f,

    integral over D of f(u, v) du dv  =  loop integral over the boundary of F(u, v) dv,
    with F(u, v) = integral from u0 to u of f(s, v) ds,

so a face integral needs only Gauss-Legendre nodes on its boundary (u_k, v_k, with the weights times
dv/dt) and F at those nodes: closed form on planes, a 16-point Gauss-Legendre rule in s elsewhere.
With the integrand f = h(S) |S_u x S_v| this gives, per face and relative to a reference point P:

    [area, first moment (3), flux of x (1), of x x_i (3), of x x_i x_j (6)]      (`N_TERMS` = 14)

where the "flux of g" is the integral of g (x . n) dA over the face, n its outward normal. Summed over
a closed shell, the divergence theorem turns those fluxes into the solid's volume (1/3), first moments
(1/4) and second moments (1/5) of volume.

Precision: exact to rounding for boundaries made of lines (and, on planes, circles): the integrands
are polynomials of low degree there. On curved surfaces the inner rule integrates trigonometric
polynomials of degree 3 over at most a full turn (error below 1e-12 relative); free-form boundaries
(B-spline pcurves) and B-spline surfaces are integrated per knot interval of the pcurve, to about
1e-9 relative. Lengths are in the kernel's unit (mm); the caller scales.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from .bspline import basis, basis_rows

#: area, first moment (3), flux of x (1), of x x (3), of x x x (6: xx, yy, zz, xy, xz, yz)
N_TERMS = 14
_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))

SurfaceKind = Literal["plane", "cylinder", "cone", "sphere", "torus", "bspline", "kernel"]

_XI16, _W16 = np.polynomial.legendre.leggauss(16)
#: polynomial B-spline surfaces: smooth pieces between their knots, where the rule restarts (8 nodes
#: agree with 24 to 1e-14 relative on the NIST files' B-spline faces); rational and other surfaces: 12
_XI_POLY, _W_POLY = np.polynomial.legendre.leggauss(8)
_XI_FREE, _W_FREE = np.polynomial.legendre.leggauss(12)


@functools.cache
def gauss(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes on [0, 1] and their weights (summing to 1); read-only, shared."""
    x, w = np.polynomial.legendre.leggauss(n)
    x, w = 0.5 * (x + 1.0), 0.5 * w
    x.flags.writeable = w.flags.writeable = False
    return x, w


@dataclass(frozen=True)
class Frame:
    """A surface's frame in kernel units: origin `loc` (3,) and axes `x`, `y`, `z` (3,) as the kernel
    gives them (`y` may be -(z x x): a left-handed frame), plus the surface's radii and angle."""

    loc: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    radius: float = 0.0
    minor: float = 0.0  # torus minor radius
    angle: float = 0.0  # cone semi-angle (rad)


@dataclass(frozen=True)
class BSplineSurface:
    """A B-spline surface in numpy: flat knot vectors `tu`, `tv`, degrees, homogeneous poles
    `poles` (nu, nv, 4) as (w x, w y, w z, w)."""

    tu: np.ndarray
    tv: np.ndarray
    ku: int
    kv: int
    poles: np.ndarray

    @property
    def rational(self) -> bool:
        return bool(np.any(self.poles[..., 3] != 1.0))


class SurfaceEvaluator(Protocol):
    """Any other surface: a callable giving S, S_u, S_v (k, m, 3) at parameters (s, v) (k, m)."""

    def __call__(self, s: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


@dataclass
class FaceBoundary:
    """One face to integrate: its surface, the outward-normal sign `sense` (+1 when S_u x S_v points out
    of the material, -1 when the face is reversed), and boundary nodes in (u, v) with `du`, `dv` the
    quadrature weight times du/dt, dv/dt at each node (so that sum(F * dv) is the loop integral).

    `inner` is the parameter the inner rule runs along ("v" swaps the roles: the integral becomes
    minus the loop integral of G du, G integrated in v); `breaks` are the surface's knots in that
    parameter, where the inner rule restarts (a B-spline is only piecewise smooth)."""

    kind: SurfaceKind
    frame: Frame | BSplineSurface | SurfaceEvaluator
    sense: float
    u: np.ndarray
    v: np.ndarray
    du: np.ndarray
    dv: np.ndarray
    inner: Literal["u", "v"] = "u"
    breaks: np.ndarray = field(default_factory=lambda: np.zeros(0))


def face_integrals(faces: list[FaceBoundary], reference: np.ndarray) -> np.ndarray:
    """(n, N_TERMS) integrals of the faces about `reference` (3,), each taken over the face's domain
    with the orientation that makes its area positive. A face whose boundary encloses no area gets
    NaN (the caller integrates it otherwise)."""
    out = np.full((len(faces), N_TERMS), np.nan)
    by_kind: dict[str, list[int]] = {}
    for i, f in enumerate(faces):
        if len(f.u):
            one_by_one = f.kind in ("bspline", "kernel")
            by_kind.setdefault(f"{f.kind}{i}" if one_by_one else f.kind, []).append(i)
    for kind, idx in by_kind.items():
        group = [faces[i] for i in idx]
        along_v = kind != "plane" and group[0].inner == "v"
        counts = np.array([len(f.u) for f in group])
        owner = np.repeat(np.arange(len(group)), counts)
        u = np.concatenate([f.u for f in group])
        v = np.concatenate([f.v for f in group])
        # the middle of each face's nodes in the inner parameter: where its inner rule starts
        inner = v if along_v else u
        starts = np.cumsum(counts) - counts
        mid = 0.5 * (np.minimum.reduceat(inner, starts) + np.maximum.reduceat(inner, starts))
        measure = -np.concatenate([f.du for f in group]) if along_v else np.concatenate([f.dv for f in group])
        used = measure != 0  # nodes on a path along the inner parameter add nothing
        owner, u, v, measure = owner[used], u[used], v[used], measure[used]
        if kind == "plane":
            terms, area = _plane_terms(group, owner, u, v, reference)
        elif kind in _REVOLUTION:
            terms, area = _revolution_terms(group, owner, u, v, reference, mid)
        else:
            terms, area = _curved_terms(group, owner, u, v, reference, along_v, mid)
        sums = _group_sums(terms * measure[:, None], owner, len(group))
        uv_area = np.bincount(owner, weights=area * measure, minlength=len(group))
        orient = np.sign(uv_area)
        sums *= orient[:, None]
        sums[orient == 0] = np.nan
        out[idx] = sums
    return out


def _group_sums(values: np.ndarray, owner: np.ndarray, n: int) -> np.ndarray:
    """Sums of the rows of `values` (k, c) by `owner` (k,), which is sorted: (n, c), zero where a
    group has no rows (`np.add.at`, in one pass over contiguous runs)."""
    out = np.zeros((n, *values.shape[1:]))
    if len(owner):
        starts = np.flatnonzero(np.concatenate([[True], owner[1:] != owner[:-1]]))
        out[owner[starts]] = np.add.reduceat(values, starts, axis=0)
    return out


def _frames(group: list[FaceBoundary]) -> list[Frame]:
    frames = [f.frame for f in group if isinstance(f.frame, Frame)]
    assert len(frames) == len(group), "a group of analytic faces holds only frames"
    return frames


def _column(frames: list[Frame], name: str, owner: np.ndarray) -> np.ndarray:
    """One field of the faces' frames, per node (the node's face is `owner`)."""
    return np.asarray(np.array([getattr(x, name) for x in frames])[owner])


def _plane_terms(
    group: list[FaceBoundary], owner: np.ndarray, u: np.ndarray, v: np.ndarray, reference: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """F in closed form on planes: x = a + s X with a = L + v Y - P, x . n constant."""
    fr = _frames(group)
    loc = _column(fr, "loc", owner) - reference
    ex, ey = _column(fr, "x", owner), _column(fr, "y", owner)
    normal = np.cross(ex, ey) * np.array([f.sense for f in group])[owner, None]
    a = loc + v[:, None] * ey
    d = np.einsum("ij,ij->i", loc, normal)  # x . n, the same all over the plane
    u1, u2, u3 = u, u * u / 2.0, u**3 / 3.0
    first = a * u1[:, None] + ex * u2[:, None]
    cols = [u1, *first.T, d * u1, *(d[:, None] * first).T]
    for i, j in _PAIRS:
        cols.append(
            d * (a[:, i] * a[:, j] * u1 + (a[:, i] * ex[:, j] + a[:, j] * ex[:, i]) * u2 + ex[:, i] * ex[:, j] * u3)
        )
    return np.stack(cols, axis=-1), u1


_REVOLUTION = ("cylinder", "cone", "sphere", "torus")


def _revolution_terms(
    group: list[FaceBoundary],
    owner: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    reference: np.ndarray,
    mid: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """F in closed form on the quadrics and tori: each is x = L + z(v) Z + rho(v) e(u), with e(u) =
    cos u X + sin u Y, so along u every integrand is a trigonometric polynomial of degree 3 at most
    (written in the basis 1, cos u, sin u, cos 2u, sin 2u, cos 3u, sin 3u) and its integral is exact.
    F starts at u = `mid` (per face)."""
    kind = group[0].kind
    fr = _frames(group)

    def col(name: str) -> np.ndarray:
        return _column(fr, name, owner)

    ex_f, ey_f, ez_f = (np.array([getattr(x, name) for x in fr]) for name in ("x", "y", "z"))
    hand = np.einsum("ij,ij->i", np.cross(ex_f, ey_f), ez_f)[owner]  # -1 for a left-handed frame
    loc, ex, ey, ez = col("loc"), ex_f[owner], ey_f[owner], ez_f[owner]
    r = col("radius")
    if kind == "cylinder":
        rho, drho, z, dz = r, np.zeros_like(v), v, np.ones_like(v)
    elif kind == "cone":
        sa, ca = np.sin(col("angle")), np.cos(col("angle"))
        rho, drho, z, dz = r + v * sa, sa, v * ca, ca
    elif kind == "sphere":
        rho, drho, z, dz = r * np.cos(v), -r * np.sin(v), r * np.sin(v), r * np.cos(v)
    else:  # torus
        m = col("minor")
        rho, drho, z, dz = r + m * np.cos(v), -m * np.sin(v), m * np.sin(v), m * np.cos(v)
    sense = np.array([f.sense for f in group])[owner]
    a = loc - reference + z[:, None] * ez  # the axis point at height z, from the reference
    ax, ay, az = (np.einsum("ij,ij->i", a, e) for e in (ex, ey, ez))
    density = np.abs(rho) * np.hypot(dz, drho)
    k = sense * hand * rho
    flux = _trig(k * (dz * rho - drho * az), k * dz * ax, k * dz * ay)
    xs = [_trig(a[:, i], rho * ex[:, i], rho * ey[:, i]) for i in range(3)]
    zero = np.zeros_like(u)
    polys = [_trig(density, zero, zero), *(p * density for p in xs), flux]
    first = [_tmul(p, flux) for p in xs]  # x_i times the flux: degree 2
    polys += first
    polys += [_tmul(first[i], xs[j]) for i, j in _PAIRS]
    basis = _antiderivative_basis(u) - _antiderivative_basis(mid)[:, owner]  # (7, k), from each face's start
    return _apply_basis(polys, basis), u - mid[owner]


def _apply_basis(polys: list[np.ndarray], basis: np.ndarray) -> np.ndarray:
    """Each trigonometric polynomial (7, k) of `polys` against the basis values (7, k), summed over
    the 7 functions in order: (k, len(polys)) (a stack and an einsum over it cost 3 to 4 times as
    much)."""
    out = np.empty((len(polys), basis.shape[1]))
    for row, p in zip(out, polys, strict=True):
        np.multiply(p[0], basis[0], out=row)
        for c in range(1, 7):
            row += p[c] * basis[c]
    return out.T


def _trig(c0: np.ndarray, c1: np.ndarray, s1: np.ndarray) -> np.ndarray:
    """A degree-1 trigonometric polynomial c0 + c1 cos u + s1 sin u as coefficients (7, k) (one row per
    basis function: each row contiguous, as the products below read them)."""
    out = np.zeros((7, len(c0)))
    out[0], out[1], out[2] = c0, c1, s1
    return out


def _tmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The product of a trigonometric polynomial p of degree 2 at most and q of degree 1, (7, k)."""
    p0, p1, p2, p3, p4 = p[0], p[1], p[2], p[3], p[4]
    q0, q1, q2 = q[0], q[1], q[2]
    out = np.empty_like(p)
    out[0] = p0 * q0 + 0.5 * (p1 * q1 + p2 * q2)
    out[1] = p0 * q1 + p1 * q0 + 0.5 * (p3 * q1 + p4 * q2)
    out[2] = p0 * q2 + p2 * q0 + 0.5 * (p4 * q1 - p3 * q2)
    out[3] = p3 * q0 + 0.5 * (p1 * q1 - p2 * q2)
    out[4] = p4 * q0 + 0.5 * (p1 * q2 + p2 * q1)
    out[5] = 0.5 * (p3 * q1 - p4 * q2)
    out[6] = 0.5 * (p3 * q2 + p4 * q1)
    return out


def _antiderivative_basis(u: np.ndarray) -> np.ndarray:
    """The antiderivatives of 1, cos u, sin u, cos 2u, sin 2u, cos 3u, sin 3u at u, (7, k)."""
    s, c = np.sin(u), np.cos(u)
    out = np.empty((7, len(u)))
    out[0], out[1], out[2] = u, s, -c
    # the multiple angles from sin u and cos u (to rounding: every value is at most 1 in size)
    ss = s * s
    out[3] = s * c  # sin 2u / 2
    out[4] = ss - 0.5  # -cos 2u / 2
    out[5] = s * (1.0 - 4.0 / 3.0 * ss)  # sin 3u / 3
    out[6] = -c * (4.0 / 3.0 * (c * c) - 1.0)  # -cos 3u / 3
    return out


def _curved_terms(
    group: list[FaceBoundary],
    owner: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    reference: np.ndarray,
    along_v: bool,
    mid: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """F at the boundary nodes, by a Gauss-Legendre rule from a reference value per face to the
    node's own, along u (or v), restarting at the face's `breaks`; also the node's offset from the
    reference (the integrand of the domain's area).

    Each node's path is cut into pieces at the breaks it crosses (a ragged list: a node crosses only
    the knots between the reference and itself). The rule starts at `mid` (per face)."""
    t = v if along_v else u
    t0 = mid[owner]
    lo, hi = np.minimum(t, t0), np.maximum(t, t0)
    breaks = np.sort(group[0].breaks) if len(group) == 1 else np.zeros(0)
    first = np.searchsorted(breaks, lo, side="right")
    count = np.searchsorted(breaks, hi, side="left") - first + 1
    node = np.repeat(np.arange(len(t)), count)  # the node each piece belongs to
    piece = first[node] + np.arange(len(node)) - np.repeat(np.cumsum(count) - count, count)
    cuts = np.concatenate([[-np.inf], breaks, [np.inf]])
    a = np.maximum(cuts[piece], lo[node])
    h = np.minimum(cuts[piece + 1], hi[node]) - a
    frame = group[0].frame
    if isinstance(frame, BSplineSurface) and not frame.rational:
        xi, wi = _XI_POLY, _W_POLY
    elif group[0].kind in ("bspline", "kernel"):
        xi, wi = _XI_FREE, _W_FREE
    else:
        xi, wi = _XI16, _W16
    s = a[:, None] + 0.5 * h[:, None] * (1.0 + xi[None, :])  # (pieces, n)
    weights = 0.5 * h[:, None] * wi[None, :] * np.sign(t - t0)[node, None]
    other = (u if along_v else v)[node]
    x, su, sv = _evaluate(group, owner[node], s, other, along_v)
    normal = np.cross(su, sv) * np.array([f.sense for f in group])[owner[node], None, None]
    da = np.sqrt(np.einsum("kmi,kmi->km", normal, normal))
    xr = x - reference
    flux = np.einsum("kmi,kmi->km", xr, normal)
    return _group_sums(_weighted_terms(weights * da, weights * flux, xr), node, len(t)), t - t0


#: the second moments' entries (x x_i x_j in `_PAIRS` order) in the (1, x) outer product
_PAIR_ROWS = np.array([i + 1 for i, _ in _PAIRS])
_PAIR_COLS = np.array([j + 1 for _, j in _PAIRS])


def _weighted_terms(wa: np.ndarray, wf: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The N_TERMS sums over the last axis of points `x` (k, m, 3) with area weights `wa` (k, m)
    and flux weights `wf` (k, m), (k, N_TERMS): `_pack` summed, as two batched products with the
    points' (1, x)."""
    x1 = np.concatenate([np.ones((*x.shape[:-1], 1)), x], axis=-1)  # (k, m, 4)
    area = (wa[:, None, :] @ x1)[:, 0]  # (k, 4): area and first moments
    flux = np.swapaxes(wf[..., None] * x1, 1, 2) @ x1  # (k, 4, 4): flux of 1, x_i and x_i x_j
    return np.column_stack([area, flux[:, 0, :], flux[:, _PAIR_ROWS, _PAIR_COLS]])


def _evaluate(
    group: list[FaceBoundary], owner: np.ndarray, s: np.ndarray, other: np.ndarray, along_v: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points S and partial derivatives S_u, S_v (k, m, 3) of the faces' surfaces where the inner
    parameter is s (k, m) and the other one is `other` (k,)."""
    kind = group[0].kind
    if kind == "bspline":
        (f,) = group
        assert isinstance(f.frame, BSplineSurface)
        return _bspline(f.frame, s, other, along_v)
    full = np.broadcast_to(other[:, None], s.shape)
    u, v = (full, s) if along_v else (s, full)
    if kind == "kernel":
        (f,) = group
        assert callable(f.frame)
        return f.frame(u, v)
    fr = _frames(group)

    def col(name: str) -> np.ndarray:
        return _column(fr, name, owner)[:, None, :]

    def scalar(name: str) -> np.ndarray:
        return _column(fr, name, owner)[:, None, None]

    loc, ex, ey, ez = col("loc"), col("x"), col("y"), col("z")
    cu, su_ = np.cos(u)[..., None], np.sin(u)[..., None]
    rho = cu * ex + su_ * ey  # radial unit vector at angle u
    tan = -su_ * ex + cu * ey  # its derivative in u
    v3 = v[..., None]
    if kind == "cylinder":
        r = scalar("radius")
        return loc + r * rho + v3 * ez, r * tan, np.broadcast_to(ez, rho.shape)
    if kind == "cone":
        r, a = scalar("radius"), scalar("angle")
        radius = r + v3 * np.sin(a)
        return loc + radius * rho + v3 * np.cos(a) * ez, radius * tan, np.sin(a) * rho + np.cos(a) * ez
    if kind == "sphere":
        r = scalar("radius")
        cv, sv_ = np.cos(v3), np.sin(v3)
        return loc + r * (cv * rho + sv_ * ez), r * cv * tan, r * (-sv_ * rho + cv * ez)
    if kind == "torus":
        big, small = scalar("radius"), scalar("minor")
        cv, sv_ = np.cos(v3), np.sin(v3)
        radius = big + small * cv
        return loc + radius * rho + small * sv_ * ez, radius * tan, small * (-sv_ * rho + cv * ez)
    raise ValueError(f"no evaluator for {kind!r} surfaces")


def _bspline(
    b: BSplineSurface, s: np.ndarray, other: np.ndarray, along_v: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Separably: the other parameter's basis once per row (k,), then the inner one per point (k, m)."""
    poles = b.poles if not along_v else b.poles.transpose(1, 0, 2)  # (inner, other, 4)
    t_in, k_in, t_out, k_out = (b.tv, b.kv, b.tu, b.ku) if along_v else (b.tu, b.ku, b.tv, b.kv)
    first, n_out, dn_out = basis(t_out, k_out, other)  # (k,), (k, p + 1)
    ctrl = poles[:, first[:, None] + np.arange(k_out + 1)[None, :]]  # (inner, k, p + 1, 4)
    q = np.einsum("kr,ikrd->kid", n_out, ctrl)  # (k, inner, 4)
    dq = np.einsum("kr,ikrd->kid", dn_out, ctrl)
    k, m = s.shape
    first_in, n_rows, dn_rows = basis_rows(t_in, k_in, s.ravel())  # (p + 1, k m) each
    if len(q[0]) == k_in + 1:
        # one polynomial piece along the inner parameter (a Bezier patch that way): every point
        # takes the same poles, and the gather of a (k, m, p + 1, 4) table is not needed
        # one batched product: [N; N'] (k, 2m, p + 1) times [Q, Q'] (k, p + 1, 8), [N; N'] laid out
        # from the basis rows in one copy each
        nn = np.empty((k, 2 * m, k_in + 1))
        nn[:, :m] = n_rows.reshape(-1, k, m).transpose(1, 2, 0)
        nn[:, m:] = dn_rows.reshape(-1, k, m).transpose(1, 2, 0)
        prod = nn @ np.concatenate([q, dq], axis=2)
        h, h_out, h_in = prod[:, :m, :4], prod[:, :m, 4:], prod[:, m:, :4]
    else:
        n_in, dn_in = n_rows.T.reshape(k, m, -1), dn_rows.T.reshape(k, m, -1)
        idx = (first_in[:, None] + np.arange(k_in + 1)[None, :]).reshape(k, m, -1)
        rows = np.arange(k)[:, None, None]
        qi, dqi = q[rows, idx], dq[rows, idx]
        h = np.einsum("kmr,kmrd->kmd", n_in, qi)
        h_in = np.einsum("kmr,kmrd->kmd", dn_in, qi)
        h_out = np.einsum("kmr,kmrd->kmd", n_in, dqi)
    w = h[..., 3:]
    x = h[..., :3] / w
    d_in = (h_in[..., :3] - x * h_in[..., 3:]) / w
    d_out = (h_out[..., :3] - x * h_out[..., 3:]) / w
    return (x, d_out, d_in) if along_v else (x, d_in, d_out)


def volume_moments(integrals: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume, first moments (3,) and second moments (3, 3) of the solid bounded by these faces
    (about the faces' reference point), from their summed fluxes (divergence theorem)."""
    total = integrals.sum(axis=0)
    volume = total[4] / 3.0
    first = total[5:8] / 4.0
    second = np.empty((3, 3))
    for (i, j), q in zip(_PAIRS, total[8:14], strict=True):
        second[i, j] = second[j, i] = q / 5.0
    return float(volume), first, second
