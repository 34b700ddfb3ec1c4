"""Capsule geometry kernels (kernels/geometry.py) against float64 NumPy references.

* ``capsule_surface_distance`` (Eq. 3) through ``capsule_distance_kernel``, against Eq. 3
  written region by region in each capsule's local frame (lower hemisphere, cylinder,
  upper hemisphere);
* ``segment_segment_distance`` through ``segment_distance_kernel``, against an exact
  reference (interior stationary point plus the four endpoint-to-segment distances),
  itself checked against dense sampling.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from warpose.kernels.geometry import capsule_distance_kernel, segment_distance_kernel

ATOL = 5e-5
RTOL = 5e-5


# ---------------------------------------------------------------------------------------------
# float64 NumPy references


def _frame(axis: np.ndarray) -> np.ndarray:
    """Rows (x, y, z) of an orthonormal frame whose z is ``axis`` (unit)."""
    z = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def eq3_distance_local(p_local: np.ndarray, l: float, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 3 region by region for local points (N, 3) of a capsule of length l and radius r
    spanning z in [0, l]: (distance to the surface (N,), region (N,) 0 lower cap, 1 cylinder,
    2 upper cap)."""
    pz = p_local[:, 2]
    region = np.where(pz < r, 0, np.where(pz < l - r, 1, 2))
    lower = np.abs(np.linalg.norm(p_local - np.array([0.0, 0.0, r]), axis=1) - r)
    cyl = np.abs(np.hypot(p_local[:, 0], p_local[:, 1]) - r)
    upper = np.abs(np.linalg.norm(p_local - np.array([0.0, 0.0, l - r]), axis=1) - r)
    return np.choose(region, [lower, cyl, upper]), region


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p (..., 3) to the segment a-b (3,), float64."""
    ab = b - a
    den = float(ab @ ab)
    if den == 0.0:
        return np.linalg.norm(p - a, axis=-1)
    s = np.clip((p - a) @ ab / den, 0.0, 1.0)
    return np.linalg.norm(p - a - s[..., None] * ab, axis=-1)


def segment_segment_exact(p1, q1, p2, q2) -> float:
    """Exact distance between two segments: the minimum of the convex squared distance over
    [0, 1]^2 is at the interior stationary point (when there is one) or on an edge of the
    square, and each edge is a point-to-segment distance."""
    p1, q1, p2, q2 = (np.asarray(v, dtype=np.float64) for v in (p1, q1, p2, q2))
    cands = [
        point_segment_distance(p1, p2, q2),
        point_segment_distance(q1, p2, q2),
        point_segment_distance(p2, p1, q1),
        point_segment_distance(q2, p1, q1),
    ]
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, b = d1 @ d1, d2 @ d2, d1 @ d2
    c, f = d1 @ r, d2 @ r
    det = a * e - b * b
    if det > 1e-14 * max(a * e, 1e-300):
        s = (b * f - c * e) / det
        t = (a * f - b * c) / det
        if 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0:
            cands.append(np.linalg.norm(p1 + s * d1 - (p2 + t * d2)))
    return float(min(cands))


def segment_segment_sampled(p1, q1, p2, q2, n: int = 4001) -> float:
    """Brute force: the first segment sampled densely, each sample's exact distance to the second."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    pts = np.asarray(p1) + s * (np.asarray(q1) - np.asarray(p1))
    return float(point_segment_distance(pts, np.asarray(p2, float), np.asarray(q2, float)).min())


# ---------------------------------------------------------------------------------------------
# launch helpers


