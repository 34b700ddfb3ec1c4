"""warpose.clean: background removal around a person standing in a room (world frame: Z up, meters)."""

from __future__ import annotations

import numpy as np
import pytest

from warpose.clean import CleanConfig, clean_cloud, prepare_cloud, voxel_downsample
from warpose.errors import InputError, OptionError

BODY, FLOOR, WALL, OUTLIER = 0, 1, 2, 3

# every step off: tests of one step switch that step back on
NOTHING = dict(min_range=None, max_range=None, voxel_size=0.0, remove_floor=False, remove_walls=False,
               outlier_neighbors=0, keep_largest_cluster=False)


def only(**on) -> CleanConfig:
    return CleanConfig(**{**NOTHING, **on})


# ---------------------------------------------------------------------------------------------
# the synthetic scene
# ---------------------------------------------------------------------------------------------


def _cylinder(rng, cx, cy, r, z0, z1, density):
    """Points on a vertical cylinder's side and both caps, ``density`` points per m^2."""
    side_area, cap_area = 2 * np.pi * r * (z1 - z0), np.pi * r * r
    ns, nc = int(side_area * density), int(2 * cap_area * density)
    th, z = rng.uniform(0, 2 * np.pi, ns), rng.uniform(z0, z1, ns)
    side = np.c_[cx + r * np.cos(th), cy + r * np.sin(th), z]
    rr, th = r * np.sqrt(rng.uniform(0, 1, nc)), rng.uniform(0, 2 * np.pi, nc)
    caps = np.c_[cx + rr * np.cos(th), cy + rr * np.sin(th), np.where(rng.uniform(size=nc) < 0.5, z0, z1)]
    return np.r_[side, caps]


def _sphere(rng, centre, r, density):
    v = rng.normal(size=(int(4 * np.pi * r * r * density), 3))
    return np.asarray(centre) + r * v / np.linalg.norm(v, axis=1, keepdims=True)


def make_body(rng, y=2.5, density=8000.0):
    """A humanoid of cylinders and a sphere, 1.7 m tall, feet on the floor z = 0, at depth ``y``."""
    parts = [
        _cylinder(rng, -0.10, y, 0.07, 0.00, 0.85, density),  # legs
        _cylinder(rng, 0.10, y, 0.07, 0.00, 0.85, density),
        _cylinder(rng, 0.00, y, 0.17, 0.85, 1.45, density),  # torso
        _cylinder(rng, 0.00, y, 0.05, 1.40, 1.55, density),  # neck
        _sphere(rng, (0.0, y, 1.60), 0.10, density),  # head
        _cylinder(rng, -0.22, y, 0.05, 0.80, 1.42, density),  # arms
        _cylinder(rng, 0.22, y, 0.05, 0.80, 1.42, density),
    ]
    return np.concatenate(parts)


def make_scene(seed=20240611):
    """(points, labels): body, floor z=0 over x in [-2, 2], y in [1, 5], wall y=4.5, 200 outliers."""
    rng = np.random.default_rng(seed)
    body = make_body(rng)
    floor = np.c_[rng.uniform(-2, 2, 20000), rng.uniform(1, 5, 20000), np.zeros(20000)]
    wall = np.c_[rng.uniform(-2, 2, 12000), np.full(12000, 4.5), rng.uniform(0, 2.5, 12000)]
    outliers = np.c_[rng.uniform(-2, 2, 200), rng.uniform(1, 4.5, 200), rng.uniform(0, 2.5, 200)]
    parts = [body, floor, wall, outliers]
    labels = np.concatenate([np.full(len(p), k) for k, p in enumerate(parts)])
    return np.concatenate(parts), labels


@pytest.fixture(scope="module")
def scene():
    return make_scene()


def _nearest_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """For each point of ``a`` the distance to the nearest point of ``b`` [m]."""
    import open3d as o3d

    pc = lambda x: o3d.geometry.PointCloud(o3d.utility.Vector3dVector(x))  # noqa: E731
    return np.asarray(pc(a).compute_point_cloud_distance(pc(b)))


# ---------------------------------------------------------------------------------------------
# the whole pipeline on the scene
# ---------------------------------------------------------------------------------------------


