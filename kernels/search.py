"""Parallel stochastic hill-climbing (Section 3.3): every individual takes ``n_steps`` random
steps in one launch, each kept only when its fitness on the current predictor improves.

A step perturbs one node, drawn uniformly among the root and the links: link parameters
get Gaussian noise of a log-uniform scale in [1e-3, 0.3] (clamped to [0, 1]); the root's
position gets the same scale times ``root_step`` [m] and its quaternion the same scale.
"""

import warp as wp

from .fitness import collision_count, subset_log_error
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
    m = subset_log_error(model, points, subset, inv_sigma, seg_a, seg_b, radius, b, i, 0)
    c = float(collision_count(model, seg_a, seg_b, radius, b, i))
    return -(1.0 + model.epsilon * c) * m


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
    seed: int,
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
    G = genome.shape[2]
    state = wp.rand_init(seed, b * genome.shape[1] + i)
    for s in range(G):
        trial[b, i, s] = genome[b, i, s]
    f = fitness[b, i]
    if valid[b, i] == 0:
        f = trial_fitness(model, points, subset, inv_sigma[b], trial, b, i, origin, rot, length, seg_a, seg_b, radius)
    accepted = int(0)
    n_nodes = model.n_links + 1
    for step in range(n_steps):
        node = wp.randi(state, 0, n_nodes)
        scale = wp.pow(10.0, -3.0 + 2.5 * wp.randf(state))
        s0 = model.node_start[node]
        s1 = model.node_start[node + 1]
        if node == 0:
            for s in range(3):
                trial[b, i, s] = genome[b, i, s] + scale * root_step[b] * wp.randn(state)
            q = wp.quat(
                genome[b, i, 3] + scale * wp.randn(state),
                genome[b, i, 4] + scale * wp.randn(state),
                genome[b, i, 5] + scale * wp.randn(state),
                genome[b, i, 6] + scale * wp.randn(state),
            )
            q = wp.normalize(q)
            trial[b, i, 3] = q[0]
            trial[b, i, 4] = q[1]
            trial[b, i, 5] = q[2]
            trial[b, i, 6] = q[3]
        else:
            for s in range(s0, s1):
                trial[b, i, s] = wp.clamp(genome[b, i, s] + scale * wp.randn(state), 0.0, 1.0)
        ft = trial_fitness(model, points, subset, inv_sigma[b], trial, b, i, origin, rot, length, seg_a, seg_b, radius)
        if ft > f:
            f = ft
            accepted += 1
            for s in range(s0, s1):
                genome[b, i, s] = trial[b, i, s]
        else:
            for s in range(s0, s1):
                trial[b, i, s] = genome[b, i, s]
    fitness[b, i] = f
    valid[b, i] = 1
    accepted_out[b, i] = accepted