def _launch_capsules(points, seg_a, seg_b, radius, device) -> np.ndarray:
    N, J = len(points), len(seg_a)
    out = wp.array(np.full((N, J), np.nan, dtype=np.float32), dtype=float, device=device)
    wp.launch(
        capsule_distance_kernel,
        dim=(N, J),
        inputs=[
            wp.array(points.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(seg_a.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(seg_b.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(radius.astype(np.float32), dtype=float, device=device),
        ],
        outputs=[out],
        device=device,
    )
    return out.numpy().astype(np.float64)


def _launch_segments(p1, q1, p2, q2, device) -> np.ndarray:
    n = len(p1)
    out = wp.array(np.full(n, np.nan, dtype=np.float32), dtype=float, device=device)
    arrs = [wp.array(np.asarray(v, dtype=np.float32), dtype=wp.vec3, device=device) for v in (p1, q1, p2, q2)]
    wp.launch(segment_distance_kernel, dim=n, inputs=arrs, outputs=[out], device=device)
    return out.numpy().astype(np.float64)


def _f32(x):
    """Inputs as the device sees them (float32), back in float64 for the references."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


# ---------------------------------------------------------------------------------------------
# capsule surface distance (Eq. 3)


def _random_capsules(rng, J):
    """J capsules: origin, unit axis, length l, radius r = f l / 2 (f = 0 and f = 1 included)."""
    origin = rng.uniform(-1.0, 1.0, size=(J, 3))
    axis = rng.normal(size=(J, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    length = rng.uniform(0.05, 0.8, size=J)
    frac = rng.uniform(0.0, 1.0, size=J)
    frac[0], frac[1] = 0.0, 1.0  # a line segment and a sphere
    radius = frac * 0.5 * length
    return origin, axis, length, radius


def _points_around(rng, origin, axis, l, r, n):
    """n world points near one capsule, drawn in its local frame so all three regions of
    Eq. 3 and both inside and outside occur: (world (n, 3), local (n, 3))."""
    z = rng.uniform(-0.5 * l - r - 0.05, 1.5 * l + r + 0.05, size=n)
    rho = rng.uniform(0.0, 2.5 * r + 0.1, size=n)
    rho[: n // 4] = rng.uniform(0.0, max(r, 1e-3), size=n // 4)  # many inside
    phi = rng.uniform(0.0, 2.0 * np.pi, size=n)
    local = np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
    # a few points exactly on the axis inside each hemisphere centre's neighbourhood
    local[-3:] = [[0.0, 0.0, 0.5 * r], [0.0, 0.0, 0.5 * l], [0.0, 0.0, l - 0.5 * r]]
    R = _frame(axis)
    return origin + local @ R, local


def test_capsule_distance_matches_eq3_region_by_region(device, rng):
    """capsule_surface_distance equals Eq. 3 evaluated region by region in the capsule's local
    frame (lower hemisphere, cylinder, upper hemisphere; |distance - r| inside and outside),
    for random capsules and points covering all three regions."""
    J, n_each = 12, 120
    origin, axis, length, radius = _random_capsules(rng, J)
    seg_a = origin + axis * radius[:, None]
    seg_b = origin + axis * (length - radius)[:, None]
    pts = []
    for j in range(J):
        w, _ = _points_around(rng, origin[j], axis[j], length[j], radius[j], n_each)
        pts.append(w)
    pts = np.concatenate(pts)
    got = _launch_capsules(pts, seg_a, seg_b, radius, device)
    assert np.isfinite(got).all(), "some outputs were not written"

    P = _f32(pts)
    regions_hit = np.zeros(3, dtype=int)
    inside = outside = 0
    for j in range(J):
        o, ax, l, r = _f32(origin[j]), axis[j], float(length[j]), float(np.float32(radius[j]))
        # local coordinates of every point with respect to capsule j
        R = _frame(ax)
        local = (P - o) @ R.T
        want, region = eq3_distance_local(local, l, r)
        np.testing.assert_allclose(got[:, j], want, atol=ATOL, rtol=RTOL, err_msg=f"capsule {j}")
        sl = slice(j * n_each, (j + 1) * n_each)  # the points drawn around capsule j
        regions_hit += np.bincount(region[sl], minlength=3)
        core = point_segment_distance(P[sl], seg_a[j], seg_b[j])
        inside += int(np.sum(core < r))
        outside += int(np.sum(core > r))
    assert (regions_hit > 50).all(), f"regions of Eq. 3 not all exercised: {regions_hit}"
    assert inside > 100 and outside > 100, (inside, outside)


def test_capsule_distance_is_zero_on_the_surface_and_r_on_the_core(device, rng):
    """Points on a capsule's surface are at distance 0; points on its core segment at distance r."""
    origin, axis, length, radius = _random_capsules(rng, 6)
    radius = np.maximum(radius, 0.01)
    length = np.maximum(length, 2 * radius)
    seg_a = origin + axis * radius[:, None]
    seg_b = origin + axis * (length - radius)[:, None]
    for j in range(6):
        R = _frame(axis[j])
        l, r = length[j], radius[j]
        phi = rng.uniform(0, 2 * np.pi, size=30)
        th = rng.uniform(0, np.pi / 2, size=30)
        cyl = np.stack([r * np.cos(phi), r * np.sin(phi), rng.uniform(r, l - r, size=30)], 1)
        cap_lo = np.stack([r * np.sin(th) * np.cos(phi), r * np.sin(th) * np.sin(phi), r - r * np.cos(th)], 1)
        cap_hi = np.stack([r * np.sin(th) * np.cos(phi), r * np.sin(th) * np.sin(phi), l - r + r * np.cos(th)], 1)
        surf = origin[j] + np.concatenate([cyl, cap_lo, cap_hi]) @ R
        core = seg_a[j] + rng.uniform(0, 1, size=(20, 1)) * (seg_b[j] - seg_a[j])
        got = _launch_capsules(np.concatenate([surf, core]), seg_a[j:j + 1], seg_b[j:j + 1], radius[j:j + 1], device)[:, 0]
        np.testing.assert_allclose(got[:90], 0.0, atol=ATOL)
        np.testing.assert_allclose(got[90:], r, atol=ATOL, rtol=RTOL)


def test_capsule_distance_of_a_zero_radius_capsule_is_the_segment_distance(device, rng):
    """With r = 0 (the linear model) the surface distance is the plain point-segment distance,
    degenerate zero-length segments included."""
    a = rng.uniform(-1, 1, size=(5, 3))
    b = a + rng.normal(size=(5, 3)) * 0.4
    b[0] = a[0]  # a point
    pts = rng.uniform(-1.5, 1.5, size=(200, 3))
    got = _launch_capsules(pts, a, b, np.zeros(5), device)
    for j in range(5):
        want = point_segment_distance(_f32(pts), _f32(a[j]), _f32(b[j]))
        np.testing.assert_allclose(got[:, j], want, atol=ATOL, rtol=RTOL)


# ---------------------------------------------------------------------------------------------
# segment-segment distance


def test_exact_segment_reference_agrees_with_dense_sampling(rng):
    """The exact NumPy reference itself matches brute-force dense sampling (random, parallel,
    crossing and degenerate cases)."""
    cases = [tuple(rng.uniform(-1, 1, size=(4, 3))) for _ in range(30)]
    cases += [_parallel_case(rng, overlap) for overlap in (True, False) for _ in range(5)]
    cases += [_crossing_case(rng) for _ in range(5)]
    cases += [_degenerate_case(rng, kind) for kind in ("both", "first", "second") for _ in range(3)]
    for p1, q1, p2, q2 in cases:
        exact = segment_segment_exact(p1, q1, p2, q2)
        sampled = segment_segment_sampled(p1, q1, p2, q2)
        # sampling can only overshoot, by at most half a sample spacing
        step = np.linalg.norm(np.asarray(q1) - np.asarray(p1)) / 4000
        assert exact <= sampled + 1e-12
        assert sampled - exact <= step + 1e-12


def _parallel_case(rng, overlap: bool):
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    p1 = rng.uniform(-1, 1, size=3)
    q1 = p1 + d * rng.uniform(0.2, 1.0)
    off = np.cross(d, rng.normal(size=3))
    off = off / np.linalg.norm(off) * rng.uniform(0.05, 0.5)
    shift = rng.uniform(-0.1, 0.1) if overlap else rng.uniform(1.2, 2.0)
    p2 = p1 + off + d * shift
    q2 = p2 + d * rng.uniform(0.2, 1.0) * rng.choice([-1.0, 1.0])  # parallel or antiparallel
    return p1, q1, p2, q2


def _crossing_case(rng):
    """Two segments through a common point (distance 0)."""
    x = rng.uniform(-0.5, 0.5, size=3)
    u, v = rng.normal(size=3), rng.normal(size=3)
    s, t = rng.uniform(0.2, 0.8, size=2)
    return x - s * u, x + (1 - s) * u, x - t * v, x + (1 - t) * v


def _degenerate_case(rng, kind):
    p1, q1, p2, q2 = rng.uniform(-1, 1, size=(4, 3))
    if kind in ("both", "first"):
        q1 = p1.copy()
    if kind in ("both", "second"):
        q2 = p2.copy()
    return p1, q1, p2, q2


def _check_segments(cases, device):
    p1, q1, p2, q2 = (np.array([c[i] for c in cases]) for i in range(4))
    got = _launch_segments(p1, q1, p2, q2, device)
    assert np.isfinite(got).all(), "some outputs were not written"
    want = np.array([segment_segment_exact(*(_f32(v) for v in c)) for c in cases])
    np.testing.assert_allclose(got, want, atol=ATOL, rtol=RTOL)
    return got


def test_segment_distance_random_pairs(device, rng):
    """segment_segment_distance matches the exact reference on random segment pairs."""
    cases = [tuple(rng.uniform(-1, 1, size=(4, 3))) for _ in range(400)]
    _check_segments(cases, device)


def test_segment_distance_parallel_and_antiparallel(device, rng):
    """Parallel and antiparallel segments, overlapping along their direction or not, and
    collinear ones, give the exact distance."""
    cases = [_parallel_case(rng, overlap) for overlap in (True, False) for _ in range(40)]
    for _ in range(20):  # collinear: same line, overlapping or apart
        p1 = rng.uniform(-1, 1, size=3)
        d = rng.normal(size=3)
        cases.append((p1, p1 + d, p1 + rng.uniform(-0.5, 2.5) * d, p1 + rng.uniform(-0.5, 2.5) * d))
    got = _check_segments(cases, device)
    assert np.sum(got < 1e-4) >= 5  # some collinear overlapping pairs touch


def test_segment_distance_crossing_segments_is_zero(device, rng):
    """Segments through a common point are at distance 0."""
    got = _check_segments([_crossing_case(rng) for _ in range(50)], device)
    np.testing.assert_allclose(got, 0.0, atol=ATOL)


def test_segment_distance_degenerate_segments(device, rng):
    """Point-point, point-segment and segment-point pairs give the exact distance."""
    cases = [_degenerate_case(rng, kind) for kind in ("both", "first", "second") for _ in range(40)]
    _check_segments(cases, device)
    p = rng.uniform(-1, 1, size=(10, 3))
    r = rng.uniform(-1, 1, size=(10, 3))
    got = _launch_segments(p, p, r, r, device)
    np.testing.assert_allclose(got, np.linalg.norm(_f32(p) - _f32(r), axis=1), atol=ATOL, rtol=RTOL)


def test_segment_distance_is_symmetric(device, rng):
    """Swapping the two segments, or reversing either, leaves the distance unchanged."""
    p1, q1, p2, q2 = (rng.uniform(-1, 1, size=(100, 3)) for _ in range(4))
    base = _launch_segments(p1, q1, p2, q2, device)
    for args in ((p2, q2, p1, q1), (q1, p1, p2, q2), (p1, q1, q2, p2)):
        np.testing.assert_allclose(_launch_segments(*args, device), base, atol=ATOL, rtol=RTOL)
