"""The symmetric-candidate arbitration and the starts read from the cloud (issue 23, items 2
and 3): the images of a pose, the arbitration's effect on a search that starts mirrored, and
where cloud-read starts put the root."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_search import humanoid_cloud, sample_surface  # noqa: E402

from warpose import metrics  # noqa: E402
from warpose.errors import OptionError  # noqa: E402
from warpose.quat import quat_rotate  # noqa: E402
from warpose.search import SearchConfig, run_search  # noqa: E402
from warpose.search.model import arbitration_images, symmetric_images  # noqa: E402
from warpose.search.schedule import ARBITRATE_FIRST  # noqa: E402
from warpose.search.starts import cloud_starts, principal_axes  # noqa: E402
from warpose.skeleton import load_skeleton  # noqa: E402


def _fitness64(skel, genome, points) -> float:
    pose = skel.pose(genome)
    a, b = pose.segments()
    return metrics.pose_metrics(points, skel, a, b, pose.radius)["Fit"]


@pytest.mark.parametrize("name", ["humanoid", "spider"])
def test_images_keep_the_centre_and_the_relabelling_is_an_involution(name, rng):
    """Every image of a pose keeps the mean of its joints where it was; the left/right
    relabelling applied twice gives the pose back; upside down points the root's vertical the
    other way."""
    skel = load_skeleton(name)
    maps, turns = arbitration_images(skel)
    assert np.array_equal(maps[0], np.arange(skel.n_genome)) and np.allclose(turns[0], [0, 0, 0, 1])
    g = skel.random_genomes(rng, 3)
    imgs = symmetric_images(skel, g, maps, turns)  # (3, T, G)
    assert imgs.shape == (3, len(maps), skel.n_genome)
    c0 = skel.pose(g).joints().mean(axis=-2)
    c = skel.pose(imgs).joints().mean(axis=-2)
    np.testing.assert_allclose(c[:, 1:], np.broadcast_to(c0[:, None], c[:, 1:].shape), atol=0.35)  # turns move joints
    np.testing.assert_allclose(imgs[:, 0], g, atol=1e-12)
    twice = symmetric_images(skel, imgs[:, 1], maps[1:2], turns[1:2])[:, 0]
    np.testing.assert_allclose(twice, g, atol=1e-9)
    up = quat_rotate(g[:, 3:7] / np.linalg.norm(g[:, 3:7], axis=1, keepdims=True), np.array([0.0, 0.0, 1.0]))
    flipped = [t for t in range(len(turns)) if np.allclose(turns[t], [1, 0, 0, 0])]
    assert flipped
    q = imgs[:, flipped[0], 3:7]
    up_f = quat_rotate(q / np.linalg.norm(q, axis=1, keepdims=True), np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(np.sum(up * up_f, axis=1), -1.0, atol=1e-9)


def test_arbitration_returns_the_truth_from_a_mirrored_start(device):
    """A search whose every start is the left/right relabelling of the true pose, with every
    move of the search off (no steps, mutation, recombination or polish) so that only the
    arbitration can leave it: with the arbitration the result is the truth's fitness (less a
    float32 margin); without it the result stays the mirrored pose's."""
    skel, truth, cloud = humanoid_cloud(seed=23, n=1500)
    maps, turns = arbitration_images(skel)
    mirrored = symmetric_images(skel, truth[None], maps[1:2], turns[1:2])[0, 0]
    f_truth, f_mirror = _fitness64(skel, truth, cloud), _fitness64(skel, mirrored, cloud)
    assert f_mirror < f_truth - 0.01, (f_mirror, f_truth)
    P = 16
    start = np.repeat(mirrored[None, None], P, axis=1)
    out = {}
    for arb in (0, 4):
        cfg = SearchConfig(budget=3e6, population=P, seed=3, arbitrate=arb, mutation=0.0, recombination=0.0,
                           exchange=0.0, half_turn=0.0, hill_climb_steps=0, polish_fraction=0.0, local_steps=0)
        res = run_search(skel, [cloud], cfg, device, initial=start)
        assert res.generations > ARBITRATE_FIRST
        out[arb] = res.fitness[0]
        assert res.evals[0] == res.planned_evals[0] <= 3e6
    assert out[4] >= f_truth - 2e-3, out
    assert out[0] <= f_mirror + 2e-3, out


