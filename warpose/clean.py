"""Background removal and clean-up of a world-frame point cloud of one person in a room.

The cloud is in warpose's world frame (Z up, meters, camera at the origin looking along +Y).
:func:`clean_cloud` runs these steps in order, each one optional (see :class:`CleanConfig`):

1. ``range``: keep points whose distance from the camera is within ``[min_range, max_range]``.
2. ``voxel``: average the points in each cube of side ``voxel_size`` (a grid aligned with the
   world origin) into one point, so later steps see an even density.
3. ``floor`` / ``walls``: up to ``max_planes`` dominant planes are found one after the other by
   RANSAC among the points not yet taken by a plane (:func:`ransac_plane`: warpose's own, in
   NumPy, seeded by ``seed`` and the plane's number, so the same input and seed give the same
   planes in every call and every process). A plane whose normal is within
   ``floor_max_tilt_deg`` of world Z, that holds at least ``min_floor_fraction`` of the step's
   input points, spreads at least ``min_plane_extent``, covers ``min_plane_coverage`` of its
   extent and has almost nothing below it is a floor candidate (its inliers and every point
   below it would go). A plane whose normal is within ``wall_max_tilt_deg`` of horizontal,
   holds at least ``min_plane_fraction`` of the step's input, spreads at least
   ``min_plane_extent`` along the wall and covers ``min_plane_coverage`` of it is a wall
   candidate (its inliers, and with ``remove_behind_walls`` the points on its far side from the
   camera, would go). Any other plane is kept and left out of later searches. The search stops
   at the first plane holding less than the smaller of the two fractions.

   **A plane is removed only if it extends well beyond the subject.** A plane reaches beyond
   a set of points when at least ``min_plane_outside`` of its inliers lie outside that set's
   box: the 2nd-98th percentile range along the plane's own directions (a floor: world x and
   y; a wall: the horizontal direction along it and world z; another plane: two directions
   within it), grown by ``plane_margin`` on every side. The subject starts as the points on
   no plane found; every plane found (kept ones too) that does not reach beyond it joins it,
   and so on until none joins. Only a floor or wall candidate still outside the subject is
   removed. A wall or floor reaches far past the person in front of or on it; a plane through
   the person's own body (a flat torso, arms held out) lies within the box of the rest of the
   body, joins the subject, and the person keeps those points.
4. ``outliers``: statistical outlier removal (open3d ``remove_statistical_outlier``).
5. ``cluster``: DBSCAN (open3d ``cluster_dbscan``); the largest cluster is kept with the
   clusters near it (``cluster_join``): the person, limbs in front of the body included.

:func:`prepare_cloud` is a depth frame's cloud to search: back-projected, then cleaned (the
tracker's frames; ``warpose infer``'s files go through :func:`clean_cloud` with their ``source``
too). open3d is imported at the top of :func:`clean_cloud`'s outlier and cluster steps, the only
ones that need it. One cohesive thing, and so one file (about 560 lines): the clean-up pipeline
and its own RANSAC, whose steps share the subject's box and the plane rules above, and its one
entry from a depth frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .errors import InputError, OptionError
from .io import depth_to_points, validate_points

__all__ = ["CleanConfig", "clean_cloud", "prepare_cloud", "voxel_downsample", "ransac_plane"]


@dataclass(frozen=True)
class CleanConfig:
    """Settings of :func:`clean_cloud`; the defaults suit one person standing 1.5-4 m from the camera.

    Attributes:
        min_range: nearest distance from the camera kept [m]; ``None`` disables.
        max_range: farthest distance from the camera kept [m]; ``None`` disables.
        voxel_size: voxel edge for down-sampling [m]; 0 disables.
        remove_floor: remove the floor plane (normal near world Z) and all points below it.
        remove_walls: remove large planes with a near-horizontal normal (walls).
        remove_behind_walls: also remove the points on a wall's far side from the camera (off by
            default: a camera cannot see through a wall, so these are few and the outlier and
            cluster steps drop them anyway).
        max_planes: most RANSAC plane searches (floor, walls and planes found but kept).
        plane_threshold: RANSAC inlier distance to a plane [m].
        plane_iterations: RANSAC iterations per plane.
        min_floor_fraction: smallest share of the points entering the plane step (after range
            clip and voxel down-sampling) a floor plane must hold.
        min_plane_fraction: smallest share of the points entering the plane step a wall must hold.
            Shares are of the step's input, not of what earlier planes left: once floor and walls
            are gone the person is most of what remains and the front of the body would pass.
        floor_max_tilt_deg: largest angle between a floor's normal and world Z [degrees].
        wall_max_tilt_deg: largest angle between a wall's normal and the horizontal plane [degrees].
        min_plane_extent: smallest spread of a floor's or wall's inliers [m] (floor: along x or
            y; wall: horizontally along the wall; 2nd-98th percentile), so a flat patch of the
            body (about 0.5 m wide) is never taken for floor or wall.
        min_plane_coverage: smallest share of a floor's or wall's extent its inliers cover (on a
            5 cm grid), so a RANSAC plane that only cuts through limbs is no wall.
        floor_max_below_fraction: a floor candidate with more than this share of the points
            more than ``plane_threshold`` below it is no floor (e.g. a table top) and is kept.
        plane_margin: growth of the subject's box on every side [m] before a plane's inliers
            count as outside it (see the module docstring).
        min_plane_outside: smallest share of a plane's inliers outside the subject's grown box
            for the plane to count as reaching beyond the subject (only such floors and walls
            are removed).
        outlier_neighbors: neighbours used by statistical outlier removal; 0 disables (the step
            is also skipped for a cloud of no more points than this).
        outlier_std: points farther than mean + ``outlier_std`` standard deviations of the
            mean neighbour distance are removed.
        keep_largest_cluster: keep the person: the largest DBSCAN cluster and the clusters whose
            bounding boxes come within ``cluster_join`` of it (limbs cut off by a depth gap).
        cluster_join: distance [m] under which a cluster joins the person's (0: touching boxes only).
        cluster_eps: DBSCAN neighbourhood radius [m].
        cluster_min_points: DBSCAN core-point neighbour count.
        seed: seed of the RANSAC plane search (with the plane's number), so results repeat.
    """

    min_range: float | None = 0.3
    max_range: float | None = 5.0
    voxel_size: float = 0.01
    remove_floor: bool = True
    remove_walls: bool = True
    remove_behind_walls: bool = False
    max_planes: int = 3
    plane_threshold: float = 0.02
    plane_iterations: int = 1000
    min_floor_fraction: float = 0.05
    min_plane_fraction: float = 0.15
    floor_max_tilt_deg: float = 30.0
    wall_max_tilt_deg: float = 30.0
    min_plane_extent: float = 1.0
    min_plane_coverage: float = 0.35
    floor_max_below_fraction: float = 0.02
    plane_margin: float = 0.3
    min_plane_outside: float = 0.5
    outlier_neighbors: int = 20
    outlier_std: float = 2.0
    keep_largest_cluster: bool = True
    cluster_eps: float = 0.05
    cluster_min_points: int = 10
    cluster_join: float = 0.3
    seed: int = 0

    def __post_init__(self):
        def num(name, *, allow_none=False, positive=False, nonneg=False, upper=None):
            v = getattr(self, name)
            if v is None and allow_none:
                return
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
                raise OptionError(f"CleanConfig.{name} must be a finite number, got {v!r}")
            if positive and not v > 0:
                raise OptionError(f"CleanConfig.{name} must be > 0, got {v!r}")
            if nonneg and not v >= 0:
                raise OptionError(f"CleanConfig.{name} must be >= 0, got {v!r}")
            if upper is not None and v > upper:
                raise OptionError(f"CleanConfig.{name} must be <= {upper}, got {v!r}")

        def integer(name, lo):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise OptionError(f"CleanConfig.{name} must be an integer >= {lo}, got {v!r}")

        num("min_range", allow_none=True, nonneg=True)
        num("max_range", allow_none=True, positive=True)
        if self.min_range is not None and self.max_range is not None and self.max_range <= self.min_range:
            raise OptionError(
                f"CleanConfig: max_range ({self.max_range}) must be greater than min_range ({self.min_range})"
            )
        num("voxel_size", nonneg=True)
        num("plane_threshold", positive=True)
        num("min_floor_fraction", nonneg=True, upper=1.0)
        num("min_plane_fraction", nonneg=True, upper=1.0)
        num("floor_max_tilt_deg", nonneg=True, upper=90.0)
        num("wall_max_tilt_deg", nonneg=True, upper=90.0)
        num("min_plane_extent", nonneg=True)
        num("min_plane_coverage", nonneg=True, upper=1.0)
        num("floor_max_below_fraction", nonneg=True, upper=1.0)
        num("plane_margin", nonneg=True)
        num("min_plane_outside", nonneg=True, upper=1.0)
        num("outlier_std", positive=True)
        num("cluster_eps", positive=True)
        num("cluster_join", nonneg=True)
        integer("max_planes", 0)
        integer("plane_iterations", 1)
        integer("outlier_neighbors", 0)
        integer("cluster_min_points", 1)
        integer("seed", 0)
        for f in fields(self):
            if f.name.startswith(("remove_", "keep_")) and not isinstance(getattr(self, f.name), (bool, np.bool_)):
                raise OptionError(f"CleanConfig.{f.name} must be True or False, got {getattr(self, f.name)!r}")


def voxel_downsample(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Average the points in each occupied voxel into one point.

    The grid is aligned with the world origin: a point ``p`` lies in voxel ``floor(p / voxel_size)``.

    Args:
        points: (N, 3) points [m].
        voxel_size: voxel edge [m], > 0.

    Returns:
        (M, 3) float64 centroids, one per occupied voxel, sorted by voxel index.
    """
    if not (math.isfinite(voxel_size) and voxel_size > 0):
        raise OptionError(f"voxel_size must be > 0 [m], got {voxel_size!r}")
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape[0] == 0:
        return pts.reshape(0, 3)
    keys = np.floor(pts / voxel_size).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    out = np.empty((counts.shape[0], 3), dtype=np.float64)
    for k in range(3):
        out[:, k] = np.bincount(inverse, weights=pts[:, k], minlength=counts.shape[0]) / counts
    return out


def _tilt_from_z_deg(normal: np.ndarray) -> float:
    """Angle between a plane normal (either sign) and world Z [degrees]."""
    n = normal / np.linalg.norm(normal)
    return math.degrees(math.acos(min(1.0, abs(float(n[2])))))


def _extent(values: np.ndarray) -> float:
    """Robust spread of 1-D values: 2nd to 98th percentile [m]."""
    if values.size < 2:
        return 0.0
    lo, hi = np.percentile(values, [2.0, 98.0])
    return float(hi - lo)


def _coverage(q: np.ndarray, normal: np.ndarray, cell: float = 0.05) -> float:
    """Share of the plane patch's extent (2nd-98th percentile in two in-plane directions) that
    its inliers ``q`` cover on a ``cell`` grid: near 1 for a wall or floor (one continuous
    surface), low for a plane that only cuts through a body's limbs."""
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    a, b = q @ u, q @ v
    lo_a, hi_a = np.percentile(a, [2.0, 98.0])
    lo_b, hi_b = np.percentile(b, [2.0, 98.0])
    na, nb = max(1, int(np.ceil((hi_a - lo_a) / cell))), max(1, int(np.ceil((hi_b - lo_b) / cell)))
    inside = (a >= lo_a) & (a <= hi_a) & (b >= lo_b) & (b <= hi_b)
    ia = np.minimum(((a[inside] - lo_a) / cell).astype(np.int64), na - 1)
    ib = np.minimum(((b[inside] - lo_b) / cell).astype(np.int64), nb - 1)
    return float(len(np.unique(ia * nb + ib))) / float(na * nb)


def ransac_plane(points, threshold: float, iterations: int, rng: np.random.Generator,
                 *, sample: int = 4096) -> tuple[np.ndarray, float, np.ndarray]:
    """The plane holding the most points within ``threshold``, by RANSAC, deterministic.

    ``iterations`` planes through three random points are drawn from ``rng``; each is scored
    by its inliers among a fixed random sample of at most ``sample`` points (drawn from
    ``rng`` too); the best one (the first of equals) is refitted by least squares to its
    inliers among all points, and its inliers are counted again. Everything is float64 NumPy
    without threads or BLAS reductions, so the same points and generator state give the same
    plane in every call and every process.

    Args:
        points: (N, 3) [m], N >= 3.
        threshold: inlier distance to the plane [m].
        iterations: candidate planes.
        rng: the generator (consumed).

    Returns:
        (normal (3,) unit, offset d with ``normal . p + d = 0``, inlier indices (K,) int64
        ascending); a zero normal and no inliers when every triple is degenerate.
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    n = p.shape[0]
    if n < 3:
        return np.zeros(3), 0.0, np.zeros(0, dtype=np.int64)
    tri = rng.integers(0, n, size=(int(iterations), 3))
    probe = p if n <= sample else p[np.sort(rng.choice(n, size=sample, replace=False))]
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    u, v = b - a, c - a
    normal = np.stack([u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1], u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
                       u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]], axis=1)
    length = np.sqrt(normal[:, 0] ** 2 + normal[:, 1] ** 2 + normal[:, 2] ** 2)
    ok = length > 1e-12
    normal = np.where(ok[:, None], normal / np.where(ok, length, 1.0)[:, None], 0.0)
    offset = -(normal[:, 0] * a[:, 0] + normal[:, 1] * a[:, 1] + normal[:, 2] * a[:, 2])
    score = np.full(len(tri), -1, dtype=np.int64)
    for s0 in range(0, len(tri), 64):  # (sample, 64) distances at a time
        s1 = min(s0 + 64, len(tri))
        nn, dd = normal[s0:s1], offset[s0:s1]
        dist = np.abs(probe[:, 0:1] * nn[:, 0] + probe[:, 1:2] * nn[:, 1] + probe[:, 2:3] * nn[:, 2] + dd)
        score[s0:s1] = np.where(ok[s0:s1], np.count_nonzero(dist <= threshold, axis=0), -1)
    best = int(np.argmax(score))
    if score[best] < 0:
        return np.zeros(3), 0.0, np.zeros(0, dtype=np.int64)

    def inliers(nv, d):
        return np.flatnonzero(np.abs(p[:, 0] * nv[0] + p[:, 1] * nv[1] + p[:, 2] * nv[2] + d) <= threshold)

    nv, d = normal[best], float(offset[best])
    idx = inliers(nv, d)
    if idx.size >= 3:  # least-squares refit: the smallest principal axis of the inliers
        q = p[idx]
        centre = q.mean(axis=0)
        r = q - centre
        cov = np.array([[np.sum(r[:, i] * r[:, j]) for j in range(3)] for i in range(3)])
        w, vec = np.linalg.eigh(cov)
        nv2 = vec[:, 0] / np.linalg.norm(vec[:, 0])
        if float(np.dot(nv2, nv)) < 0:
            nv2 = -nv2
        d2 = -float(np.dot(nv2, centre))
        idx2 = inliers(nv2, d2)
        if idx2.size >= idx.size:
            nv, d, idx = nv2, d2, idx2
    return nv, d, idx.astype(np.int64)


def _outside_share(q: np.ndarray, subject: np.ndarray, axes: list, margin: float) -> float:
    """Share of the plane inliers ``q`` outside the subject's box (2nd-98th percentile along
    each of ``axes``, grown by ``margin``); 1 when the subject has too few points for a box."""
    if len(subject) < 10:
        return 1.0
    inside = np.ones(len(q), dtype=bool)
    for ax in axes:
        s = subject @ ax
        lo, hi = np.percentile(s, [2.0, 98.0])
        t = q @ ax
        inside &= (t >= lo - margin) & (t <= hi + margin)
    return float(np.count_nonzero(~inside)) / max(1, len(q))


def _remove_planes(pts: np.ndarray, cfg: CleanConfig, planes_log: list) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (floor, wall) of the points removed as floor and as walls."""
    n = pts.shape[0]
    taken = np.zeros(n, dtype=bool)  # inliers of every plane found (and what a floor candidate takes below it)
    planes = []  # (entry, kind or None, inliers, points it takes, in-plane axes)
    smallest = min(cfg.min_floor_fraction if cfg.remove_floor else 1.0,
                   cfg.min_plane_fraction if cfg.remove_walls else 1.0)
    for k in range(cfg.max_planes):
        search = np.nonzero(~taken)[0]
        if search.size < max(3, int(math.ceil(smallest * n))):
            break
        rng = np.random.default_rng([int(cfg.seed), k, 0x91A4E])
        normal, d, inliers = ransac_plane(pts[search], cfg.plane_threshold, cfg.plane_iterations, rng)
        if inliers.size == 0:
            break
        if normal[2] < 0:  # orient the normal up: for a floor, signed distance < 0 is below it
            normal, d = -normal, -d
        frac = inliers.size / n
        if frac < smallest:
            break  # the largest plane left is too small to be a floor or a wall: stop searching
        idx = search[inliers]
        tilt = _tilt_from_z_deg(normal)
        entry = {"normal": normal.tolist(), "offset": d, "inliers": int(inliers.size), "fraction": frac,
                 "tilt_deg": tilt, "kind": "kept"}
        signed = pts @ normal + d
        takes = np.zeros(n, dtype=bool)
        takes[idx] = True
        kind = None
        axes = list(_in_plane_axes(normal))
        if cfg.remove_floor and tilt <= cfg.floor_max_tilt_deg and frac >= cfg.min_floor_fraction:
            q = pts[idx]
            extent = max(_extent(q[:, 0]), _extent(q[:, 1]))
            cover = _coverage(q, normal)
            below = (signed < -cfg.plane_threshold) & ~taken
            below_frac = float(np.count_nonzero(below)) / n
            entry.update(extent=extent, below_fraction=below_frac, coverage=cover)
            if (extent >= cfg.min_plane_extent and below_frac <= cfg.floor_max_below_fraction
                    and cover >= cfg.min_plane_coverage):
                kind = "floor"
                takes |= below
                entry["removed_below"] = int(np.count_nonzero(below))
                axes = [np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])]
        elif cfg.remove_walls and (90.0 - tilt) <= cfg.wall_max_tilt_deg and frac >= cfg.min_plane_fraction:
            # horizontal direction within the wall: perpendicular to its normal and to Z
            along = np.cross(normal, [0.0, 0.0, 1.0])
            along /= max(np.linalg.norm(along), 1e-12)
            extent = _extent(pts[idx] @ along)
            cover = _coverage(pts[idx], normal)
            entry.update(extent=extent, coverage=cover)
            if extent >= cfg.min_plane_extent and cover >= cfg.min_plane_coverage:
                kind = "wall"
                if cfg.remove_behind_walls:
                    # the camera (origin) has signed distance d: the far side has the other sign
                    behind = (signed * math.copysign(1.0, d) < -cfg.plane_threshold) if d != 0.0 \
                        else np.zeros(n, dtype=bool)
                    behind &= ~taken
                    takes |= behind
                    entry["removed_behind"] = int(np.count_nonzero(behind))
                axes = [along, np.array([0.0, 0.0, 1.0])]
        taken |= takes
        planes_log.append(entry)
        planes.append((entry, kind, idx, takes, axes))

    # The subject: what no plane takes, joined by every plane that does not reach well beyond
    # it (a plane through the body), until no more join. Only floor and wall candidates left
    # outside the subject are removed.
    joined = [False] * len(planes)
    on_plane = np.zeros(n, dtype=bool)
    for _, _, idx, _, _ in planes:
        on_plane[idx] = True
    subject_mask = ~on_plane  # what a floor would take below it stays: it is not the plane
    share = [1.0] * len(planes)
    changed = True
    while changed:
        changed = False
        subject = pts[subject_mask]
        for i, (entry, kind, idx, takes, axes) in enumerate(planes):
            if joined[i]:
                continue
            share[i] = _outside_share(pts[idx], subject, axes, cfg.plane_margin)
            if share[i] < cfg.min_plane_outside:
                joined[i] = True
                subject_mask = subject_mask | takes
                changed = True
    floor_mask = np.zeros(n, dtype=bool)
    wall_mask = np.zeros(n, dtype=bool)
    for i, (entry, kind, idx, takes, axes) in enumerate(planes):
        if kind is None:
            continue
        entry["outside_subject"] = share[i]
        if joined[i]:
            entry["why"] = "does not extend well beyond the subject"
            continue
        entry["kind"] = kind
        if kind == "floor":
            floor_mask |= takes & ~wall_mask
        else:
            wall_mask |= takes & ~floor_mask
    return floor_mask, wall_mask


