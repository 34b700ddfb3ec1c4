"""The device's genetic operators, selection and predictor operators (kernels/operators.py,
kernels/select.py, kernels/predictors.py, kernels/random.py, through warpose.search.step)
against NumPy references that draw the same counter-based random numbers
(warpose.search.streams), on every device present."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from warpose.search import SearchConfig
from warpose.search import step as st
from warpose.search import streams as rs
from warpose.search.model import make_model
from warpose.search.state import make_state
from warpose.skeleton import load_skeleton, quat_normalize

PURPOSE = {"init": 1, "offspring": 2, "mutation": 3, "immigrant": 4, "predictor": 6, "random_predictor": 7}


def _clouds(rng, sizes, centre=(0.0, 2.0, 0.0)):
    return [np.asarray(centre) + rng.normal(size=(n, 3)) * 0.4 for n in sizes]


def _search(name, device, rng, *, sizes=(300, 170), seed=5, **cfg):
    skel = load_skeleton(name)
    clouds = _clouds(rng, sizes)
    cfg.setdefault("variant", "CEV")  # these kernels are the co-evolved variants' (the default is REV since 2026-12-25)
    c = SearchConfig(seed=seed, **cfg).validate()
    model = make_model(skel, clouds, c, device)
    state = make_state(model)
    state.clock.limit.assign(np.full(model.B, 1000, dtype=np.int32))
    return skel, clouds, c, model, state


def _set_generation(state, g):
    state.clock.generation.assign(np.full(state.clock.generation.shape[0], g, dtype=np.int32))


def _random_slot_ref(cloud, key, s):
    """NumPy twin of kernels.operators.random_slot."""
    if s < 3:
        return cloud.astype(np.float32)[int(rs.below(key, 0, len(cloud)))][s]
    if s < 7:
        q = quat_normalize(np.array([rs.normal(key, j) for j in range(4)]))
        return q[s - 3]
    return float(rs.uniform(key, 24 + s))


# ------------------------------------------------------------------------------ random streams


def test_device_streams_equal_the_numpy_twin(device):
    """mix, key_of, uniform, normal and below on the device equal warpose.search.streams."""
    from warpose.kernels import random as krand

    @wp.kernel
    def draw(keys: wp.array[wp.uint32], u: wp.array2d[float], z: wp.array2d[float], k: wp.array2d[wp.int32],
             h: wp.array2d[wp.uint32]):
        i, j = wp.tid()
        u[i, j] = krand.uniform(keys[i], j)
        z[i, j] = krand.normal(keys[i], j)
        k[i, j] = krand.below(keys[i], j, 7 + j)
        h[i, j] = krand.key_of(keys[i], j)

    keys = np.array([0, 1, 12345, 2**31 + 7, 2**32 - 1], dtype=np.uint32)
    n = 40
    outs = [wp.zeros((len(keys), n), dtype=t, device=device) for t in (float, float, wp.int32, wp.uint32)]
    wp.launch(draw, dim=(len(keys), n), inputs=[wp.array(keys, dtype=wp.uint32, device=device)], outputs=outs,
              device=device)
    u, z, k, h = (o.numpy() for o in outs)
    j = np.arange(n)
    for i, key in enumerate(keys):
        np.testing.assert_array_equal(h[i], rs.key_of(key, j))
        np.testing.assert_array_equal(u[i], rs.uniform(key, j).astype(np.float32))
        np.testing.assert_allclose(z[i], rs.normal(key, j), atol=2e-5, rtol=1e-5)
        np.testing.assert_array_equal(k[i], rs.below(key, j, 7 + j))
    assert 0.0 <= u.min() and u.max() < 1.0
    assert abs(z.mean()) < 0.2 and 0.8 < z.std() < 1.2


@pytest.mark.parametrize("n", [1, 2, 3, 7, 8, 31, 64, 256, 513, 1000])
def test_permute_is_a_permutation_equal_to_numpy(device, n):
    """kernels.random.permute maps [0, n) onto itself one to one, as the NumPy twin does."""
    from warpose.kernels import random as krand

    @wp.kernel
    def perm(n: int, bits: int, key: wp.uint32, out: wp.array[wp.int32]):
        i = wp.tid()
        out[i] = krand.permute(i, n, bits, key)

    for key in (3, 99991):
        out = wp.zeros(n, dtype=wp.int32, device=device)
        wp.launch(perm, dim=n, inputs=[n, rs.half_bits(n), wp.uint32(key)], outputs=[out], device=device)
        got = out.numpy()
        assert sorted(got.tolist()) == list(range(n))
        assert got.tolist() == [rs.permute(i, n, key) for i in range(n)]


# ------------------------------------------------------------------------------ initialisation, offspring


@pytest.mark.parametrize("name", ["spider", "humanoid"])
def test_init_population_draws_as_section_3_3(device, rng, name):
    """Every individual: root on a point of its own image's cloud, unit quaternion, link
    parameters in [0, 1]; equal to the NumPy twin's draws."""
    skel, clouds, cfg, model, state = _search(name, device, rng, population=16)
    st.init_population(model, state)
    g = state.genome.numpy()[:, : model.P]
    keys = model.images.key.numpy()
    for b, cloud in enumerate(clouds):
        c32 = cloud.astype(np.float32)
        d = np.min(np.linalg.norm(g[b, :, None, 0:3] - c32[None], axis=2), axis=1)
        assert np.all(d == 0.0), "root not on a cloud point"
        np.testing.assert_allclose(np.linalg.norm(g[b, :, 3:7], axis=1), 1.0, atol=1e-5)
        assert np.all((g[b, :, 7:] >= 0) & (g[b, :, 7:] < 1))
        for i in (0, 5, 15):
            key = rs.key_of(rs.key_of(keys[b], PURPOSE["init"]), i)
            want = [_random_slot_ref(cloud, key, s) for s in range(model.G)]
            np.testing.assert_allclose(g[b, i], want, atol=2e-5)


