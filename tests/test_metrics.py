"""warpose.metrics: the four metrics of Section 4.3 on hand-made cases, summaries and formatting,
and agreement of the float64 Fit with the Warp kernels' own fitness."""

from __future__ import annotations

import math

import numpy as np
import pytest

from warpose.api import InferResult, infer
from warpose.camera import Intrinsics
from warpose.errors import InputError
from warpose.metrics import (
    capsules_of,
    display_exponent,
    evaluate,
    evaluate_folder,
    evaluate_paths,
    fitness_from_distances,
    format_mean_se,
    joint_error,
    pose_metrics,
    summarize,
    surface_distances,
)
from warpose.skeleton import load_skeleton, skeleton_from_dict
from warpose.geometry64 import cloud_sigma
from warpose.synth import load_truth, random_scene, write_dataset

SMALL = Intrinsics.from_fov(160, 120, 57.0, 48.0)

# one capsule along +z from the origin: l = 1, r = 0.1 (fraction 0.2 of l / 2); core z in [0.1, 0.9]
STICK = skeleton_from_dict({"name": "stick", "links": [{"name": "a", "parent": "root", "length": 1.0, "radius": 0.2}]})
POINTS = np.array([
    [0.0, 0.0, 0.5],  # inside, on the axis: 0.1 from the wall
    [0.3, 0.0, 0.5],  # beside the cylinder wall, 0.3 from the axis: 0.2 outside
    [0.0, 0.0, 1.5],  # beyond the top cap: 0.6 from the core end, 0.5 outside
])
D_HAND = np.array([0.1, 0.2, 0.5])


A_HAND, B_HAND, R_HAND = np.array([[0.0, 0.0, 0.1]]), np.array([[0.0, 0.0, 0.9]]), np.array([0.1])


def _stick_capsule():
    return None, A_HAND, B_HAND, R_HAND


def test_stick_pose_is_the_hand_capsule():
    pose = STICK.pose(STICK.rest_genome())
    a, b = pose.segments()
    # the skeleton table keeps its bounds in float32: equal to ~1e-8
    np.testing.assert_allclose(a, A_HAND, atol=1e-8)
    np.testing.assert_allclose(b, B_HAND, atol=1e-8)
    np.testing.assert_allclose(pose.radius, R_HAND, atol=1e-8)
    a2, b2, r2 = capsules_of(pose.origin, pose.rotation, pose.length, pose.radius)
    np.testing.assert_allclose(a2, a)
    np.testing.assert_allclose(b2, b)


def test_surface_distance_abs_rms_fit_by_hand():
    _, a, b, r = _stick_capsule()
    np.testing.assert_allclose(surface_distances(POINTS, a, b, r), D_HAND, atol=1e-12)
    sigma = 0.5
    m = pose_metrics(POINTS, STICK, a, b, r, sigma=sigma)
    assert m["Abs"] == pytest.approx(0.8 / 3, abs=1e-12)
    assert m["RMS"] == pytest.approx(math.sqrt((0.01 + 0.04 + 0.25) / 3), abs=1e-12)  # sqrt(0.1)
    assert m["Fit"] == pytest.approx(-(math.log(1.2) + math.log(1.4) + math.log(2.0)) / 3, abs=1e-12)
    assert m["collisions"] == 0 and m["n_points"] == 3 and math.isnan(m["Joint"])
    # default sigma: RMS distance of the points to their centroid (0.1, 0, 5/6)
    s_hand = math.sqrt(((0.01 + 1 / 9) + (0.04 + 1 / 9) + (0.01 + 4 / 9)) / 3)
    assert cloud_sigma(POINTS) == pytest.approx(s_hand, abs=1e-12)
    m2 = pose_metrics(POINTS, STICK, a, b, r)
    assert m2["sigma"] == pytest.approx(s_hand)
    assert m2["Fit"] == pytest.approx(-np.mean(np.log(1 + D_HAND / s_hand)), abs=1e-12)


