"""warpose.synth: random synthetic scenes (Section 4.3) and data-set files."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from faultkit import run as scaled_run  # noqa: E402  (waits scaled by WARPOSE_TEST_TIMEOUT_SCALE)

from warpose.camera import Intrinsics, load_intrinsics
from warpose.errors import InputError
from warpose.io import depth_to_points, read_depth_png, read_point_cloud
from warpose.skeleton import load_skeleton, skeleton_from_dict
from warpose.synth import (
    DATA_STREAM,
    collision_pairs_hit,
    in_frame,
    load_truth,
    max_reach,
    random_scene,
    scene_distance,
    segment_distance,
    write_dataset,
)

SMALL = Intrinsics.from_fov(160, 120, 57.0, 48.0)  # the paper's field of view at 1/4 resolution


def _seg_dist_brute(p1, q1, p2, q2):
    """Ternary search over the first segment of the (convex) distance of its point a(s) to
    the second segment, that distance by clamped projection."""
    d2 = q2 - p2

    def f(s):
        a = p1 + s * (q1 - p1)
        t = np.clip((a - p2) @ d2 / (d2 @ d2), 0.0, 1.0) if d2 @ d2 > 0 else 0.0
        return np.linalg.norm(a - p2 - t * d2)

    lo, hi = 0.0, 1.0
    for _ in range(200):
        m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        if f(m1) <= f(m2):
            hi = m2
        else:
            lo = m1
    return min(f(0.0), f(1.0), f(0.5 * (lo + hi)))


def _folded(gap_lo=0.15, gap_hi=0.5):
    """Three links: ``a`` up the z axis (l = 1, r = 0.1), ``b`` sideways (length in
    [gap_lo, gap_hi]), ``c`` back down parallel to ``a`` (l = 1, r = 0.1): ``a`` and ``c`` form a
    collision pair whose core segments are ``b``'s length apart."""
    return skeleton_from_dict({
        "name": "folded",
        "links": [
            {"name": "a", "parent": "root", "length": 1.0, "radius": 0.2, "direction": [0, 0, 1]},
            # thin, not of zero radius: a zero-radius b would be a frame offset joining c to a
            {"name": "b", "parent": "a", "length": [gap_lo, gap_hi], "radius": 0.01, "direction": [1, 0, 0]},
            {"name": "c", "parent": "b", "length": 1.0, "radius": 0.2, "direction": [0, 0, -1]},
        ],
    })


# ---------------------------------------------------------------------------------------------
# geometry helpers


def test_segment_distance_matches_brute_force_including_degenerate_segments(rng):
    for _ in range(40):
        p1, q1, p2, q2 = rng.normal(size=(4, 3))
        if rng.random() < 0.2:
            q1 = p1.copy()
        if rng.random() < 0.2:
            q2 = p2.copy()
        if rng.random() < 0.2:  # parallel
            q2 = p2 + (q1 - p1) * rng.uniform(0.2, 2.0)
        ref = _seg_dist_brute(p1, q1, p2, q2)
        assert abs(float(segment_distance(p1, q1, p2, q2)) - ref) < 1e-6
        assert abs(float(segment_distance(p2, q2, p1, q1)) - ref) < 1e-6


def test_max_reach_is_the_longest_chain_of_maximum_lengths():
    hum = load_skeleton("humanoid")
    # pelvis, torso, clavicle, upper arm, forearm, hand
    expect = sum(l.length[1] for l in hum.links if l.name in
                 ("pelvis", "torso", "clavicle_l", "upper_arm_l", "forearm_l", "hand_l"))
    assert max_reach(hum) == pytest.approx(expect, rel=1e-6)
    spider = load_skeleton("spider")
    assert max_reach(spider) == pytest.approx(0.15 + 0.1875, rel=1e-5)


def test_scene_distance_fits_the_skeleton_size():
    assert 2.5 < scene_distance(load_skeleton("humanoid"), "paper") < 3.8
    assert 0.5 < scene_distance(load_skeleton("spider"), "paper") < 0.9


# ---------------------------------------------------------------------------------------------
# scenes


