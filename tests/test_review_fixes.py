"""The fixes of issue 24's review (item 5), one behaviour each, and the host work of item 4
(sigma once per image, the distinct-point check on a sample, batched host kinematics) that
must leave results unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from warpose.errors import OptionError
from warpose.search import Search, SearchConfig
from warpose.search.model import make_model
from warpose.search.schedule import make_schedule
from warpose.search.state import as_int32
from warpose.skeleton import load_skeleton

MAX_GENERATIONS = int(np.iinfo(np.int32).max)  # the device's generation counter is int32


def _clouds(rng, sizes, centre=(0.0, 2.0, 0.0)):
    return [np.asarray(centre) + rng.normal(size=(n, 3)) * 0.4 for n in sizes]


# ------------------------------------------------------------------------------ d: int32 generation counts


def test_a_huge_budget_gives_generation_limits_that_fit_the_device_counter(rng):
    """At the largest budget and the cheapest generation (population 2, no hill-climbing
    steps, one-point predictors) the schedule's generations would overflow int32: they are
    capped, the device clock holds exactly them, and the schedule stays within the budget."""
    skel = load_skeleton("spider")
    clouds = _clouds(rng, (40,))
    cfg = SearchConfig(budget=1e15, population=2, hill_climb_steps=0, predictor_size=1, n_predictors=2,
                       n_trainers=2, hypotheses=0).validate()
    model = make_model(skel, clouds, cfg, "cpu")
    sched = make_schedule(model, cfg)
    assert 0 < int(sched.limit.max()) <= MAX_GENERATIONS
    assert np.all(sched.total() <= cfg.budget)
    search = Search(skel, clouds, cfg, "cpu")
    np.testing.assert_array_equal(search.state.clock.limit.numpy(), search.schedule.limit)


def test_counts_beyond_int32_are_refused_not_wrapped():
    """A generation count beyond the device's int32 counter raises OptionError (it would wrap
    round to a negative limit, and the image would silently not run)."""
    assert as_int32([0, MAX_GENERATIONS], "generations").tolist() == [0, MAX_GENERATIONS]
    with pytest.raises(OptionError, match="32-bit"):
        as_int32([MAX_GENERATIONS + 1], "generations")
    with pytest.raises(OptionError):
        as_int32([-1], "generations")


# ------------------------------------------------------------------------------ e: the ablation's records


def test_the_ablation_json_records_the_budget_each_row_ran_with(tmp_path):
    """``benchmarks/ablation.py --budget B --json``: every row's recorded configuration and
    every image's recorded budget are B (not the configuration's default), and the
    evaluations spent stay within it."""
    import importlib.util
    import json
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "ablation", Path(__file__).resolve().parents[1] / "benchmarks" / "ablation.py")
    ablation = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ablation)
    cam = tmp_path / "camera.json"
    cam.write_text(json.dumps({"width": 96, "height": 72, "fx": 80.0, "fy": 80.0, "cx": 47.5, "cy": 35.5}))
    out = tmp_path / "ablation.json"
    budget = 2e6
    ablation.main(["--skeleton", "spider", "--budget", str(budget), "--images", "1", "--device", "cpu",
                   "--row", "population=16,hypotheses=0", "--intrinsics", str(cam), "--json", str(out)])
    report = json.loads(out.read_text())
    assert report["budget"] == budget
    (row,) = report["rows"]
    assert row["config"]["budget"] == budget
    assert row["budget"] == [budget]
    assert 0 < row["evals"][0] <= budget


# ------------------------------------------------------------------------------ a: a stream per predictor round


def test_no_two_predictor_rounds_of_an_image_draw_the_same_stream(rng, monkeypatch):
    """The start's predictor rounds and those of generations 0 and 1 each pair the predictors
    differently (a round's pairing is a pure function of its stream: equal pairings of 16
    predictors by chance have odds of about 1e-13), for every image of the batch."""
    from warpose.search import step as st

    skel = load_skeleton("spider")
    clouds = _clouds(rng, (200, 150))
    cfg = SearchConfig(variant="CEV", budget=1e5, population=16, n_predictors=16, predictor_size=8, initial_predictor_rounds=4,
                       predictor_every=1500.0, hypotheses=0, seed=3).validate()
    search = Search(skel, clouds, cfg, "cpu")
    assert search.schedule.predictor_rounds >= 2 and search.schedule.evolve_every == 1
    pairings = []
    score = st.score_predictors

    def spy(model, state, policy, caps, rows, subsets, out, clock=None):
        if subsets is state.children:  # a predictor round: its children are made
            pairings.append(state.child_parent.numpy().copy())
        return score(model, state, policy, caps, rows, subsets, out, clock=clock)

    monkeypatch.setattr(st, "score_predictors", spy)
    search.start()
    search.generation(0)
    search.generation(1)
    assert len(pairings) == 4 + 2 * search.schedule.predictor_rounds
    for b in range(len(clouds)):
        seen = [p[b].tobytes() for p in pairings]
        assert len(set(seen)) == len(seen), f"image {b}: two rounds drew the same pairing"


# ------------------------------------------------------------------------------ b: the Feistel rounds' own stream


def _feistel_on_the_callers_substreams(i: int, n: int, key: int) -> int:
    """The pairing as it was: Feistel rounds drawn from sub-streams 4 x + r of ``key`` itself,
    the sub-streams the pair and child keys are also drawn from."""
    from warpose.search import streams as rs

    h = rs.half_bits(n)
    mask = (1 << h) - 1
    x = int(i)
    while True:
        left, right = x >> h, x & mask
        for r in range(4):
            left, right = right, left ^ (int(rs.key_of(key, right * 4 + r)) & mask)
        x = (left << h) | right
        if x < n:
            return x


def test_the_feistel_permutation_draws_apart_from_the_pair_and_child_keys(device):
    """The device's permutation is not the one its caller's own sub-streams would give (it
    was: its round values were the pair keys), and the values its rounds draw share nothing
    with the pair and child keys of a predictor round (Q = 8) or an offspring launch (P = 64)."""
    import warp as wp

    from warpose.kernels import random as krand
    from warpose.search import streams as rs

    @wp.kernel
    def perm(n: int, bits: int, key: wp.uint32, out: wp.array[wp.int32]):
        i = wp.tid()
        out[i] = krand.permute(i, n, bits, key)

    n = 64
    for key in (3, 99991, 123456789):
        out = wp.zeros(n, dtype=wp.int32, device=device)
        wp.launch(perm, dim=n, inputs=[n, rs.half_bits(n), wp.uint32(key)], outputs=[out], device=device)
        got = out.numpy().tolist()
        assert sorted(got) == list(range(n))
        assert got != [_feistel_on_the_callers_substreams(i, n, key) for i in range(n)]
    for n in (8, 64):
        h = rs.half_bits(n)
        for key in (3, 99991):
            rounds = {int(v) for v in rs.key_of(rs.permute_key(key), np.arange(4 << h))}
            pairs = {int(v) for v in rs.key_of(key, np.arange(n // 2))}
            children = {int(v) for v in rs.key_of(key, 1 + n + np.arange(n))}
            assert not rounds & (pairs | children)


# ------------------------------------------------------------------------------ c: one numeric path for the elite


def _eq1_64(skel, genome, points) -> float:
    """Float64 Eq. 1 of one genome on a cloud (warpose.geometry64, the kernels' reference)."""
    from warpose import geometry64 as g64

    pose = skel.pose(genome)
    a, b = pose.segments()
    d = g64.surface_distances(points, a, b, pose.radius, mask=skel.table.geometric)
    c = g64.collision_count(a, b, pose.radius, skel.table.pairs)
    return g64.fitness_from_distances(d, g64.cloud_sigma(points), skel.epsilon, c)


def test_the_elite_fitness_is_its_full_cloud_score_after_every_generation(rng):
    """After every generation (the population's best offered to the elite, the elite
    polished, trainers refreshed) the elite's fitness is exactly the full-cloud score
    (forward kinematics and full_fitness_*) of the elite's genome, the one path every
    candidate of the elite is scored by, and equals the float64 reference to 1e-5."""
    from warpose.search.score import score_poses

    skel = load_skeleton("spider")
    clouds = _clouds(rng, (300, 220), centre=(0.0, 0.6, 0.0))
    clouds = [0.3 * (c - c.mean(axis=0)) + [0.0, 0.6, 0.0] for c in clouds]
    cfg = SearchConfig(budget=3e5, population=16, polish_fraction=0.2, hypotheses=0, seed=4).validate()
    search = Search(skel, clouds, cfg, "cpu")
    assert search.schedule.polish_rate.min() > 0
    search.start()
    for g in range(search.schedule.generations):
        search.generation(g)
        elite = search.state.elite_genome.numpy()
        fit = search.state.elite_fitness.numpy()[:, 0].astype(np.float64)
        exact = score_poses(skel, clouds, elite, "cpu")[0][:, 0]
        np.testing.assert_array_equal(fit, exact, err_msg=f"generation {g}")
        want = [_eq1_64(skel, elite[b, 0].astype(np.float64), clouds[b]) for b in range(len(clouds))]
        np.testing.assert_allclose(fit, want, rtol=1e-5, err_msg=f"generation {g}")


# ------------------------------------------------------------------------------ item 4: host work, results unchanged


def _spider_clouds(rng, n_clouds=3, n=400):
    """Clouds of points along the core segments of random spider poses (NumPy only)."""
    skel = load_skeleton("spider")
    out = []
    for k in range(n_clouds):
        g = skel.random_genomes(rng, 1, np.zeros((1, 3)))[0]
        g[0:3] = (0.0, 0.8, 0.0)
        pose = skel.pose(g)
        a, b = pose.segments()
        t = rng.random((n, 1))
        link = rng.integers(0, skel.n_links, size=n)
        out.append(a[link] + t * (b[link] - a[link]) + rng.normal(scale=0.01, size=(n, 3)))
    return skel, out


def test_infer_batch_computes_each_clouds_sigma_once_and_reports_it(rng, monkeypatch):
    """sigma of Eq. 1 is computed once per cloud (at validation) and carried into the search
    and the results; the reported sigma is the cloud's."""
    import warpose
    from warpose import api, geometry64
    from warpose.io import clouds as io_clouds
    from warpose.search import model as search_model

    skel, clouds = _spider_clouds(rng)
    calls = []

    def counting(points):
        calls.append(len(points))
        return geometry64.cloud_sigma(points)

    for mod in (api, io_clouds, search_model):
        monkeypatch.setattr(mod, "cloud_sigma", counting)
    res = warpose.infer_batch(clouds, skel, budget=3e5, population=16, device="cpu", seed=2)
    assert len(calls) == len(clouds)
    for r, c in zip(res, clouds):
        assert r.sigma == geometry64.cloud_sigma(c)


def test_results_and_hypotheses_are_posed_in_batches_equal_to_posing_each_alone(rng, monkeypatch):
    """infer_batch poses its results and their hypotheses by batched float64 forward
    kinematics (no genome posed alone), and every recorded link and joint equals posing that
    genome alone to 1e-12 (NumPy's vectorised sine and cosine may differ from the scalar
    ones in the last bit)."""
    import warpose
    from warpose.skel.model import Skeleton

    skel, clouds = _spider_clouds(rng)
    alone = []
    pose = Skeleton.pose

    def counting(self, genome):
        if np.ndim(genome) == 1:
            alone.append(1)
        return pose(self, genome)

    monkeypatch.setattr(Skeleton, "pose", counting)
    res = warpose.infer_batch(clouds, skel, budget=3e5, population=16, device="cpu", seed=2)
    assert not alone
    monkeypatch.setattr(Skeleton, "pose", pose)
    assert any(r.hypotheses for r in res)
    for r in res:
        one = skel.pose(r.genome)
        for got, want in ((r.link_origin, one.origin), (r.link_rotation, one.rotation), (r.link_length, one.length),
                          (r.link_radius, one.radius), (r.joint_positions, one.joints())):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
        for h in r.hypotheses:
            np.testing.assert_allclose(np.asarray(h["joint_positions"]), skel.pose(np.asarray(h["genome"])).joints(),
                                       rtol=1e-12, atol=1e-14)


def test_a_batched_pose_row_is_the_pose_of_that_genome_alone(rng):
    """Pose.at((b, i)) of a (B, n, G) forward kinematics is the pose of genome (b, i) alone
    (to 1e-12: vectorised and scalar sines may differ in the last bit)."""
    skel = load_skeleton("humanoid")
    g = skel.random_genomes(rng, 12, rng.normal(size=(50, 3)))
    batch = skel.pose(g.reshape(3, 4, -1))
    for b in range(3):
        for i in range(4):
            one, row = skel.pose(g[4 * b + i]), batch.at((b, i))
            for f in ("origin", "rotation", "length", "radius", "root_pos", "root_quat"):
                assert getattr(row, f).shape == getattr(one, f).shape
                np.testing.assert_allclose(getattr(row, f), getattr(one, f), rtol=1e-12, atol=1e-14)


def test_the_sampled_distinct_point_check_decides_as_the_exact_count(rng, monkeypatch):
    """check_spread refuses a cloud exactly when it has fewer distinct float32 points than
    asked (also when a duplicate-heavy sample hides enough of them), naming the exact count;
    a cloud of distinct points passes on a sample, without hashing the whole cloud."""
    from warpose.errors import InputError
    from warpose.io import clouds as io_clouds

    base = rng.normal(size=(300, 3))
    cases = [
        base,
        np.repeat(base[:40], 500, axis=0),  # 40 distinct in 20,000 rows
        np.concatenate([np.repeat(base[:1], 30000, axis=0), base[:70]]),  # enough, but not in any sample
        np.concatenate([np.repeat(base[:1], 30000, axis=0), base[:50]]),  # 51 distinct
    ]
    for cloud in cases:
        exact = len(np.unique(cloud.astype(np.float32), axis=0))
        for need in (2, 64, 100):
            if exact < need:
                with pytest.raises(InputError, match=f"only {exact} distinct"):
                    io_clouds.check_spread(cloud, min_distinct=need)
            else:
                io_clouds.check_spread(cloud, min_distinct=need)
    sizes = []
    bound = io_clouds._distinct_lower_bound

    def spy(a32):
        sizes.append(len(a32))
        return bound(a32)

    monkeypatch.setattr(io_clouds, "_distinct_lower_bound", spy)
    big = rng.normal(size=(200_000, 3))
    sigma = io_clouds.check_spread(big, min_distinct=64)
    assert sizes and max(sizes) < len(big) // 10
    assert sigma == pytest.approx(float(np.sqrt(np.mean(np.sum((big - big.mean(axis=0)) ** 2, axis=1)))), rel=1e-12)


def test_the_hill_climb_kernels_are_made_on_the_calling_thread(rng, monkeypatch):
    """A hill-climb cut into several CPU launches makes its kernels before the threads start
    (Warp's code generation, Python's ast, is not safe in several threads at once)."""
    import threading

    from warpose.search import step as st
    from warpose.search.harness import KernelHarness

    skel = load_skeleton("spider")
    clouds = _clouds(rng, (120,))
    sc = KernelHarness(skel, clouds, "cpu", 32)
    sc.policy.threads = 2
    assert len(sc.policy.split_rows(32)) == 2
    made = []
    make = st.hill_climb_kernel

    def spy(*args, **kwargs):
        made.append(threading.current_thread() is threading.main_thread())
        return make(*args, **kwargs)

    monkeypatch.setattr(st, "hill_climb_kernel", spy)
    sc.upload(np.stack([skel.random_genomes(rng, 32, clouds[0])]))
    sc.hill_climb(32, rng.integers(0, 120, size=(1, 16)), 2)
    assert made and all(made)
