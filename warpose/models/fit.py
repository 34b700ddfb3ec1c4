"""Capsules fitted to link geometry: the least-volume capsule that covers a mesh.

A capsule covers a mesh exactly when it covers the mesh's convex hull (a capsule is convex),
so only the hull's vertices matter. For an axis direction ``u`` and a line through ``c``
along it, vertex ``i`` sits at axial coordinate ``t_i`` and distance ``rho_i`` from the line;
a capsule of radius ``r >= max rho`` covers it when its core segment ``[t0, t1]`` reaches
within ``s_i = sqrt(r^2 - rho_i^2)`` of ``t_i``, so the shortest core is
``t0 = min(t_i + s_i)``, ``t1 = max(t_i - s_i)`` (a sphere where ``t0 > t1``). The volume
``pi r^2 (t1 - t0) + 4/3 pi r^3`` is minimised over ``r`` for each line, and the line
(direction and offset) by a Nelder-Mead search started on each principal direction of the
hull. A link whose capsule is more than ``max_ratio`` times its hull's volume is cut in two
across its principal direction where the pair of capsules is smallest (kept when it is
smaller than the single one).

Everything is float64, meters, in the frame the points are given in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..geometry64 import point_segment_distance

__all__ = ["CapsuleFit", "LinkFit", "fit_capsule", "fit_link", "hull_of", "capsule_volume", "MAX_RATIO"]

MAX_RATIO = 1.5  # a capsule more than this many times its hull's volume is split
_N_RADII = 48
_N_SEARCH = 400  # hull vertices the local search looks at


@dataclass(frozen=True)
class CapsuleFit:
    """One capsule: the core segment ``a``-``b`` [m] and ``radius`` [m].

    Attributes:
        a, b: (3,) core segment ends (equal for a sphere), in the frame of the fitted points.
        radius: [m].
        volume: the capsule's volume [m^3].
    """

    a: np.ndarray
    b: np.ndarray
    radius: float

    @property
    def volume(self) -> float:
        return capsule_volume(float(np.linalg.norm(self.b - self.a)), self.radius)

    @property
    def length(self) -> float:
        """Pole-to-pole length [m] (core length + 2 r), warpose's link length."""
        return float(np.linalg.norm(self.b - self.a)) + 2.0 * self.radius

    @property
    def axis(self) -> np.ndarray:
        d = self.b - self.a
        n = float(np.linalg.norm(d))
        return d / n if n > 1e-12 else np.array([0.0, 0.0, 1.0])

    def covers(self, points: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(np.all(point_segment_distance(points, self.a[None], self.b[None])[:, 0] <= self.radius + tol))

    def transformed(self, rot: np.ndarray, pos: np.ndarray) -> "CapsuleFit":
        """The capsule moved by ``x -> rot @ x + pos`` (rot a 3x3 rotation)."""
        return CapsuleFit(rot @ self.a + pos, rot @ self.b + pos, self.radius)


@dataclass(frozen=True)
class LinkFit:
    """The capsules fitted to one link's geometry and how well they fit.

    Attributes:
        capsules: one capsule, or two where one fitted badly (the second a fixed child).
        hull_volume: the convex hull's volume [m^3] (0 for flat geometry).
        single_ratio: the single capsule's volume over the hull's.
        exact: the geometry was a capsule (or cylinder) given as it is, not fitted.
        method: ``"cover"`` (the least-volume covering capsules of this module) or
            ``"surface"`` (fitted to the surface, :mod:`.surface`).
        mean_distance, worst_distance: [m] the area-weighted mean and the largest distance from
            the mesh's surface to the capsules' (None: not measured).
        worst_point: (3,) where the largest distance is, in the frame of the fitted points.
        means: [m] a surface fit's mean distance with 1, 2, ... capsules, as tried.
    """

    capsules: tuple[CapsuleFit, ...]
    hull_volume: float
    single_ratio: float
    exact: bool = False
    method: str = "cover"
    mean_distance: float | None = None
    worst_distance: float | None = None
    worst_point: np.ndarray | None = None
    means: tuple = ()

    @property
    def volume(self) -> float:
        return float(sum(c.volume for c in self.capsules))

    @property
    def ratio(self) -> float:
        """Capsule volume (both capsules of a split link added) over the hull's volume."""
        return self.volume / self.hull_volume if self.hull_volume > 0 else math.inf

    @property
    def split(self) -> bool:
        return len(self.capsules) > 1

    def measured(self, mean: float, worst: float, point: np.ndarray, **changes) -> "LinkFit":
        """This fit with its surface distances (and any other field) set."""
        return replace(self, mean_distance=float(mean), worst_distance=float(worst),
                       worst_point=np.asarray(point, dtype=np.float64), **changes)


def capsule_volume(core_length: float, radius: float) -> float:
    return math.pi * radius * radius * core_length + 4.0 / 3.0 * math.pi * radius ** 3


def hull_of(points: np.ndarray) -> tuple[np.ndarray, float]:
    """(hull vertices (H, 3), hull volume [m^3]) of a point set; flat or tiny sets give all
    their distinct points and volume 0."""
    pts = np.unique(np.asarray(points, dtype=np.float64).reshape(-1, 3), axis=0)
    if len(pts) < 4:
        return pts, 0.0
    from scipy.spatial import ConvexHull, QhullError

    try:
        h = ConvexHull(pts)
    except (QhullError, ValueError):
        return pts, 0.0
    return pts[h.vertices], float(h.volume)


def _frame(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing u to an orthonormal frame."""
    h = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(u, h)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


def _best_on_line(t: np.ndarray, rho: np.ndarray) -> tuple[float, float, float, float]:
    """(volume, r, t0, t1) of the least-volume capsule about one line covering points at axial
    coordinates ``t`` and line distances ``rho``: a grid over the radius, then a finer grid
    about its best value (the volume is smooth in r)."""
    rmin = float(rho.max())
    span = float(t.max() - t.min())
    rmax = max(rmin, 0.5 * math.hypot(span, 2.0 * rmin)) * 1.0001 + 1e-12

    def grid(radii):
        s = np.sqrt(np.maximum(radii[:, None] ** 2 - rho[None, :] ** 2, 0.0))
        t0 = (t[None, :] + s).min(axis=1)
        t1 = (t[None, :] - s).max(axis=1)
        vol = math.pi * radii ** 2 * np.maximum(t1 - t0, 0.0) + 4.0 / 3.0 * math.pi * radii ** 3
        return vol, t0, t1

    radii = rmin + (rmax - rmin) * np.linspace(0.0, 1.0, _N_RADII) ** 2  # denser near rmin
    vol, _, _ = grid(radii)
    k = int(np.argmin(vol))
    lo, hi = radii[max(k - 1, 0)], radii[min(k + 1, len(radii) - 1)]
    fine = np.concatenate([np.linspace(lo, hi, 33), radii[k:k + 1]])
    vol, t0, t1 = grid(fine)
    k = int(np.argmin(vol))
    a0, a1 = float(t0[k]), float(t1[k])
    if a0 > a1:  # a sphere: any centre in [a1, a0] covers everything
        a0 = a1 = 0.5 * (a0 + a1)
    return float(vol[k]), float(fine[k]), a0, a1


def _line_capsule(pts: np.ndarray, c: np.ndarray, u: np.ndarray) -> tuple[float, CapsuleFit]:
    d = pts - c
    t = d @ u
    perp = d - t[:, None] * u
    rho = np.linalg.norm(perp, axis=1)
    v, r, t0, t1 = _best_on_line(t, rho)
    return v, CapsuleFit(c + t0 * u, c + t1 * u, r)


def _principal_axes(pts: np.ndarray) -> np.ndarray:
    """Principal directions (3, 3) of a point set, rows, longest extent first."""
    c = pts.mean(axis=0)
    cov = (pts - c).T @ (pts - c)
    w, v = np.linalg.eigh(cov)
    return v[:, ::-1].T


def fit_capsule(points: np.ndarray, *, refine: bool = True) -> CapsuleFit:
    """The least-volume capsule (found by local search) covering a set of points [m].

    The search starts from each principal direction of the points' hull and moves the
    axis direction (two angles) and the line's offset (two coordinates) by Nelder-Mead;
    the radius and the core segment follow from each line exactly. One point gives a
    sphere of radius 0.
    """
    pts, _ = hull_of(points)
    if len(pts) == 0:
        raise ValueError("no points to fit")
    if len(pts) == 1:
        return CapsuleFit(pts[0].copy(), pts[0].copy(), 0.0)
    scale = float(np.max(np.ptp(pts, axis=0)))
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    # the search runs on at most _N_SEARCH hull vertices; the final capsule covers them all
    if len(pts) > _N_SEARCH:  # every k-th in lexicographic order: the same for the same point set in any order
        srt = pts[np.lexsort(pts.T[::-1])]
        sub = srt[np.linspace(0, len(srt) - 1, _N_SEARCH).astype(np.int64)]
    else:
        sub = pts
    starts = []
    for u0 in _principal_axes(pts):
        starts.append((_line_capsule(sub, centre, u0)[0], u0))
    starts.sort(key=lambda s: s[0])
    best_v, best = math.inf, None
    for _, u0 in starts[: (2 if refine else 3)]:
        e1, e2 = _frame(u0)

        def line(x):
            u = u0 + x[0] * e1 + x[1] * e2
            u = u / np.linalg.norm(u)
            return centre + scale * (x[2] * e1 + x[3] * e2), u

        x = np.zeros(4)
        if refine:
            from scipy.optimize import minimize

            v0 = _line_capsule(sub, *line(x))[0]
            res = minimize(lambda x: _line_capsule(sub, *line(x))[0], x, method="Nelder-Mead",
                           options={"xatol": 1e-6, "fatol": 1e-7 * v0, "maxiter": 400,
                                    "initial_simplex": np.vstack([x, 0.05 * np.eye(4)])})
            if res.fun <= v0:
                x = res.x
        v, cap = _line_capsule(pts, *line(x))
        if v < best_v:
            best_v, best = v, cap
    return best


def _hull_edges(pts: np.ndarray) -> np.ndarray:
    """(E, 2) vertex index pairs of the edges of the convex hull of ``pts`` (its vertices)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        simp = ConvexHull(pts).simplices
    except (QhullError, ValueError):
        n = len(pts)
        return np.array([(a, b) for a in range(n) for b in range(a + 1, n)], dtype=np.int64).reshape(-1, 2)
    e = np.concatenate([simp[:, [0, 1]], simp[:, [1, 2]], simp[:, [0, 2]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def _slice_points(pts: np.ndarray, edges: np.ndarray, u: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """The two convex pieces of a hull cut by the plane ``x . u = s``, as point sets spanning
    them: each side's vertices plus where the hull's edges cross the plane."""
    t = pts @ u
    below = t <= s
    a, b = edges[:, 0], edges[:, 1]
    crossing = below[a] != below[b]
    ta, tb = t[a[crossing]], t[b[crossing]]
    w = (s - ta) / (tb - ta)
    cross = pts[a[crossing]] + w[:, None] * (pts[b[crossing]] - pts[a[crossing]])
    lo, hi = pts[below], pts[~below]
    if len(lo) == 0 or len(hi) == 0:
        return lo, hi
    return np.vstack([lo, cross]), np.vstack([hi, cross])


def fit_link(points: np.ndarray, *, max_ratio: float = MAX_RATIO, split: bool = True) -> LinkFit:
    """Capsules for one link's geometry (its mesh vertices, or any points on it) [m].

    One least-volume capsule; where its volume is more than ``max_ratio`` times the convex
    hull's and ``split`` is on, the hull is cut in two across one of its principal directions
    (or the capsule's axis) at the best of a few positions, a capsule fitted to each piece,
    and the pair kept when together they are at least 2 % smaller than the single capsule. The first capsule is the one nearer
    the start of the principal direction.
    """
    hull_pts, hull_vol = hull_of(points)
    if len(hull_pts) >= 4:
        # fit in the hull's canonical frame (centroid, principal axes, signs by skewness), so
        # the same or a mirrored mesh anywhere gets the same capsules, moved or mirrored along
        c, A = _canonical(hull_pts)
        f = _fit_link((hull_pts - c) @ A.T, hull_vol, max_ratio, split)
        return LinkFit(tuple(CapsuleFit(A.T @ k.a + c, A.T @ k.b + c, k.radius) for k in f.capsules),
                       f.hull_volume, f.single_ratio)
    return _fit_link(hull_pts, hull_vol, max_ratio, split)


def _canonical(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centroid, rows of principal axes, each signed so the points' third moment along it is
    positive; a reflection where that needs one)."""
    c = pts.mean(axis=0)
    A = _principal_axes(pts)
    q = (pts - c) @ A.T
    scale = float(np.abs(q).max()) or 1.0
    m3 = (q / scale) ** 3
    for i in range(3):
        if m3[:, i].sum() < -1e-9 * len(pts):
            A[i] = -A[i]
    return c, A


def _fit_link(hull_pts: np.ndarray, hull_vol: float, max_ratio: float, split: bool) -> LinkFit:
    one = fit_capsule(hull_pts)
    ratio = one.volume / hull_vol if hull_vol > 0 else math.inf
    result = LinkFit((one,), hull_vol, ratio)
    if not split or ratio <= max_ratio or hull_vol <= 0 or len(hull_pts) < 8:
        return result
    # cuts across each principal direction (and the capsule's axis) at a few positions, the
    # pieces fitted roughly; the best two cuts are fitted again with the local search
    dirs = [one.axis] if np.linalg.norm(one.b - one.a) > 1e-9 else []
    dirs += list(_principal_axes(hull_pts))
    rough = []
    edges = _hull_edges(hull_pts)
    for u in dirs:
        t = hull_pts @ u
        lo, hi = float(t.min()), float(t.max())
        for frac in (0.25, 0.35, 0.45, 0.55, 0.65, 0.75):
            s = lo + frac * (hi - lo)
            p1, p2 = _slice_points(hull_pts, edges, u, s)
            if len(p1) < 2 or len(p2) < 2:
                continue
            v = fit_capsule(p1, refine=False).volume + fit_capsule(p2, refine=False).volume
            rough.append((v, u, s, p1, p2))
    rough.sort(key=lambda r: r[0])
    best_v, best, best_u = one.volume, None, None
    for _, u, s, p1, p2 in rough[:2]:
        c1, c2 = fit_capsule(p1), fit_capsule(p2)
        v = c1.volume + c2.volume
        if v < best_v:
            best_v, best, best_u = v, (c1, c2), u
    if best is None or best_v >= 0.98 * one.volume:
        return result
    u = best_u
    c1, c2 = best
    # orient both along u: the first capsule's core runs toward the second
    if (c1.b - c1.a) @ u < 0:
        c1 = CapsuleFit(c1.b, c1.a, c1.radius)
    if (c2.b - c2.a) @ u < 0:
        c2 = CapsuleFit(c2.b, c2.a, c2.radius)
    return LinkFit((c1, c2), hull_vol, ratio)
