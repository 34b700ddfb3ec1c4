"""Eq. 1 on the device: F = -(1 + eps c) * (1/N) sum_n ln(1 + ||p*(theta) - p_n|| / sigma).

``p*`` is the nearest capsule surface point over all links (Eq. 2, 3), ``c`` the number of
intersecting non-adjacent link pairs. Clouds of a batch are padded to (B, N_max) with
``n_points`` (B,) valid points each; every reduction runs in a fixed order, so results are
the same from run to run on one device.
"""

import warp as wp

from .geometry import capsule_surface_distance, segment_segment_distance
from .kinematics import SkeletonModel


@wp.func
def nearest_surface_distance(
    model: SkeletonModel,
    p: wp.vec3,
    seg_a: wp.array3d[wp.vec3],
    seg_b: wp.array3d[wp.vec3],
    radius: wp.array3d[float],
    length: wp.array3d[float],
    b: int,
    i: int,
) -> float:
    """min over links of the distance from p to the link's surface (links of zero length skipped).

    A capsule of length l lies in the sphere of radius l / 2 about its segment's midpoint, so
    its surface is at least |p - mid| - l / 2 away: a link whose sphere is farther than the
    nearest surface found so far is passed over without the exact distance (same result)."""
    dmin = float(1.0e30)
    for j in range(model.n_links):
        if model.len_hi[j] > 0.0:
            a = seg_a[b, i, j]
            e = seg_b[b, i, j]
            dc = p - 0.5 * (a + e)
            reach = 0.5 * length[b, i, j] + dmin
            if wp.dot(dc, dc) < reach * reach:
                dmin = wp.min(dmin, capsule_surface_distance(p, a, e, radius[b, i, j]))
    return dmin


@wp.func
def pair_collides(
    model: SkeletonModel,
    n: int,
    seg_a: wp.array3d[wp.vec3],
    seg_b: wp.array3d[wp.vec3],
    radius: wp.array3d[float],
    length: wp.array3d[float],
    b: int,
    i: int,
) -> bool:
    """Whether collision pair n of individual (b, i) intersects (segment distance < r_i + r_j).
    Capsules whose bounding spheres (radius l / 2 about the midpoint) are apart cannot."""
    pi = model.pair_i[n]
    pj = model.pair_j[n]
    ai = seg_a[b, i, pi]
    bi = seg_b[b, i, pi]
    aj = seg_a[b, i, pj]
    bj = seg_b[b, i, pj]
    dc = 0.5 * (ai + bi - aj - bj)
    reach = 0.5 * (length[b, i, pi] + length[b, i, pj])
    if wp.dot(dc, dc) >= reach * reach:
        return False
    return segment_segment_distance(ai, bi, aj, bj) < radius[b, i, pi] + radius[b, i, pj]


@wp.func
def collision_count(
    model: SkeletonModel,
    seg_a: wp.array3d[wp.vec3],
    seg_b: wp.array3d[wp.vec3],
    radius: wp.array3d[float],
    length: wp.array3d[float],
    b: int,
    i: int,
) -> int:
    """Number of intersecting link pairs (pairs neither parent-child nor siblings)."""
    c = int(0)
    for n in range(model.n_pairs):
        if pair_collides(model, n, seg_a, seg_b, radius, length, b, i):
            c += 1
    return c


@wp.func
def subset_log_error(
    model: SkeletonModel,
    points: wp.array2d[wp.vec3],
    subsets: wp.array3d[wp.int32],
    inv_sigma: float,
    seg_a: wp.array3d[wp.vec3],
    seg_b: wp.array3d[wp.vec3],
    radius: wp.array3d[float],
    length: wp.array3d[float],
    b: int,
    i: int,
    q: int,
) -> float:
    """Mean of ln(1 + d / sigma) over the points of predictor q of image b, for individual i."""
    n_sub = subsets.shape[2]
    acc = float(0.0)
    for k in range(n_sub):
        p = points[b, subsets[b, q, k]]
        d = nearest_surface_distance(model, p, seg_a, seg_b, radius, length, b, i)
        acc += wp.log(1.0 + d * inv_sigma)
    return acc / float(n_sub)


@wp.kernel
def collision_counts(
    # Model:
    model: SkeletonModel,
    # Data in:
    seg_a: wp.array3d[wp.vec3],  # (B, M, L)
    seg_b: wp.array3d[wp.vec3],
    radius: wp.array3d[float],
    length: wp.array3d[float],
    # Data out:
    count_out: wp.array2d[wp.int32],  # (B, M)
):
    b, i = wp.tid()
    count_out[b, i] = collision_count(model, seg_a, seg_b, radius, length, b, i)


