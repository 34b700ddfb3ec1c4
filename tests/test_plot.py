"""Tests of warpose.plot: valid PNGs written atomically, and projections that put the skeleton on
the body. Test scenes are a random humanoid pose 3 m in front of the camera, its depth image
ray-cast here in NumPy (each capsule as a dense chain of spheres) and back-projected by
warpose.io.depth_to_points, so the pictures are checked against code independent of plot.py."""

from __future__ import annotations

import os

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from warpose.camera import Intrinsics, load_intrinsics  # noqa: E402
from warpose.errors import InputError  # noqa: E402
from warpose.io import depth_to_points  # noqa: E402
from warpose.skeleton import load_skeleton  # noqa: E402
from warpose import plot  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SMALL = Intrinsics(160, 120, 131.25, 131.25, 79.5, 59.5)  # the kinect preset at a quarter size


def _scene_genome(skel, seed=0):
    g = skel.random_genomes(np.random.default_rng(seed), 1)[0]
    g[0:3] = [0.0, 3.0, 0.0]
    return g


def _raycast(pose, intr: Intrinsics, per_link: int = 40) -> np.ndarray:
    """Depth image [m] (0 = no hit) of a pose's capsules, each a chain of spheres along its core."""
    a, b = pose.segments()
    t = np.linspace(0.0, 1.0, per_link)
    centres = (a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]).reshape(-1, 3)
    radii = np.repeat(pose.radius, per_link)
    keep = radii > 0
    centres, radii = centres[keep], radii[keep]
    cam = np.stack([centres[:, 0], -centres[:, 2], centres[:, 1]], axis=1)  # world -> camera frame
    v, u = np.mgrid[0 : intr.height, 0 : intr.width]
    d = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u, dtype=float)], -1).reshape(-1, 3)
    qa = np.sum(d * d, axis=1)[:, None]
    qb = d @ cam.T
    qc = np.sum(cam * cam, axis=1)[None] - radii[None] ** 2
    disc = qb * qb - qa * qc
    with np.errstate(invalid="ignore"):
        tt = np.where(disc >= 0, (qb - np.sqrt(np.maximum(disc, 0))) / qa, np.inf)
    tt[tt <= 0] = np.inf
    z = tt.min(axis=1)  # D has camera z = 1, so the ray parameter is the depth
    z[~np.isfinite(z)] = 0.0
    return z.reshape(intr.height, intr.width)


@pytest.fixture(scope="module")
def scene():
    skel = load_skeleton("humanoid")
    g = _scene_genome(skel)
    pose = skel.pose(g)
    depth = _raycast(pose, SMALL)
    points, (rows, cols) = depth_to_points(depth, SMALL, return_pixels=True)
    return skel, g, pose, depth, points, rows, cols


def _fake_result(skel, g):
    """An InferResult for the scene's pose (as infer would return it)."""
    from warpose.api import InferResult

    pose = skel.pose(g)
    return InferResult(
        skeleton=skel.name, variant="CEV", seed=0, device="cpu", genome=g, link_names=skel.link_names,
        link_origin=pose.origin, link_rotation=pose.rotation, link_length=pose.length, link_radius=pose.radius,
        joint_names=skel.joint_names, joint_positions=pose.joints(), fitness=-1.2345, evals=123456,
        history=[], generations=3, seconds=1.0, n_points=100, sigma=0.3,
    )


def _check_png(path, width=None, height=None):
    import matplotlib.image as mpimg

    assert path.exists()
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > 10_000
    img = mpimg.imread(str(path))
    assert img.ndim == 3 and img.shape[2] in (3, 4)
    if width is not None:
        assert img.shape[1] == width and img.shape[0] == height
    # no leftover temporary files beside it
    leftovers = [n for n in os.listdir(path.parent) if n.startswith(".") or n.endswith(".tmp") or ".tmp." in n]
    assert leftovers == []
    return img


# --------------------------------------------------------------------------- projection


