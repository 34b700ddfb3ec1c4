"""Capsules fitted to a mesh's surface (the surface a camera sees), not around it.

The covering capsule of :mod:`.fit` holds every vertex, so on a boxy link its surface lies
centimetres outside the real one, and Eq. 1 charges every point seen there. Here the
capsules are fitted to the surface itself: the area-weighted mean distance from points on
the mesh's triangles to the nearest capsule's surface (``|dist(p, segment) - r|``, the
distance the fitness kernels take) is minimised, with up to ``max_capsules`` capsules per
link, each rigid in the link's frame.

* Surface points: each triangle is cut into ``n x n`` equal triangles (n from its area), and
  each piece's centroid carries the piece's area as its weight; the pieces are pooled into a
  grid of cells (weighted centroid, summed area) so a dense mesh gives a bounded number of
  points. The scheme depends on the triangles as a set, not on their order or their vertices'
  order, so a mirrored mesh gets mirrored points.
* The fit runs in the hull's canonical frame (:func:`.fit._canonical`, as the covering fit),
  so mirrored links (a left and a right leg) get mirrored capsules and the skeleton's
  symmetries are still found.
* The objective is the weighted mean of a pseudo-Huber form of the distance
  (``sqrt(d^2 + delta^2) - delta``, delta 0.2 % of the link's size: the mean distance
  smoothed below a fraction of a millimetre), minimised by SciPy's ``least_squares``; each
  capsule is its two core ends and its radius, kept (by a penalty) inside the ball about the
  centroid that holds the surface: the distance from the surface alone is one-sided, and the
  side of a huge capsule would fit a flat patch.
* One capsule, then one more at a time (started from where the fit is worst, and from cutting
  the link in slabs along its principal direction); a capsule is added only when it lowers
  the mean surface distance by at least ``gain`` (25 %) of the fewer capsules' figure, and
  none is added to a fit already within 1 mm of the surface on average (a sphere stays one).
  The covering capsule is the first capsule where the fitted one does not beat it by ``gain``
  either, or it is itself within 1 mm on average (a sphere, a cylinder): exact there, and
  mirrored to the last digit for a mirrored mesh, which a least-squares fit is not.

Everything is float64, meters, in the frame the mesh is given in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..geometry64 import point_segment_distance
from .fit import CapsuleFit, _canonical, fit_capsule, hull_of

__all__ = ["SurfaceSamples", "surface_samples", "surface_distance", "surface_stats", "fit_surface", "MAX_CAPSULES",
           "GAIN", "MAX_POINTS", "GOOD_ENOUGH"]

MAX_CAPSULES = 3  # capsules per link at most (default)
GAIN = 0.25  # a further capsule must lower the mean surface distance by this fraction
MAX_POINTS = 900  # surface points a fit works on (about)
GOOD_ENOUGH = 1e-3  # [m] a fit this close to the surface on average gets no further capsule
_DELTA = 2e-3  # pseudo-Huber scale, a fraction of the link's size
_PENALTY = 10.0  # weight of a capsule's reach past the ball that holds the surface


@dataclass(frozen=True)
class SurfaceSamples:
    """Points on a mesh's surface with the area each stands for.

    Attributes:
        points: (N, 3) [m]; weights: (N,) [m^2], summing to the mesh's area;
        vertices: (V, 3) the mesh's vertices (where the worst distance is also looked for).
    """

    points: np.ndarray
    weights: np.ndarray
    vertices: np.ndarray


def surface_samples(meshes, max_points: int = MAX_POINTS) -> SurfaceSamples:
    """Area-weighted points on the triangles of ``meshes`` ([(vertices (V, 3), faces (F, 3))]).

    Each triangle is cut into ``n^2`` equal pieces (``n = ceil(sqrt(area / target))``, target
    the total area over ``max_points``), each piece's centroid weighted by its area; where that
    makes more than ``max_points`` points they are pooled in a grid of cubic cells (weighted
    centroid, summed weight). Meshes without faces give their vertices, equally weighted.
    """
    tris, verts = [], []
    for v, f in meshes:
        v = np.asarray(v, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
        verts.append(v)
        if len(f):
            tris.append(v[f])
    vertices = np.vstack(verts) if verts else np.zeros((0, 3))
    if not tris:
        return SurfaceSamples(vertices.copy(), np.ones(len(vertices)), vertices)
    t = np.concatenate(tris)  # (F, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    keep = area > 0
    t, area = t[keep], area[keep]
    total = float(area.sum())
    if total <= 0:
        return SurfaceSamples(vertices.copy(), np.ones(len(vertices)), vertices)
    target = total / max_points
    n = np.clip(np.ceil(np.sqrt(area / target)), 1, 16).astype(np.int64)
    pts, wts = [], []
    for k in np.unique(n):
        sel = n == k
        bary = _centroid_bary(int(k))  # (k^2, 3), symmetric in the three corners
        pts.append(np.einsum("pc,fcx->fpx", bary, t[sel]).reshape(-1, 3))
        wts.append(np.repeat(area[sel] / (k * k), k * k))
    p, w = np.vstack(pts), np.concatenate(wts)
    order = np.lexsort(p.T[::-1])  # one order whatever the meshes' order: the same sums, bit for bit
    p, w = p[order], w[order]
    if len(p) > max_points:
        p, w = _pool(p, w, max_points)
    return SurfaceSamples(p, w, vertices)


def _centroid_bary(n: int) -> np.ndarray:
    """Barycentric coordinates of the centroids of the n^2 triangles of a triangle cut n ways."""
    out = []
    for i in range(n):
        for j in range(n - i):
            out.append((3 * i + 1, 3 * j + 1, 3 * (n - i - j) - 2))  # upward pieces
            if i + j < n - 1:
                out.append((3 * i + 2, 3 * j + 2, 3 * (n - i - j) - 4))  # downward pieces
    return np.array(out, dtype=np.float64) / (3.0 * n)


def _pool(p: np.ndarray, w: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Points pooled into cubic cells (about ``max_points`` occupied): weighted centroid and
    summed weight per cell, cells in lexicographic order of their index."""
    lo, hi = p.min(axis=0), p.max(axis=0)
    c = 0.5 * (lo + hi)
    ext = float(np.max(hi - lo)) or 1.0
    h = ext / math.sqrt(max_points)  # a surface fills about ext^2 / h^2 cells
    for _ in range(12):
        cell = np.floor((p - c) / h).astype(np.int64)
        keys, inv = np.unique(cell, axis=0, return_inverse=True)
        if len(keys) <= max_points:
            break
        h *= 1.25
    inv = inv.reshape(-1)
    ws = np.bincount(inv, weights=w)
    ps = np.stack([np.bincount(inv, weights=w * p[:, i]) for i in range(3)], axis=1) / ws[:, None]
    return ps, ws