def test_cloud_starts_put_the_root_inside_the_cloud_and_use_both_signs_of_its_axes():
    """Cloud-read starts: every root within the cloud's bounding box (grown by its spread), and
    the four sign patterns of the principal axes among the starts."""
    skel = load_skeleton("humanoid")
    rng = np.random.default_rng(5)
    g = skel.random_genomes(rng, 1)[0]
    cloud = sample_surface(skel, g, 2000, rng)
    starts = cloud_starts(skel, cloud, 8, np.random.default_rng(1), jitter=0.0)
    c, axes = principal_axes(cloud)
    spread = np.sqrt(np.mean(np.sum((cloud - c) ** 2, axis=1)))
    lo, hi = cloud.min(0) - spread, cloud.max(0) + spread
    assert np.all((starts[:, :3] >= lo) & (starts[:, :3] <= hi))
    rest = skel.pose(skel.neutral_genome()).joints()
    _, raxes = principal_axes(rest)
    major = quat_rotate(starts[:, 3:7], np.broadcast_to(raxes[0], (8, 3)))
    signs = np.sign(major @ axes[0])
    assert set(signs.tolist()) == {-1.0, 1.0}
    np.testing.assert_allclose(np.abs(major @ axes[0]), 1.0, atol=1e-9)
    # the start's rest-pose centre sits on the cloud's centre (jitter 0 keeps the position jitter)
    centre = skel.pose(np.concatenate([starts[:, :7], np.broadcast_to(skel.neutral_genome()[7:], (8, skel.n_genome - 7))],
                                      axis=1)).joints().mean(axis=1)
    assert np.all(np.linalg.norm(centre - c, axis=1) <= 0.5 * spread)


def test_cloud_starts_change_only_the_roots_of_their_share(device, rng):
    """With cloud_starts = 0.5, the first half of the initial population differs from the
    paper's draw in the root slots alone; the rest is the paper's draw."""
    from warpose.search import Search

    skel = load_skeleton("spider")
    g = skel.random_genomes(rng, 1)[0]
    cloud = sample_surface(skel, g, 500, rng)
    a = Search(skel, [cloud], SearchConfig(budget=1e6, population=16, seed=2), device).state.genome.numpy()
    b = Search(skel, [cloud], SearchConfig(budget=1e6, population=16, seed=2, cloud_starts=0.5),
               device).state.genome.numpy()
    np.testing.assert_array_equal(a[:, 8:16], b[:, 8:16])
    np.testing.assert_array_equal(a[:, :8, 7:], b[:, :8, 7:])
    assert not np.allclose(a[:, :8, :7], b[:, :8, :7])


def test_default_streams_follow_the_image_not_its_place(device, rng):
    """By default each image's stream is keyed on its own points: two different clouds of a
    batch get different keys, the same cloud gets the same key in any batch and place."""
    from warpose.search.model import make_images

    skel = load_skeleton("spider")
    a = sample_surface(skel, skel.random_genomes(rng, 1)[0], 300, rng)
    b = sample_surface(skel, skel.random_genomes(rng, 1)[0], 400, rng)
    k_ab = make_images([a, b], device, seed=1)[0].key.numpy()
    k_ba = make_images([b, a], device, seed=1)[0].key.numpy()
    k_a = make_images([a], device, seed=1)[0].key.numpy()
    assert k_ab[0] != k_ab[1]
    assert k_ab[0] == k_ba[1] == k_a[0] and k_ab[1] == k_ba[0]
    assert make_images([a], device, seed=2)[0].key.numpy()[0] != k_a[0]
    assert make_images([a, a], device, seed=1, streams=[0, 1])[0].key.numpy().tolist() != k_ab.tolist()


def test_an_upside_down_start_comes_back_upright(device):
    """A search started upside down (every start the truth turned half a turn about its local
    X), with every move of the search off (CHV, no steps: no immigrant either): the first arbitration (after 16 generations)
    returns the upright pose (the truth's fitness less a float32 margin, the root's vertical
    the truth's); without arbitration the result stays upside down."""
    skel, truth, cloud = humanoid_cloud(seed=29, n=1500)
    maps, turns = arbitration_images(skel)
    flip = [t for t in range(len(turns)) if np.allclose(turns[t], [1, 0, 0, 0])][0]
    upside = symmetric_images(skel, truth[None], maps[flip:flip + 1], turns[flip:flip + 1])[0, 0]
    f_truth, f_flip = _fitness64(skel, truth, cloud), _fitness64(skel, upside, cloud)
    assert f_flip < f_truth - 0.01, (f_flip, f_truth)
    P = 16
    start = np.repeat(upside[None, None], P, axis=1)
    z = np.array([0.0, 0.0, 1.0])
    up_truth = quat_rotate(truth[3:7] / np.linalg.norm(truth[3:7]), z)
    out = {}
    for arb in (0, 4):
        cfg = SearchConfig(variant="CHV", budget=6e5, population=P, seed=3, arbitrate=arb, hill_climb_steps=0,
                           polish_fraction=0.0, local_steps=0)
        res = run_search(skel, [cloud], cfg, device, initial=start)
        assert res.generations > ARBITRATE_FIRST
        assert res.evals[0] == res.planned_evals[0] <= 6e5
        q = res.genome[0, 3:7]
        out[arb] = (res.fitness[0], float(quat_rotate(q / np.linalg.norm(q), z) @ up_truth))
    assert out[4][0] >= f_truth - 2e-3 and out[4][1] > 0.95, out
    assert out[0][0] <= f_flip + 2e-3 and out[0][1] < 0, out


