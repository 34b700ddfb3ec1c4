"""Float64 geometry of capsule skeletons on the host: Eq. 1-3 of the paper and sigma.

The one NumPy implementation of the fitness's geometry, the reference the Warp kernels
(``warpose.kernels.geometry`` and ``.fitness``) are tested against on every device, and what
metrics, synthetic data, the benchmark's NumPy baseline, USD export and pictures compute with:

* Eq. 3, a capsule: the points within ``r`` of its core segment ``A = o + r z`` to
  ``B = o + (l - r) z`` along the link's local +Z axis ``z`` (:func:`capsules_of`), so it spans
  exactly ``[0, l]`` along the axis;
* Eq. 2, a point's distance to the nearest capsule surface, ``min_j |dist(p, A_j B_j) - r_j|``
  (a point inside a capsule counts its distance to the surface, as in the kernels)
  (:func:`surface_distances`);
* Eq. 1, the fitness ``-(1 + epsilon c) mean_n ln(1 + d_n / sigma)``
  (:func:`fitness_from_distances`), ``c`` the intersecting collision pairs (core-segment
  distance below the sum of the radii: :func:`collision_count`, :func:`collision_pairs_hit`),
  ``sigma`` the spread of the cloud (:func:`cloud_sigma`).

Everything broadcasts over leading axes where its docstring says so; nothing here imports Warp.
Units: meters; quaternions (x, y, z, w).
"""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .quat import Z_AXIS, quat_normalize, quat_rotate

__all__ = [
    "cloud_sigma",
    "link_axes",
    "link_ends",
    "capsules_of",
    "point_segment_distance",
    "segment_distance",
    "surface_distances",
    "collision_hits",
    "collision_count",
    "collision_pairs_hit",
    "fitness_from_distances",
    "log_fitness",
]

_CHUNK = 8192  # points per NumPy block of surface_distances


def cloud_sigma(points: np.ndarray) -> float:
    """sigma of Eq. 1: the standard deviation of the cloud's points, taken as the RMS distance
    of the points (N, 3) to their centroid [m]."""
    p = np.asarray(points, dtype=np.float64)
    return float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))


def link_axes(rotation) -> np.ndarray:
    """(..., L, 3) each link's axis, the local +Z of its (..., L, 4) rotation (normalised first)."""
    return quat_rotate(quat_normalize(np.asarray(rotation, dtype=np.float64)), Z_AXIS)


def link_ends(origin, rotation, length) -> np.ndarray:
    """(..., L, 3) the far end of each link [m]: its origin plus its axis times its length."""
    o = np.asarray(origin, dtype=np.float64)
    return o + link_axes(rotation) * np.asarray(length, dtype=np.float64)[..., None]


