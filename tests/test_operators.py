"""Genetic operators of the scheduler (Fig. 4, Alg. 1): recombine, mutate, age-fitness Pareto
selection and the genome's node masks. Host-side NumPy code, tested with hypothesis."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from warpose.scheduler import afp_select, afp_select_batch, mutate, node_masks, recombine
from warpose.skeleton import ROOT_SLOTS, load_skeleton

SKELS = {name: load_skeleton(name) for name in ("spider", "humanoid")}
MASKS = {name: node_masks(s) for name, s in SKELS.items()}

common = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
skel_names = st.sampled_from(sorted(SKELS))
seeds = st.integers(0, 2**32 - 1)


def _parents(skel, rng, n):
    cloud = rng.normal(size=(50, 3))
    return skel.random_genomes(rng, n, cloud), skel.random_genomes(rng, n, cloud), cloud


def _assert_valid(g):
    assert np.all(g[:, ROOT_SLOTS:] >= 0.0) and np.all(g[:, ROOT_SLOTS:] <= 1.0)
    np.testing.assert_allclose(np.linalg.norm(g[:, 3:7], axis=1), 1.0, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# recombination


@common
@given(name=skel_names, seed=seeds, n=st.integers(1, 40), p=st.floats(0.0, 1.0))
def test_recombine_keeps_parameters_in_bounds_and_quaternion_unit(name, seed, n, p):
    """Offspring of recombination have every link parameter in [0, 1] and a unit quaternion."""
    rng = np.random.default_rng(seed)
    a, b, _ = _parents(SKELS[name], rng, n)
    c1, c2 = recombine(a, b, MASKS[name][1], p, rng)
    assert c1.shape == a.shape and c2.shape == b.shape
    _assert_valid(c1)
    _assert_valid(c2)


@common
@given(name=skel_names, seed=seeds, n=st.integers(1, 40))
def test_recombine_swaps_exactly_one_subtree_slot_range(name, seed, n):
    """With p = 1 each pair swaps exactly the slot range of one link's subtree: outside it the
    children carry their own parent's values, inside it the other parent's, and the root's
    slots are never swapped."""
    skel = SKELS[name]
    _, sub = MASKS[name]
    rng = np.random.default_rng(seed)
    a, b, _ = _parents(skel, rng, n)
    c1, c2 = recombine(a, b, sub, 1.0, rng)
    for i in range(n):
        swapped = c1[i] != a[i]  # random parents differ in every slot (with probability 1)
        assert any(np.array_equal(swapped, sub[k]) for k in range(skel.n_links)), "not one subtree's slot range"
        np.testing.assert_array_equal(c1[i][swapped], b[i][swapped])
        np.testing.assert_array_equal(c1[i][~swapped], a[i][~swapped])
        np.testing.assert_array_equal(c2[i][swapped], a[i][swapped])
        np.testing.assert_array_equal(c2[i][~swapped], b[i][~swapped])
        assert not swapped[:ROOT_SLOTS].any()


def test_recombine_picks_every_link_as_crossover_point():
    """Over many pairs every link of the humanoid serves as the crossover point."""
    skel = SKELS["humanoid"]
    _, sub = MASKS["humanoid"]
    rng = np.random.default_rng(0)
    a, b, _ = _parents(skel, rng, 2000)
    c1, _ = recombine(a, b, sub, 1.0, rng)
    seen = set()
    for i in range(len(a)):
        sw = c1[i] != a[i]
        seen.update(k for k in range(skel.n_links) if np.array_equal(sw, sub[k]))
    assert seen == set(range(skel.n_links))


@common
@given(name=skel_names, seed=seeds, n=st.integers(1, 40))
def test_recombine_with_p0_leaves_pairs_alone(name, seed, n):
    """With p = 0 the offspring are copies of their parents."""
    rng = np.random.default_rng(seed)
    a, b, _ = _parents(SKELS[name], rng, n)
    c1, c2 = recombine(a, b, MASKS[name][1], 0.0, rng)
    np.testing.assert_array_equal(c1, a)
    np.testing.assert_array_equal(c2, b)


def test_recombine_swaps_about_a_fraction_p_of_pairs():
    """With p = 0.5 about half the pairs swap a subgraph."""
    skel = SKELS["spider"]
    rng = np.random.default_rng(1)
    a, b, _ = _parents(skel, rng, 4000)
    c1, _ = recombine(a, b, MASKS["spider"][1], 0.5, rng)
    frac = np.mean((c1 != a).any(axis=1))
    assert 0.45 < frac < 0.55


# ---------------------------------------------------------------------------------------------
# mutation


@common
@given(name=skel_names, seed=seeds, n=st.integers(1, 40), p=st.floats(0.0, 1.0))
def test_mutate_keeps_parameters_in_bounds_and_quaternion_unit(name, seed, n, p):
    """Mutated genomes keep every link parameter in [0, 1] and a unit root quaternion, and the
    input is not modified in place."""
    rng = np.random.default_rng(seed)
    g, _, cloud = _parents(SKELS[name], rng, n)
    keep = g.copy()
    out = mutate(g, MASKS[name][0], p, rng, cloud)
    _assert_valid(out)
    np.testing.assert_array_equal(g, keep)


@common
@given(name=skel_names, seed=seeds, n=st.integers(1, 40))
def test_mutate_with_p0_changes_nothing(name, seed, n):
    """With p = 0 mutation returns the genomes unchanged."""
    rng = np.random.default_rng(seed)
    g, _, cloud = _parents(SKELS[name], rng, n)
    np.testing.assert_array_equal(mutate(g, MASKS[name][0], 0.0, rng, cloud), g)


@common
@given(name=skel_names, seed=seeds, n=st.integers(1, 40))
def test_mutate_with_p1_redraws_every_node(name, seed, n):
    """With p = 1 every node is redrawn as at initialisation: every link parameter changes, the
    root moves onto a cloud point and gets a new unit quaternion."""
    rng = np.random.default_rng(seed)
    g, _, cloud = _parents(SKELS[name], rng, n)
    out = mutate(g, MASKS[name][0], 1.0, rng, cloud)
    assert np.all(out[:, ROOT_SLOTS:] != g[:, ROOT_SLOTS:])
    assert np.all(out[:, 3:7] != g[:, 3:7])
    for i in range(n):
        assert np.any(np.all(cloud == out[i, 0:3], axis=1)), "root not on a cloud point"
    _assert_valid(out)


def test_mutate_batched_uses_each_images_cloud():
    """Batched mutation (B, n, G) with one cloud per image: with p = 1 every root lands on a
    point of its own image's cloud and every parameter stays in [0, 1]; with p = 0 nothing
    changes."""
    skel = SKELS["spider"]
    node, _ = MASKS["spider"]
    rng = np.random.default_rng(4)
    clouds = [rng.normal(size=(30, 3)) + 10.0 * b for b in range(3)]
    g = np.stack([skel.random_genomes(rng, 12, c) for c in clouds])
    np.testing.assert_array_equal(mutate(g, node, 0.0, rng, clouds), g)
    out = mutate(g, node, 1.0, rng, clouds)
    assert out.shape == g.shape
    for b in range(3):
        _assert_valid(out[b])
        assert np.all(out[b, :, ROOT_SLOTS:] != g[b, :, ROOT_SLOTS:])
        for i in range(12):
            assert np.any(np.all(clouds[b] == out[b, i, 0:3], axis=1)), "root not on its image's cloud"


def test_mutate_redraws_whole_nodes_only():
    """A mutation changes all the slots of a node or none of them (node-local, Fig. 4a), at a
    rate close to p per node."""
    skel = SKELS["humanoid"]
    node, _ = MASKS["humanoid"]
    rng = np.random.default_rng(2)
    g, _, cloud = _parents(skel, rng, 3000)
    out = mutate(g, node, 0.1, rng, cloud)
    changed = out != g
    hits = 0
    for k in range(node.shape[0]):
        part = changed[:, node[k]]
        if k == 0:
            part = part[:, 3:7]  # a cloud point may share a coordinate by chance; the quaternion never
        assert np.all(part.all(axis=1) | (~part).all(axis=1)), f"node {k} partly mutated"
        hits += part.all(axis=1).sum()
    rate = hits / (3000 * node.shape[0])
    assert 0.09 < rate < 0.11


# ---------------------------------------------------------------------------------------------
# age-fitness Pareto selection


def pareto_front(age, fit) -> np.ndarray:
    """Brute force: indices no other individual dominates (no older, no less fit, better in one)."""
    n = len(fit)
    out = []
    for i in range(n):
        dominated = any(
            age[j] <= age[i] and fit[j] >= fit[i] and (age[j] < age[i] or fit[j] > fit[i]) for j in range(n) if j != i
        )
        if not dominated:
            out.append(i)
    return np.array(out, dtype=int)


@st.composite
def populations(draw):
    n = draw(st.integers(2, 60))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    age = rng.integers(0, draw(st.integers(1, 12)), size=n).astype(float)
    fit = -rng.random(n)  # distinct fitness values (with probability 1)
    if draw(st.booleans()):  # a correlated population: the old are the fit
        fit = np.sort(fit)[np.argsort(np.argsort(age + rng.random(n) * 0.5))]
    target = draw(st.integers(1, n))
    return age, fit, target, seed


@common
@given(pop=populations())
def test_afp_keeps_exactly_target(pop):
    """AFP selection keeps exactly ``target`` distinct individuals, returned sorted."""
    age, fit, target, seed = pop
    keep = afp_select(age, fit, target, np.random.default_rng(seed))
    assert len(keep) == target
    assert np.array_equal(keep, np.unique(keep))
    assert keep.min() >= 0 and keep.max() < len(fit)


@common
@given(pop=populations())
def test_afp_keeps_the_whole_front_when_it_fits(pop):
    """When the non-dominated set (brute-force Pareto front of age and fitness) fits in
    ``target``, every non-dominated individual is kept."""
    age, fit, target, seed = pop
    front = pareto_front(age, fit)
    keep = set(afp_select(age, fit, target, np.random.default_rng(seed)).tolist())
    if len(front) <= target:
        assert set(front.tolist()) <= keep
    else:
        assert keep <= set(front.tolist()), "a dominated individual kept while the front overflows"


@common
@given(pop=populations())
def test_afp_never_keeps_dominated_over_non_dominated(pop):
    """No dominated individual is kept while a non-dominated one is dropped."""
    age, fit, target, seed = pop
    front = set(pareto_front(age, fit).tolist())
    keep = set(afp_select(age, fit, target, np.random.default_rng(seed)).tolist())
    kept_dominated = keep - front
    dropped_front = front - keep
    assert not (kept_dominated and dropped_front)


@common
@given(pop=populations())
def test_afp_always_keeps_the_fittest(pop):
    """The single fittest individual always survives."""
    age, fit, target, seed = pop
    keep = afp_select(age, fit, target, np.random.default_rng(seed))
    assert int(np.argmax(fit)) in keep


@common
@given(seed=seeds, B=st.integers(1, 5), n=st.integers(2, 40), data=st.data())
def test_afp_batch_selects_each_population_by_the_same_rules(seed, B, n, data):
    """afp_select_batch (all images at once, as the scheduler calls it) keeps exactly
    ``target`` per population, the whole front when it fits (else only front members), and
    the fittest of each population."""
    target = data.draw(st.integers(1, n))
    rng = np.random.default_rng(seed)
    age = rng.integers(0, 6, size=(B, n)).astype(float)
    fit = -rng.random((B, n))
    keep = afp_select_batch(age, fit, target, rng)
    assert keep.shape == (B, target)
    for b in range(B):
        k = set(keep[b].tolist())
        assert len(k) == target and list(keep[b]) == sorted(k)
        front = set(pareto_front(age[b], fit[b]).tolist())
        assert front <= k if len(front) <= target else k <= front
        assert int(np.argmax(fit[b])) in k


def test_afp_protects_the_young():
    """A new random individual (age 0) survives even when it is the least fit: nobody younger
    or as young dominates it."""
    rng = np.random.default_rng(3)
    age = rng.integers(1, 10, size=100).astype(float)
    fit = -rng.random(100)
    age[17], fit[17] = 0.0, -5.0
    assert 17 in afp_select(age, fit, 50, rng)


# ---------------------------------------------------------------------------------------------
# node masks


@pytest.mark.parametrize("name", sorted(SKELS))
def test_node_masks_partition_the_genome(name):
    """The node masks partition the genome's slots (root = slots 0-6, then each link's own), and
    each link's subtree mask is the union of its subtree's node masks: a contiguous range."""
    skel = SKELS[name]
    node, sub = MASKS[name]
    G, L = skel.n_genome, skel.n_links
    assert node.shape == (L + 1, G) and sub.shape == (L, G)
    np.testing.assert_array_equal(node.sum(axis=0), np.ones(G))
    assert node[0, :ROOT_SLOTS].all() and node[0].sum() == ROOT_SLOTS
    t = skel.table
    for k in range(L):
        want = node[k + 1: t.subtree_end[k] + 1].any(axis=0)
        np.testing.assert_array_equal(sub[k], want)
        idx = np.nonzero(sub[k])[0]
        if len(idx):
            assert np.array_equal(idx, np.arange(idx[0], idx[-1] + 1)), "subtree slots not contiguous"
        # descendants by parent links
        desc = {k}
        for j in range(k + 1, L):
            if t.parent[j] in desc:
                desc.add(j)
        assert desc == set(range(k, t.subtree_end[k]))
