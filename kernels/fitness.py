"""Eq. 1 on the device: F = -(1 + eps c) * (1/N) sum_n ln(1 + ||p*(theta) - p_n|| / sigma).

``p*`` is the nearest capsule surface point over all links (Eq. 2, 3), ``c`` the number of
intersecting non-adjacent link pairs. These kernels score posed capsules (from
:func:`kernels.kinematics.forward_kinematics`): a population on predictors (Q subsets of K
points) and chosen members on the full cloud. Clouds of a batch are padded to (B, N_max)
(:class:`kernels.batch.Images`); every image is scored on its own points only, and every
reduction runs in a fixed order, so results are the same from run to run on one device.
Each kernel adds the pose-point evaluations it did to ``evals_inout`` (B,).
"""

import warp as wp

from .batch import Clock, Images, active
from .geometry import capsule_surface_distance, segment_segment_distance
from .kinematics import SkeletonModel

__all__ = [
    "nearest_surface_distance",
    "pair_collides",
    "collision_count",
    "collision_counts",
    "subset_fitness",
    "full_fitness_partial",
    "full_fitness_finish",
]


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


@wp.kernel
def collision_counts(
    # Model:
    model: SkeletonModel,
    # Data in:
    seg_a_in: wp.array3d[wp.vec3],  # (B, M, L)
    seg_b_in: wp.array3d[wp.vec3],
    radius_in: wp.array3d[float],
    length_in: wp.array3d[float],
    # Data out:
    count_out: wp.array2d[wp.int32],  # (B, M)
):
    b, i = wp.tid()
    count_out[b, i] = collision_count(model, seg_a_in, seg_b_in, radius_in, length_in, b, i)


@wp.kernel
def subset_fitness(
    # Model:
    model: SkeletonModel,
    images: Images,
    clock: Clock,
    # Data in:
    subsets_in: wp.array3d[wp.int32],  # (B, Q, K) point indices of Q predictors
    seg_a_in: wp.array3d[wp.vec3],  # (B, M, L)
    seg_b_in: wp.array3d[wp.vec3],
    radius_in: wp.array3d[float],
    length_in: wp.array3d[float],  # (B, M, L) [m]
    collisions_in: wp.array2d[wp.int32],  # (B, M)
    # Data out:
    fitness_out: wp.array3d[float],  # (B, M, Q) Eq. 1 on each predictor
    # Data in/out:
    evals_inout: wp.array[wp.int64],  # (B,)
):
    """Fitness of every individual on every predictor: one block per (image, individual,
    predictor), the predictor's points shared out among its threads (launch_tiled)."""
    b, i, q, lane = wp.tid()
    if not active(clock, b):
        return
    n_sub = subsets_in.shape[2]
    inv_s = images.inv_sigma[b]
    acc = float(0.0)
    for k in range(lane, n_sub, wp.block_dim()):
        d = nearest_surface_distance(model, images.points[b, subsets_in[b, q, k]], seg_a_in, seg_b_in, radius_in,
                                     length_in, b, i)
        acc += wp.log(1.0 + d * inv_s)
    total = wp.tile_sum(wp.tile(acc))
    if lane == 0:
        c = float(collisions_in[b, i])
        fitness_out[b, i, q] = -(1.0 + model.epsilon * c) * total[0] / float(n_sub)
        wp.atomic_add(evals_inout, b, wp.int64(n_sub))


@wp.kernel
def full_fitness_partial(
    # Model:
    model: SkeletonModel,
    images: Images,
    clock: Clock,
    # Data in:
    members_in: wp.array2d[wp.int32],  # (B, n) rows to score (T trainers, H candidates, 1, A)
    chunk: int,  # points per thread
    seg_a_in: wp.array3d[wp.vec3],
    seg_b_in: wp.array3d[wp.vec3],
    radius_in: wp.array3d[float],
    length_in: wp.array3d[float],
    # Data out:
    partial_out: wp.array3d[float],  # (B, n, n_chunks) sums of ln(1 + d / sigma)
):
    """Exact fitness on the full cloud, first pass: one thread per (image, member, chunk)."""
    b, t, c = wp.tid()
    if not active(clock, b):
        return
    i = members_in[b, t]
    start = c * chunk
    stop = wp.min(start + chunk, images.n_points[b])
    inv_s = images.inv_sigma[b]
    acc = float(0.0)
    for n in range(start, stop):
        d = nearest_surface_distance(model, images.points[b, n], seg_a_in, seg_b_in, radius_in, length_in, b, i)
        acc += wp.log(1.0 + d * inv_s)
    partial_out[b, t, c] = acc


@wp.kernel
def full_fitness_finish(
    # Model:
    model: SkeletonModel,
    images: Images,
    clock: Clock,
    # Data in:
    members_in: wp.array2d[wp.int32],  # (B, n)
    partial_in: wp.array3d[float],  # (B, n, n_chunks)
    collisions_in: wp.array2d[wp.int32],  # (B, M)
    # Data out:
    fitness_out: wp.array2d[float],  # (B, n)
    # Data in/out:
    evals_inout: wp.array[wp.int64],  # (B,) += pose-point evaluations done
):
    """Second pass: sum the image's own chunks in order and apply the collision factor."""
    b, t = wp.tid()
    if not active(clock, b):
        return
    n = images.n_points[b]
    acc = float(0.0)
    for c in range(partial_in.shape[2]):
        acc += partial_in[b, t, c]
    col = float(collisions_in[b, members_in[b, t]])
    fitness_out[b, t] = -(1.0 + model.epsilon * col) * acc / float(n)
    wp.atomic_add(evals_inout, b, wp.int64(n))