def test_surface_distance_takes_the_nearest_link_and_skips_links_that_are_never_long():
    a = np.array([[0, 0, 0.1], [5, 0, 0.1]])
    b = np.array([[0, 0, 0.9], [5, 0, 0.9]])
    r = np.array([0.1, 0.1])
    p = np.array([[4.8, 0, 0.5], [0.3, 0, 0.5]])
    np.testing.assert_allclose(surface_distances(p, a, b, r), [0.1, 0.2], atol=1e-12)
    np.testing.assert_allclose(surface_distances(p, a, b, r, mask=[True, False]), [4.7, 0.2], atol=1e-12)
    with pytest.raises(InputError):
        surface_distances(p, a, b, r, mask=[False, False])


def test_fit_counts_intersecting_pairs():
    folded = skeleton_from_dict({
        "name": "folded", "epsilon": 0.1,
        "links": [
            {"name": "a", "parent": "root", "length": 1.0, "radius": 0.2, "direction": [0, 0, 1]},
            # b is thin but not of zero radius: a zero-radius link is a frame offset, and a and c
            # would then meet at a joint (no pair), see skeleton.collision_pairs
            {"name": "b", "parent": "a", "length": [0.15, 0.5], "radius": 0.01, "direction": [1, 0, 0]},
            {"name": "c", "parent": "b", "length": 1.0, "radius": 0.2, "direction": [0, 0, -1]},
        ]})
    g = folded.rest_genome()
    for frac, c in ((0.0, 1), (1.0, 0)):  # a and c 0.15 m apart (< 0.2: they touch) or 0.5 m apart
        g[7] = frac
        pose = folded.pose(g)
        a, b = pose.segments()
        m = pose_metrics(POINTS, folded, a, b, pose.radius, sigma=0.5)
        d = surface_distances(POINTS, a, b, pose.radius)
        assert m["collisions"] == c
        assert m["Fit"] == pytest.approx(-(1 + 0.1 * c) * np.mean(np.log1p(d / 0.5)), abs=1e-12)
    assert fitness_from_distances(D_HAND, 0.5, 0.1, 2) == pytest.approx(1.2 * fitness_from_distances(D_HAND, 0.5))


def test_joint_error_by_hand():
    j1 = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    j2 = np.array([[0.0, 0.0, 0.3], [0.4, 0.0, 1.0]])
    assert joint_error(j1, j2) == pytest.approx(0.35)
    assert joint_error(j1, j1) == 0.0
    with pytest.raises(InputError):
        joint_error(j1, j2[:1])


def test_summarize_mean_and_standard_error():
    rows = [{"Fit": -1.0, "Abs": 1.0, "RMS": 2, "Joint": 0.5}, {"Fit": -2.0, "Abs": 2.0, "RMS": 2, "Joint": 0.5},
            {"Fit": -3.0, "Abs": 3.0, "RMS": 2, "Joint": 0.5}, {"Fit": -4.0, "Abs": 4.0, "RMS": 2, "Joint": math.nan}]
    s = summarize(rows)
    se = math.sqrt(((1.5 ** 2 + 0.5 ** 2) * 2) / 3) / 2  # sample sd of 1..4 over sqrt(4)
    assert s["Fit"] == pytest.approx((-2.5, se))
    assert s["Abs"] == pytest.approx((2.5, se))
    assert s["RMS"] == pytest.approx((2.0, 0.0))
    assert s["Joint"] == pytest.approx((0.5, 0.0))  # the NaN row is skipped
    one = summarize([{"Fit": -1.0}])
    assert one["Fit"][0] == -1.0 and math.isnan(one["Fit"][1]) and "Abs" not in one


def test_format_mean_se_rounds_like_table_2():
    assert format_mean_se(-0.010712, 0.00031, exponent=-2) == "-1.07 ± 0.03"
    assert format_mean_se(3.1, 1.2) == "3 ± 1"
    assert format_mean_se(8.04, 0.7) == "8.0 ± 0.7"
    assert format_mean_se(123.4, 56.0) == "120 ± 60"
    assert format_mean_se(0.5, 0.0961) == "0.5 ± 0.1"
    assert format_mean_se(2.0, math.nan) == "2 ± n/a"
    assert format_mean_se(math.nan, 1.0) == "n/a"
    assert display_exponent([-0.0107, -0.226, math.nan]) == -2
    assert display_exponent([]) == 0


# ---------------------------------------------------------------------------------------------
# against real results: the kernels' fitness and evaluate / evaluate_folder