@pytest.mark.parametrize("name", ["spider", "humanoid"])
def test_scene_points_lie_on_the_capsule_surface_of_the_link_they_see(name):
    skel = load_skeleton(name)
    sc = random_scene(skel, np.random.default_rng(11), intrinsics=SMALL, device="cpu")
    assert sc.depth.shape == (120, 160) and sc.link.shape == (120, 160)
    assert sc.points.shape[1] == 3 and len(sc.points) == int((sc.depth > 0).sum()) >= 64
    assert np.array_equal(sc.depth > 0, sc.link >= 0)
    a, b = sc.pose.segments()
    r = sc.pose.radius
    lab = sc.link[sc.pixels]
    for j in np.unique(lab):
        p = sc.points[lab == j]
        ab = b[j] - a[j]
        t = np.clip((p - a[j]) @ ab / max(ab @ ab, 1e-300), 0.0, 1.0)
        d = np.linalg.norm(p - a[j] - t[:, None] * ab, axis=1)
        assert np.max(np.abs(d - r[j])) < 1e-4, f"link {j}"
    # nothing is hit on the border, the pose is collision free and the root where placed
    assert not ((sc.link[0] >= 0).any() or (sc.link[-1] >= 0).any() or (sc.link[:, 0] >= 0).any() or (sc.link[:, -1] >= 0).any())
    assert not collision_pairs_hit(skel, sc.pose).any()
    assert in_frame(skel, sc.pose, SMALL)
    np.testing.assert_allclose(sc.genome[:3], [0.0, sc.distance, 0.0])
    assert np.linalg.norm(sc.genome[3:7]) == pytest.approx(1.0)
    assert np.all((sc.genome[7:] >= 0) & (sc.genome[7:] <= 1))


def test_collision_check_refuses_intersecting_links_and_accepts_separated_ones():
    skel = _folded()
    assert [tuple(p) for p in skel.table.pairs] == [(0, 2)]
    g = skel.rest_genome()
    g[7] = 0.0  # b = 0.15 m: core segments 0.15 apart < r_a + r_c = 0.2
    assert collision_pairs_hit(skel, skel.pose(g)).tolist() == [True]
    g[7] = 1.0  # b = 0.5 m
    assert collision_pairs_hit(skel, skel.pose(g)).tolist() == [False]


def test_random_scene_redraws_a_first_pose_whose_links_intersect():
    hum = load_skeleton("humanoid")
    dist = scene_distance(hum, SMALL)
    for k in range(100):  # a seed whose first draw intersects
        g0 = hum.random_genomes(np.random.default_rng(k), 1)[0]
        g0[:3] = [0.0, dist, 0.0]
        if collision_pairs_hit(hum, hum.pose(g0)).any():
            break
    else:
        pytest.fail("no intersecting first draw in 100 seeds")
    sc = random_scene(hum, np.random.default_rng(k), intrinsics=SMALL, device="cpu")
    assert sc.tries >= 2
    assert not np.allclose(sc.genome, g0)
    assert not collision_pairs_hit(hum, sc.pose).any()


def test_pose_outside_the_frame_is_refused():
    spider = load_skeleton("spider")
    g = spider.rest_genome()
    g[:3] = [0.0, 0.7, 0.0]
    assert in_frame(spider, spider.pose(g), SMALL)
    for root in ([0.5, 0.7, 0.0], [0.0, 0.7, 0.45], [0.0, -0.7, 0.0], [0.0, 0.05, 0.0]):
        g[:3] = root  # off to the right, above, behind the camera, too close
        assert not in_frame(spider, spider.pose(g), SMALL), root
    # a camera too close for any pose: every draw leaves the frame
    with pytest.raises(InputError, match="leaving the image"):
        random_scene(spider, np.random.default_rng(0), intrinsics=SMALL, distance=0.1, max_tries=20, device="cpu")


def test_random_scene_redraws_a_first_pose_that_leaves_the_frame():
    spider = load_skeleton("spider")
    dist = 0.45  # close: many poses leave the image
    for k in range(200):
        g0 = spider.random_genomes(np.random.default_rng(k), 1)[0]
        g0[:3] = [0.0, dist, 0.0]
        p = spider.pose(g0)
        if not collision_pairs_hit(spider, p).any() and not in_frame(spider, p, SMALL):
            break
    else:
        pytest.fail("no out-of-frame first draw")
    sc = random_scene(spider, np.random.default_rng(k), intrinsics=SMALL, distance=dist, device="cpu")
    assert sc.tries >= 2 and in_frame(spider, sc.pose, SMALL)


def test_noise_is_depth_dependent_gaussian_and_quantised_to_a_millimetre():
    hum = load_skeleton("humanoid")
    clean = random_scene(hum, np.random.default_rng(5), intrinsics=SMALL, device="cpu")
    noisy = random_scene(hum, np.random.default_rng(5), intrinsics=SMALL, noise=True, device="cpu")
    np.testing.assert_array_equal(noisy.genome, clean.genome)  # noise is drawn after the pose
    hit = clean.depth > 0
    assert np.array_equal(noisy.depth > 0, hit) and noisy.noise
    mm = noisy.depth[hit] * 1000.0
    assert np.max(np.abs(mm - np.rint(mm))) < 1e-6
    z = clean.depth[hit]
    res = (noisy.depth[hit] - z) / (1.425e-3 * z * z)  # ~ N(0, 1), slightly widened by 1 mm steps
    assert 0.8 < np.std(res) < 1.25
    assert abs(np.mean(res)) < 4.0 / np.sqrt(hit.sum())
    assert np.max(np.abs(noisy.depth[hit] - z)) < 6 * 1.425e-3 * z.max() ** 2 + 1e-3
    assert len(noisy.points) == len(clean.points)