def test_project_points_principal_point_and_up():
    intr = load_intrinsics("kinect")
    uv, z = plot.project_points(np.array([[0.0, 2.0, 0.0], [0.0, 2.0, 0.5], [0.4, 2.0, 0.0], [0.0, -1.0, 0.0]]), intr)
    assert np.allclose(uv[0], [intr.cx, intr.cy])
    assert np.allclose(z[:3], 2.0)
    # above the optical axis (world +Z) -> smaller row, same column
    assert uv[1, 1] < intr.cy and np.isclose(uv[1, 0], intr.cx)
    assert np.isclose(uv[1, 1], intr.cy - intr.fy * 0.5 / 2.0)
    # to the right (world +X) -> larger column
    assert np.isclose(uv[2, 0], intr.cx + intr.fx * 0.4 / 2.0) and np.isclose(uv[2, 1], intr.cy)
    # behind the camera -> NaN
    assert np.isnan(uv[3]).all() and z[3] < 0


def test_project_points_inverts_depth_to_points():
    depth = np.zeros((SMALL.height, SMALL.width))
    depth[10, 20] = 2.5
    depth[100, 150] = 4.0
    pts, (rows, cols) = depth_to_points(depth, SMALL, return_pixels=True)
    uv, z = plot.project_points(pts, SMALL)
    assert np.allclose(uv[:, 0], cols) and np.allclose(uv[:, 1], rows)
    assert np.allclose(z, [2.5, 4.0])


def test_skeleton_pixels_hand_case():
    # a one-link skeleton pointing up from 2 m in front of the camera: the start on the principal
    # point, the far end straight above it (smaller row), the joints root then end
    skel = load_skeleton({"name": "stick", "links": [{"name": "s", "parent": "root", "length": 0.5, "radius": 0.2}]})
    g = skel.rest_genome()
    g[0:3] = [0.0, 2.0, 0.0]
    intr = load_intrinsics("kinect")
    start, end, joints = plot.skeleton_pixels((skel, g), intr)
    assert np.allclose(start[0], [intr.cx, intr.cy])
    assert np.allclose(end[0], [intr.cx, intr.cy - intr.fy * 0.5 / 2.0])
    assert np.allclose(joints, [start[0], end[0]])


def test_skeleton_lands_on_the_body(scene):
    skel, g, pose, depth, points, rows, cols = scene
    start, end, joints = plot.skeleton_pixels((skel, g), SMALL)
    body = depth > 0
    # every link with a visible capsule has its midpoint on a body pixel (within a pixel)
    grown = body.copy()
    grown[1:] |= body[:-1]
    grown[:-1] |= body[1:]
    grown[:, 1:] |= body[:, :-1]
    grown[:, :-1] |= body[:, 1:]
    mid = np.rint(0.5 * (start + end)).astype(int)
    inside = (mid[:, 0] >= 0) & (mid[:, 0] < SMALL.width) & (mid[:, 1] >= 0) & (mid[:, 1] < SMALL.height)
    thick = pose.radius > 0.02
    sel = inside & thick
    assert sel.sum() >= 8
    assert grown[mid[sel, 1], mid[sel, 0]].all()
    # the same from an InferResult
    s2, e2, j2 = plot.skeleton_pixels(_fake_result(skel, g), SMALL)
    assert np.allclose(s2, start) and np.allclose(e2, end) and np.allclose(j2, joints)


def test_overlay_panel_draws_the_projected_skeleton(scene):
    """The first panel's line segments are the projected links and lie on the depth image's body."""
    from matplotlib.collections import LineCollection

    skel, g, pose, depth, points, rows, cols = scene
    fig = plot.result_figure((skel, g), points, depth=depth, intrinsics=SMALL)
    ax = fig.axes[0]
    lcs = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert len(lcs) == 1
    segs = np.array(lcs[0].get_segments())
    start, end, _ = plot.skeleton_pixels((skel, g), SMALL)
    assert segs.shape == (skel.n_links, 2, 2)
    assert np.allclose(segs[:, 0], start) and np.allclose(segs[:, 1], end)
    img = ax.images[0].get_array()
    assert img.shape == depth.shape
    assert np.array_equal(~np.ma.getmaskarray(img), depth > 0)


# --------------------------------------------------------------------------- pictures


def test_result_picture_from_result_with_depth(tmp_path, scene):
    skel, g, pose, depth, points, rows, cols = scene
    out = plot.result_picture(tmp_path / "r.png", _fake_result(skel, g), points, depth=depth, intrinsics=SMALL,
                              title="a test")
    assert out == tmp_path / "r.png"
    img = _check_png(out, 1950, 740)
    assert img[..., :3].std() > 0.05  # not a blank canvas


