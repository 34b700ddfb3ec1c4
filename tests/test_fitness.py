"""Eq. 1 on the device (kernels/fitness.py through warpose.search.harness.KernelHarness, and
warpose.search.score.score_poses) against a float64 NumPy Eq. 1, self-collision counts, and
the evaluation counter."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from warpose.kernels.fitness import collision_counts
from warpose.skeleton import load_skeleton, skeleton_from_dict
from warpose.search.model import cloud_sigma, skeleton_model
from warpose.errors import InputError
from warpose.search.harness import KernelHarness
from warpose.search.score import score_poses

ATOL = 5e-5
RTOL = 5e-5
MARGIN = 1e-4  # collision pairs this close to touching may go either way in float32


# ---------------------------------------------------------------------------------------------
# float64 NumPy references


def point_segment_distance(p, a, b):
    """(N,) distances of points p (N, 3) to segment a-b."""
    ab = b - a
    den = float(ab @ ab)
    s = np.zeros(len(p)) if den == 0.0 else np.clip((p - a) @ ab / den, 0.0, 1.0)
    return np.linalg.norm(p - a - s[:, None] * ab, axis=1)


def segment_distance(p1, q1, p2, q2) -> float:
    """Exact segment-segment distance: interior stationary point or a boundary edge."""
    c = [point_segment_distance(p[None], p2, q2)[0] for p in (p1, q1)]
    c += [point_segment_distance(p[None], p1, q1)[0] for p in (p2, q2)]
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, b, cc, f = d1 @ d1, d2 @ d2, d1 @ d2, d1 @ r, d2 @ r
    det = a * e - b * b
    if det > 1e-14 * max(a * e, 1e-300):
        s, t = (b * f - cc * e) / det, (a * f - b * cc) / det
        if 0 <= s <= 1 and 0 <= t <= 1:
            c.append(np.linalg.norm(p1 + s * d1 - p2 - t * d2))
    return float(min(c))


def pose_arrays(skel, genome):
    """float64 capsules of (n, G) genomes: seg_a, seg_b (n, L, 3), radius (n, L)."""
    pose = skel.pose(genome)
    a, b = pose.segments()
    return a, b, pose.radius


def collision_range(skel, a, b, r) -> tuple[int, int]:
    """(certain, possible) collision counts of one individual: pairs of skel.table.pairs whose
    core distance is below r_i + r_j by more than MARGIN, and those within MARGIN of it too."""
    lo = hi = 0
    for i, j in skel.table.pairs:
        gap = segment_distance(a[i], b[i], a[j], b[j]) - (r[i] + r[j])
        lo += gap < -MARGIN
        hi += gap < MARGIN
    return lo, hi


def nearest_distance(skel, pts, a, b, r):
    """(N,) Eq. 2-3: min over links with len_hi > 0 of |dist(p, core) - r|."""
    d = [np.abs(point_segment_distance(pts, a[k], b[k]) - r[k]) for k in range(skel.n_links) if skel.table.len_hi[k] > 0]
    return np.min(d, axis=0)


def eq1(skel, pts, a, b, r, c, sigma) -> float:
    """F = -(1 + eps c) mean ln(1 + d / sigma)."""
    d = nearest_distance(skel, pts, a, b, r)
    return float(-(1.0 + skel.epsilon * c) * np.mean(np.log1p(d / sigma)))


def _f64(x):
    return np.asarray(x, dtype=np.float32).astype(np.float64)


# ---------------------------------------------------------------------------------------------
# fixtures


def random_skeleton(rng):
    """A small random tree: branches, a zero-length link, a fixed link, ball joints."""
    links = [
        {"name": "body", "parent": "root", "length": [0.3, 0.5], "radius": [0.3, 0.9]},
        {"name": "ball", "parent": "body", "length": [0.0, 0.0], "radius": [0, 0],
         "rotation": [{"axis": [1, 0, 0], "range": [-90, 90]}, {"axis": [0, 1, 0], "range": [-90, 90]},
                      {"axis": [0, 0, 1], "range": [-90, 90]}]},
        {"name": "arm", "parent": "ball", "length": [0.2, 0.4], "radius": [0.1, 0.5], "direction": [1, 0, 0]},
        {"name": "hand", "parent": "arm", "length": [0.15, 0.15], "radius": [0.4, 0.4],
         "rotation": [{"axis": [0, 0, 1], "range": [-150, 150]}]},
        {"name": "leg", "parent": "body", "length": [0.3, 0.5], "radius": [0.2, 0.6], "attach": 0.5,
         "direction": [0, 0, -1], "rotation": [{"axis": [1, 0, 0], "range": [-170, 170]}]},
        {"name": "tail", "parent": "root", "length": [0.2, 0.6], "radius": [0.1, 0.3], "direction": [0, 1, 0],
         "rotation": [{"axis": [0, 0, 1], "range": [-170, 170]}]},
    ]
    rng.shuffle(links)
    return skeleton_from_dict({"name": "rnd", "epsilon": 0.3, "links": links})


def make_population(skel, clouds, M, device):
    return KernelHarness(skel, clouds, device, M)


def random_genomes(skel, rng, clouds, M):
    """(B, M, G) genomes with the root on a cloud point, as float32 round-trips them."""
    g = np.stack([skel.random_genomes(rng, M, c) for c in clouds])
    return _f64(g)


def random_clouds(rng, sizes, centre=(0.0, 0.0, 0.0), spread=0.5):
    return [np.asarray(centre) + rng.normal(size=(n, 3)) * spread for n in sizes]


SKELETONS = ["spider", "humanoid", "random"]


def _skel(name, rng):
    return random_skeleton(rng) if name == "random" else load_skeleton(name)


# ---------------------------------------------------------------------------------------------
# Eq. 1 on predictor subsets and on the full cloud


@pytest.mark.parametrize("name", SKELETONS)
def test_subset_fitness_matches_numpy_eq1(device, rng, name):
    """subset_fitness (B, M, Q) equals NumPy Eq. 1 on each predictor's points: nearest capsule
    surface over links with len_hi > 0, sigma = cloud_sigma, collision factor 1 + eps c."""
    skel = _skel(name, rng)
    clouds = random_clouds(rng, [300, 170])
    B, M, Q, K = 2, 12, 3, 40
    pop = make_population(skel, clouds, M, device)
    g = random_genomes(skel, rng, clouds, M)
    pop.upload(g)
    subsets = np.stack([rng.integers(0, len(c), size=(Q, K)) for c in clouds]).astype(np.int32)
    got = pop.score_subsets(M, wp.array(subsets, dtype=wp.int32, device=device))
    assert got.shape == (B, M, Q) and np.isfinite(got).all()
    kcol = pop.collisions(M)
    for bi, cloud in enumerate(clouds):
        P = _f64(cloud)
        sigma = cloud_sigma(cloud)
        a, b, r = pose_arrays(skel, g[bi])
        for i in range(M):
            lo, hi = collision_range(skel, a[i], b[i], r[i])
            assert lo <= kcol[bi, i] <= hi
            for q in range(Q):
                want = eq1(skel, P[subsets[bi, q]], a[i], b[i], r[i], kcol[bi, i], sigma)
                np.testing.assert_allclose(got[bi, i, q], want, atol=ATOL, rtol=RTOL)


@pytest.mark.parametrize("name", SKELETONS)
def test_full_fitness_matches_numpy_eq1(device, rng, name):
    """KernelHarness.score_full equals NumPy Eq. 1 on every point of each cloud (clouds of
    different sizes, several 256-point chunks, members in any order)."""
    skel = _skel(name, rng)
    clouds = random_clouds(rng, [700, 260], centre=(0.0, 3.0, 0.0))
    B, M, T = 2, 10, 5
    pop = make_population(skel, clouds, M, device)
    g = random_genomes(skel, rng, clouds, M)
    pop.upload(g)
    members = np.stack([rng.choice(M, size=T, replace=False) for _ in range(B)]).astype(np.int32)
    got = pop.score_full(members)
    assert got.shape == (B, T) and np.isfinite(got).all()
    kcol = pop.collisions(M)
    for bi, cloud in enumerate(clouds):
        P = _f64(cloud)
        a, b, r = pose_arrays(skel, g[bi])
        for t, i in enumerate(members[bi]):
            lo, hi = collision_range(skel, a[i], b[i], r[i])
            assert lo <= kcol[bi, i] <= hi
            want = eq1(skel, P, a[i], b[i], r[i], kcol[bi, i], cloud_sigma(cloud))
            np.testing.assert_allclose(got[bi, t], want, atol=ATOL, rtol=RTOL)


@pytest.mark.parametrize("name", SKELETONS)
def test_score_poses_matches_numpy_eq1_and_the_kernel_harness(device, rng, name):
    """score_poses equals NumPy Eq. 1 on every point of each cloud (clouds of different sizes),
    equals the kernel harness's full-cloud score (the search's own launches on a search state)
    bit for bit, and counts n N_b evaluations an image."""
    skel = _skel(name, rng)
    clouds = random_clouds(rng, [700, 260], centre=(0.0, 3.0, 0.0))
    B, M = 2, 7
    g = random_genomes(skel, rng, clouds, M)
    got, evals = score_poses(skel, clouds, g, device)
    assert got.shape == (B, M) and got.dtype == np.float64 and np.isfinite(got).all()
    assert evals.dtype == np.int64 and list(evals) == [M * len(c) for c in clouds]
    pop = make_population(skel, clouds, M, device)
    pop.upload(g)
    np.testing.assert_array_equal(got, pop.score_full(np.tile(np.arange(M, dtype=np.int32), (B, 1))))
    kcol = pop.collisions(M)
    for bi, cloud in enumerate(clouds):
        P = _f64(cloud)
        a, b, r = pose_arrays(skel, g[bi])
        for i in range(M):
            lo, hi = collision_range(skel, a[i], b[i], r[i])
            assert lo <= kcol[bi, i] <= hi
            want = eq1(skel, P, a[i], b[i], r[i], kcol[bi, i], cloud_sigma(cloud))
            np.testing.assert_allclose(got[bi, i], want, atol=ATOL, rtol=RTOL)


def test_score_poses_takes_given_sigmas_and_refuses_bad_shapes(rng):
    """Given sigmas are the ones Eq. 1 divides by; genomes that are not (B, n, G) for B clouds,
    and clouds that are not (N >= 1, 3), are refused; no poses score to empty arrays."""
    skel = load_skeleton("spider")
    clouds = random_clouds(rng, [50, 80])
    g = random_genomes(skel, rng, clouds, 3)
    sig = np.array([cloud_sigma(c) for c in clouds])
    np.testing.assert_array_equal(score_poses(skel, clouds, g, "cpu", sigma=sig)[0], score_poses(skel, clouds, g, "cpu")[0])
    assert not np.array_equal(score_poses(skel, clouds, g, "cpu", sigma=2 * sig)[0], score_poses(skel, clouds, g, "cpu")[0])
    with pytest.raises(InputError, match="genomes of shape"):
        score_poses(skel, clouds, g[0], "cpu")
    with pytest.raises(InputError, match="genomes of shape"):
        score_poses(skel, clouds[:1], g, "cpu")
    with pytest.raises(InputError, match="genomes of shape"):
        score_poses(skel, clouds, g[:, :, :-1], "cpu")
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        score_poses(skel, [clouds[0], np.zeros((0, 3))], g, "cpu")
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        score_poses(skel, [clouds[0], np.zeros((5, 2))], g, "cpu")
    fit, evals = score_poses(skel, clouds, g[:, :0], "cpu")
    assert fit.shape == (2, 0) and list(evals) == [0, 0]


def test_fitness_is_zero_for_points_on_the_surface(device, rng):
    """A cloud sampled on the surfaces of a collision-free pose scores F = 0 (its maximum)."""
    skel = load_skeleton("spider")
    g = skel.rest_genome()[None]
    a, b, r = pose_arrays(skel, g)
    pts = []
    for k in range(skel.n_links):
        ax = (b[0, k] - a[0, k]) / np.linalg.norm(b[0, k] - a[0, k])
        perp = np.cross(ax, rng.normal(size=(40, 3)))
        perp /= np.linalg.norm(perp, axis=1, keepdims=True)
        pts.append(a[0, k] + rng.uniform(0, 1, (40, 1)) * (b[0, k] - a[0, k]) + r[0, k] * perp)
    cloud = np.concatenate(pts)
    pop = make_population(skel, [cloud], 1, device)
    pop.upload(g[None])
    assert collision_range(skel, a[0], b[0], r[0]) == (0, 0)
    np.testing.assert_allclose(pop.score_full(np.zeros((1, 1), np.int32)), 0.0, atol=ATOL)


def test_zero_length_links_never_explain_points(device):
    """Links whose length is fixed at zero (joints of a ball cascade) are skipped by Eq. 2: a
    point exactly at the zero-length link, inside the real link's capsule, is at the real
    capsule's surface distance (its radius), not at distance 0."""
    d = {"name": "z", "links": [
        {"name": "a", "parent": "root", "length": [1, 1], "radius": [0.5, 0.5]},  # r = 0.25
        {"name": "j", "parent": "a", "length": [0, 0], "radius": [0, 0], "attach": 0.5},
    ]}
    skel = skeleton_from_dict(d)
    assert not skel.table.geometric[1]
    cloud = np.array([[0.0, 0.0, 0.5], [0.5, 0.0, 0.5], [0.0, 0.0, 2.0]])
    pop = make_population(skel, [cloud], 1, device)
    pop.upload(np.array([[[0, 0, 0, 0, 0, 0, 1.0]]]))
    got = pop.score_full(np.zeros((1, 1), np.int32))[0, 0]
    dist = np.array([0.25, 0.25, 1.0])  # to the capsule of radius 0.25 around z in [0.25, 0.75]
    want = -np.mean(np.log1p(dist / cloud_sigma(cloud)))
    np.testing.assert_allclose(got, want, atol=ATOL, rtol=RTOL)


