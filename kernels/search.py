"""Parallel stochastic hill-climbing (Section 3.3): every individual takes ``n_steps`` random
steps in one launch, each kept only when its fitness on the current predictor improves.

A step perturbs one node, drawn uniformly among the root and the links: link parameters
get Gaussian noise of a log-uniform scale in [1e-3, 0.3] (clamped to [0, 1]); the root's
position gets the same scale times ``root_step`` [m] and its quaternion the same scale.
"""

import warp as wp

from .fitness import collision_count, nearest_surface_distance, pair_collides, subset_log_error
from .kinematics import SkeletonModel, pose_individual


@wp.func
def trial_fitness(
    model: SkeletonModel,
    points: wp.array2d[wp.vec3],
    subset: wp.array3d[wp.int32],
    inv_sigma: float,
    trial: wp.array3d[float],
    b: int,
    i: int,
    origin: wp.array3d[wp.vec3],
    rot: wp.array3d[wp.quat],
    length: wp.array3d[float],
    seg_a: wp.array3d[wp.vec3],
    seg_b: wp.array3d[wp.vec3],
    radius: wp.array3d[float],
) -> float:
    pose_individual(model, trial, b, i, origin, rot, length, seg_a, seg_b, radius)
    m = subset_log_error(model, points, subset, inv_sigma, seg_a, seg_b, radius, length, b, i, 0)
    c = float(collision_count(model, seg_a, seg_b, radius, length, b, i))
    return -(1.0 + model.epsilon * c) * m


@wp.func
def propose(
    model: SkeletonModel,
    genome: wp.array3d[float],
    trial: wp.array3d[float],
    b: int,
    i: int,
    r: int,
    root_step: float,
    n_nodes: int,
    state: wp.uint32,
):
    """Write a random step of individual (b, i) into row r of ``trial``; return the slot range changed
    and the advanced random state (Warp passes the state by value)."""
    node = wp.randi(state, 0, n_nodes)
    scale = wp.pow(10.0, -3.0 + 2.5 * wp.randf(state))
    s0 = model.node_start[node]
    s1 = model.node_start[node + 1]
    if node == 0:
        for s in range(3):
            trial[b, r, s] = genome[b, i, s] + scale * root_step * wp.randn(state)
        q = wp.quat(
            genome[b, i, 3] + scale * wp.randn(state),
            genome[b, i, 4] + scale * wp.randn(state),
            genome[b, i, 5] + scale * wp.randn(state),
            genome[b, i, 6] + scale * wp.randn(state),
        )
        q = wp.normalize(q)
        trial[b, r, 3] = q[0]
        trial[b, r, 4] = q[1]
        trial[b, r, 5] = q[2]
        trial[b, r, 6] = q[3]
    else:
        for s in range(s0, s1):
            trial[b, r, s] = wp.clamp(genome[b, i, s] + scale * wp.randn(state), 0.0, 1.0)
    return wp.vec2i(s0, s1), state


@wp.kernel
def hill_climb(
    # Model:
    model: SkeletonModel,
    # Data in:
    points: wp.array2d[wp.vec3],  # (B, N_max) [m]
    inv_sigma: wp.array[float],  # (B,) [1/m]
    root_step: wp.array[float],  # (B,) root position step scale [m]
    subset: wp.array3d[wp.int32],  # (B, 1, K) the current predictor of each image
    n_steps: int,
    seed: wp.array[wp.int32],  # (1,) in an array, so a captured CUDA graph replays with new seeds
    row0: int,  # first population row of this launch (launches over row ranges share streams)
    rows_total: int,  # rows of the whole population
    # Data in/out:
    genome: wp.array3d[float],  # (B, M, G)
    fitness: wp.array2d[float],  # (B, M) fitness on the current predictor
    valid: wp.array2d[wp.int32],  # (B, M) 1 where fitness is up to date; set to 1
    # Scratch (B, M, ...):
    trial: wp.array3d[float],
    origin: wp.array3d[wp.vec3],
    rot: wp.array3d[wp.quat],
    length: wp.array3d[float],
    seg_a: wp.array3d[wp.vec3],
    seg_b: wp.array3d[wp.vec3],
    radius: wp.array3d[float],
    # Data out:
    accepted_out: wp.array2d[wp.int32],  # (B, M) steps kept
):
    b, i = wp.tid()
    r = i
    G = genome.shape[2]
    state = wp.rand_init(seed[0], b * rows_total + row0 + i)
    for s in range(G):
        trial[b, r, s] = genome[b, i, s]
    f = fitness[b, i]
    if valid[b, i] == 0:
        f = trial_fitness(model, points, subset, inv_sigma[b], trial, b, r, origin, rot, length, seg_a, seg_b, radius)
    accepted = int(0)
    n_nodes = model.n_links + 1
    for step in range(n_steps):
        slots, state = propose(model, genome, trial, b, i, r, root_step[b], n_nodes, state)
        s0 = slots[0]
        s1 = slots[1]
        ft = trial_fitness(model, points, subset, inv_sigma[b], trial, b, r, origin, rot, length, seg_a, seg_b, radius)
        if ft > f:
            f = ft
            accepted += 1
            for s in range(s0, s1):
                genome[b, i, s] = trial[b, r, s]
        else:
            for s in range(s0, s1):
                trial[b, r, s] = genome[b, i, s]
    fitness[b, i] = f
    valid[b, i] = 1
    accepted_out[b, i] = accepted


