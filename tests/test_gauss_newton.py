"""The gradient local search (kernels/gauss_newton.py): its articulated Jacobian against
float64 finite differences of the reference kinematics, on every device present, at random
poses, at the parameters' bounds and at the capsules' end caps; and its steps."""

import numpy as np
import pytest
import warp as wp

from warpose.kernels import gauss_newton as kgn
from warpose.kernels import tree_factor as ktree
from warpose.quat import quat_from_axis_angle, quat_mul, quat_normalize
from warpose.search.model import skeleton_model
from warpose.search.state import local_scratch
from warpose.skeleton import load_skeleton



def _genomes(skel, rng, n, at_bounds=False):
    G = skel.n_genome
    g = rng.uniform(0.05, 0.95, size=(n, G))
    if at_bounds:  # every other link parameter exactly at 0 or 1
        idx = np.arange(7, G)
        pick = idx[rng.random(len(idx)) < 0.5]
        g[:, pick] = rng.integers(0, 2, size=(n, len(pick))).astype(float)
    g[:, 0:3] = rng.normal(0.0, 0.5, size=(n, 3))
    g[:, 3:7] = quat_normalize(rng.normal(size=(n, 4)))
    return g


def _points(skel, g, rng, m, caps=False):
    """m points near random capsules of pose g: beside the core, or (caps) beyond its ends."""
    pose = skel.pose(g)
    a, b = pose.segments()
    live = np.flatnonzero(skel.table.len_hi > 0)
    pts = []
    for _ in range(m):
        j = rng.choice(live)
        u = rng.choice([-0.4, 1.4]) * rng.uniform(0.3, 1.0) if caps else rng.uniform(0.1, 0.9)
        c = a[j] + u * (b[j] - a[j])
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        pts.append(c + v * pose.radius[j] * rng.uniform(0.5, 2.0) + rng.normal(0, 0.002, 3))
    return np.array(pts)


def _signed(skel, g, p, j):
    pose = skel.pose(g)
    a, b = pose.segments()
    ab = b[j] - a[j]
    l2 = ab @ ab
    u = np.clip((p - a[j]) @ ab / l2, 0.0, 1.0) if l2 > 0 else 0.0
    return np.linalg.norm(p - a[j] - u * ab) - pose.radius[j]


def _perturbed(g, x, h):
    g2 = g.copy()
    if x < 3:
        g2[x] += h
    elif x < 6:
        e = np.zeros(3)
        e[x - 3] = 1.0
        g2[3:7] = quat_normalize(quat_mul(quat_from_axis_angle(e, h), quat_normalize(g[3:7])))
    else:
        g2[x + 1] += h
    return g2


def _fd_row(skel, g, p, j, h=1e-6):
    D = skel.n_genome - 1
    row = np.zeros(D)
    for x in range(D):
        if x >= 6 and g[x + 1] >= 1.0:  # one-sided inward at the upper bound (second order)
            f0, f1, f2 = (_signed(skel, _perturbed(g, x, -k * h), p, j) for k in (0, 1, 2))
            row[x] = (3 * f0 - 4 * f1 + f2) / (2 * h)
        elif x >= 6 and g[x + 1] <= 0.0:
            f0, f1, f2 = (_signed(skel, _perturbed(g, x, k * h), p, j) for k in (0, 1, 2))
            row[x] = (-3 * f0 + 4 * f1 - f2) / (2 * h)
        else:
            row[x] = (_signed(skel, _perturbed(g, x, h), p, j) - _signed(skel, _perturbed(g, x, -h), p, j)) / (2 * h)
    return row


def _kernel_rows(skel, genomes, points, device):
    B, R = 1, len(genomes)
    n = points.shape[1]
    G = skel.n_genome
    D = G - 1
    t = skel.table
    sm = skeleton_model(skel, device)
    scratch = local_scratch(B, R, t.n_links, int(t.rot_start[-1]), G, device)
    link = wp.zeros((B, R, n), dtype=wp.int32, device=device)
    dist = wp.zeros((B, R, n), dtype=float, device=device)
    jac = wp.zeros((B, R, n, D), dtype=float, device=device)
    wp.launch(kgn.jacobian_rows, dim=(B, R),
              inputs=[sm, wp.array(genomes[None].astype(np.float32), dtype=float, device=device),
                      wp.array(points[None].astype(np.float32), dtype=wp.vec3, device=device), scratch],
              outputs=[link, dist, jac], device=device)
    return link.numpy()[0], dist.numpy()[0], jac.numpy()[0]