def test_retargeting_brings_the_relabelled_turned_image_near_the_body_it_means(rng):
    """search.retarget: a body facing the wrong way (the rigid relabel-and-half-turn image of a
    random pose) is turned back by the same image, but rigidly its limbs bend the mirrored way;
    re-fitted to the base's relabelled joints, the image's joints come at least twice as near
    the pose the relabelling means, within the bounds, and never farther from their targets."""
    from warpose.search.retarget import relabelled_joints, retarget, retarget_rows

    skel = load_skeleton("humanoid")
    maps, turns = arbitration_images(skel)
    rows = retarget_rows(maps, turns)
    assert len(rows) == 1 and np.allclose(turns[rows[0]], [0, 0, 1, 0])  # relabelled and half a turn
    t = int(rows[0])
    perm = relabelled_joints(skel, maps[t])
    assert sorted(perm) == list(range(skel.n_links + 1)) and np.array_equal(perm[perm], np.arange(len(perm)))
    assert not np.array_equal(perm, np.arange(len(perm)))  # the arms and legs change sides
    truth = skel.random_genomes(rng, 6)
    backwards = symmetric_images(skel, truth, maps[t:t + 1], turns[t:t + 1])[:, 0]  # facing the other way
    rigid = symmetric_images(skel, backwards, maps[t:t + 1], turns[t:t + 1])[:, 0]
    target = skel.pose(backwards).joints()[:, perm]
    fitted = retarget(skel, rigid, target, iterations=16)

    def err(g, to):
        return np.mean(np.linalg.norm(skel.pose(g).joints() - to, axis=-1), axis=-1)

    e_rigid, e_fit = err(rigid, target), err(fitted, target)
    assert np.all(e_fit <= e_rigid + 1e-12)
    assert np.mean(e_fit) <= 0.5 * np.mean(e_rigid), (e_rigid, e_fit)
    assert np.all((fitted[:, 7:] >= 0) & (fitted[:, 7:] <= 1)) and np.array_equal(fitted[:, :7], rigid[:, :7])


def test_the_trunk_is_the_branching_links_and_the_first_link_of_each_limb():
    from warpose.search.starts import trunk_links

    h = load_skeleton("humanoid")
    assert [h.link_names[i] for i in trunk_links(h)] == ["pelvis", "torso", "head", "clavicle_l", "clavicle_r",
                                                         "hip_l", "hip_r"]
    s = load_skeleton("spider")
    assert [s.link_names[i] for i in trunk_links(s)] == [f"upper_{k}" for k in range(len(s.link_names) // 2)]


def test_trunk_starts_are_counted_in_the_budget_and_the_device_count_agrees(device, rng):
    """A search with trunk-fitted starts spends the fit's evaluations (trunk_start_cost, from
    the start) and the device's count equals the schedule's; the share's rows differ from the
    paper's draw in the root slots alone."""
    from warpose.search import Search
    from warpose.search.starts import trunk_start_cost

    skel = load_skeleton("humanoid")
    _, _, cloud = humanoid_cloud(5, 600)
    cfg = SearchConfig(budget=3e6, population=16, seed=2, cloud_starts=0.5, cloud_start_fit="trunk")
    s = Search(skel, [cloud], cfg, device)
    assert int(s.schedule.start_cost[0]) == trunk_start_cost(len(cloud)) > 0
    assert int(s.state.evals.numpy()[0]) == trunk_start_cost(len(cloud))
    a = Search(skel, [cloud], SearchConfig(budget=3e6, population=16, seed=2, cloud_starts=0.5), device)
    np.testing.assert_array_equal(s.state.genome.numpy()[:, :8, 7:], a.state.genome.numpy()[:, :8, 7:])
    out = run_search(skel, [cloud], cfg, device)
    assert out.evals[0] == out.planned_evals[0] <= 3e6
    with pytest.raises(OptionError, match="cloud start fit must be one of axes, trunk"):
        SearchConfig(cloud_start_fit="pca").validate()


@pytest.mark.slow
def test_trunk_starts_find_the_roots_orientation_on_80_percent_of_32_synthetic_humanoids():
    """Issue 23's must-show: on the 32 standard synthetic humanoid scenes, among 32 trunk-fitted
    starts one is within 30 degrees of the truth's root orientation on at least 80 % of the
    images, and every start's root lies within the cloud's box (5 cm of slack). (The principal
    axes reach 13 of 32, benchmarks/cloud_starts_check.py --fit axes.)"""
    from warpose import synth
    from warpose.quat import quat_angle
    from warpose.search.starts import trunk_starts

    skel = load_skeleton("humanoid")
    hits = 0
    for i in range(32):
        sc = synth.random_scene(skel, np.random.default_rng([7, i]), intrinsics="paper", device="cpu")
        starts = trunk_starts(skel, sc.points, 32, np.random.default_rng(i))
        lo, hi = sc.points.min(0) - 0.05, sc.points.max(0) + 0.05
        assert np.all((starts[:, :3] >= lo) & (starts[:, :3] <= hi)), i
        hits += bool(np.degrees(quat_angle(starts[:, 3:7], sc.genome[3:7])).min() <= 30)
    assert hits >= 26, hits  # 80 % of 32 is 25.6