def _distances(points: np.ndarray, caps: list[CapsuleFit]) -> np.ndarray:
    """(N, K) signed distances (dist(p, segment) - r) of points to each capsule's surface."""
    a = np.array([c.a for c in caps])
    b = np.array([c.b for c in caps])
    r = np.array([c.radius for c in caps])
    return point_segment_distance(points, a, b) - r[None, :]


def surface_distance(points: np.ndarray, caps) -> np.ndarray:
    """(N,) distance of each point to the nearest capsule surface, ``min_k |dist - r_k|`` (the
    distance of the fitness kernels)."""
    caps = list(caps)
    if not caps or len(points) == 0:
        return np.full(len(points), math.inf)
    return np.abs(_distances(np.asarray(points, dtype=np.float64), caps)).min(axis=1)


def surface_stats(samples: SurfaceSamples, caps) -> tuple[float, float, np.ndarray]:
    """(area-weighted mean surface distance [m], worst distance [m], the worst point (3,)) of a
    mesh's surface samples and vertices against capsules."""
    d = surface_distance(samples.points, caps)
    mean = float(np.sum(d * samples.weights) / np.sum(samples.weights))
    allp = np.vstack([samples.points, samples.vertices]) if len(samples.vertices) else samples.points
    dd = np.concatenate([d, surface_distance(samples.vertices, caps)]) if len(samples.vertices) else d
    k = int(np.argmax(dd))
    return mean, float(dd[k]), allp[k].copy()


# --------------------------------------------------------------------------- the fit


def _pack(caps: list[CapsuleFit]) -> np.ndarray:
    return np.concatenate([np.concatenate([c.a, c.b, [c.radius]]) for c in caps])


def _unpack(x: np.ndarray) -> list[CapsuleFit]:
    x = x.reshape(-1, 7)
    return [CapsuleFit(r[0:3].copy(), r[3:6].copy(), float(r[6])) for r in x]