@pytest.mark.parametrize("name", ["humanoid", "spider"])
@pytest.mark.parametrize("case", ["random", "bounds", "caps"])
def test_jacobian_matches_float64_finite_differences(device, name, case):
    skel = load_skeleton(name)
    rng = np.random.default_rng({"random": 1, "bounds": 2, "caps": 3}[case] + 10 * len(name))
    R, m = 4, 12
    g = _genomes(skel, rng, R, at_bounds=case == "bounds")
    g32 = g.astype(np.float32).astype(np.float64)  # the kernel sees float32 genomes: differentiate at those
    pts = np.stack([_points(skel, g32[r], rng, m, caps=case == "caps") for r in range(R)])
    link, dist, jac = _kernel_rows(skel, g32, pts, device)
    worst = 0.0
    for r in range(R):
        for k in range(m):
            j = int(link[r, k])
            assert j >= 0
            assert dist[r, k] == pytest.approx(_signed(skel, g32[r], pts[r, k], j), abs=2e-5)
            fd = _fd_row(skel, g32[r], pts[r, k], j)
            err = np.linalg.norm(jac[r, k] - fd) / np.linalg.norm(fd)
            worst = max(worst, err)
    assert worst <= 1e-4, f"largest relative error of a Jacobian row {worst:.2e}"


# ---------------------------------------------------------------------------------------------
# the local search in a search

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_search import eq1_ref, humanoid_cloud, joint_error, sample_surface  # noqa: E402

from warpose.search import SearchConfig, run_search  # noqa: E402
from warpose.search import step as sstep  # noqa: E402
from warpose.search.launch import LaunchPolicy  # noqa: E402
from warpose.search.model import make_model  # noqa: E402
from warpose.search.state import make_state  # noqa: E402


def _perturbed_rows(truth, M, rng, joint_sd, root_sd):
    """(M, G) copies of ``truth`` with every link parameter moved by N(0, joint_sd) (clamped to
    [0, 1]) and the root by N(0, root_sd) [m]."""
    g = np.repeat(truth[None], M, axis=0)
    g[:, 7:] = np.clip(g[:, 7:] + rng.normal(0, joint_sd, size=g[:, 7:].shape), 0, 1)
    g[:, 0:3] += rng.normal(0, root_sd, size=(M, 3))
    return g


def _local_setup(device, genomes, cloud, subset, steps, extra=0, skeleton="humanoid"):
    """A model and state of one image whose rows are ``genomes`` (M, G) and whose current
    predictor is ``subset`` (K,), with the clock letting one generation run."""
    skel = load_skeleton(skeleton)
    M = len(genomes)
    cfg = SearchConfig(population=M, local_steps=steps, local_points=extra, predictor_size=len(subset),
                       variant="CHV")
    model = make_model(skel, [cloud], cfg, device)
    state = make_state(model)
    state.genome.assign(genomes[None].astype(np.float32))
    sub = np.zeros((1, model.Q, model.K), dtype=np.int32)
    sub[0, :] = subset
    state.subsets.assign(sub)
    state.clock.limit.fill_(1)
    return skel, cfg, model, state