def test_result_picture_from_genome_without_depth(tmp_path, scene):
    skel, g, pose, depth, points, rows, cols = scene
    out = plot.result_picture(tmp_path / "sub" / "g.png", (skel, g), points)  # kinect intrinsics, cloud projected
    _check_png(out, 1950, 740)
    fig = plot.result_figure(("humanoid", g), points)
    img = fig.axes[0].images[0].get_array()
    assert img.shape == (480, 640) and (~np.ma.getmaskarray(img)).sum() > 100


def test_result_picture_subsamples_big_clouds(scene):
    skel, g, pose, depth, points, rows, cols = scene
    big = np.repeat(points, 1 + (3 * plot.MAX_CLOUD_POINTS) // len(points), axis=0)
    fig = plot.result_figure((skel, g), big, depth=depth, intrinsics=SMALL)
    n3d = [len(c.get_offsets()) for ax in fig.axes[1:3] for c in ax.collections if hasattr(c, "_offsets3d")]
    assert n3d and max(n3d) == plot.MAX_CLOUD_POINTS


def test_result_picture_rejects_bad_input(tmp_path, scene):
    skel, g, pose, depth, points, rows, cols = scene
    with pytest.raises(InputError):
        plot.result_picture(tmp_path / "x.png", (skel, g), points, depth=depth)  # 160x120 depth, kinect intrinsics
    with pytest.raises(InputError):
        plot.result_picture(tmp_path / "x.png", (skel, g[:-1]), points)
    with pytest.raises(InputError):
        plot.result_picture(tmp_path / "x.png", (skel, g), points[:, :2])
    assert list(tmp_path.iterdir()) == []


def test_predictor_histogram_image_and_scatter(tmp_path, scene):
    skel, g, pose, depth, points, rows, cols = scene
    rng = np.random.default_rng(1)
    usage = np.zeros(len(points), dtype=np.int64)
    np.add.at(usage, rng.integers(0, len(points), size=3000), 1)
    a = plot.predictor_histogram(tmp_path / "h_img.png", points, usage, depth_shape=depth.shape, pixels=(rows, cols))
    _check_png(a, 1000, 800)
    b = plot.predictor_histogram(tmp_path / "h_sc.png", points, usage, intrinsics=SMALL)
    _check_png(b, 1000, 800)
    c = plot.predictor_histogram(tmp_path / "h_zero.png", points, np.zeros(len(points)))
    _check_png(c)
    with pytest.raises(InputError):
        plot.predictor_histogram(tmp_path / "bad.png", points, usage[:-1])
    with pytest.raises(InputError):
        plot.predictor_histogram(tmp_path / "bad.png", points, usage, depth_shape=(10, 10), pixels=(rows, cols))
    assert not (tmp_path / "bad.png").exists()


def test_skeleton_picture(tmp_path):
    out = plot.skeleton_picture(tmp_path / "s.png", "humanoid")
    _check_png(out, 1000, 1000)
    skel = load_skeleton("spider")
    out2 = plot.skeleton_picture(tmp_path / "sp.png", skel, _scene_genome(skel, 3))
    _check_png(out2, 1000, 1000)
    with pytest.raises(InputError):
        plot.skeleton_picture(tmp_path / "bad.png", skel, np.zeros(3))


def test_existing_file_is_replaced_atomically(tmp_path):
    target = tmp_path / "s.png"
    target.write_bytes(b"old")
    plot.skeleton_picture(target, "humanoid")
    assert target.read_bytes()[:8] == PNG_SIGNATURE
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.png"]


def test_failed_save_leaves_no_temp_file(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    def boom(self, *a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(Figure, "savefig", boom)
    with pytest.raises(RuntimeError):
        plot.skeleton_picture(tmp_path / "s.png", "humanoid")
    assert list(tmp_path.iterdir()) == []


def test_import_is_lazy():
    import subprocess
    import sys

    code = "import sys, warpose.plot; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": os.path.dirname(os.path.dirname(os.path.abspath(__file__)))})
    assert out.stdout.strip() == "False"


def test_result_picture_linear_skeleton_and_empty_cloud(tmp_path, scene):
    skel, g, pose, depth, points, rows, cols = scene
    lin = skel.linear()  # zero radii: links drawn as lines in 3D
    out = plot.result_picture(tmp_path / "lin.png", (lin, _scene_genome(lin)), points, depth=depth, intrinsics=SMALL)
    _check_png(out)
    out2 = plot.result_picture(tmp_path / "empty.png", (skel, g), np.zeros((0, 3)))
    _check_png(out2)
