"""Search: the parallel hill-climbing kernel (kernels/search.py through Population.hill_climb)
and end-to-end inference through ``warpose.infer`` (Algorithm 1 and its variants)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

import warpose
from warpose.errors import OptionError
from warpose.scheduler import SearchConfig
from warpose.skeleton import load_skeleton
from warpose.state import CloudBatch, Population, model_arrays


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
    """A population of two images x M random individuals and one predictor per image."""
    skel = load_skeleton(preset)
    clouds = [rng.normal(size=(400, 3)) * 0.4 + [0, 3, 0], rng.normal(size=(250, 3)) * 0.3]
    cloud = CloudBatch.from_numpy(clouds, device)
    pop = Population(skel, model_arrays(skel, device), cloud, M, device)
    g = np.stack([skel.random_genomes(rng, M, c) for c in clouds])
    edge = rng.random(g[:, :, 7:].shape)  # parameters at the bounds, to exercise the clamp
    g[:, :, 7:][edge < 0.15] = 0.0
    g[:, :, 7:][edge > 0.85] = 1.0
    subset = wp.array(np.stack([rng.integers(0, len(c), size=(1, K)) for c in clouds]).astype(np.int32),
                      dtype=wp.int32, device=device)
    root_step = wp.array(cloud.sigma.astype(np.float32), dtype=float, device=device)
    return skel, pop, g, subset, root_step


# ---------------------------------------------------------------------------------------------
# hill-climbing


def test_hill_climb_never_lowers_fitness(device, rng):
    """After hill-climbing every individual's fitness is at least its fitness before."""
    skel, pop, g, subset, step = climb_setup(device, rng)
    M = g.shape[1]
    pop.upload(g)
    before = pop.score_subsets(M, subset)[:, :, 0]
    pop.hill_climb(M, subset, 12, seed=3, root_step=step)
    after = pop.fitness.numpy()
    assert np.all(after >= before - 1e-6)
    assert np.any(after > before + 1e-4), "no step was ever accepted"
    assert pop.accepted.numpy().sum() > 0


def test_hill_climb_keeps_parameters_in_bounds_and_quaternion_unit(device, rng):
    """Every link parameter stays in [0, 1] and the root quaternion stays unit."""
    skel, pop, g, subset, step = climb_setup(device, rng)
    M = g.shape[1]
    pop.upload(g)
    pop.hill_climb(M, subset, 40, seed=11, root_step=step)
    out, _ = pop.download(M)
    assert np.all(out[:, :, 7:] >= 0.0) and np.all(out[:, :, 7:] <= 1.0)
    np.testing.assert_allclose(np.linalg.norm(out[:, :, 3:7], axis=2), 1.0, atol=1e-5)
    assert np.all(np.isfinite(out))


def test_hill_climb_fitness_is_a_fresh_evaluation_of_its_genome(device, rng):
    """The fitness returned for each individual equals a fresh evaluation of the returned genome
    on the same predictor, to 1e-5, and the valid flags are set."""
    skel, pop, g, subset, step = climb_setup(device, rng)
    M = g.shape[1]
    pop.upload(g)
    pop.hill_climb(M, subset, 10, seed=5, root_step=step)
    returned = pop.fitness.numpy().astype(np.float64)
    assert (pop.valid.numpy()[:, :M] == 1).all()
    fresh = pop.score_subsets(M, subset)[:, :, 0]
    np.testing.assert_allclose(returned, fresh, atol=1e-5, rtol=1e-5)


def test_hill_climb_same_seed_same_genomes(device, rng):
    """The same start, predictor and seed give identical genomes and fitness; another seed not."""
    skel, pop, g, subset, step = climb_setup(device, rng)
    M = g.shape[1]
    runs = []
    for seed in (7, 7, 8):
        pop.upload(g)
        pop.hill_climb(M, subset, 8, seed=seed, root_step=step)
        runs.append(pop.download(M))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert not np.array_equal(runs[0][0], runs[2][0])


def test_hill_climb_counts_invalid_plus_steps_times_k(device, rng):
    """A hill-climb adds (n_invalid + n * steps) * K evaluations per image, n_invalid the rows
    whose fitness had to be computed first; the valid rows' fitness is taken as given."""
    skel, pop, g, subset, step = climb_setup(device, rng, M=20, K=32)
    M, n, steps, K = 20, 17, 3, 32
    pop.upload(g)
    f0 = pop.score_subsets(M, subset)[:, :, 0]
    valid = (rng.random((2, M)) < 0.5).astype(np.int32)
    valid[0, :3] = 1
    valid[1, :n] = 0
    pop.upload(g, f0, valid)
    before = pop.evals.copy()
    pop.hill_climb(n, subset, steps, seed=1, root_step=step)
    n_invalid = (valid[:, :n] == 0).sum(axis=1)
    np.testing.assert_array_equal(pop.evals - before, (n_invalid + n * steps) * K)
    # with zero steps the invalid rows are merely scored
    pop.upload(g, f0, valid)
    before = pop.evals.copy()
    pop.hill_climb(n, subset, 0, seed=1, root_step=step)
    np.testing.assert_array_equal(pop.evals - before, n_invalid * K)
    np.testing.assert_allclose(pop.fitness.numpy()[:, :n], f0[:, :n], atol=1e-6)


def test_hill_climb_leaves_rows_beyond_n_alone(device, rng):
    """Only rows 0..n-1 are climbed: the genomes of the other rows are untouched."""
    skel, pop, g, subset, step = climb_setup(device, rng, M=16)
    pop.upload(g)
    pop.hill_climb(10, subset, 6, seed=2, root_step=step)
    out, _ = pop.download(16)
    np.testing.assert_array_equal(out[:, 10:], g[:, 10:].astype(np.float32))


# ---------------------------------------------------------------------------------------------
# end to end


@pytest.fixture(scope="module")
def cloud_case():
    return humanoid_cloud()


def test_cev_beats_the_static_baseline(device, cloud_case):
    """On a cloud sampled from a known humanoid pose, CEV ends far above the Static baseline of
    the same seed: clearly higher fitness and a clearly lower mean joint error."""
    skel, truth, pts = cloud_case
    cfg = SearchConfig(population=64, hill_climb_steps=8)
    kw = dict(budget=1e7, config=cfg, device=device, seed=0)
    static = warpose.infer(pts, "humanoid", variant="Static", **kw)
    cev = warpose.infer(pts, "humanoid", variant="CEV", **kw)
    e_static = joint_error(skel, static.genome, truth)
    e_cev = joint_error(skel, cev.genome, truth)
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
    """A budget below one generation plus the final scoring raises OptionError before searching."""
    _, _, pts = cloud_case
    for variant in ("CEV", "REV", "CHV", "CEL"):
        with pytest.raises(OptionError, match="budget"):
            warpose.infer(pts, "humanoid", variant=variant, budget=1e4, device=device, seed=0)