def test_local_steps_never_lower_the_sample_fitness_and_mostly_raise_it(device):
    """On its sample alone (no extra points), a row's Eq. 1 never falls (float64 reference),
    rises for most rows started near the truth, and every step is counted: 2 K per step."""
    skel, truth, cloud = humanoid_cloud(seed=7, n=1200)
    rng = np.random.default_rng(4)
    M, K, steps = 12, 96, 4
    g = _perturbed_rows(truth, M, rng, 0.08, 0.03)
    g = g.astype(np.float32).astype(np.float64)
    subset = rng.choice(len(cloud), size=K, replace=False)
    skel, cfg, model, state = _local_setup(device, g, cloud, subset, steps)
    pts = cloud[subset]
    before = np.array([eq1_ref(skel, x, pts) for x in g])
    sstep.local_search(model, state, LaunchPolicy(device), cfg)
    after_g = state.genome.numpy()[0].astype(np.float64)
    after = np.array([eq1_ref(skel, x, pts) for x in after_g])
    assert np.all(after >= before - 1e-5), (before, after)
    assert np.mean(after > before + 1e-4) >= 0.75, (before, after)
    assert np.all((after_g[:, 7:] >= 0) & (after_g[:, 7:] <= 1))
    np.testing.assert_allclose(np.linalg.norm(after_g[:, 3:7], axis=1), 1.0, atol=1e-5)
    assert int(state.evals.numpy()[0]) == M * steps * 2 * K


def test_local_steps_pull_a_perturbed_pose_back_toward_the_truth(device):
    """Twenty steps on the predictor and 200 points from the cloud bring poses perturbed
    from the truth (about 0.1 m mean joint error) at least halfway back, on average."""
    skel, truth, cloud = humanoid_cloud(seed=9, n=3000)
    rng = np.random.default_rng(5)
    M = 8
    g = _perturbed_rows(truth, M, rng, 0.1, 0.05)
    start = np.array([joint_error(skel, x, truth) for x in g])
    subset = rng.choice(len(cloud), size=64, replace=False)
    skel, cfg, model, state = _local_setup(device, g, cloud, subset, 20, extra=200)
    sstep.local_search(model, state, LaunchPolicy(device), cfg)
    end = np.array([joint_error(skel, x, truth) for x in state.genome.numpy()[0].astype(np.float64)])
    assert end.mean() <= 0.5 * start.mean(), (start, end)


def test_a_search_with_local_steps_counts_what_its_schedule_says(device):
    """The device's count equals the schedule's, within the budget, with the local search on."""
    skel, truth, cloud = humanoid_cloud(seed=3, n=800)
    for budget in (2e6, 5e6):
        cfg = SearchConfig(budget=budget, population=16, local_steps=2, local_points=32, hill_climb_steps=4, seed=1)
        out = run_search(skel, [cloud], cfg, device)
        np.testing.assert_array_equal(out.evals, out.planned_evals)
        assert np.all(out.evals <= budget) and np.all(out.evals > 0.5 * budget)