def test_defaults_keep_the_body_and_remove_floor_wall_and_outliers(scene):
    points, labels = scene
    report = {}
    kept = clean_cloud(points, report=report)
    assert kept.dtype == np.float64 and kept.ndim == 2 and kept.shape[1] == 3
    body, background = points[labels == BODY], points[labels != BODY]

    # with voxel down-sampling the kept points are voxel centroids: a kept point counts as body
    # when its nearest input point is a body point, and a body point counts as kept when a kept
    # point lies in reach of its voxel (the voxel's diagonal).
    kept_is_body = _nearest_distance(kept, body) <= _nearest_distance(kept, background)
    assert kept_is_body.mean() >= 0.95
    reach = CleanConfig().voxel_size * np.sqrt(3.0)
    assert (_nearest_distance(body, kept) <= reach).mean() >= 0.90

    # floor, wall and outliers gone
    far_from_body = np.hypot(kept[:, 0], kept[:, 1] - 2.5) > 0.4
    assert not np.any(far_from_body & (kept[:, 2] < 0.05)), "floor points kept"
    assert not np.any(np.abs(kept[:, 1] - 4.5) < 0.05), "wall points kept"
    assert (_nearest_distance(points[labels == OUTLIER], kept) < 0.01).sum() <= 2
    kinds = [p["kind"] for p in report["planes"]]
    assert "floor" in kinds and "wall" in kinds
    assert report["floor"] > 0 and report["walls"] > 0


def test_without_voxel_kept_points_are_95_percent_body_and_90_percent_of_body_is_kept(scene):
    points, labels = scene
    kept = clean_cloud(points, CleanConfig(voxel_size=0.0))
    label_of = {tuple(p): k for p, k in zip(points.tolist(), labels.tolist())}
    kept_labels = np.array([label_of[tuple(p)] for p in kept.tolist()])  # kept rows are input rows
    n_body = np.count_nonzero(labels == BODY)
    assert np.mean(kept_labels == BODY) >= 0.95
    assert np.count_nonzero(kept_labels == BODY) >= 0.90 * n_body
    for k in (FLOOR, WALL, OUTLIER):
        assert np.count_nonzero(kept_labels == k) <= 0.01 * np.count_nonzero(labels == k)


def test_report_counts_add_up_and_results_repeat(scene):
    points, _ = scene
    r1, r2 = {}, {}
    a = clean_cloud(points, report=r1)
    b = clean_cloud(points, report=r2)
    np.testing.assert_array_equal(a, b)  # RANSAC is seeded
    removed = sum(r1[k] for k in ("range", "voxel", "floor", "walls", "outliers", "cluster"))
    assert r1["input"] == len(points) and r1["kept"] == len(a)
    assert r1["input"] - removed == r1["kept"]
    assert {k: v for k, v in r1.items() if k != "planes"} == {k: v for k, v in r2.items() if k != "planes"}


def test_clean_cloud_does_not_modify_its_input_and_works_without_report(scene):
    points, _ = scene
    before = points.copy()
    clean_cloud(points)
    np.testing.assert_array_equal(points, before)


def test_already_clean_body_loses_nothing_to_plane_removal():
    # once floor and walls are gone the body is all that is left: its flat-ish front or a cap
    # must not be taken for a wall or a floor
    body = make_body(np.random.default_rng(3))
    report = {}
    kept = clean_cloud(body, only(remove_floor=True, remove_walls=True), report=report)
    assert len(kept) == len(body)
    assert all(p["kind"] == "kept" for p in report["planes"])


# ---------------------------------------------------------------------------------------------
# each step on its own
# ---------------------------------------------------------------------------------------------


def test_range_clip_keeps_only_points_within_min_and_max_distance_of_the_camera(rng):
    pts = rng.uniform(-6, 6, size=(5000, 3))
    r = np.linalg.norm(pts, axis=1)
    report = {}
    kept = clean_cloud(pts, only(min_range=1.0, max_range=3.0), report=report)
    kr = np.linalg.norm(kept, axis=1)
    assert np.all((kr >= 1.0) & (kr <= 3.0))
    assert len(kept) == np.count_nonzero((r >= 1.0) & (r <= 3.0))
    assert report["range"] == len(pts) - len(kept)
    assert len(clean_cloud(pts, only(min_range=None, max_range=3.0))) == np.count_nonzero(r <= 3.0)
    assert len(clean_cloud(pts, only(min_range=2.0, max_range=None))) == np.count_nonzero(r >= 2.0)