@pytest.mark.parametrize("name,variant", [("spider", "CEV"), ("humanoid", "CEL"), ("humanoid", "Static")])
def test_numpy_fit_agrees_with_the_kernels_fitness(name, variant):
    skel = load_skeleton(name)
    sc = random_scene(skel, np.random.default_rng(2), intrinsics=SMALL, device="cpu")
    r = infer(sc.points, skel, variant=variant, budget=2e5, population=16, seed=1, device="cpu")
    m = evaluate(r, sc.points, sc.pose.joints())
    assert m["Fit"] == pytest.approx(r.fitness, rel=1e-4)
    assert m["kernel_fitness"] == r.fitness and m["n_points"] == len(sc.points)
    assert m["Joint"] == pytest.approx(np.mean(np.linalg.norm(r.joint_positions - sc.pose.joints(), axis=1)))
    assert 0 < m["Abs"] <= m["RMS"]
    if variant == "CEL":
        assert np.all(r.link_radius == 0.0)  # evaluated with its own (linear) model


def test_evaluate_folder_pairs_results_with_truth_files(tmp_path):
    spider = load_skeleton("spider")
    data = tmp_path / "data"
    res = tmp_path / "res"
    write_dataset(spider, 2, data, seed=1, intrinsics=SMALL, device="cpu")
    expect = []
    for i in range(2):
        t = load_truth(data / f"{i:04d}_truth.json")
        pts = t.load_points()
        r = infer(pts, spider, variant="Static", population=8, seed=i, device="cpu")
        r.save(res / f"{i:04d}_result.json")
        expect.append(evaluate(r, pts, t))
    (res / "notes.txt").write_text("ignored")
    (res / "0001_cloud_result.json").write_text((res / "0001_result.json").read_text())  # as `warpose infer` names it
    rows = evaluate_folder(res, data)
    assert [row["image"] for row in rows] == [0, 1, 1]
    assert rows[1]["result"].endswith("0001_cloud_result.json")
    for row, e in zip(rows, expect + expect[1:]):
        for k in ("Fit", "Abs", "RMS", "Joint"):
            assert row[k] == pytest.approx(e[k], rel=1e-12)
    # files and folders, a result named otherwise paired by its source's name
    other = tmp_path / "elsewhere" / "pose.json"
    r = InferResult.load(res / "0001_result.json")
    r.source = str(data / "0001_cloud.ply")
    r.save(other)
    rows2 = evaluate_paths([res / "0000_result.json", other, res], data)
    assert [row["image"] for row in rows2] == [0, 1, 0, 1, 1]
    assert rows2[1]["Fit"] == pytest.approx(expect[1]["Fit"], rel=1e-12)
    (tmp_path / "anon.json").write_text(other.read_text().replace("0001_cloud.ply", "cloud.ply"))
    with pytest.raises(InputError, match="cannot tell its image"):
        evaluate_paths([tmp_path / "anon.json"], data)
    (data / "0001_truth.json").unlink()
    with pytest.raises(InputError, match="no truth file"):
        evaluate_folder(res, data)
    with pytest.raises(InputError, match="not found"):
        evaluate_folder(tmp_path / "nothing", data)


def test_symmetric_joint_error_forgives_swapped_legs_and_nothing_else():
    """A spider whose legs are all found one place round has a large Joint but a zero Joint*;
    a pose that is simply off keeps the same error under both."""
    from warpose.metrics import joint_error, joint_error_sym
    from warpose.skeleton import load_skeleton

    skel = load_skeleton("spider")
    sym = skel.joint_symmetries()
    assert sym.shape == (24, 9) and np.array_equal(sym[0], np.arange(9))
    truth = skel.pose(skel.random_genomes(np.random.default_rng(0), 1)[0]).joints()
    swapped = truth.copy()
    swapped[[1, 2]], swapped[[3, 4]] = truth[[3, 4]], truth[[1, 2]]  # legs 0 and 1 trade places
    assert joint_error(swapped, truth) > 0.01
    assert joint_error_sym(swapped, truth, sym) == pytest.approx(0.0, abs=1e-12)
    off = truth + np.array([0.1, 0.0, 0.0])
    assert joint_error_sym(off, truth, sym) == pytest.approx(joint_error(off, truth))
    assert load_skeleton("humanoid").joint_symmetries().shape == (4, 18)  # arms, legs