# ---------------------------------------------------------------------------------------------
# data sets


def test_write_dataset_files_read_back(tmp_path):
    spider = load_skeleton("spider")
    seen = []
    paths = write_dataset(spider, 2, tmp_path / "ds", seed=3, intrinsics=SMALL, device="cpu",
                          progress=lambda *a: seen.append(a))
    d = tmp_path / "ds"
    assert paths == [d / "0000_truth.json", d / "0001_truth.json"]
    assert seen == [(1, 2), (2, 2)]
    intr = load_intrinsics(d / "intrinsics.json")
    assert intr == SMALL
    for i, p in enumerate(paths):
        for suffix in ("depth.png", "cloud.ply", "truth.json"):
            assert (d / f"{i:04d}_{suffix}").is_file()
        t = load_truth(p)
        depth = read_depth_png(d / t.depth_file, depth_scale=t.depth_scale)
        from_png = depth_to_points(depth, t.intrinsics)
        ply = read_point_cloud(d / t.cloud_file)
        assert from_png.shape == ply.shape and len(ply) == t.n_points
        assert np.max(np.abs(from_png - ply)) < 1e-3
        # the truth: joints of the stored genome, the skeleton definition, the settings
        assert t.skeleton_def == spider.to_dict() and t.skeleton == "spider"
        np.testing.assert_allclose(t.skeleton_object().pose(t.genome).joints(), t.joint_positions, atol=1e-12)
        pose = spider.pose(t.genome)
        np.testing.assert_array_equal(t.joint_positions, pose.joints())
        np.testing.assert_array_equal(t.link_origin, pose.origin)
        np.testing.assert_array_equal(t.link_radius, pose.radius)
        assert t.joint_names == spider.joint_names and t.link_names == spider.link_names
        assert (t.seed, t.index, t.noise, t.depth_scale) == (3, i, False, 1000.0)
        raw = json.loads(p.read_text())
        for key in ("skeleton", "skeleton_def", "genome", "link_origin", "link_rotation", "link_length",
                    "link_radius", "joint_names", "joint_positions", "intrinsics", "depth_scale", "noise", "seed"):
            assert key in raw
        # image i depends on (seed, i) only
        sc = random_scene(spider, np.random.default_rng([3, i, DATA_STREAM]), intrinsics=SMALL, device="cpu")
        np.testing.assert_array_equal(sc.genome, t.genome)
    # resume: complete images are kept as they are
    mt = {f.name: f.stat().st_mtime_ns for f in d.iterdir()}
    write_dataset(spider, 2, d, seed=3, intrinsics=SMALL, device="cpu", skip_existing=True)
    records = ("intrinsics.json", "dataset.json")  # rewritten by every call
    assert {f.name: f.stat().st_mtime_ns for f in d.iterdir() if f.name not in records} == \
        {k: v for k, v in mt.items() if k not in records}
    assert json.loads((d / "dataset.json").read_text())["complete"] is True
    assert not [f for f in d.iterdir() if f.name.startswith(".")]  # no temporary files left


def test_load_truth_refuses_other_files(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_truth(tmp_path / "none.json")
    (tmp_path / "x.json").write_text('{"format": "something"}')
    with pytest.raises(InputError, match="not a warpose truth"):
        load_truth(tmp_path / "x.json")
    (tmp_path / "y.json").write_text("{")
    with pytest.raises(InputError, match="cannot read"):
        load_truth(tmp_path / "y.json")


def test_the_data_sets_ply_is_read_without_open3d(tmp_path, rng):
    """warpose's own binary float64 PLY reads back exactly through read_point_cloud, in a
    process where open3d cannot be imported (the truth's cloud needs no open3d)."""
    from warpose.io import write_point_cloud

    pts = rng.normal(size=(57, 3))
    write_point_cloud(tmp_path / "c.ply", pts)
    np.save(tmp_path / "want.npy", pts)
    code = ("import sys; sys.modules['open3d'] = None\n"
            "import numpy as np; from warpose.io import read_point_cloud\n"
            f"got = read_point_cloud({str(tmp_path / 'c.ply')!r})\n"
            f"assert np.array_equal(got, np.load({str(tmp_path / 'want.npy')!r})), got[:2]\n"
            "print('ok')")
    out = scaled_run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                     env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]
    (tmp_path / "bad.ply").write_bytes(b"ply\nformat ascii 1.0\nend_header\n")
    with pytest.raises(InputError):
        read_point_cloud(tmp_path / "bad.ply")
