"""Analytic ray-capsule depth rendering (kernels/raycast.py, warpose/render.py)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from warpose.camera import CAMERA_TO_WORLD, INTRINSICS_PRESETS, Intrinsics, camera_to_world
from warpose.errors import DeviceError, InputError
from warpose.kernels.raycast import RAY_MISS, ray_capsule
from warpose.render import render_depth

PAPER = INTRINSICS_PRESETS["paper"]
SMALL = Intrinsics.from_fov(64, 48, 57.0, 48.0)  # the paper's field of view at 1/10 resolution
MEDIUM = Intrinsics.from_fov(160, 120, 57.0, 48.0)


# ---------------------------------------------------------------------------------------------
# float64 NumPy helpers (independent of the kernel's formulation)


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p (N, 3) to the segment a-b, float64."""
    ab = b - a
    den = ab @ ab
    s = np.zeros(len(p)) if den == 0.0 else np.clip((p - a) @ ab / den, 0.0, 1.0)
    return np.linalg.norm(p - a - s[:, None] * ab, axis=1)


def _ref_ray_capsule(ro: np.ndarray, rd: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    """Entry t > 0 of unit rays (ro (3,), rd (N, 3)) into capsule (a, b, r), np.inf for a miss.

    The textbook form (Quilez): unnormalized cylinder quadratic, then the end sphere on the
    side the cylinder entry fell on. Camera assumed outside the capsule.
    """
    n = len(rd)
    t_out = np.full(n, np.inf)
    if r <= 0.0:
        return t_out
    ba = b - a
    oa = ro - a
    baba = ba @ ba
    if baba == 0.0:
        bb = rd @ oa
        h = bb * bb - (oa @ oa - r * r)
        t = -bb - np.sqrt(np.where(h >= 0, h, 0.0))
        return np.where((h >= 0) & (t > 0), t, np.inf)
    bard = rd @ ba
    baoa = ba @ oa
    rdoa = rd @ oa
    oaoa = oa @ oa
    qa = baba - bard * bard
    qb = baba * rdoa - baoa * bard
    qc = baba * oaoa - baoa * baoa - r * r * baba
    h = qb * qb - qa * qc
    ok = h >= 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-qb - np.sqrt(np.where(ok, h, 0.0))) / qa
    y = baoa + t * bard
    body = ok & (y > 0.0) & (y < baba) & np.isfinite(t)
    t_out[body] = t[body]
    cap = ok & ~body
    oc = np.where((y <= 0.0)[:, None] | ~np.isfinite(y)[:, None], oa, ro - b)
    bb = np.einsum("ij,ij->i", rd, oc)
    hc = bb * bb - (np.einsum("ij,ij->i", oc, oc) - r * r)
    tc = -bb - np.sqrt(np.where(hc > 0, hc, 0.0))
    capok = cap & (hc > 0.0)
    t_out[capok] = tc[capok]
    t_out[t_out <= 0.0] = np.inf
    return t_out


def _ref_render(a, b, r, intr: Intrinsics, rot=CAMERA_TO_WORLD, pos=np.zeros(3)):
    """Brute-force float64 depth (z_cam, 0 = miss) and link (-1 = miss) images of one scene."""
    v, u = np.mgrid[0 : intr.height, 0 : intr.width]
    d_cam = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones(u.shape)], -1).reshape(-1, 3)
    d_cam /= np.linalg.norm(d_cam, axis=1, keepdims=True)
    rd = d_cam @ np.asarray(rot, np.float64).T
    ts = np.stack([_ref_ray_capsule(np.asarray(pos, float), rd, a[k], b[k], r[k]) for k in range(len(r))], 1)
    link = np.argmin(ts, axis=1)
    t = ts[np.arange(len(ts)), link]
    hit = np.isfinite(t)
    depth = np.where(hit, t * d_cam[:, 2], 0.0)
    link = np.where(hit, link, -1)
    return depth.reshape(intr.height, intr.width), link.reshape(intr.height, intr.width)