@wp.func
def trial_fitness_lanes(
    model: SkeletonModel,
    points: wp.array2d[wp.vec3],
    subset: wp.array3d[wp.int32],
    inv_sigma: float,
    trial: wp.array3d[float],
    b: int,
    i: int,
    lane: int,
    origin: wp.array3d[wp.vec3],
    rot: wp.array3d[wp.quat],
    length: wp.array3d[float],
    seg_a: wp.array3d[wp.vec3],
    seg_b: wp.array3d[wp.vec3],
    radius: wp.array3d[float],
) -> float:
    """Eq. 1 of trial (b, i) on the predictor, the points and collision pairs shared out among
    the lanes of a block. Every lane poses the trial into its own scratch row ``i``."""
    pose_individual(model, trial, b, i, origin, rot, length, seg_a, seg_b, radius)
    bd = wp.block_dim()
    n_sub = subset.shape[2]
    acc = float(0.0)
    for k in range(lane, n_sub, bd):
        d = nearest_surface_distance(model, points[b, subset[b, 0, k]], seg_a, seg_b, radius, length, b, i)
        acc += wp.log(1.0 + d * inv_sigma)
    c = float(0.0)
    for n in range(lane, model.n_pairs, bd):
        if pair_collides(model, n, seg_a, seg_b, radius, length, b, i):
            c += 1.0
    total = wp.tile_sum(wp.tile(acc))
    count = wp.tile_sum(wp.tile(c))
    return -(1.0 + model.epsilon * count[0]) * total[0] / float(n_sub)


@wp.kernel
def hill_climb_tiled(
    # Model:
    model: SkeletonModel,
    # Data in:
    points: wp.array2d[wp.vec3],
    inv_sigma: wp.array[float],
    root_step: wp.array[float],
    subset: wp.array3d[wp.int32],
    n_steps: int,
    seed: wp.array[wp.int32],  # (1,) in an array, so a captured CUDA graph replays with new seeds
    row0: int,  # first population row of this launch (launches over row ranges share streams)
    rows_total: int,  # rows of the whole population
    # Data in/out:
    genome: wp.array3d[float],
    fitness: wp.array2d[float],
    valid: wp.array2d[wp.int32],
    # Scratch (B, M, ...):
    trial: wp.array3d[float],
    origin: wp.array3d[wp.vec3],
    rot: wp.array3d[wp.quat],
    length: wp.array3d[float],
    seg_a: wp.array3d[wp.vec3],
    seg_b: wp.array3d[wp.vec3],
    radius: wp.array3d[float],
    # Data out:
    accepted_out: wp.array2d[wp.int32],
):
    """:func:`hill_climb` with one block per individual (launch_tiled): the lanes share out the
    predictor's points and the collision pairs. Every lane draws the same random steps into
    its own scratch row (i * block_dim + lane) and takes the same decisions, so the genome
    rows they all write get identical values. Scratch arrays have M * block_dim rows.
    The same steps as :func:`hill_climb` for the same seed (sums may round differently)."""
    b, i, lane = wp.tid()
    r = i * wp.block_dim() + lane  # this lane's own scratch row
    G = genome.shape[2]
    state = wp.rand_init(seed[0], b * rows_total + row0 + i)
    for s in range(G):
        trial[b, r, s] = genome[b, i, s]
    f = fitness[b, i]
    if valid[b, i] == 0:
        f = trial_fitness_lanes(model, points, subset, inv_sigma[b], trial, b, r, lane, origin, rot, length, seg_a, seg_b, radius)
    accepted = int(0)
    n_nodes = model.n_links + 1
    for step in range(n_steps):
        slots, state = propose(model, genome, trial, b, i, r, root_step[b], n_nodes, state)
        s0 = slots[0]
        s1 = slots[1]
        ft = trial_fitness_lanes(model, points, subset, inv_sigma[b], trial, b, r, lane, origin, rot, length, seg_a, seg_b, radius)
        if ft > f:
            f = ft
            accepted += 1
            for s in range(s0, s1):
                genome[b, i, s] = trial[b, r, s]
        else:
            for s in range(s0, s1):
                trial[b, r, s] = genome[b, i, s]
    if lane == 0:
        fitness[b, i] = f
        valid[b, i] = 1
        accepted_out[b, i] = accepted