def test_floor_removal_drops_floor_and_points_below_it_and_keeps_the_body(rng):
    body = make_body(rng)
    # camera 1.2 m above the floor: floor at z = -1.2, tilted by 5 degrees, plus noise below it
    x, y = rng.uniform(-2, 2, 15000), rng.uniform(1, 5, 15000)
    tilt = np.tan(np.radians(5.0))
    floor = np.c_[x, y, -1.2 + tilt * (y - 2.5)]
    below = np.c_[rng.uniform(-2, 2, 100), rng.uniform(1, 5, 100), rng.uniform(-1.8, -1.35, 100)]
    body = body + [0.0, 0.0, -1.2]
    pts = np.concatenate([body, floor, below])
    report = {}
    kept = clean_cloud(pts, only(remove_floor=True), report=report)
    plane = [p for p in report["planes"] if p["kind"] == "floor"]
    assert len(plane) == 1 and plane[0]["tilt_deg"] == pytest.approx(5.0, abs=0.5)
    assert plane[0]["removed_below"] >= 100
    height = kept[:, 2] - (-1.2 + tilt * (kept[:, 1] - 2.5))
    assert np.all(height > 0.02)  # nothing on or below the floor is left
    assert len(kept) >= 0.97 * len(body)  # only the soles (lowest 2 cm) of the body go
    assert report["floor"] == len(pts) - len(kept)


def test_floor_removal_leaves_walls_and_steep_planes_alone(rng):
    wall = np.c_[rng.uniform(-2, 2, 5000), np.full(5000, 4.0), rng.uniform(0, 2.5, 5000)]
    ramp_y = rng.uniform(2, 3, 5000)  # a 60 degree slope is no floor
    ramp = np.c_[rng.uniform(-1, 1, 5000), ramp_y, np.tan(np.radians(60.0)) * (ramp_y - 2.0)]
    kept = clean_cloud(np.concatenate([wall, ramp]), only(remove_floor=True))
    assert len(kept) == 10000


def test_wall_removal_drops_a_large_vertical_plane_only_when_enabled(rng):
    body = make_body(rng)
    wall = np.c_[rng.uniform(-2, 2, 12000), np.full(12000, 4.5), rng.uniform(0, 2.5, 12000)]
    pts = np.concatenate([body, wall])
    report = {}
    kept = clean_cloud(pts, only(remove_walls=True), report=report)
    assert not np.any(np.abs(kept[:, 1] - 4.5) < 0.02)
    assert len(kept) >= 0.99 * len(body)
    assert report["walls"] >= 11900
    assert len(clean_cloud(pts, only(remove_walls=False))) == len(pts)


def test_remove_behind_walls_drops_points_beyond_the_wall(rng):
    wall = np.c_[rng.uniform(-2, 2, 8000), np.full(8000, 4.0), rng.uniform(-1, 1.5, 8000)]
    front = np.c_[rng.uniform(-0.3, 0.3, 1000), rng.uniform(2.0, 2.3, 1000), rng.uniform(-1, 0.7, 1000)]
    behind = np.c_[rng.uniform(-1, 1, 300), rng.uniform(4.2, 4.8, 300), rng.uniform(-1, 1, 300)]
    pts = np.concatenate([wall, front, behind])
    kept = clean_cloud(pts, only(remove_walls=True, remove_behind_walls=True))
    assert len(kept) == len(front) and np.all(kept[:, 1] < 2.5)
    kept_default = clean_cloud(pts, only(remove_walls=True))  # off by default: behind points stay
    assert len(kept_default) == len(front) + len(behind)


def test_statistical_outlier_removal_drops_isolated_points_and_keeps_the_blob(rng):
    blob = rng.normal(size=(4000, 3)) * 0.1 + [0.0, 2.5, 1.0]
    noise = rng.uniform([-2, 1, -1], [2, 5, 2.5], size=(100, 3))
    noise = noise[np.linalg.norm(noise - [0.0, 2.5, 1.0], axis=1) > 1.0]  # well clear of the blob
    report = {}
    kept = clean_cloud(np.concatenate([blob, noise]), only(outlier_neighbors=20, outlier_std=2.0), report=report)
    assert (_nearest_distance(noise, kept) == 0).sum() == 0  # every outlier removed
    assert (_nearest_distance(blob, kept) == 0).mean() >= 0.95
    assert report["outliers"] == len(blob) + len(noise) - len(kept)