def _in_plane_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two orthonormal directions within the plane of ``normal``."""
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def _person_clusters(pts: np.ndarray, labels: np.ndarray, join: float) -> list:
    """The largest DBSCAN cluster and, transitively, every cluster whose bounding box comes
    within ``join`` [m] of a kept one: a limb in front of the body is cut off from it by a
    depth gap, yet belongs to the person; clutter a metre away does not."""
    ids = np.unique(labels[labels >= 0])
    sizes = np.array([np.count_nonzero(labels == c) for c in ids])
    lo = np.array([pts[labels == c].min(axis=0) for c in ids])
    hi = np.array([pts[labels == c].max(axis=0) for c in ids])
    kept = np.zeros(len(ids), dtype=bool)
    kept[int(np.argmax(sizes))] = True
    changed = True
    while changed:
        changed = False
        for c in np.flatnonzero(~kept):
            gap = np.maximum(0.0, np.maximum(lo[kept] - hi[c], lo[c] - hi[kept]))  # (k, 3) per-axis gaps
            if np.min(np.linalg.norm(gap, axis=1)) <= join:
                kept[c] = True
                changed = True
    return ids[kept].tolist()


def clean_cloud(points, config: CleanConfig | None = None, *, report: dict | None = None,
                source: str | None = None) -> np.ndarray:
    """Remove the background (floor, walls, clutter, outliers) around one person.

    Args:
        points: (N, 3) world-frame points [m] (Z up, camera at the origin looking along +Y).
        config: the steps to run and their settings; ``CleanConfig()`` when None.
        report: if a dict, it is filled with ``input`` (points in), ``range``, ``voxel``,
            ``floor``, ``walls``, ``outliers``, ``cluster`` (points each step removed; 0 for a
            step that did not run), ``kept`` (points out) and ``planes`` (one dict per plane
            RANSAC found: unit ``normal`` (z >= 0) and ``offset`` d of the plane
            ``normal . p + d = 0``, ``inliers``, ``fraction`` of the step's input, ``tilt_deg``
            from world Z, ``extent`` [m], and ``kind``: "floor", "wall" or "kept").
        source: what an error names first (``SOURCE: ...``: a file, a frame); None: nothing.

    Returns:
        (M, 3) float64 kept points [m]; voxel centroids when ``voxel_size`` > 0.

    Raises:
        InputError: bad points, or a step left no point (the message names the step).
        OptionError: ``config`` is not a :class:`CleanConfig`.
    """
    if source is not None:
        try:
            return clean_cloud(points, config, report=report)
        except InputError as e:
            raise InputError(f"{source}: {e}") from None
    cfg = CleanConfig() if config is None else config
    if not isinstance(cfg, CleanConfig):
        raise OptionError(f"config must be a CleanConfig, got {type(cfg).__name__}")
    pts = validate_points(points, source="points to clean")
    rep: dict = {"input": int(pts.shape[0])}
    for step in ("range", "voxel", "floor", "walls", "outliers", "cluster"):
        rep[step] = 0
    rep["planes"] = []

    def done(step: str, new: np.ndarray, removed: int) -> np.ndarray:
        rep[step] = int(removed)
        if new.shape[0] == 0:
            if isinstance(report, dict):
                report.update(rep, kept=0)
            raise InputError(
                f"points to clean: background removal left no points after step '{step}' "
                f"({removed} removed); check the input or relax CleanConfig"
            )
        return new

    # 1. range clip
    if cfg.min_range is not None or cfg.max_range is not None:
        r = np.linalg.norm(pts, axis=1)
        keep = np.ones(pts.shape[0], dtype=bool)
        if cfg.min_range is not None:
            keep &= r >= cfg.min_range
        if cfg.max_range is not None:
            keep &= r <= cfg.max_range
        pts = done("range", pts[keep], int(np.count_nonzero(~keep)))

    # 2. voxel down-sampling
    if cfg.voxel_size > 0:
        new = voxel_downsample(pts, cfg.voxel_size)
        pts = done("voxel", new, pts.shape[0] - new.shape[0])

    need_o3d = cfg.outlier_neighbors > 0 or cfg.keep_largest_cluster
    o3d = None
    if need_o3d:
        import open3d as o3d  # lazy: optional dependency

    # 3. floor and walls
    if cfg.max_planes > 0 and (cfg.remove_floor or cfg.remove_walls):
        floor_mask, wall_mask = _remove_planes(pts, cfg, rep["planes"])
        n_floor = int(np.count_nonzero(floor_mask))
        n_wall = int(np.count_nonzero(wall_mask & ~floor_mask))
        rep["floor"] = n_floor
        if n_floor == pts.shape[0]:
            pts = done("floor", pts[:0], n_floor)
        pts = done("walls", pts[~(floor_mask | wall_mask)], n_wall)

    # 4. statistical outliers
    if o3d is not None and cfg.outlier_neighbors > 0 and pts.shape[0] > cfg.outlier_neighbors:
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            _, ind = pc.remove_statistical_outlier(
                nb_neighbors=int(cfg.outlier_neighbors), std_ratio=float(cfg.outlier_std)
            )
        ind = np.asarray(ind, dtype=np.int64)
        pts = done("outliers", pts[ind], pts.shape[0] - ind.size)

    # 5. largest cluster
    if o3d is not None and cfg.keep_largest_cluster:
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            labels = np.asarray(
                pc.cluster_dbscan(eps=float(cfg.cluster_eps), min_points=int(cfg.cluster_min_points)), dtype=np.int64
            )
        if labels.size and labels.max() >= 0:
            keep = np.isin(labels, _person_clusters(pts, labels, float(cfg.cluster_join)))
        else:
            keep = np.zeros(pts.shape[0], dtype=bool)
        pts = done("cluster", pts[keep], int(np.count_nonzero(~keep)))

    rep["kept"] = int(pts.shape[0])
    if isinstance(report, dict):
        report.update(rep)
    return pts


def prepare_cloud(depth: np.ndarray, intrinsics, clean_config: CleanConfig | None = None, *, source: str = "frame",
                  report: dict | None = None) -> np.ndarray:
    """A depth frame's world cloud [m]: the depth back-projected (:func:`warpose.io.depth_to_points`),
    then cleaned with ``clean_config`` (None: not cleaned); an error names ``source``."""
    pts = depth_to_points(depth, intrinsics, source=source)
    return pts if clean_config is None else clean_cloud(pts, clean_config, report=report, source=source)