def _offspring_ref(skel, model, cloud, key_b, parents, ages, gen, rec, mut, exchange=0.0, half_turn=0.0):
    """NumPy twin of kernels.operators.offspring for one image: (children (2 (P//2) + 1, G),
    their ages, crossover link per pair)."""
    from warpose.search.model import symmetry_maps
    from warpose.skeleton import quat_mul

    t = skel.table
    P, G, L = model.P, model.G, model.L
    sub_lo = t.node_start[1: L + 1]
    sub_hi = t.node_start[t.subtree_end + 1]
    maps = symmetry_maps(skel)
    n_pairs = P // 2
    k_gen = rs.key_of(rs.key_of(key_b, PURPOSE["offspring"]), gen)
    kids = np.zeros((2 * n_pairs + 1, G))
    kid_age = np.zeros(2 * n_pairs + 1, dtype=np.int64)
    links = np.full(n_pairs, -1)
    f32 = np.float32
    for c in range(2 * n_pairs):
        pair = c // 2
        pa, pb = rs.permute(2 * pair, P, k_gen), rs.permute(2 * pair + 1, P, k_gen)
        src, other = (pa, pb) if c % 2 == 0 else (pb, pa)
        k_pair = rs.key_of(k_gen, pair)
        link = int(rs.below(k_pair, 1, L)) if rs.uniform(k_pair, 0) < f32(rec) else -1
        if c % 2 == 0:
            links[pair] = link
        k_mut = rs.key_of(rs.key_of(rs.key_of(key_b, PURPOSE["mutation"]), gen), c)

        def slot(s):
            v = parents[other][s] if link >= 0 and sub_lo[link] <= s < sub_hi[link] else parents[src][s]
            node = t.slot_node[s]
            if rs.uniform(k_mut, node) < f32(mut):
                v = _random_slot_ref(cloud, rs.key_of(rs.key_of(k_mut, node), 1), s)
            return v

        k_sym = rs.key_of(k_mut, 1 << 20)
        m, turn = -1, False
        if len(maps) > 1:
            if rs.uniform(k_sym, 0) < f32(half_turn):
                m, turn = 0, True
            elif rs.uniform(k_sym, 1) < f32(exchange):
                m = 1 + int(rs.below(k_sym, 2, len(maps) - 1))
        child = np.array([slot(maps[m][s] if m >= 0 else s) for s in range(G)])
        if turn:
            child[3:7] = quat_mul(np.array([slot(s) for s in range(3, 7)]), [0.0, 0.0, 1.0, 0.0])
        kids[c] = child
        kid_age[c] = max(ages[pa], ages[pb])
    k_imm = rs.key_of(rs.key_of(key_b, PURPOSE["immigrant"]), gen)
    kids[-1] = [_random_slot_ref(cloud, k_imm, s) for s in range(G)]
    return kids, kid_age, links