@wp.kernel
def subset_fitness(
    # Model:
    model: SkeletonModel,
    # Data in:
    points: wp.array2d[wp.vec3],  # (B, N_max) [m]
    inv_sigma: wp.array[float],  # (B,) 1 / sigma [1/m]
    subsets: wp.array3d[wp.int32],  # (B, Q, K) point indices of Q predictors
    seg_a: wp.array3d[wp.vec3],  # (B, M, L)
    seg_b: wp.array3d[wp.vec3],
    radius: wp.array3d[float],
    length: wp.array3d[float],  # (B, M, L) [m]
    collisions: wp.array2d[wp.int32],  # (B, M)
    # Data out:
    fitness_out: wp.array3d[float],  # (B, M, Q) Eq. 1 on each predictor
):
    """Fitness of every individual on every predictor: one thread per (image, individual, predictor)."""
    b, i, q = wp.tid()
    m = subset_log_error(model, points, subsets, inv_sigma[b], seg_a, seg_b, radius, length, b, i, q)
    c = float(collisions[b, i])
    fitness_out[b, i, q] = -(1.0 + model.epsilon * c) * m


@wp.kernel
def full_fitness_partial(
    # Model:
    model: SkeletonModel,
    # Data in:
    points: wp.array2d[wp.vec3],  # (B, N_max)
    n_points: wp.array[wp.int32],  # (B,)
    inv_sigma: wp.array[float],  # (B,)
    members: wp.array2d[wp.int32],  # (B, T) individuals to score
    chunk: int,  # points per thread
    seg_a: wp.array3d[wp.vec3],
    seg_b: wp.array3d[wp.vec3],
    radius: wp.array3d[float],
    length: wp.array3d[float],
    # Data out:
    partial_out: wp.array3d[float],  # (B, T, n_chunks) sums of ln(1 + d / sigma)
):
    """Exact fitness on the full cloud, first pass: one thread per (image, member, chunk)."""
    b, t, c = wp.tid()
    i = members[b, t]
    start = c * chunk
    stop = wp.min(start + chunk, n_points[b])
    acc = float(0.0)
    for n in range(start, stop):
        d = nearest_surface_distance(model, points[b, n], seg_a, seg_b, radius, length, b, i)
        acc += wp.log(1.0 + d * inv_sigma[b])
    partial_out[b, t, c] = acc


@wp.kernel
def full_fitness_finish(
    # Model:
    model: SkeletonModel,
    # Data in:
    n_points: wp.array[wp.int32],
    members: wp.array2d[wp.int32],  # (B, T)
    partial: wp.array3d[float],  # (B, T, n_chunks)
    collisions: wp.array2d[wp.int32],  # (B, M)
    # Data out:
    fitness_out: wp.array2d[float],  # (B, T)
):
    """Second pass: sum the chunks in order and apply the collision factor."""
    b, t = wp.tid()
    acc = float(0.0)
    for c in range(partial.shape[2]):
        acc += partial[b, t, c]
    col = float(collisions[b, members[b, t]])
    fitness_out[b, t] = -(1.0 + model.epsilon * col) * acc / float(n_points[b])


@wp.kernel
def subset_fitness_tiled(
    # Model:
    model: SkeletonModel,
    # Data in:
    points: wp.array2d[wp.vec3],  # (B, N_max) [m]
    inv_sigma: wp.array[float],  # (B,) [1/m]
    subsets: wp.array3d[wp.int32],  # (B, Q, K)
    seg_a: wp.array3d[wp.vec3],  # (B, M, L)
    seg_b: wp.array3d[wp.vec3],
    radius: wp.array3d[float],
    length: wp.array3d[float],
    collisions: wp.array2d[wp.int32],  # (B, M)
    # Data out:
    fitness_out: wp.array3d[float],  # (B, M, Q)
):
    """:func:`subset_fitness` with one block per (image, individual, predictor) and the
    predictor's points shared out among its lanes (launch_tiled; for GPUs)."""
    b, i, q, lane = wp.tid()
    n_sub = subsets.shape[2]
    acc = float(0.0)
    for k in range(lane, n_sub, wp.block_dim()):
        d = nearest_surface_distance(model, points[b, subsets[b, q, k]], seg_a, seg_b, radius, length, b, i)
        acc += wp.log(1.0 + d * inv_sigma[b])
    total = wp.tile_sum(wp.tile(acc))
    if lane == 0:
        c = float(collisions[b, i])
        fitness_out[b, i, q] = -(1.0 + model.epsilon * c) * total[0] / float(n_sub)