def test_voxel_downsample_leaves_one_point_per_occupied_voxel(rng):
    # a 0.5 m x 0.5 m wall patch sampled every 2 mm: 62500 points, 50 x 50 voxels of 1 cm
    g = (np.arange(250) + 0.5) * 0.002
    u, w = np.meshgrid(g, g)
    pts = np.c_[u.ravel() - 0.25, np.full(u.size, 2.0053), w.ravel() + 0.5]
    report = {}
    kept = clean_cloud(pts, only(voxel_size=0.01), report=report)
    keys = np.floor(kept / 0.01).astype(np.int64)
    assert len(np.unique(keys, axis=0)) == len(kept) == 2500  # exactly one point per voxel
    assert report["voxel"] == len(pts) - 2500
    # about one point per voxel: neighbours are a voxel apart
    d2 = ((kept[:, None, :] - kept[None, :, :]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    np.testing.assert_allclose(np.sqrt(d2.min(axis=1)), 0.01, atol=1e-9)
    # each kept point is the centroid of its voxel's points
    in_first = np.all(np.floor(pts / 0.01).astype(np.int64) == keys[0], axis=1)
    np.testing.assert_allclose(kept[0], pts[in_first].mean(axis=0), atol=1e-12)


def test_voxel_downsample_function_averages_points_in_the_same_voxel():
    pts = np.array([[0.001, 0.001, 0.001], [0.009, 0.009, 0.009], [0.015, 0.0, 0.0]])
    out = voxel_downsample(pts, 0.01)
    np.testing.assert_allclose(out, [[0.005, 0.005, 0.005], [0.015, 0.0, 0.0]])
    with pytest.raises(OptionError):
        voxel_downsample(pts, 0.0)


def test_largest_cluster_keeps_the_big_blob_and_drops_a_small_far_blob(rng):
    big = make_body(rng, density=4000.0)  # the person
    small = _sphere(rng, (1.5, 3.5, 0.5), 0.1, 4000.0)  # a ball 1.5 m to the side
    assert 300 < len(small) < 0.1 * len(big)
    report = {}
    kept = clean_cloud(np.concatenate([big, small]), only(keep_largest_cluster=True), report=report)
    assert len(kept) >= 0.99 * len(big)
    assert np.all(np.linalg.norm(kept - [1.5, 3.5, 0.5], axis=1) > 0.5)
    assert report["cluster"] == len(big) + len(small) - len(kept)


# ---------------------------------------------------------------------------------------------
# errors
# ---------------------------------------------------------------------------------------------


def test_empty_result_raises_input_error_naming_the_step(rng):
    far = rng.uniform(-1, 1, size=(500, 3)) + [0.0, 10.0, 0.0]
    with pytest.raises(InputError, match=r"background removal left no points after step 'range'"):
        clean_cloud(far)
    sparse = rng.uniform(-5, 5, size=(50, 3))  # no DBSCAN core point anywhere
    report = {}
    with pytest.raises(InputError, match=r"left no points after step 'cluster'"):
        clean_cloud(sparse, only(keep_largest_cluster=True), report=report)
    assert report["cluster"] == 50 and report["kept"] == 0
    floor_only = np.c_[rng.uniform(-2, 2, 3000), rng.uniform(1, 4, 3000), np.zeros(3000)]
    with pytest.raises(InputError, match=r"after step 'floor'"):
        clean_cloud(floor_only, only(remove_floor=True))


def test_a_source_names_the_file_or_frame_first_and_the_report_is_filled_all_the_same(rng):
    """``clean_cloud(source=...)`` (jobs' files, the tracker's frames): the same refusal with the
    source first, the report filled as without it."""
    far = rng.uniform(-1, 1, size=(500, 3)) + [0.0, 10.0, 0.0]
    report = {}
    with pytest.raises(InputError, match=r"^x/0003_depth\.png: points to clean: background removal left no points "
                                         r"after step 'range'"):
        clean_cloud(far, report=report, source="x/0003_depth.png")
    assert report["range"] == 500 and report["kept"] == 0
    near = rng.uniform(-0.3, 0.3, size=(400, 3)) + [0.0, 2.0, 1.0]
    cfg = only(min_range=1.0, max_range=3.0, voxel_size=0.05)
    np.testing.assert_array_equal(clean_cloud(near, cfg, source="frame 3"), clean_cloud(near, cfg))


def test_prepare_cloud_is_the_depth_back_projected_then_cleaned():
    """A depth frame's cloud to search (the tracker's and the track job's): the back-projection
    alone without a clean-up config, else that cleaned; an empty clean-up names the frame."""
    from warpose.camera import Intrinsics
    from warpose.io import depth_to_points

    intr = Intrinsics.from_fov(40, 30, 57.0, 48.0)
    depth = np.full((30, 40), 2.0)
    depth[:5] = 0.0  # no reading
    np.testing.assert_array_equal(prepare_cloud(depth, intr), depth_to_points(depth, intr))
    cfg = only(voxel_size=0.05)
    np.testing.assert_array_equal(prepare_cloud(depth, intr, cfg), clean_cloud(depth_to_points(depth, intr), cfg))
    with pytest.raises(InputError, match=r"^frame 7: points to clean: .* after step 'range'"):
        prepare_cloud(depth, intr, only(max_range=1.0), source="frame 7")


def test_bad_points_and_bad_config_are_refused():
    with pytest.raises(InputError, match="non-finite"):
        clean_cloud(np.array([[0.0, 1.0, np.nan]]))
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        clean_cloud(np.zeros((5, 2)))
    with pytest.raises(OptionError):
        clean_cloud(np.zeros((5, 3)), config={"voxel_size": 0.01})
    for bad in (dict(voxel_size=-0.01), dict(min_range=3.0, max_range=2.0), dict(max_planes=-1),
                dict(min_plane_fraction=1.5), dict(outlier_std=0.0), dict(cluster_eps=float("nan")),
                dict(remove_floor="yes"), dict(cluster_min_points=0)):
        with pytest.raises(OptionError):
            CleanConfig(**bad)


def test_default_config_values_are_documented_ones():
    c = CleanConfig()
    assert (c.min_range, c.max_range, c.voxel_size) == (0.3, 5.0, 0.01)
    assert c.remove_floor and c.remove_walls and c.keep_largest_cluster and not c.remove_behind_walls
    assert (c.max_planes, c.plane_threshold, c.min_plane_fraction) == (3, 0.02, 0.15)
    assert (c.cluster_eps, c.cluster_min_points, c.outlier_neighbors, c.outlier_std) == (0.05, 10, 20, 2.0)


def test_a_body_alone_keeps_its_limbs_and_loses_no_plane():
    """A ray-traced humanoid with nothing behind it: no plane through its limbs is taken for a
    wall, and limbs cut off from the torso by a depth gap stay (only voxel down-sampling and a
    few statistical outliers go)."""
    from warpose.io import depth_to_points
    from warpose.synth import random_scene

    for seed in (0, 1):
        scene = random_scene("humanoid", np.random.default_rng([7, seed]), device="cpu")
        pts = depth_to_points(scene.depth, scene.intrinsics)
        report = {}
        kept = clean_cloud(pts, report=report)
        assert report["walls"] == 0 and report["floor"] == 0
        assert report["cluster"] <= 0.02 * len(pts)
        assert len(kept) >= 0.9 * (len(pts) - report["voxel"])


def test_a_limb_in_front_of_the_body_joins_the_person_but_clutter_does_not(rng):
    big = make_body(rng, density=4000.0)
    arm = _sphere(rng, (0.0, 2.2, 0.9), 0.05, 4000.0)  # a hand 30 cm in front of the chest, apart in depth
    clutter = _sphere(rng, (1.6, 3.5, 0.5), 0.1, 4000.0)
    kept = clean_cloud(np.concatenate([big, arm, clutter]), only(keep_largest_cluster=True))
    near = lambda c, r: np.count_nonzero(np.linalg.norm(kept - c, axis=1) < r)  # noqa: E731
    assert near((0.0, 2.2, 0.9), 0.06) >= 0.9 * len(arm)
    assert near((1.6, 3.5, 0.5), 0.2) == 0