@pytest.mark.parametrize("name,P,rec,mut,ex,turn", [("spider", 16, 0.5, 0.01, 0.05, 0.05), ("humanoid", 9, 1.0, 0.2, 0.5, 0.3),
                                                    ("humanoid", 12, 0.0, 0.0, 0.0, 0.0), ("spider", 32, 0.5, 0.1, 0.4, 0.4)])
def test_offspring_equal_the_numpy_reference(device, rng, name, P, rec, mut, ex, turn):
    """Children of random pairs (a permutation per image and generation), the subtree swap of
    Fig. 4b, the node mutation of Fig. 4a, ages of the older parent, one immigrant: the
    device's rows P..M-1 equal the NumPy reference; rows 0..P-1 are left alone."""
    skel, clouds, cfg, model, state = _search(name, device, rng, population=P, recombination=rec, mutation=mut,
                                              exchange=ex, half_turn=turn)
    st.init_population(model, state)
    ages = rng.integers(0, 50, size=(model.B, model.M)).astype(np.int32)
    state.age.assign(ages)
    gen = 7
    _set_generation(state, gen)
    before = state.genome.numpy().copy()
    st.offspring(model, state, cfg)
    g = state.genome.numpy()
    a = state.age.numpy()
    links = state.crossover.numpy()
    keys = model.images.key.numpy()
    np.testing.assert_array_equal(g[:, :P], before[:, :P])
    for b, cloud in enumerate(clouds):
        kids, kid_age, want_links = _offspring_ref(skel, model, cloud, keys[b], before[b, :P].astype(np.float64),
                                                   ages[b], gen, rec, mut, ex, turn)
        np.testing.assert_allclose(g[b, P:], kids, atol=2e-5)
        np.testing.assert_array_equal(a[b, P:-1], kid_age[:-1])
        assert a[b, -1] == 0
        np.testing.assert_array_equal(links[b, : P // 2], want_links)


def test_subtree_swap_exchanges_exactly_the_chosen_subtree(device, rng):
    """With recombination 1 and no mutation, the children of a pair differ from their first
    parents exactly on the genome slots of the crossover link's subtree, where they carry
    the other parent's values; the crossover links cover every link over many pairs."""
    skel, clouds, cfg, model, state = _search("humanoid", device, rng, population=256, recombination=1.0, mutation=0.0,
                                              exchange=0.0, half_turn=0.0, sizes=(200,))
    st.init_population(model, state)
    t = skel.table
    sub_lo = t.node_start[1: skel.n_links + 1]
    sub_hi = t.node_start[t.subtree_end + 1]
    seen = set()
    for gen in range(3):
        _set_generation(state, gen)
        st.offspring(model, state, cfg)
        g = state.genome.numpy()[0]
        links = state.crossover.numpy()[0]
        k_gen = rs.key_of(rs.key_of(model.images.key.numpy()[0], PURPOSE["offspring"]), gen)
        for pair in range(model.P // 2):
            pa, pb = rs.permute(2 * pair, model.P, k_gen), rs.permute(2 * pair + 1, model.P, k_gen)
            k = links[pair]
            assert 0 <= k < skel.n_links
            seen.add(int(k))
            c1, c2 = g[model.P + 2 * pair], g[model.P + 2 * pair + 1]
            inside = np.zeros(model.G, dtype=bool)
            inside[sub_lo[k]: sub_hi[k]] = True
            np.testing.assert_array_equal(c1[inside], g[pb][inside])
            np.testing.assert_array_equal(c1[~inside], g[pa][~inside])
            np.testing.assert_array_equal(c2[inside], g[pa][inside])
            np.testing.assert_array_equal(c2[~inside], g[pb][~inside])
    assert seen == set(range(skel.n_links))


def test_pairs_swap_at_the_recombination_rate(device, rng):
    """The fraction of pairs that recombine is the set probability (1,536 pairs, 5 sigma)."""
    p = 0.3
    _, _, cfg, model, state = _search("spider", device, rng, population=512, recombination=p, mutation=0.0,
                                           exchange=0.0, half_turn=0.0, sizes=(100,))
    st.init_population(model, state)
    swapped = []
    for gen in range(6):
        _set_generation(state, gen)
        st.offspring(model, state, cfg)
        swapped.append(state.crossover.numpy()[0, : model.P // 2] >= 0)
    frac = np.concatenate(swapped).mean()
    n = 6 * (model.P // 2)
    assert abs(frac - p) < 5 * np.sqrt(p * (1 - p) / n), frac


def test_mutation_hits_nodes_at_the_set_rate(device, rng):
    """With no recombination, a child's node differs from its parent's exactly where it was
    redrawn; the fraction of redrawn nodes is the mutation rate (binomial, 5 sigma over
    256 children x 18 nodes x 4 generations), and the root is redrawn as often as the links."""
    p = 0.05
    skel, clouds, cfg, model, state = _search("humanoid", device, rng, population=256, recombination=0.0, mutation=p,
                                              exchange=0.0, half_turn=0.0, sizes=(500,))
    st.init_population(model, state)
    ns = skel.table.node_start
    hits = []
    for gen in range(4):
        _set_generation(state, gen)
        st.offspring(model, state, cfg)
        g = state.genome.numpy()[0]
        k_gen = rs.key_of(rs.key_of(model.images.key.numpy()[0], PURPOSE["offspring"]), gen)
        for c in range(model.n_children):
            pair = c // 2
            src = rs.permute(2 * pair + (c % 2), model.P, k_gen)
            diff = g[model.P + c] != g[src]
            hits.append([diff[ns[n]: ns[n + 1]].any() for n in range(skel.n_links + 1) if ns[n + 1] > ns[n]])
    hits = np.array(hits)
    n = hits.size
    assert abs(hits.mean() - p) < 5 * np.sqrt(p * (1 - p) / n), hits.mean()
    assert abs(hits[:, 0].mean() - p) < 5 * np.sqrt(p * (1 - p) / len(hits)), hits[:, 0].mean()


# ------------------------------------------------------------------------------ selection


def _select_ref(age, fit, P, immigrant_row):
    """NumPy twin of kernels.select: effective ages, domination counts, the Pareto ranking."""
    M = len(fit)
    eff = age.astype(np.int64) + (np.arange(M) != immigrant_row)
    f = np.where(np.isnan(fit), -3e38, fit)
    count = np.zeros(M, dtype=np.int64)
    for i in range(M):
        for j in range(M):
            if j != i and eff[j] <= eff[i] and f[j] >= f[i] and (eff[j] < eff[i] or f[j] > f[i] or j < i):
                count[i] += 1
    order = sorted(range(M), key=lambda i: (count[i], -f[i], i))
    return np.array(order[:P]), eff, count


@pytest.mark.parametrize("P", [8, 31, 64])
def test_selection_equals_the_numpy_pareto_ranking(device, rng, P):
    """select gathers the survivors in the order (rows dominating it, fitness descending, row),
    with ages one generation older but the immigrant's; ties, clones and NaN included."""
    _, _, cfg, model, state = _search("spider", device, rng, population=P)
    M = model.M
    age = rng.integers(0, 6, size=(model.B, M)).astype(np.int32)
    fit = -rng.random((model.B, M)).astype(np.float32)
    fit[:, 3] = fit[:, 4]
    age[:, 3] = age[:, 4]  # identical individuals: one dominates the other
    fit[:, 5] = np.nan
    st.init_population(model, state)
    g = rng.random((model.B, M, model.G)).astype(np.float32)
    state.genome.assign(g)
    state.age.assign(age)
    state.fitness.assign(fit)
    st.select(model, state)
    got_g, got_a, got_f = state.genome_next.numpy(), state.age_next.numpy(), state.fitness_next.numpy()
    for b in range(model.B):
        keep, eff, count = _select_ref(age[b], fit[b].astype(np.float64), P, model.immigrant_row)
        np.testing.assert_array_equal(got_g[b, :P], g[b, keep])
        np.testing.assert_array_equal(got_a[b, :P], eff[keep])
        np.testing.assert_array_equal(got_f[b, :P], fit[b, keep])


def test_selection_keeps_the_target_and_never_a_dominated_one_over_the_front(device, rng):
    """P survivors, all distinct rows; if any dominated row survives, the whole non-dominated
    set survived too; the immigrant (age 0) always survives unless an age-0 row is fitter."""
    _, _, cfg, model, state = _search("spider", device, rng, population=40, sizes=(80,))
    M, P = model.M, model.P
    for trial in range(5):
        age = rng.integers(1, 30, size=(1, M)).astype(np.int32)
        age[0, -1] = 0
        fit = -rng.random((1, M)).astype(np.float32)
        g = np.zeros((1, M, model.G), dtype=np.float32)
        g[0, :, 0] = np.arange(M)  # the row number, to find where each survivor came from
        state.genome.assign(g)
        state.age.assign(age)
        state.fitness.assign(fit)
        st.select(model, state)
        rows = state.genome_next.numpy()[0, :P, 0].astype(int)
        assert len(set(rows.tolist())) == P
        _, eff, count = _select_ref(age[0], fit[0].astype(np.float64), P, M - 1)
        front = set(np.flatnonzero(count == 0).tolist())
        if any(count[r] > 0 for r in rows):
            assert front <= set(rows.tolist())
        assert M - 1 in rows


# ------------------------------------------------------------------------------ predictors


def _agreement_ref(pred, exact):
    T = len(exact)
    iu, ju = np.triu_indices(T, 1)
    concord = np.mean(np.sign(pred[iu] - pred[ju]) == np.sign(exact[iu] - exact[ju]))
    return concord - 1e-3 * np.mean(np.abs(pred - exact)) / (np.mean(np.abs(exact)) + 1e-12 / T)


def test_predictor_offspring_equal_the_numpy_reference(device, rng):
    """One-point crossover of paired predictors and index mutation at 1/8, each child's
    indices within its own image's cloud."""
    _, clouds, cfg, model, state = _search("spider", device, rng, population=16, n_predictors=8, predictor_size=20,
                                           sizes=(300, 37))
    sub = np.stack([rng.integers(0, len(c), size=(model.Q, model.K)) for c in clouds]).astype(np.int32)
    state.subsets.assign(sub)
    _set_generation(state, 4)
    rounds = np.array([5, 2], dtype=np.int32)  # rounds each image has done: the stream of this one
    state.rounds.assign(rounds)
    wp.launch(st.kpred.predictor_offspring, dim=(model.B, model.Q, model.K),
              inputs=[model.images, state.clock, model.predictor_bits, state.rounds, state.subsets],
              outputs=[state.children, state.child_parent], device=model.device)
    kids, parent = state.children.numpy(), state.child_parent.numpy()
    keys = model.images.key.numpy()
    Q, K = model.Q, model.K
    for b, cloud in enumerate(clouds):
        k_gen = rs.key_of(rs.key_of(keys[b], PURPOSE["predictor"]), int(rounds[b]))
        for c in range(Q):
            pair = c // 2
            pa, pb = rs.permute(2 * pair, Q, k_gen), rs.permute(2 * pair + 1, Q, k_gen)
            first, second = (pa, pb) if c % 2 == 0 else (pb, pa)
            cut = 1 + int(rs.below(rs.key_of(k_gen, pair), 0, K - 1))
            want = np.concatenate([sub[b, first, :cut], sub[b, second, cut:]])
            k_child = rs.key_of(k_gen, 1 + Q + c)
            for k in range(K):
                if rs.uniform(k_child, 2 * k) < np.float32(0.125):
                    want[k] = rs.below(k_child, 2 * k + 1, len(cloud))
            np.testing.assert_array_equal(kids[b, c], want)
            assert parent[b, c] == first
        assert sorted(parent[b].tolist()) == list(range(Q))
        assert kids[b].max() < len(cloud)


def test_predictor_scores_replacement_and_choice(device, rng):
    """Rank agreement equals the NumPy formula; a child replaces its parent when it ranks the
    trainers at least as well; the best predictor becomes current and its points are counted."""
    _, clouds, cfg, model, state = _search("spider", device, rng, population=16, n_predictors=6, predictor_size=5,
                                           sizes=(50,))
    T, Q, K = model.T, model.Q, model.K
    exact = -rng.random((1, T)).astype(np.float32)
    on = (exact[:, :, None] + 0.05 * rng.normal(size=(1, T, Q))).astype(np.float32)
    state.trainers.exact.assign(exact)
    state.trainer_on_predictors.assign(on)
    wp.launch(st.kpred.predictor_scores, dim=(1, Q), inputs=[state.clock, state.trainer_on_predictors,
                                                             state.trainers.exact], outputs=[state.score],
              device=model.device)
    score = state.score.numpy()[0]
    want = [_agreement_ref(on[0, :, q].astype(np.float64), exact[0].astype(np.float64)) for q in range(Q)]
    np.testing.assert_allclose(score, want, atol=1e-5)
    sub = rng.integers(0, 50, size=(1, Q, K)).astype(np.int32)
    state.subsets.assign(sub)
    kids = rng.integers(0, 50, size=(1, Q, K)).astype(np.int32)
    parent = np.array([[1, 0, 3, 2, 5, 4]], dtype=np.int32)
    kid_on = (exact[:, :, None] + 0.05 * rng.normal(size=(1, T, Q))).astype(np.float32)
    kid_on[0, :, 0] = exact[0]  # a perfect child: it must replace its parent 1
    state.children.assign(kids)
    state.child_parent.assign(parent)
    state.children_on_trainers.assign(kid_on)
    wp.launch(st.kpred.predictor_replace, dim=(1, Q),
              inputs=[state.clock, state.children, state.child_parent, state.children_on_trainers, state.trainers.exact],
              outputs=[state.subsets, state.score, state.rounds], device=model.device)
    assert state.rounds.numpy().tolist() == [1]  # one round done: the next draws a new stream
    new_sub, new_score = state.subsets.numpy()[0], state.score.numpy()[0]
    for c in range(Q):
        s = _agreement_ref(kid_on[0, :, c].astype(np.float64), exact[0].astype(np.float64))
        p = parent[0, c]
        if s >= score[p] + 1e-6:
            np.testing.assert_array_equal(new_sub[p], kids[0, c])
        elif s < score[p] - 1e-6:
            np.testing.assert_array_equal(new_sub[p], sub[0, p])
    np.testing.assert_array_equal(new_sub[1], kids[0, 0])
    state.usage.zero_()
    st.choose_predictor(model, state)
    best = int(np.argmax(new_score))
    assert state.current.numpy()[0] == best
    np.testing.assert_array_equal(state.usage.numpy()[0], np.bincount(new_sub[best], minlength=50))


def test_random_predictor_draws_k_points_of_its_own_cloud(device, rng):
    """REV's predictor: K indices below each image's own point count, new each generation."""
    _, clouds, cfg, model, state = _search("spider", device, rng, variant="REV", population=16, predictor_size=64,
                                           sizes=(500, 30))
    draws = []
    for gen in range(3):
        _set_generation(state, gen)
        st.random_predictor(model, state)
        s = state.subsets.numpy()[:, 0]
        assert s[0].max() < 500 and s[1].max() < 30 and s.min() >= 0
        draws.append(s.copy())
    assert not np.array_equal(draws[0], draws[1])
    assert np.all(state.current.numpy() == 0)


# ------------------------------------------------------------------------------ symmetry moves


def test_half_turn_maps_a_spider_pose_to_itself_relabelled(device, rng):
    """The half-turn symmetry move (no recombination, no mutation): every child is its parent
    turned half a turn about its own vertical with opposite legs exchanged, which for the
    spider is the same pose with its legs relabelled: the child's joints are the parent's
    under one of the skeleton's joint symmetries (to 1e-5 m), and it is not the identity."""
    skel, clouds, cfg, model, state = _search("spider", device, rng, population=16, recombination=0.0, mutation=0.0,
                                              half_turn=1.0, exchange=0.0, sizes=(300,))
    st.init_population(model, state)
    st.offspring(model, state, cfg)
    g = state.genome.numpy()[0].astype(np.float64)
    perms = skel.joint_symmetries()
    k_gen = rs.key_of(rs.key_of(model.images.key.numpy()[0], PURPOSE["offspring"]), 0)
    for c in range(model.n_children):
        src = rs.permute(2 * (c // 2) + (c % 2), model.P, k_gen)
        child = skel.pose(g[model.P + c]).joints()
        par = skel.pose(g[src]).joints()
        d = np.linalg.norm(child[:, None] - par[None], axis=2)
        match = np.argmin(d, axis=1)
        assert np.all(d[np.arange(len(child)), match] < 1e-5)
        assert any(np.array_equal(match, p) for p in perms[1:]), match
        assert np.all((g[model.P + c, 7:] >= 0) & (g[model.P + c, 7:] <= 1))
        np.testing.assert_allclose(np.linalg.norm(g[model.P + c, 3:7]), 1.0, atol=1e-5)


def test_exchange_swaps_the_parameters_of_identical_siblings(device, rng):
    """The exchange move on the humanoid: each child carries its parent's genome with the
    slots of one pair of identical sibling subtrees (both arms or both legs) exchanged, and
    over many children both pairs occur; the root and the central chain are untouched."""
    from warpose.search.model import symmetry_maps

    skel, clouds, cfg, model, state = _search("humanoid", device, rng, population=64, recombination=0.0, mutation=0.0,
                                              exchange=1.0, half_turn=0.0, sizes=(300,))
    maps = symmetry_maps(skel)
    assert maps.shape[0] == 3  # the half-turn, the arms, the legs
    st.init_population(model, state)
    st.offspring(model, state, cfg)
    g = state.genome.numpy()[0]
    k_gen = rs.key_of(rs.key_of(model.images.key.numpy()[0], PURPOSE["offspring"]), 0)
    seen = set()
    for c in range(model.n_children):
        src = rs.permute(2 * (c // 2) + (c % 2), model.P, k_gen)
        hits = [m for m in (1, 2) if np.array_equal(g[model.P + c], g[src][maps[m]])]
        assert hits, "child is not its parent under one sibling exchange"
        seen.update(hits)
        np.testing.assert_array_equal(g[model.P + c, :7], g[src, :7])
    assert seen == {1, 2}