def _optimise(p: np.ndarray, w: np.ndarray, caps: list[CapsuleFit], scale: float) -> tuple[float, list[CapsuleFit]]:
    """Least-squares refinement of capsules (points in units of ``scale``): (mean distance, capsules)."""
    from scipy.optimize import least_squares

    delta = _DELTA
    sw = np.sqrt(w / w.sum())
    K = len(caps)

    rows = np.arange(len(p))

    def parts(x):
        x = x.reshape(K, 7)
        a, b = x[:, 0:3], x[:, 3:6]
        ab = b - a
        l2 = np.sum(ab * ab, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(l2 > 0, np.einsum("nkx,kx->nk", p[:, None, :] - a[None], ab) / l2, 0.0)
        t = np.clip(t, 0.0, 1.0)
        e = a[None] + t[..., None] * ab[None] - p[:, None, :]  # (N, K, 3) nearest core point - p
        dist = np.linalg.norm(e, axis=2)
        s = dist - x[None, :, 6]
        k = np.argmin(np.abs(s), axis=1)
        return s[rows, k], k, t[rows, k], e[rows, k], dist[rows, k]

    # every capsule stays inside the ball about the centroid that holds the surface (5 % more):
    # one-sided, the distance from the surface alone would let a flat patch be fitted by the
    # side of a huge capsule
    rho = 1.05 * float(np.max(np.linalg.norm(p, axis=1)))

    def excess(x):
        x = x.reshape(K, 7)
        ends = np.stack([x[:, 0:3], x[:, 3:6]], axis=1)  # (K, 2, 3)
        norm = np.linalg.norm(ends, axis=2)
        return norm, ends, np.maximum(norm + np.abs(x[:, 6])[:, None] - rho, 0.0)  # (K, 2)

    def resid(x):
        sk = parts(x)[0]
        return np.concatenate([sw * np.sign(sk) * np.sqrt(np.sqrt(sk * sk + delta * delta) - delta),
                               _PENALTY * excess(x)[2].ravel()])

    def jac(x):
        sk, k, t, e, dist = parts(x)
        q = np.sqrt(sk * sk + delta * delta)
        h = np.sqrt(np.maximum(q - delta, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            ds = np.where(h > 1e-12, sw * np.abs(sk) / (2.0 * h * q), sw / math.sqrt(2.0 * delta))
            n = np.where(dist[:, None] > 1e-15, e / dist[:, None], 0.0)
        J = np.zeros((len(p), K, 7))
        J[rows, k, 0:3] = (ds * (1.0 - t))[:, None] * n
        J[rows, k, 3:6] = (ds * t)[:, None] * n
        J[rows, k, 6] = -ds
        norm, ends, ex = excess(x)
        P = np.zeros((K, 2, K, 7))
        for i in range(K):
            for j in range(2):
                if ex[i, j] > 0:
                    P[i, j, i, 3 * j:3 * j + 3] = _PENALTY * ends[i, j] / max(norm[i, j], 1e-15)
                    P[i, j, i, 6] = _PENALTY * np.sign(x[7 * i + 6])
        return np.vstack([J.reshape(len(p), 7 * K), P.reshape(2 * K, 7 * K)])

    x0 = _pack(caps)
    # MINPACK's Levenberg-Marquardt (QR based; the radius needs no bound: a negative one only
    # moves the surface away from every point)
    res = least_squares(resid, x0, jac=jac, method="lm", x_scale=1.0, max_nfev=40 * (1 + K), ftol=1e-7, xtol=1e-7)
    res.x[6::7] = np.abs(res.x[6::7])
    if not np.all(np.isfinite(res.x)) or float(excess(res.x)[2].max()) > 0.05 * rho:
        return math.inf, caps  # diverged: never chosen over a fit that did not
    out = _unpack(res.x)
    d = np.abs(_distances(p, out)).min(axis=1)
    return float(np.sum(d * w) / np.sum(w)), out


def _pca_capsule(p: np.ndarray, w: np.ndarray) -> CapsuleFit:
    """A capsule started on weighted points: their principal line, the radius their median
    distance to it, the core their axial extent less the radius."""
    c = np.average(p, axis=0, weights=w)
    q = p - c
    cov = (q * w[:, None]).T @ q
    _, vec = np.linalg.eigh(cov)
    u = vec[:, -1]
    t = q @ u
    rho = np.linalg.norm(q - t[:, None] * u, axis=1)
    r = float(np.median(rho)) if len(rho) else 0.0
    t0, t1 = float(np.quantile(t, 0.02)), float(np.quantile(t, 0.98))
    r = min(r, 0.5 * (t1 - t0)) if t1 > t0 else r
    a0, a1 = t0 + r, t1 - r
    if a0 > a1:
        a0 = a1 = 0.5 * (t0 + t1)
    return CapsuleFit(c + a0 * u, c + a1 * u, max(r, 1e-6))


def _slabs(p: np.ndarray, w: np.ndarray, k: int) -> list[CapsuleFit]:
    """k capsules started on slabs of equal area across the points' longest principal direction."""
    t = p[:, 0]  # the canonical frame: x is the longest principal direction
    order = np.argsort(t, kind="stable")
    cw = np.cumsum(w[order]) / w.sum()
    caps = []
    for i in range(k):
        sel = order[(cw > i / k) & (cw <= (i + 1) / k + 1e-12)]
        if len(sel) < 4:
            return []
        caps.append(_pca_capsule(p[sel], w[sel]))
    return caps


def fit_surface(samples: SurfaceSamples, *, max_capsules: int = MAX_CAPSULES, gain: float = GAIN,
                hull: np.ndarray | None = None, good_enough: float = GOOD_ENOUGH) -> tuple[list[CapsuleFit], list[float]]:
    """Capsules fitted to a mesh's surface (see the module docstring).

    Args:
        samples: the surface (:func:`surface_samples`).
        max_capsules: at most this many capsules.
        gain: a further capsule is kept only when the mean surface distance falls by at least
            this fraction of the fewer capsules' mean.
        good_enough: [m] no capsule is added to a fit whose mean is at most this.
        hull: the points the canonical frame is taken from (default: the mesh's vertices).

    Returns:
        (the capsules, the mean surface distance [m] of the best fit with 1, 2, ... capsules
        tried).
    """
    pts_h, _ = hull_of(samples.vertices if hull is None else hull)
    if len(pts_h) < 4 or len(samples.points) < 4:  # flat or tiny: the covering capsule
        return [fit_capsule(samples.vertices if len(samples.vertices) else samples.points)], []
    c, A = _canonical(pts_h)
    p = (samples.points - c) @ A.T
    w = samples.weights
    scale = float(np.max(np.ptp(p, axis=0))) or 1.0
    pu = p / scale
    # the points in one order whatever the mesh's order (rounded, so a mirror gives the same order)
    order = np.lexsort(np.round(pu, 9).T[::-1])
    pu, w = pu[order], w[order]

    def unit(cap: CapsuleFit) -> CapsuleFit:  # canonical meters -> canonical units
        return CapsuleFit(cap.a / scale, cap.b / scale, cap.radius / scale)

    # the covering capsule where it is already close (a sphere, a cylinder): it is exact there,
    # and the same for a mirrored mesh to the last digit, which a least-squares fit is not
    cover_m = fit_capsule(pts_h)
    cover_mean = surface_stats(samples, [cover_m])[0]
    if cover_mean <= good_enough:
        return [cover_m], []
    cover = unit(CapsuleFit((cover_m.a - c) @ A.T, (cover_m.b - c) @ A.T, cover_m.radius))
    shrunk = CapsuleFit(cover.a, cover.b, float(np.median(np.abs(_distances(pu, [CapsuleFit(cover.a, cover.b, 0.0)])))))
    best = None
    for start in (_pca_capsule(pu, w), shrunk):
        m, caps = _optimise(pu, w, [start], scale)
        if best is None or m < best[0]:
            best = (m, caps)
    one = best[1][0]
    if np.linalg.norm(one.b - one.a) < 0.1 * one.radius:
        # a ball: centred on the surface's centroid, so a mesh symmetric about a plane (a torso's
        # sphere) gets a ball centred on that plane to the last digit (its principal axes are
        # no frame to fit in: they are all alike)
        centre = np.average(pu, axis=0, weights=w)
        rad = np.linalg.norm(pu - centre, axis=1)
        ball = CapsuleFit(centre, centre.copy(), float(np.sum(rad * w) / np.sum(w)))
        best = (float(np.sum(np.abs(rad - ball.radius) * w) / np.sum(w)), [ball])
    if best[0] * scale > (1.0 - gain) * cover_mean:  # no gain over the covering capsule: keep it
        best = (cover_mean / scale, [cover])
    means = [best[0] * scale]
    for k in range(2, int(max_capsules) + 1):
        if best[0] * scale <= good_enough:
            break
        tries = []
        d = np.abs(_distances(pu, best[1])).min(axis=1)
        worst = d >= np.quantile(d, 0.75)
        if worst.sum() >= 4:
            tries.append(best[1] + [_pca_capsule(pu[worst], w[worst])])
        sl = _slabs(pu, w, k)
        if sl:
            tries.append(sl)
        cand = None
        for start in tries:
            m, caps = _optimise(pu, w, start, scale)
            if cand is None or m < cand[0]:
                cand = (m, caps)
        if cand is None:
            break
        means.append(cand[0] * scale)
        if cand[0] > (1.0 - gain) * best[0]:
            break
        best = cand
    caps = [c_ for c_ in best[1] if c_.radius > 0 or np.linalg.norm(c_.b - c_.a) > 0]
    # back to the mesh's frame and meters
    out = [CapsuleFit(A.T @ (k.a * scale) + c, A.T @ (k.b * scale) + c, k.radius * scale) for k in caps]
    return out, means