def capsules_of(origin, rotation, length, radius) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Core segments (A, B) (L, 3) and radii (L,) from link origins (L, 3) [m], world rotations
    (L, 4) (x, y, z, w), lengths and radii (L,) [m]: ``A = o + r z``, ``B = o + (l - r) z`` (Eq. 3)."""
    o = np.asarray(origin, dtype=np.float64)
    z = quat_rotate(np.asarray(rotation, dtype=np.float64), Z_AXIS)
    l = np.asarray(length, dtype=np.float64)
    r = np.asarray(radius, dtype=np.float64)
    return o + z * r[..., None], o + z * (l - r)[..., None], r


def point_segment_distance(points, a, b) -> np.ndarray:
    """Distances (..., N, L) of points (..., N, 3) to the segments a-b (..., L, 3), float64
    (a zero-length segment is its point)."""
    p = np.asarray(points, dtype=np.float64)[..., :, None, :]
    a = np.asarray(a, dtype=np.float64)[..., None, :, :]
    b = np.asarray(b, dtype=np.float64)[..., None, :, :]
    ab = b - a
    l2 = np.sum(ab * ab, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(l2 > 0.0, np.sum((p - a) * ab, axis=-1) / l2, 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(p - a - t[..., None] * ab, axis=-1)


def segment_distance(p1, q1, p2, q2) -> np.ndarray:
    """Shortest distance between segments p1-q1 and p2-q2, float64, broadcasting over
    leading axes of (..., 3) arrays (Ericson, Real-Time Collision Detection 5.1.9; points,
    i.e. zero-length segments, included)."""
    p1, q1, p2, q2 = (np.asarray(x, dtype=np.float64) for x in (p1, q1, p2, q2))
    d1 = q1 - p1
    d2 = q2 - p2
    r = p1 - p2
    a = np.sum(d1 * d1, axis=-1)
    e = np.sum(d2 * d2, axis=-1)
    f = np.sum(d2 * r, axis=-1)
    c = np.sum(d1 * r, axis=-1)
    b = np.sum(d1 * d2, axis=-1)
    eps = 1e-15
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = a * e - b * b
        s = np.where(denom > eps * np.maximum(a * e, eps), np.clip((b * f - c * e) / denom, 0.0, 1.0), 0.0)
        t = np.where(e > eps, (b * s + f) / e, 0.0)
        s_lo = np.where(a > eps, np.clip(-c / a, 0.0, 1.0), 0.0)
        s_hi = np.where(a > eps, np.clip((b - c) / a, 0.0, 1.0), 0.0)
        s = np.where(t < 0.0, s_lo, np.where(t > 1.0, s_hi, s))
        t = np.clip(t, 0.0, 1.0)
        # degenerate first segment: t from the projection of p1 on the second
        t = np.where(a <= eps, np.where(e > eps, np.clip(f / e, 0.0, 1.0), 0.0), t)
        s = np.where(a <= eps, 0.0, s)
        # degenerate second segment: s from the projection of p2 on the first
        s = np.where((e <= eps) & (a > eps), s_lo, s)
        t = np.where(e <= eps, 0.0, t)
    c1 = p1 + d1 * s[..., None]
    c2 = p2 + d2 * t[..., None]
    return np.linalg.norm(c1 - c2, axis=-1)


def surface_distances(points, a, b, radius, mask=None) -> np.ndarray:
    """Eq. 2: the distance (..., N) of every point (N, 3) to the nearest capsule surface,
    ``min_j |dist(p, a_j b_j) - r_j|`` over the links (..., L) where ``mask`` (L,) is true
    (default all), float64 [m]; the points are taken in blocks of 8192.

    Raises:
        InputError: no link is left (``mask`` all false, or L = 0).
    """
    p = np.asarray(points, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    r = np.asarray(radius, dtype=np.float64)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        a, b, r = a[..., m, :], b[..., m, :], r[..., m]
    if a.shape[-2] == 0:
        raise InputError("metrics: the pose has no link with a non-zero maximum length")
    out = np.empty(a.shape[:-2] + (len(p),))
    for s in range(0, len(p), _CHUNK):
        d = point_segment_distance(p[s:s + _CHUNK], a, b)
        out[..., s:s + _CHUNK] = np.min(np.abs(d - r[..., None, :]), axis=-1)
    return out


def collision_hits(a, b, radius, pairs) -> np.ndarray:
    """(..., C) boolean: which link pairs (C, 2) of capsules with core segments a, b (..., L, 3)
    and radii (..., L) intersect, i.e. have core-segment distance < r_i + r_j (the rule of
    Eq. 1's collision count)."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    a = np.asarray(a, dtype=np.float64)
    if len(pairs) == 0:
        return np.zeros(a.shape[:-2] + (0,), dtype=bool)
    b = np.asarray(b, dtype=np.float64)
    r = np.asarray(radius, dtype=np.float64)
    i, j = pairs[:, 0], pairs[:, 1]
    d = segment_distance(a[..., i, :], b[..., i, :], a[..., j, :], b[..., j, :])
    return d < r[..., i] + r[..., j]


def collision_count(a, b, radius, pairs) -> int:
    """Intersecting pairs among ``pairs`` (C, 2) of one pose: core-segment distance < r_i + r_j."""
    return int(np.sum(collision_hits(a, b, radius, pairs)))


def collision_pairs_hit(skel, pose) -> np.ndarray:
    """(..., C) boolean: which of the skeleton's collision pairs (``skel.table.pairs``) intersect
    in ``pose`` (a :class:`~warpose.skeleton.Pose`, any leading axes)."""
    a, b = pose.segments()
    return collision_hits(a, b, pose.radius, skel.table.pairs)


def fitness_from_distances(d, sigma: float, epsilon: float = 0.0, collisions: int = 0) -> float:
    """Eq. 1 from the surface distances ``d`` (N,) [m]: ``-(1 + epsilon c) mean ln(1 + d / sigma)``.

    Raises:
        InputError: ``sigma`` is not positive.
    """
    d = np.asarray(d, dtype=np.float64)
    if not (sigma > 0.0):
        raise InputError(f"metrics: sigma must be positive, got {sigma!r} (a cloud of one repeated point?)")
    return float(-(1.0 + float(epsilon) * collisions) * np.mean(np.log1p(d / float(sigma))))


def log_fitness(seg_a, seg_b, radius, points, sigma: float) -> np.ndarray:
    """Eq. 1 without its collision factor for many poses at once: ``-mean_n ln(1 + d_n / sigma)``
    of capsules (M, L, 3), (M, L) against points (K, 3), shape (M,); every link counts (the
    benchmark's NumPy baseline; memory grows as M K L)."""
    d = surface_distances(points, seg_a, seg_b, radius)
    return -np.mean(np.log1p(d / float(sigma)), axis=-1)