@pytest.mark.parametrize("name", ["humanoid", "spider"])
def test_the_tree_factorization_solves_as_float64_numpy_does(device, name):
    """The normal equations' L^T D L along the dof tree (kernels/gauss_newton.tree_factor and
    tree_solve) against numpy.linalg.solve in float64: random matrices J^T J + damping built
    from Jacobian-shaped rows (each row nonzero on one root-to-link chain of dof_parents), so
    the matrix has exactly the structure the local search makes; and the structure itself: an
    entry between two dofs neither of which is the other's ancestor is never nonzero in such a
    matrix, which is what lets the factorization skip it."""
    from warpose.search.model import dof_parents

    skel = load_skeleton(name)
    par = dof_parents(skel.table)
    D = len(par)
    assert np.all(par < np.arange(D)) and par[0] == -1
    chains = []
    for x in range(D):  # the chain of every dof: itself and its ancestors
        c, a = [], x
        while a >= 0:
            c.append(a)
            a = par[a]
        chains.append(np.array(c))
    rng = np.random.default_rng(11)
    R = 6
    mats, rhs = [], []
    for _ in range(R):
        H = np.zeros((D, D))
        for _ in range(4 * D):
            c = chains[rng.integers(D)]
            j = np.zeros(D)
            j[c] = rng.normal(size=len(c))
            H += rng.uniform(0.1, 2.0) * np.outer(j, j)
        H += np.diag(0.05 * np.diag(H) + 1e-3)
        mats.append(H)
        rhs.append(rng.normal(size=D))
    anc = np.zeros((D, D), dtype=bool)
    for x in range(D):
        anc[x, chains[x]] = True
    related = anc | anc.T
    assert np.all(np.abs(np.array(mats))[:, ~related] == 0.0)
    r_idx, c_idx = np.tril_indices(D)
    order = np.argsort(r_idx * (r_idx + 1) // 2 + c_idx)
    packed = np.stack([m[r_idx[order], c_idx[order]] for m in mats])[None].astype(np.float32)
    a = wp.array(packed, dtype=float, device=device)
    x = wp.array(np.stack(rhs)[None].astype(np.float32), dtype=float, device=device)
    wp.launch(ktree.tree_solve_rows, dim=(1, R), inputs=[wp.array(par, dtype=wp.int32, device=device)],
              outputs=[a, x], device=device)
    got = x.numpy()[0].astype(np.float64)
    for k in range(R):
        want = np.linalg.solve(mats[k], rhs[k])
        rel = np.linalg.norm(got[k] - want) / np.linalg.norm(want)
        assert rel < 1e-3, (k, rel)


def test_the_scratch_stored_rows_fastest_gives_the_same_steps(device):
    """local_scratch(rows_fastest=True), the layout a CUDA device gets (entries strided by the
    row, so a warp's threads read consecutive addresses), is a transposed view the same
    kernel reads: the local search's steps are bit for bit those of the row-major layout."""
    skel, truth, cloud = humanoid_cloud(seed=7, n=1500)
    rng = np.random.default_rng(8)
    M = 10
    g = _perturbed_rows(truth, M, rng, 0.08, 0.03)
    subset = rng.choice(len(cloud), size=64, replace=False)
    out = []
    for fast in (False, True):
        skel, cfg, model, state = _local_setup(device, g, cloud, subset, 3, extra=32)
        ref = state.local
        B, R, L = ref.origin.shape
        state.local = local_scratch(B, R, L, ref.axis.shape[2], ref.trial.shape[2], device, n_sample=ref.loss.shape[2],
                                    rows_fastest=fast)
        assert state.local.normal.is_contiguous != fast
        sstep.local_search(model, state, LaunchPolicy(device), cfg)
        out.append(state.genome.numpy().copy())
    assert not np.array_equal(out[0][0, :M], g.astype(np.float32))  # the steps moved the rows
    np.testing.assert_array_equal(out[0], out[1])


@pytest.mark.parametrize("name", ["humanoid", "spider"])
def test_the_wide_and_the_one_thread_a_row_steps_agree(device, name):
    """policy.wide_local: the six launches a step (a thread a row, a (row, point) or a (row,
    dof); the GPU's) and one thread a row for the whole call (gn_rows; the CPU's) take the same
    steps: bit for bit on the CPU (the same functions, the same order of every sum and product),
    to float32 rounding on a GPU (whose compiler may fuse a multiply-add in one and not the
    other), with the same evaluations counted."""
    if name == "humanoid":
        skel, truth, cloud = humanoid_cloud(seed=7, n=1500)
    else:
        skel = load_skeleton("spider")
        truth = skel.random_genomes(np.random.default_rng(3), 1)[0]
        cloud = sample_surface(skel, truth, 1500, np.random.default_rng(4))
    rng = np.random.default_rng(8)
    M = 10
    g = _perturbed_rows(truth, M, rng, 0.08, 0.03)
    subset = rng.choice(len(cloud), size=64, replace=False)
    out, evals = [], []
    for wide in (False, True):
        skel, cfg, model, state = _local_setup(device, g, cloud, subset, 3, extra=32, skeleton=name)
        policy = LaunchPolicy(device)
        policy.wide_local = wide
        sstep.local_search(model, state, policy, cfg)
        out.append(state.genome.numpy().copy())
        evals.append(int(state.evals.numpy()[0]))
    assert not np.array_equal(out[0][0, :M], g.astype(np.float32))  # the steps moved the rows
    assert evals[0] == evals[1] > 0
    if wp.get_device(device).is_cpu:
        np.testing.assert_array_equal(out[0], out[1])
    else:
        np.testing.assert_allclose(out[0], out[1], atol=1e-4)


def _solve_case(name):
    """(skeleton, a genome, a cloud on its surface) of ``name``: a preset, or chain-N, a tree of
    N links of two rotations each (warpose.bench's link sweep)."""
    from warpose.bench import _chain_skeleton

    rng = np.random.default_rng(21)
    skel = _chain_skeleton(int(name.split("-")[1])) if name.startswith("chain-") else load_skeleton(name)
    truth = skel.random_genomes(rng, 1)[0]
    truth[0:3] = (0.0, 1.0, 0.0)
    return skel, truth, sample_surface(skel, truth, 1200, rng)


def _posed_sample(device, name, *, seed, rows, predictor, extra):
    """(model, state) of ``rows`` perturbed copies of :func:`_solve_case`'s pose of ``name``, a
    local step's first stages run on them (gn_begin: the poses; gn_points: each sample point's
    nearest link, distance, weight and Jacobian row), the normal equations not yet formed."""
    skel, truth, cloud = _solve_case(name)
    rng = np.random.default_rng(seed)
    g = _perturbed_rows(truth, rows, rng, 0.1, 0.04)
    subset = rng.choice(len(cloud), size=predictor, replace=False)
    _, _, model, state = _local_setup(device, g, cloud, subset, 1, extra=extra, skeleton=skel)
    sc, sk, clock, d = state.local, model.skel, state.clock, model.device
    wp.launch(kgn.gn_begin, dim=(1, rows), inputs=[sk, clock, state.genome, 1, 0.01, 0], outputs=[sc], device=d)
    wp.launch(kgn.gn_points, dim=(1, rows, sc.loss.shape[2]), inputs=[sk, model.images, clock, state.subsets,
                                                                     state.current, state.genome, 7, 0],
              outputs=[sc], device=d)
    return model, state


@pytest.mark.parametrize("name", ["humanoid", "spider", "chain-1", "chain-33", "chain-64"])
def test_the_solve_a_block_a_row_equals_the_solve_a_thread_a_row(device, name):
    """gn_solve_tiled (a block a row, the normal equations in shared memory, the factorization
    a dof at a time with its updates shared out) against gn_solve (one thread a row in global
    memory) on the same normal equations: the same step, trial genome, trial pose and current
    fitness, bit for bit on the CPU and to float32 rounding on a GPU; and the step against
    numpy's float64 solve of the damped matrix, for skeletons of 1, 8, 17, 33 and 64 links."""
    from warpose.kernels.search import size_class

    M = 6
    model, state = _posed_sample(device, name, seed=5, rows=M, predictor=48, extra=16)
    sc, sk, clock, d = state.local, model.skel, state.clock, model.device
    D = model.G - 1
    # the factorization's pairs are laid out as the normal equations' (dof_pairs: x's pairs from pair_start[x])
    np.testing.assert_array_equal(sk.pair_x.numpy(), np.repeat(np.arange(D), np.diff(sk.pair_start.numpy())))
    wp.launch(kgn.gn_normal, dim=(1, M, sk.pair_x.shape[0] + D), inputs=[sk, clock, 0], outputs=[sc], device=d)
    normal = sc.normal.numpy().copy()
    rhs = sc.rhs.numpy()[0].astype(np.float64)
    fields = ("delta", "trial", "f_cur", "t_seg_a", "t_seg_b", "t_radius", "t_length", "t_rot")
    out = []
    for tiled in (False, True):
        sc.normal.assign(normal)
        for f in fields:
            getattr(sc, f).zero_()
        if tiled:
            kernel = kgn.gn_solve_tiled_kernel(size_class(sk.pair_x.shape[0]), size_class(D))
            wp.launch_tiled(kernel, dim=(1, M), inputs=[sk, clock, state.genome, 0], outputs=[sc],
                            block_dim=kgn.SOLVE_BLOCK, device=d)
        else:
            wp.launch(kgn.gn_solve, dim=(1, M), inputs=[sk, clock, state.genome, 0], outputs=[sc], device=d)
        out.append({f: getattr(sc, f).numpy()[0, :M].copy() for f in fields})
    assert np.any(out[0]["delta"] != 0.0)
    for f in fields:
        if wp.get_device(device).is_cpu:
            np.testing.assert_array_equal(out[1][f], out[0][f], err_msg=f)
        else:
            np.testing.assert_allclose(out[1][f], out[0][f], rtol=1e-4, atol=1e-6, err_msg=f)
    # the float64 reference: the damped matrix J^T W J (1 + lam) on its diagonal + mu, solved for -g
    r_idx, c_idx = np.tril_indices(D)
    lam = float(sc.lam.numpy()[0, 0])
    for i in range(M):
        packed = normal[0, i].astype(np.float64)
        A = np.zeros((D, D))
        A[r_idx, c_idx] = packed[r_idx * (r_idx + 1) // 2 + c_idx]
        A = A + np.tril(A, -1).T
        big = np.max(np.diag(A))
        A[np.diag_indices(D)] = np.diag(A) * (1.0 + lam) + 1e-6 * big + 1e-12
        want = np.linalg.solve(A, -rhs[i])
        got = out[1]["delta"][i].astype(np.float64)
        assert np.linalg.norm(got - want) <= 2e-3 * np.linalg.norm(want) + 1e-9, (i, got, want)


@pytest.mark.parametrize("name", ["humanoid", "spider", "chain-17"])
def test_the_normal_equations_are_float64_numpys_of_the_jacobian_rows(device, name):
    """gn_normal (a thread an entry: a structural pair (x, a) of J^T W J, or an entry of g)
    against float64 NumPy on the same inputs (the scratch's Jacobian rows, weights, distances
    and nearest links after gn_points): every pair of a dof and its ancestor is
    sum_m w_m J[m, x] J[m, a] over the points whose row holds both dofs, g[x] = sum_m w_m J[m, x]
    d_m; the entries that are no pair are never written (they stay at a marker)."""
    M = 5
    model, state = _posed_sample(device, name, seed=9, rows=M, predictor=40, extra=24)
    sc, sk, clock, d = state.local, model.skel, state.clock, model.device
    n, D = sc.loss.shape[2], model.G - 1
    sc.normal.fill_(-7.0)
    wp.launch(kgn.gn_normal, dim=(1, M, sk.pair_x.shape[0] + D), inputs=[sk, clock, 0], outputs=[sc], device=d)
    got, got_g = sc.normal.numpy()[0].astype(np.float64), sc.rhs.numpy()[0].astype(np.float64)
    jac, w = sc.jac.numpy()[0].astype(np.float64), sc.weight.numpy()[0].astype(np.float64)
    dist, link = sc.dist.numpy()[0].astype(np.float64), sc.link.numpy()[0]
    dof_link, sub_end = sk.dof_link.numpy(), sk.subtree_end.numpy()
    radius = sk.dof_radius.numpy() != 0
    px, pa = sk.pair_x.numpy(), sk.pair_a.numpy()

    def holds(x, j):  # whether a point nearest link j has dof x in its Jacobian row
        lx = dof_link[x]
        return lx < 0 or (lx <= j < sub_end[lx] and (not radius[x] or j == lx))

    tri = px * (px + 1) // 2 + pa
    assert np.all(got[:, np.setdiff1d(np.arange(got.shape[1]), tri)] == -7.0)  # the rest untouched
    assert np.sum(link[:M] >= 0) > M * n // 2  # most points found a link
    for i in range(M):
        on = [[link[i, m] >= 0 and holds(x, link[i, m]) for m in range(n)] for x in range(D)]
        on = np.array(on)  # (D, n)
        want_g = np.array([np.sum((w[i] * jac[i, :, x] * dist[i])[on[x]]) for x in range(D)])
        want = np.array([np.sum((w[i] * jac[i, :, x] * jac[i, :, a])[on[x] & on[a]]) for x, a in zip(px, pa)])
        scale = np.max(np.abs(want)) + 1e-30
        np.testing.assert_allclose(got[i, tri], want, rtol=1e-4, atol=1e-5 * scale)
        np.testing.assert_allclose(got_g[i], want_g, rtol=1e-4, atol=1e-5 * (np.max(np.abs(want_g)) + 1e-30))
