"""Search: the parallel hill-climbing kernel (kernels/search.py through KernelHarness.hill_climb),
the device-resident search's budget, determinism and batch independence, and end-to-end
inference through ``warpose.infer`` (Algorithm 1 and its variants)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import warp as wp

import warpose
from warpose.errors import OptionError
from warpose import metrics
from warpose.search import Search, SearchConfig, run_search
from warpose.search.model import cloud_sigma
from warpose.search.harness import KernelHarness
from warpose.search.score import score_poses
from warpose.skeleton import load_skeleton


# ---------------------------------------------------------------------------------------------
# helpers


def sample_surface(skel, genome, n, rng) -> np.ndarray:
    """n points uniformly on the capsule surfaces of one posed skeleton (float64)."""
    pose = skel.pose(genome)
    a, b = pose.segments()
    r = pose.radius
    h = np.linalg.norm(b - a, axis=1)
    area = 2 * np.pi * r * h + 4 * np.pi * r**2
    area[~skel.table.geometric] = 0.0
    links = rng.choice(skel.n_links, size=n, p=area / area.sum())
    out = np.empty((n, 3))
    for i, k in enumerate(links):
        ax = (b[k] - a[k]) / h[k] if h[k] > 0 else np.array([0.0, 0.0, 1.0])
        if rng.random() < 2 * np.pi * r[k] * h[k] / area[k]:  # cylinder
            d = np.cross(ax, rng.normal(size=3))
            out[i] = a[k] + rng.random() * (b[k] - a[k]) + r[k] * d / np.linalg.norm(d)
        else:  # one of the two hemispheres
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            out[i] = (a[k] if d @ ax < 0 else b[k]) + r[k] * d
    return out


def _set_rotation(skel, g, link, i, value):
    """Set the genome parameter of rotation i of ``link`` (in [0, 1] along its range)."""
    t = skel.table
    k = skel.link_names.index(link)
    slots = [s for s in t.rot_slot[t.rot_start[k]: t.rot_start[k + 1]] if s >= 0]
    g[slots[i]] = value


def humanoid_cloud(seed: int = 5, n: int = 3000):
    """A known, asymmetric humanoid pose (left arm raised forward, right arm down with the
    elbow bent, left leg straight, right leg flexed at hip and knee; other parameters at
    mid-range), root (hips) at (0, 3, 0), with n points sampled on its capsule surfaces.
    (An asymmetric pose: the mirror-symmetric mid-range pose has equally good fits with
    left and right exchanged, which the joint error would count as wrong.)"""
    rng = np.random.default_rng(seed)
    skel = load_skeleton("humanoid")
    g = skel.rest_genome()
    g[0:3] = (0.0, 3.0, 0.0)
    for link, i, v in [("upper_arm_l", 0, 0.68), ("upper_arm_l", 1, 0.118), ("forearm_l", 0, 0.1),
                       ("upper_arm_r", 0, 0.27), ("upper_arm_r", 1, 0.2), ("forearm_r", 0, 0.6),
                       ("thigh_l", 0, 0.2), ("shin_l", 0, 0.05), ("thigh_r", 0, 0.5), ("shin_r", 0, 0.5)]:
        _set_rotation(skel, g, link, i, v)
    return skel, g, sample_surface(skel, g, n, rng)


def joint_error(skel, genome_a, genome_b) -> float:
    """Mean joint distance error (Section 4.3) between two genomes of one skeleton [m]."""
    return float(np.linalg.norm(skel.pose(genome_a).joints() - skel.pose(genome_b).joints(), axis=1).mean())


def climb_setup(device, rng, M=24, K=48, preset="humanoid"):
    """Two images x M random individuals (parameters at the bounds too) and one predictor each."""
    skel = load_skeleton(preset)
    clouds = [rng.normal(size=(400, 3)) * 0.4 + [0, 3, 0], rng.normal(size=(250, 3)) * 0.3]
    pop = KernelHarness(skel, clouds, device, M, seed=3)
    g = np.stack([skel.random_genomes(rng, M, c) for c in clouds])
    edge = rng.random(g[:, :, 7:].shape)  # parameters at the bounds, to exercise the clamp
    g[:, :, 7:][edge < 0.15] = 0.0
    g[:, :, 7:][edge > 0.85] = 1.0
    subset = np.stack([rng.integers(0, len(c), size=K) for c in clouds]).astype(np.int32)
    return skel, clouds, pop, g.astype(np.float32).astype(np.float64), subset


def eq1_ref(skel, genome, points) -> float:
    """Float64 Eq. 1 of one genome on a cloud (warpose.metrics)."""
    pose = skel.pose(genome)
    a, b = pose.segments()
    d = metrics.surface_distances(points, a, b, pose.radius, mask=skel.table.geometric)
    c = metrics.collision_count(a, b, pose.radius, skel.table.pairs)
    return metrics.fitness_from_distances(d, cloud_sigma(points), skel.epsilon, c)


def assert_eq1(value, genome, skel, points) -> None:
    """A reported fitness is Eq. 1 of the genome on the cloud: within 1e-5 relative of the
    float64 reference, or (for a near-perfect fit, where the float32 geometry's rounding is all
    that is left) within a mean distance error of a quarter of float32's spacing at the cloud's
    scale: d ln(1 + d / sigma) / dd <= 1 / sigma, so that error moves Eq. 1 by at most
    0.25 eps32 R / sigma (R the largest coordinate [m])."""
    ref = eq1_ref(skel, genome, points)
    pts = np.asarray(points, dtype=np.float64)
    floor = 0.25 * np.finfo(np.float32).eps * float(np.max(np.abs(pts))) / cloud_sigma(pts)
    assert abs(value - ref) <= max(1e-5 * abs(ref), floor), (value, ref, floor)


# ---------------------------------------------------------------------------------------------
# hill-climbing


@pytest.mark.parametrize("preset", ["humanoid", "spider"])
def test_hill_climb_never_lowers_fitness_and_reports_a_fresh_evaluation(device, rng, preset):
    """After S steps every individual's fitness is no lower than its start's and equals a
    fresh evaluation of the genome it returns on the same predictor."""
    skel, clouds, pop, g, subset = climb_setup(device, rng, preset=preset)
    M = g.shape[1]
    pop.upload(g)
    before = pop.score_subsets(M, subset[:, None, :])[:, :, 0]
    out, fit = pop.hill_climb(M, subset, 12)
    assert np.all(fit >= before - 1e-6)
    assert np.mean(fit > before + 1e-6) > 0.5, "hardly any step was accepted"
    fresh = pop.score_subsets(M, subset[:, None, :])[:, :, 0]
    np.testing.assert_allclose(fit, fresh, atol=2e-5, rtol=2e-5)


def test_hill_climb_keeps_parameters_in_bounds_and_quaternion_unit(device, rng):
    skel, clouds, pop, g, subset = climb_setup(device, rng)
    pop.upload(g)
    out, _ = pop.hill_climb(g.shape[1], subset, 40)
    assert np.all(out[:, :, 7:] >= 0.0) and np.all(out[:, :, 7:] <= 1.0)
    np.testing.assert_allclose(np.linalg.norm(out[:, :, 3:7], axis=2), 1.0, atol=1e-5)


def test_hill_climb_changes_one_node_per_accepted_step(device, rng):
    """A single step changes the slots of at most one node (Section 3.3's node-local steps)."""
    skel, clouds, pop, g, subset = climb_setup(device, rng, M=64)
    ns = skel.table.node_start
    pop.upload(g)
    out, _ = pop.hill_climb(64, subset, 1)
    changed = out != g
    nodes = [[changed[b, i, ns[n]: ns[n + 1]].any() for n in range(skel.n_links + 1)] for b in range(2) for i in range(64)]
    counts = np.sum(nodes, axis=1)
    assert counts.max() == 1 and counts.sum() > 5


def test_hill_climb_same_streams_same_genomes(device, rng):
    """The same genomes, predictor and generation give identical results; another generation
    draws other steps."""
    skel, clouds, pop, g, subset = climb_setup(device, rng)
    res = []
    for gen in (0, 0, 1):
        pop.upload(g)
        res.append(pop.hill_climb(g.shape[1], subset, 8, generation=gen)[0])
    np.testing.assert_array_equal(res[0], res[1])
    assert not np.array_equal(res[0], res[2])


def test_hill_climb_counts_steps_plus_one_times_k(device, rng):
    """Scoring and S steps of n individuals on K points add exactly n (S + 1) K evaluations."""
    skel, clouds, pop, g, subset = climb_setup(device, rng, K=30)
    pop.upload(g)
    for n, steps in ((24, 5), (7, 0), (1, 13)):
        before = pop.evals.copy()
        pop.hill_climb(n, subset, steps)
        np.testing.assert_array_equal(pop.evals - before, [n * (steps + 1) * 30] * 2)


def test_hill_climb_leaves_rows_beyond_n_alone(device, rng):
    skel, clouds, pop, g, subset = climb_setup(device, rng)
    pop.upload(g)
    pop.hill_climb(10, subset, 6)
    rest = pop.genome.numpy()[:, 10:]
    np.testing.assert_array_equal(rest, g[:, 10:].astype(np.float32))


def test_hill_climb_builds_and_loads_every_copy_before_the_cpu_threads_start(rng, monkeypatch):
    """On the CPU the hill-climb is cut into one launch per thread, each on its own copy of the
    kernel: every copy is built in the calling thread and its module loaded before the threads
    start (building parses kernel source, and Python 3.11's AST recursion counter is not
    thread-safe: CPython issue 106905)."""
    import threading

    from warpose.kernel_cache import _loaded
    from warpose.search import step as st

    skel, clouds, pop, g, subset = climb_setup("cpu", rng, M=24)
    pop.policy.threads = 2
    assert len(pop.policy.split_rows(24)) == 2
    built, checked = [], []
    real_kernel, real_parallel = st.hill_climb_kernel, pop.policy.parallel

    def kernel(*args):
        built.append((threading.current_thread() is threading.main_thread(), args))
        return real_kernel(*args)

    def parallel(fns):
        dev = pop.policy.device
        checked.append([_loaded(real_kernel(pop.model.max_links, pop.model.max_genome, c, 0).module, dev)
                        for c in range(len(fns))])
        return real_parallel(fns)

    monkeypatch.setattr(st, "hill_climb_kernel", kernel)
    monkeypatch.setattr(pop.policy, "parallel", parallel)
    pop.upload(g)
    pop.hill_climb(24, subset, 2)
    assert sorted(a[2] for _, a in built) == [0, 1]
    assert all(main for main, _ in built), "a kernel copy was built inside a launch thread"
    assert checked == [[True, True]], "a copy's module was not loaded before the threads started"


# ---------------------------------------------------------------------------------------------
# the device-resident search


def _spider_clouds(rng, sizes):
    skel = load_skeleton("spider")
    out = []
    for n in sizes:
        g = skel.random_genomes(rng, 1)[0]
        g[0:3] = (0.0, 1.0, 0.0)
        out.append(sample_surface(skel, g, n, rng))
    return skel, out


@pytest.mark.parametrize("variant", ["CEV", "REV", "CHV", "CEL"])
def test_budget_is_never_exceeded_and_the_device_count_equals_the_schedule(device, rng, variant):
    """The evaluations counted on the device equal what the schedule accounts for from the
    shapes of the launches, and stay within the budget, for images of different sizes."""
    skel, clouds = _spider_clouds(rng, [600, 1300])
    for budget in (4e5, 1.3e6):
        out = run_search(skel, clouds, SearchConfig(variant=variant, budget=budget, population=16, seed=2), device)
        np.testing.assert_array_equal(out.evals, out.planned_evals)
        assert np.all(out.evals <= budget) and np.all(out.evals > 0.5 * budget), (out.evals, budget)


@pytest.mark.parametrize("variant", ["CEV", "CHV"])
def test_trainers_rolled_in_one_at_a_time_are_counted_as_the_schedule_says(device, rng, variant):
    """trainer_roll: the device's count equals the schedule's, within the budget, with T times
    as many (cheaper) trainer changes as the paper's refresh."""
    skel, clouds = _spider_clouds(rng, [600, 1300])
    cfg = SearchConfig(variant=variant, budget=1.3e6, population=16, seed=2, trainer_every=2e5, trainer_roll=True)
    out = run_search(skel, clouds, cfg, device)
    np.testing.assert_array_equal(out.evals, out.planned_evals)
    assert np.all(out.evals <= 1.3e6) and np.all(out.evals > 0.5 * 1.3e6), out.evals
    s = Search(skel, clouds, cfg, device)
    paper = Search(skel, clouds, SearchConfig(**{**cfg.__dict__, "trainer_roll": False}), device)
    assert s.schedule.refresh_every * s.model.T == pytest.approx(paper.schedule.refresh_every, rel=0.5)


def test_a_trainer_roll_without_trainers_is_refused():
    with pytest.raises(OptionError, match="trainer roll needs co-evolved predictors .* REV has no trainers"):
        SearchConfig(trainer_roll=True).validate()
    assert SearchConfig(variant="CEL", trainer_roll=True).validate().trainer_roll


def test_a_rolled_in_trainer_is_the_most_disputed_individual_in_the_oldest_slot(device, rng):
    """After the first roll: the count of rolls is 1, slot 0 holds the population's row with
    the largest spread of its predicted fitnesses, its exact fitness is Eq. 1 of that pose on
    the full cloud, and the other trainers are as they were."""
    skel, clouds = _spider_clouds(rng, [700])
    cfg = SearchConfig(variant="CEV", budget=2e6, population=16, seed=4, trainer_every=1e5, trainer_roll=True)
    s = Search(skel, clouds, cfg, device)
    s.start()
    before = s.state.trainer_genome.numpy().copy()
    g = 0
    while not s.schedule.plan(g).refresh:
        s.generation(g)
        g += 1
    s.generation(g)
    st = s.state
    assert st.trainer_rolls.numpy().tolist() == [1]
    preds = st.population_on_predictors.numpy()[0]  # (P, Q) the survivors on every predictor
    spread = np.std(preds.astype(np.float64), axis=1)
    row = int(np.argmax(spread))
    after = st.trainer_genome.numpy()
    np.testing.assert_array_equal(after[0, 0], st.genome.numpy()[0, row])
    np.testing.assert_array_equal(after[0, 1:], before[0, 1:])
    exact = float(st.trainers.exact.numpy()[0, 0])
    ref = eq1_ref(skel, after[0, 0].astype(np.float64), clouds[0])
    assert exact == pytest.approx(ref, rel=1e-4, abs=1e-7)


def test_an_image_gets_the_same_result_alone_and_in_a_batch(device, rng):
    """Counter-based random streams and per-image clocks: an image searched alone and the same
    image in a batch of clouds of other sizes give the identical genome and fitness, and the
    reported fitness is Eq. 1 on the image's own cloud (float64 reference, :func:`assert_eq1`)."""
    skel, clouds = _spider_clouds(rng, [500, 1400, 900, 500])
    cfg = SearchConfig(budget=8e5, population=24, seed=9)
    batch = run_search(skel, clouds, cfg, device)
    for b in (0, 1, 2):
        alone = run_search(skel, [clouds[b]], cfg, device)
        np.testing.assert_array_equal(alone.genome[0], batch.genome[b])
        assert alone.fitness[0] == batch.fitness[b] and alone.evals[0] == batch.evals[b]
        assert_eq1(batch.fitness[b], batch.genome[b], skel, clouds[b])


def test_searches_of_one_skeleton_share_its_tables_and_give_the_same_result(device, rng):
    """The skeleton's device tables (kinematics, symmetry maps, arbitration images) are made once
    per skeleton object and device and shared by its searches; a search of a fresh copy of the
    skeleton (its own tables) gives the identical result; a skeleton's entry goes with it."""
    import gc

    from warpose.search.model import _SKELETON_TABLES, make_model, skeleton_tables
    from warpose.skeleton import skeleton_from_dict

    skel, clouds = _spider_clouds(rng, [600])
    cfg = SearchConfig(budget=4e5, population=16, seed=3)
    m1, m2 = make_model(skel, clouds, cfg, device), make_model(skel, clouds, cfg, device)
    assert m1.skel is m2.skel and m1.swap_maps is m2.swap_maps and m1.arb_maps is m2.arb_maps
    assert not m1.arb_maps.flags.writeable
    copy = skeleton_from_dict(skel.to_dict())
    assert skeleton_tables(copy, device)[0] is not m1.skel
    a, b = run_search(skel, clouds, cfg, device), run_search(copy, clouds, cfg, device)
    np.testing.assert_array_equal(a.genome, b.genome)
    assert a.fitness[0] == b.fitness[0]
    key = id(copy)
    assert key in _SKELETON_TABLES
    del copy, b
    gc.collect()
    assert key not in _SKELETON_TABLES


def test_same_seed_same_result_and_another_seed_another(device, rng):
    skel, clouds = _spider_clouds(rng, [700])
    cfg = SearchConfig(budget=5e5, population=16, seed=11)
    a, b = run_search(skel, clouds, cfg, device), run_search(skel, clouds, cfg, device)
    np.testing.assert_array_equal(a.genome, b.genome)
    assert a.history == b.history
    c = run_search(skel, clouds, SearchConfig(budget=5e5, population=16, seed=12), device)
    assert not np.array_equal(a.genome, c.genome)


def test_a_larger_budget_never_returns_a_worse_pose(device, rng):
    """With the elite (the default), the same seed with a larger budget runs the smaller
    budget's generations first and returns a pose at least as good on the full cloud."""
    skel, clouds = _spider_clouds(rng, [800])
    prev = -np.inf
    for budget in (3e5, 4.5e5, 7e5, 1.1e6, 1.8e6):
        out = run_search(skel, clouds, SearchConfig(budget=budget, population=24, seed=4), device)
        assert out.fitness[0] >= prev, (budget, out.fitness[0], prev)
        prev = out.fitness[0]


def test_history_is_the_best_so_far_and_ends_at_the_result(device, rng):
    """With the elite, the checkpoints are non-decreasing in evaluations and fitness, and the
    last one is (evaluations spent, returned fitness)."""
    skel, clouds = _spider_clouds(rng, [700])
    out = run_search(skel, clouds, SearchConfig(budget=2e6, population=16, seed=1), device)
    ev = [e for e, _ in out.history[0]]
    f = [x for _, x in out.history[0]]
    assert len(ev) > 5 and ev == sorted(ev) and f == sorted(f)
    assert out.history[0][-1] == (out.evals[0], out.fitness[0])


def test_faithful_config_returns_the_best_by_predictor_scored_exactly(device, rng):
    """The paper's configuration (no elite, no polish): the result is the final population's
    best by predictor, and its reported fitness is Eq. 1 on the full cloud."""
    skel, clouds = _spider_clouds(rng, [600])
    cfg = SearchConfig.faithful(budget=1e6, population=16, seed=3)
    out = run_search(skel, clouds, cfg, device)
    assert_eq1(out.fitness[0], out.genome[0], skel, clouds[0])
    np.testing.assert_array_equal(out.evals, out.planned_evals)
    assert out.evals[0] <= 1e6


@pytest.mark.parametrize("variant", ["CEV", "CEL"])
def test_score_poses_gives_the_searchs_reported_fitness_of_its_result(device, rng, variant):
    """A search's result genome scored by score_poses (the search's skeleton: CEL's linear one)
    gets exactly the fitness the search reported for it, for images of different sizes, and
    the float64 reference (:func:`assert_eq1`)."""
    skel, clouds = _spider_clouds(rng, [500, 900])
    out = run_search(skel, clouds, SearchConfig(variant=variant, budget=5e5, population=16, seed=7), device)
    searched = skel.linear() if variant == "CEL" else skel
    got, evals = score_poses(searched, clouds, out.genome[:, None], device)
    np.testing.assert_array_equal(got[:, 0], out.fitness)
    assert list(evals) == [len(c) for c in clouds]
    for b, c in enumerate(clouds):
        assert_eq1(got[b, 0], out.genome[b], searched, c)


def test_time_limit_stops_the_search_early(device, rng):
    skel, clouds = _spider_clouds(rng, [600])
    full = run_search(skel, clouds, SearchConfig(budget=5e7, population=16), device)
    cut = run_search(skel, clouds, SearchConfig(budget=5e7, population=16, time_limit=1e-6), device)
    assert cut.generations < full.generations
    np.testing.assert_array_equal(cut.evals, cut.planned_evals)


def test_search_steps_can_be_driven_one_generation_at_a_time(device, rng):
    """Search.generation(g) advances every image's clock by one; stepping by hand to the end
    gives the same result as Search.run."""
    skel, clouds = _spider_clouds(rng, [500, 800])
    cfg = SearchConfig(budget=4e5, population=16, seed=6)
    s = Search(skel, clouds, cfg, device)
    s.start()
    for g in range(s.schedule.generations):
        s.generation(g)
        assert np.all(s.state.clock.generation.numpy() == np.minimum(g + 1, s.schedule.limit))
    s.finish()
    by_hand = s.state.one.numpy()[:, 0]
    ref = run_search(skel, clouds, cfg, device)
    np.testing.assert_array_equal(by_hand, ref.genome.astype(np.float32))


# ---------------------------------------------------------------------------------------------
# end to end


@pytest.fixture(scope="module")
def cloud_case():
    return humanoid_cloud()


def test_cev_beats_the_static_baseline(device, cloud_case):
    """On a cloud sampled from a known humanoid pose, CEV ends far above the Static baseline of
    the same seed: clearly higher fitness, and a clearly lower joint error up to the
    skeleton's symmetries (Joint*: a fit with left and right exchanged explains the cloud as
    well, and which of the two a short search lands in depends on the device's rounding)."""
    skel, truth, pts = cloud_case
    cfg = SearchConfig(population=64, hill_climb_steps=8)
    kw = dict(budget=1e7, config=cfg, device=device, seed=0)
    static = warpose.infer(pts, "humanoid", variant="Static", **kw)
    cev = warpose.infer(pts, "humanoid", variant="CEV", **kw)
    sym = skel.joint_symmetries()
    t = skel.pose(truth).joints()
    e_static = metrics.joint_error_sym(skel.pose(static.genome).joints(), t, sym)
    e_cev = metrics.joint_error_sym(skel.pose(cev.genome).joints(), t, sym)
    assert cev.fitness > static.fitness + 0.08, (cev.fitness, static.fitness)
    assert e_cev < 0.5 * e_static, (e_cev, e_static)
    assert e_cev < 0.3, e_cev
    assert cev.evals <= 1e7


def test_same_seed_same_result(device, cloud_case):
    """The same seed, inputs and device give the identical result (genome and fitness)."""
    _, _, pts = cloud_case
    kw = dict(variant="CEV", budget=4e5, population=24, device=device, seed=4)
    a = warpose.infer(pts, "humanoid", **kw)
    b = warpose.infer(pts, "humanoid", **kw)
    np.testing.assert_array_equal(a.genome, b.genome)
    assert a.fitness == b.fitness and a.evals == b.evals and a.history == b.history
    c = warpose.infer(pts, "humanoid", **{**kw, "seed": 5})
    assert not np.array_equal(a.genome, c.genome)


def _smallest_budget(pts, **kw) -> float:
    """The smallest budget (to 3 %) that infer accepts: the checks run before any search."""
    b = 1e4
    while True:
        try:
            warpose.infer(pts, "humanoid", budget=b, time_limit=1e-9, **kw)
            return b
        except OptionError:
            b *= 1.03


@pytest.mark.parametrize("variant", ["CEV", "REV", "CHV", "CEL"])
def test_variants_run_within_a_tiny_budget(device, cloud_case, variant):
    """CEV, REV, CHV and CEL all run at a tiny budget (the smallest accepted one, and three
    times that), never spend more than it, and return a pose whose history is non-decreasing
    in evaluations and ends at the evaluations spent (CEL: every radius zero)."""
    skel, _, pts = cloud_case
    pts = pts[:1000]
    kw = dict(variant=variant, population=16, device=device, seed=0)
    smallest = _smallest_budget(pts, **kw)
    for budget in (smallest, 3 * smallest):
        res = warpose.infer(pts, "humanoid", budget=budget, **kw)
        assert 0 < res.evals <= budget, (res.evals, budget)
        assert np.isfinite(res.fitness) and res.fitness < 0
        ev = [e for e, _ in res.history]
        assert ev == sorted(ev) and ev[-1] == res.evals
        assert res.history[-1][1] == pytest.approx(res.fitness)
        assert res.generations >= 1
        if variant == "CEL":
            assert np.all(res.link_radius == 0.0)
        else:
            assert np.all(res.link_radius[skel.table.geometric] > 0.0)


@pytest.mark.parametrize("budget", [3.3e5, 1e6, 3e6])
def test_cev_evals_stay_within_budget_and_history_is_ordered(device, cloud_case, budget):
    """CEV spends no more than its budget, just above the minimum or not, and its history is
    non-decreasing in evaluations, ending at the evaluations spent with the returned fitness."""
    _, _, pts = cloud_case
    res = warpose.infer(pts, "humanoid", variant="CEV", budget=budget, population=32, device=device, seed=1)
    assert res.evals <= budget
    ev = [e for e, _ in res.history]
    assert ev == sorted(ev)
    assert res.history[-1] == (res.evals, pytest.approx(res.fitness))


def test_odd_population_runs(device, cloud_case):
    """An odd population size (one individual sits out the pairing) runs and returns a pose."""
    _, _, pts = cloud_case
    res = warpose.infer(pts[:500], "spider", variant="CEV", budget=2e5, population=7, device=device, seed=0)
    assert np.isfinite(res.fitness) and res.evals <= 2e5


def test_too_small_a_budget_raises_option_error(device, cloud_case):
    """A budget below the start, one generation and the final scoring raises OptionError
    before searching."""
    _, _, pts = cloud_case
    for variant in ("CEV", "REV", "CHV", "CEL"):
        with pytest.raises(OptionError, match="budget"):
            warpose.infer(pts, "humanoid", variant=variant, budget=1e4, device=device, seed=0)


def test_a_search_can_start_from_a_kept_population_with_its_ages(device, rng):
    """keep_population returns the final population (ages grown by the generations run); a new
    search started from it with those ages keeps them, and a bad shape is refused."""
    skel, clouds = _spider_clouds(rng, [600])
    cfg = SearchConfig(budget=4e5, population=16, seed=2)
    first = run_search(skel, clouds, cfg, device, keep_population=True)
    assert first.population.shape == (1, 16, skel.n_genome) and first.population_age.max() >= 1
    second = run_search(skel, clouds, cfg, device, initial=first.population, initial_age=first.population_age,
                        keep_population=True)
    assert second.population_age.max() > first.population_age.max()
    assert second.fitness[0] >= first.fitness[0] - 0.05
    with pytest.raises(OptionError, match="initial ages"):
        run_search(skel, clouds, cfg, device, initial=first.population, initial_age=np.zeros((1, 3)))


def test_hypotheses_are_distinct_sorted_and_do_not_change_the_result(device, rng):
    """The runner-up hypotheses are sorted by full-cloud fitness, each differs from the result
    and from the others by more than the threshold (mean joint distance), their fitness is
    Eq. 1 on the cloud, and asking for them changes the returned pose only through the budget
    their scoring takes: with the budget raised by their 16 x N evaluations the pose is the
    same, and at the same budget the search may lose its last generation (9 against 10 on
    the CPU for the first rng seed of a plain generator). The budget is a few generations':
    a population that has converged (as a longer search on a GPU did, its fast-math
    trajectory ending nearer the truth) may hold no pose 5 cm from the result, and then none
    is returned."""
    skel, clouds = _spider_clouds(rng, [900])
    kw = dict(population=48, seed=5)
    cost = min(4 * 4, 48) * len(clouds[0])  # the 16 candidates' full-cloud scoring
    none = warpose.infer(clouds[0], skel, device=device, config=SearchConfig(budget=3e5, hypotheses=0, **kw))
    res = warpose.infer(clouds[0], skel, device=device,
                        config=SearchConfig(budget=3e5 + cost, hypotheses=4, hypothesis_distance=0.05, **kw))
    np.testing.assert_array_equal(none.genome, res.genome)
    assert res.evals == none.evals + cost  # the same generations, and the candidates' scoring on top
    hyp = res.hypotheses
    assert 1 <= len(hyp) <= 4
    fits = [h["fitness"] for h in hyp]
    assert fits == sorted(fits, reverse=True)
    joints = [res.joint_positions] + [np.asarray(h["joint_positions"]) for h in hyp]
    for i in range(len(joints)):
        for j in range(i + 1, len(joints)):
            assert np.mean(np.linalg.norm(joints[i] - joints[j], axis=1)) > 0.05
    for h in hyp:
        assert_eq1(h["fitness"], np.asarray(h["genome"]), skel, clouds[0])
    scored = score_poses(skel, clouds[:1], np.array([[h["genome"] for h in hyp]]), device)[0][0]
    np.testing.assert_array_equal(scored, fits)  # the search's own numbers, by the one scoring path
    assert res.evals <= 3e5 + cost
    back = warpose.InferResult.from_dict(json.loads(json.dumps(res.to_dict())))
    assert len(back.hypotheses) == len(hyp)


# ---------------------------------------------------------------------------------------------
# step(): the caller owns the swap


class _ReplayLike:
    """A launch policy that runs every generation eagerly but answers "a graph was replayed"
    (``run`` returns False), as a CUDA policy does from the third generation of a kind on."""

    def __init__(self, policy):
        self._policy = policy

    def __getattr__(self, name):
        return getattr(self._policy, name)

    def run(self, key, fn) -> bool:
        fn()
        return False


@pytest.mark.parametrize("variant", ["CEV", "CHV"])
def test_step_changes_no_host_state_and_the_caller_swaps(device, rng, variant):
    """``step`` only launches: every field of the state holds the same object afterwards (so
    replaying a captured graph of it is the same as calling it), the survivors are in the
    ``_next`` buffers, and :meth:`Search.generation` swaps them (a genetic variant) whether
    the policy says the generation ran or was replayed: the same search through a policy
    that answers "replayed" every time gives the identical result."""
    from dataclasses import fields

    from warpose.search import step as st

    skel, clouds = _spider_clouds(rng, [600])
    cfg = SearchConfig(variant=variant, budget=4e5, population=16, seed=3)
    srch = Search(skel, clouds, cfg, device)
    srch.start()
    s = srch.state
    before = {f.name: getattr(s, f.name) for f in fields(s)}
    st.step(srch.model, s, srch.policy, srch.cfg, srch.schedule.plan(0))
    assert all(getattr(s, k) is v for k, v in before.items())
    srch.generation(1)
    genetic = srch.model.variant.genetic
    assert (s.genome is before["genome_next"]) == genetic and (s.fitness is before["fitness_next"]) == genetic

    plain = run_search(skel, clouds, cfg, device)
    replay = Search(skel, clouds, cfg, device)
    replay.policy = _ReplayLike(replay.policy)
    out = replay.run()
    np.testing.assert_array_equal(plain.genome, out.genome)
    np.testing.assert_array_equal(plain.evals, out.evals)
    assert plain.history == out.history


def test_cpu_launch_threads_count_into_the_states_declared_counters(device, rng):
    """The hill-climb and the local search cut by rows into CPU threads count into the
    state's ``thread_evals`` ((threads - 1, B), allocated by ``make_state``; no dict grows),
    which are added into ``evals`` and zeroed: 1 or 3 threads give the identical result and
    count; a state made for fewer threads than the policy runs is refused."""
    if device != "cpu":
        pytest.skip("CPU launch threads")
    from warpose.search import step as st
    from warpose.search.launch import LaunchPolicy
    from warpose.search.state import make_state

    skel, clouds = _spider_clouds(rng, [600])
    cfg = SearchConfig(budget=4e5, population=16, seed=3, local_steps=1)
    outs = []
    for n in (1, 3):
        pol = LaunchPolicy("cpu")
        pol.threads = n
        srch = Search(skel, clouds, cfg, "cpu", policy=pol)
        assert srch.state.thread_evals.shape == (n - 1, 1)
        outs.append(srch.run())
        assert not srch.state.thread_evals.numpy().any()
    np.testing.assert_array_equal(outs[0].genome, outs[1].genome)
    np.testing.assert_array_equal(outs[0].evals, outs[1].evals)
    np.testing.assert_array_equal(outs[1].evals, outs[1].planned_evals)
    small = make_state(srch.model, threads=1)
    with pytest.raises(OptionError, match="launch threads"):
        st.hill_climb(srch.model, small, pol)