def _random_scene(rng, n_links=6, with_sphere=True):
    """Capsules in front of the default camera (world +Y), 1.5-4 m away."""
    c = np.stack(
        [rng.uniform(-0.7, 0.7, n_links), rng.uniform(1.5, 4.0, n_links), rng.uniform(-0.5, 0.5, n_links)], 1
    )
    axis = rng.normal(size=(n_links, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    half = rng.uniform(0.05, 0.35, n_links)
    if with_sphere:
        half[0] = 0.0  # a zero-length segment: a sphere
    a = c - half[:, None] * axis
    b = c + half[:, None] * axis
    r = rng.uniform(0.04, 0.2, n_links)
    return a, b, r


def _back_project(depth: np.ndarray, intr: Intrinsics, mask: np.ndarray) -> np.ndarray:
    v, u = np.nonzero(mask)
    z = depth[v, u].astype(np.float64)
    pts = np.stack([(u - intr.cx) * z / intr.fx, (v - intr.cy) * z / intr.fy, z], 1)
    return camera_to_world(pts)


# ---------------------------------------------------------------------------------------------
# ray_capsule itself


@wp.kernel
def _ray_capsule_cases(
    ro: wp.array[wp.vec3],
    rd: wp.array[wp.vec3],
    a: wp.array[wp.vec3],
    b: wp.array[wp.vec3],
    r: wp.array[float],
    t_out: wp.array[float],
):
    i = wp.tid()
    t_out[i] = ray_capsule(ro[i], wp.normalize(rd[i]), a[i], b[i], r[i])


def test_ray_capsule_func_entry_and_misses(device):
    miss = None
    cases = [  # ro, rd, a, b, r, expected t (None = miss)
        ((0, 0, 0), (0, 1, 0), (-1, 3, 0), (1, 3, 0), 0.5, 2.5),  # across the body
        ((0, 0, 0), (0, 1, 0), (0, 2, 0), (0, 4, 0), 0.3, 1.7),  # along the axis, into end sphere a
        ((0, -1, 0), (1, 1, 0), (-10, 0, 0), (1, 0, 0), 0.3, 0.7 * np.sqrt(2.0)),  # midpoint behind the origin
        ((0, 0, 0), (0, 1, 0), (0, 5, 0), (0, 5, 0), 1.0, 4.0),  # degenerate segment = sphere
        ((0, 0, 0), (1, 0, 0), (1, -4, 0), (1, 4, 0), 0.5, 0.5),  # body, long capsule
        ((0, 0, 0), (0, 1, 0), (0, 2, -1), (0, 4, 1), 0.2, 3.0 - 0.2 * np.sqrt(2.0)),  # axis at 45 degrees
        ((0, 0, 0), (0, -1, 0), (-1, 3, 0), (1, 3, 0), 0.5, miss),  # pointing away
        ((0, 0, 0), (0, 1, 0), (-1, -3, 0), (1, -3, 0), 0.5, miss),  # capsule behind the camera
        ((0, 0, 0), (0, 1, 0), (0.6, 3, -1), (0.6, 3, 1), 0.5, miss),  # passes beside
        ((0, 3, 0.1), (0, 1, 0), (-1, 3, 0), (1, 3, 0), 0.5, miss),  # starts inside
        ((0, 0, 0), (0, 1, 0), (-1, 3, 0), (1, 3, 0), 0.0, miss),  # r = 0 is invisible
        ((0, 0, 0), (0, 1, 0), (0, 5, 0), (0, 5, 0), 0.0, miss),  # r = 0 sphere is invisible
        ((1.5, 3, 0), (1, 0, 0), (-1, 3, 0), (1, 3, 0), 0.2, miss),  # beyond end b, looking away
        ((1.5, 3, 0), (-1, 0, 0), (-1, 3, 0), (1, 3, 0), 0.2, 0.3),  # beyond end b, looking back
    ]
    cols = list(zip(*cases))
    arr = lambda c, dt: wp.array(np.asarray(c, np.float32), dtype=dt, device=device)  # noqa: E731
    t_out = wp.zeros(len(cases), dtype=float, device=device)
    wp.launch(
        _ray_capsule_cases,
        dim=len(cases),
        inputs=[arr(cols[0], wp.vec3), arr(cols[1], wp.vec3), arr(cols[2], wp.vec3), arr(cols[3], wp.vec3),
                arr(cols[4], float)],
        outputs=[t_out],
        device=device,
    )
    t = t_out.numpy()
    for i, exp in enumerate(cols[5]):
        if exp is None:
            assert t[i] >= 0.5 * RAY_MISS, f"case {i}: expected a miss, got t={t[i]}"
        else:
            assert t[i] == pytest.approx(exp, abs=1e-5), f"case {i}"


# ---------------------------------------------------------------------------------------------
# render_depth


def test_horizontal_capsule_centre_pixel_depth_is_distance_minus_radius(device):
    for d, r in ((2.0, 0.1), (3.7, 0.25), (1.2, 0.05)):
        a = np.array([[-10.0, d, 0.0]])
        b = np.array([[10.0, d, 0.0]])
        depth, link = render_depth(a, b, np.array([r]), PAPER, device=device)
        assert depth.shape == (PAPER.height, PAPER.width) and depth.dtype == np.float32
        assert link.shape == (PAPER.height, PAPER.width) and link.dtype == np.int32
        vc, uc = int(PAPER.cy), int(PAPER.cx)  # the paper preset's principal point is a pixel centre
        assert abs(float(depth[vc, uc]) - (d - r)) < 1e-4
        assert link[vc, uc] == 0
        # The capsule runs across the full width at the centre row, and is thin vertically.
        assert np.all(link[vc] == 0)
        assert np.all(link[:, uc][[0, -1]] == -1)


def test_missed_rays_give_zero_depth_and_link_minus_one(device, rng):
    a, b, r = _random_scene(rng, 4)
    depth, link = render_depth(a, b, r, SMALL, device=device)
    miss = link == -1
    assert miss.any() and (~miss).any()
    assert np.all(depth[miss] == 0.0)
    assert np.all(depth[~miss] > 0.0)
    assert set(np.unique(link[~miss])) <= set(range(len(r)))

    # Nothing in view: capsules behind the camera, far to the side, or with r = 0.
    a2 = np.array([[-1.0, -3.0, 0.0], [50.0, 1.0, 0.0], [-1.0, 3.0, 0.0]])
    b2 = np.array([[1.0, -3.0, 0.0], [51.0, 1.0, 0.0], [1.0, 3.0, 0.0]])
    r2 = np.array([0.5, 0.5, 0.0])
    depth2, link2 = render_depth(a2, b2, r2, SMALL, device=device)
    assert np.all(depth2 == 0.0) and np.all(link2 == -1)

    # No capsules at all.
    depth3, link3 = render_depth(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), SMALL, device=device)
    assert depth3.shape == (SMALL.height, SMALL.width)
    assert np.all(depth3 == 0.0) and np.all(link3 == -1)


def test_back_projected_hits_lie_on_their_capsule_surface(device, rng):
    for _ in range(3):
        a, b, r = _random_scene(rng, 5)
        depth, link = render_depth(a, b, r, MEDIUM, device=device)
        assert (link >= 0).sum() > 100
        for k in range(len(r)):
            mask = link == k
            if not mask.any():
                continue
            pts = _back_project(depth, MEDIUM, mask)
            err = np.abs(_seg_dist(pts, a[k], b[k]) - r[k])
            assert err.max() < 1e-4, f"link {k}: max surface error {err.max():.2e} m"


def test_hidden_capsule_gets_no_pixels(device):
    big = (np.array([-1.0, 2.0, 0.0]), np.array([1.0, 2.0, 0.0]), 0.3)
    small = (np.array([-0.1, 3.0, 0.0]), np.array([0.1, 3.0, 0.05]), 0.05)
    a = np.stack([big[0], small[0]])
    b = np.stack([big[1], small[1]])
    r = np.array([big[2], small[2]])
    _, link = render_depth(a, b, r, PAPER, device=device)
    assert (link == 0).any()
    assert not (link == 1).any()
    # Sanity: on its own the small capsule is visible.
    _, link_alone = render_depth(a[1:], b[1:], r[1:], PAPER, device=device)
    assert (link_alone == 0).sum() > 50


def test_kernel_depth_matches_float64_reference(device, rng):
    for _ in range(2):
        a, b, r = _random_scene(rng, 7)
        depth, link = render_depth(a, b, r, SMALL, device=device)
        ref_depth, ref_link = _ref_render(a, b, r, SMALL)
        assert (ref_link >= 0).sum() > 50
        differ = link != ref_link
        assert differ.sum() <= 4, f"{differ.sum()} pixels with different hit links"
        same_hit = ~differ & (link >= 0)
        err = np.abs(depth[same_hit] - ref_depth[same_hit])
        assert err.max() < 1e-4, f"max depth error {err.max():.2e} m"
        assert np.all(depth[ref_link == -1][~differ[ref_link == -1]] == 0.0)


def test_moved_camera_and_scene_render_the_same_image(device, rng):
    a, b, r = _random_scene(rng, 6)
    depth0, link0 = render_depth(a, b, r, SMALL, device=device)
    # A rigid motion M applied to the scene and the camera together leaves the image unchanged.
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    t = np.array([0.7, -1.3, 2.1])
    depth1, link1 = render_depth(
        a @ rot.T + t, b @ rot.T + t, r, SMALL, cam_rot=rot @ CAMERA_TO_WORLD, cam_pos=t, device=device
    )
    differ = link0 != link1
    assert differ.sum() <= 4
    same = ~differ & (link0 >= 0)
    assert np.abs(depth0[same] - depth1[same]).max() < 1e-4
    # And the float64 reference with that pose agrees.
    ref_depth, ref_link = _ref_render(a @ rot.T + t, b @ rot.T + t, r, SMALL, rot @ CAMERA_TO_WORLD, t)
    same_ref = (ref_link == link1) & (link1 >= 0)
    assert (ref_link != link1).sum() <= 4
    assert np.abs(ref_depth[same_ref] - depth1[same_ref]).max() < 1e-4


def test_batch_of_two_images_renders_each_independently(device, rng):
    a0, b0, r0 = _random_scene(rng, 5)
    a1, b1, r1 = _random_scene(rng, 5)
    depth, link = render_depth(np.stack([a0, a1]), np.stack([b0, b1]), np.stack([r0, r1]), SMALL, device=device)
    assert depth.shape == (2, SMALL.height, SMALL.width) and link.shape == depth.shape
    d0, l0 = render_depth(a0, b0, r0, SMALL, device=device)
    d1, l1 = render_depth(a1, b1, r1, SMALL, device=device)
    np.testing.assert_array_equal(depth[0], d0)
    np.testing.assert_array_equal(link[0], l0)
    np.testing.assert_array_equal(depth[1], d1)
    np.testing.assert_array_equal(link[1], l1)
    assert not np.array_equal(link[0], link[1])


def test_render_depth_rejects_bad_input():
    a = np.zeros((2, 3))
    b = np.ones((2, 3))
    r = np.full(2, 0.1)
    with pytest.raises(InputError):
        render_depth(a, b[:1], r, SMALL)
    with pytest.raises(InputError):
        render_depth(a, b, r[:1], SMALL)
    with pytest.raises(InputError):
        render_depth(a, b, -r, SMALL)
    with pytest.raises(InputError):
        render_depth(a[:, :2], b[:, :2], r, SMALL)
    with pytest.raises(InputError):
        render_depth(np.full((2, 3), np.nan), b, r, SMALL)
    with pytest.raises(InputError):
        render_depth(a, b, r, SMALL, cam_rot=2.0 * np.eye(3))
    with pytest.raises(InputError):
        render_depth(a, b, r, SMALL, cam_pos=np.zeros(2))
    with pytest.raises(DeviceError):
        render_depth(a, b, r, SMALL, device="cuda:99")