# ---------------------------------------------------------------------------------------------
# self-collisions


def _launch_counts(skel, a, b, r, device):
    """collision_counts on capsules (B, M, L, ...) given directly; output poisoned with -1.
    Each capsule's length is its core segment's plus both caps."""
    B, M, L = r.shape
    length = np.linalg.norm(b - a, axis=-1) + 2.0 * r
    out = wp.array(np.full((B, M), -1, np.int32), dtype=wp.int32, device=device)
    wp.launch(
        collision_counts,
        dim=(B, M),
        inputs=[skeleton_model(skel, device),
                wp.array(a.astype(np.float32), dtype=wp.vec3, device=device),
                wp.array(b.astype(np.float32), dtype=wp.vec3, device=device),
                wp.array(r.astype(np.float32), dtype=float, device=device),
                wp.array(length.astype(np.float32), dtype=float, device=device)],
        outputs=[out],
        device=device,
    )
    return out.numpy()


@pytest.mark.parametrize("name", SKELETONS)
def test_collision_counts_match_numpy(device, rng, name):
    """collision_counts equals the number of skel.table.pairs whose cores are closer than
    r_i + r_j, on random poses where both colliding and collision-free individuals occur."""
    skel = _skel(name, rng)
    B, M = 2, 64
    g = skel.random_genomes(rng, B * M)
    # shrink the radii of half the individuals so collision-free poses occur as well
    rad_slots = skel.table.rad_slot[skel.table.rad_slot >= 0]
    g[: B * M // 2, rad_slots] = 0.0
    g = _f64(g)
    a, b, r = pose_arrays(skel, g)
    if name != "random":
        r[: B * M // 4] = 0.0  # a quarter with zero radius: no collision at all
    got = _launch_counts(skel, a.reshape(B, M, -1, 3), b.reshape(B, M, -1, 3), r.reshape(B, M, -1), device).reshape(-1)
    want = [collision_range(skel, a[i], b[i], _f64(r[i])) for i in range(B * M)]
    lo = np.array([w[0] for w in want])
    hi = np.array([w[1] for w in want])
    assert np.all((lo <= got) & (got <= hi))
    assert (got == 0).sum() >= 5, "no collision-free individual: the test does not cover that case"
    assert (got > 0).sum() >= 5, "no colliding individual: the test does not cover that case"


def _crossed_arms(dir_l, dir_r) -> dict:
    """Two-arm body: shoulders along +-X under the root, forearms hanging off each shoulder end
    (radius 0.2 x l/2 = 0.05 m), pointing along the given rest directions."""
    return {"name": "arms", "epsilon": 0.5, "links": [
        {"name": "shoulder_l", "parent": "root", "length": [0.2, 0.2], "radius": [0.2, 0.2], "direction": [1, 0, 0]},
        {"name": "shoulder_r", "parent": "root", "length": [0.2, 0.2], "radius": [0.2, 0.2], "direction": [-1, 0, 0]},
        {"name": "fore_l", "parent": "shoulder_l", "length": [0.5, 0.5], "radius": [0.2, 0.2], "direction": dir_l},
        {"name": "fore_r", "parent": "shoulder_r", "length": [0.5, 0.5], "radius": [0.2, 0.2], "direction": dir_r},
    ]}


def test_crossed_forearms_count_as_one_collision(device):
    """Forearms crossed through each other (an X in front of the body) are one collision, and
    the same body with the forearms pointing away from each other has none; the collision
    factor (1 + eps c) scales the fitness."""
    crossed = skeleton_from_dict(_crossed_arms([-0.8, 0.6, 0], [0.8, 0.6, 0]))
    apart = skeleton_from_dict(_crossed_arms([0.8, 0.6, 0], [-0.8, 0.6, 0]))
    names = crossed.link_names
    pair = sorted((names.index("fore_l"), names.index("fore_r")))
    assert pair in crossed.table.pairs.tolist()
    cloud = np.array([[0.0, 1.0, 0.0], [0.1, 0.5, 0.2], [-0.3, 0.2, 0.1], [0.2, -0.1, 0.0]])
    g = np.array([[[0, 0, 0, 0, 0, 0, 1.0]]])
    for skel, c in ((crossed, 1), (apart, 0)):
        pop = make_population(skel, [cloud], 1, device)
        pop.upload(g)
        f = pop.score_full(np.zeros((1, 1), np.int32))[0, 0]
        assert pop.collisions(1)[0, 0] == c
        a, b, r = pose_arrays(skel, g[0])
        assert collision_range(skel, a[0], b[0], r[0]) == (c, c)
        want = eq1(skel, cloud, a[0], b[0], r[0], c, cloud_sigma(cloud))
        np.testing.assert_allclose(f, want, atol=ATOL, rtol=RTOL)


def test_adjacent_and_sibling_links_never_collide(device):
    """Overlapping parent-child links and overlapping children of one parent (here: every link
    under the root, and the clavicles and head under the torso of the humanoid) are not counted."""
    skel = load_skeleton("humanoid")
    names = skel.link_names
    pairs = {tuple(p) for p in skel.table.pairs.tolist()}
    ix = names.index
    for u, v in [("pelvis", "torso"), ("torso", "head"), ("head", "clavicle_l"), ("clavicle_l", "clavicle_r"),
                 ("upper_arm_l", "forearm_l"), ("pelvis", "hip_l"), ("hip_l", "hip_r"), ("hip_l", "thigh_l")]:
        assert tuple(sorted((ix(u), ix(v)))) not in pairs, (u, v)
    assert tuple(sorted((ix("forearm_l"), ix("forearm_r")))) in pairs
    assert tuple(sorted((ix("thigh_l"), ix("thigh_r")))) in pairs
    # every capsule stacked on the same spot: only the listed pairs count
    L = skel.n_links
    a = np.zeros((1, 1, L, 3))
    b = np.zeros((1, 1, L, 3))
    b[..., 2] = 0.3
    r = np.full((1, 1, L), 0.05)
    assert _launch_counts(skel, a, b, r, device)[0, 0] == len(pairs)


# ---------------------------------------------------------------------------------------------
# the evaluation counter


def test_subset_scoring_counts_n_q_k_evaluations(device, rng):
    """score_subsets of n individuals on Q predictors of K points adds exactly n * Q * K to every
    image's evaluation counter."""
    skel = load_skeleton("spider")
    clouds = random_clouds(rng, [200, 90])
    pop = make_population(skel, clouds, 16, device)
    pop.upload(random_genomes(skel, rng, clouds, 16))
    before = pop.evals.copy()
    for n, Q, K in ((16, 3, 20), (5, 1, 7), (1, 4, 64)):
        subsets = np.stack([rng.integers(0, len(c), size=(Q, K)) for c in clouds]).astype(np.int32)
        pop.score_subsets(n, wp.array(subsets, dtype=wp.int32, device=device))
        np.testing.assert_array_equal(pop.evals - before, [n * Q * K] * 2)
        before = pop.evals.copy()


def test_full_scoring_counts_t_n_evaluations(device, rng):
    """score_full of T members adds exactly T * N_b to image b's counter (N_b its own size)."""
    skel = load_skeleton("spider")
    clouds = random_clouds(rng, [300, 123])
    pop = make_population(skel, clouds, 8, device)
    pop.upload(random_genomes(skel, rng, clouds, 8))
    for T in (1, 3, 8):
        before = pop.evals.copy()
        pop.score_full(np.tile(np.arange(T, dtype=np.int32), (2, 1)))
        np.testing.assert_array_equal(pop.evals - before, [T * 300, T * 123])
