"""Genetic operators on the device (Section 3.3, Fig. 4; Algorithm 1 lines 1-9 and 14).

* :func:`init_population`: individuals drawn as at initialisation: the root on a random
  cloud point, a normalised Gaussian quaternion, link parameters uniform in [0, 1].
* :func:`offspring`: the parents (rows 0..P-1) meet in random pairs (a pseudo-random
  permutation per image and generation); a pair swaps the genome slots of the subtree under
  a random crossover link with probability ``recombination`` (Fig. 4b; links are stored
  depth first, so a subtree is one contiguous slot range); every node of every child is
  redrawn as at initialisation with probability ``mutation`` (Fig. 4a); a child's age is
  its older parent's. The last row receives one random immigrant of age 0 (line 14).

One thread per (image, row, genome slot); every draw comes from a counter-based stream, so
threads need no coordination and the result does not depend on the batch.
"""

import warp as wp

from .batch import Clock, Images, active
from .kinematics import SkeletonModel
from .random import (
    PURPOSE_IMMIGRANT,
    PURPOSE_INIT,
    PURPOSE_MUTATION,
    PURPOSE_OFFSPRING,
    below,
    key_of,
    normal,
    permute,
    uniform,
)

__all__ = ["random_slot", "child_slot", "init_population", "offspring"]


@wp.func
def random_slot(images: Images, b: int, key: wp.uint32, s: int) -> float:
    """Slot ``s`` of a genome drawn from stream ``key`` as at initialisation: slots 0-2 a
    random point of image b's cloud, 3-6 a normalised Gaussian quaternion, others uniform."""
    if s < 3:
        return images.points[b, below(key, 0, images.n_points[b])][s]
    if s < 7:
        q = wp.normalize(wp.quat(normal(key, 0), normal(key, 1), normal(key, 2), normal(key, 3)))
        return q[s - 3]
    return uniform(key, 24 + s)


@wp.kernel
def init_population(
    # Model:
    images: Images,
    # Data out:
    genome_out: wp.array3d[float],  # (B, P, G)
    age_out: wp.array2d[wp.int32],  # (B, P)
):
    b, i, s = wp.tid()
    key = key_of(key_of(images.key[b], PURPOSE_INIT), i)
    genome_out[b, i, s] = random_slot(images, b, key, s)
    if s == 0:
        age_out[b, i] = 0


@wp.func
def child_slot(
    model: SkeletonModel,
    images: Images,
    genome: wp.array3d[float],
    b: int,
    src: int,
    other: int,
    link: int,
    k_mut: wp.uint32,
    mutation: float,
    s: int,
) -> float:
    """Slot s of a child of parents (src, other): src's value, other's inside the subtree of
    the crossover ``link`` (-1: none), redrawn where its node mutates (a pure function of its
    arguments, so any thread can compute any slot of the child)."""
    v = genome[b, src, s]
    if link >= 0:
        if s >= model.sub_lo[link] and s < model.sub_hi[link]:
            v = genome[b, other, s]
    node = model.slot_node[s]
    if uniform(k_mut, node) < mutation:
        v = random_slot(images, b, key_of(key_of(k_mut, node), 1), s)
    return v


@wp.kernel
def offspring(
    # Model:
    model: SkeletonModel,
    images: Images,
    clock: Clock,
    population: int,  # P, parents in rows 0..P-1
    half_bits: int,  # 4**half_bits >= P (pairing permutation)
    recombination: float,  # probability that a pair swaps a subtree
    mutation: float,  # probability that a node of a child is redrawn
    exchange: float,  # probability that a child swaps the parameters of two identical sibling subtrees
    half_turn: float,  # probability that a child turns half a turn about the vertical, limbs exchanged
    swap_maps: wp.array2d[wp.int32],  # (1 + n_swaps, G) row 0: the half-turn's slot map, rows 1.. one sibling pair each
    # Data in/out (rows P.. written):
    genome_inout: wp.array3d[float],  # (B, M, G)
    age_inout: wp.array2d[wp.int32],  # (B, M)
    # Data out:
    crossover_out: wp.array2d[wp.int32],  # (B, P // 2) crossover link of each pair, -1 none
):
    b, c, s = wp.tid()
    if not active(clock, b):
        return
    gen = clock.generation[b]
    P = population
    n_pairs = P // 2
    row = P + c
    if c == 2 * n_pairs:  # the immigrant
        k_imm = key_of(key_of(images.key[b], PURPOSE_IMMIGRANT), gen)
        genome_inout[b, row, s] = random_slot(images, b, k_imm, s)
        if s == 0:
            age_inout[b, row] = 0
        return
    k_gen = key_of(key_of(images.key[b], PURPOSE_OFFSPRING), gen)
    pair = c // 2
    pa = permute(2 * pair, P, half_bits, k_gen)
    pb = permute(2 * pair + 1, P, half_bits, k_gen)
    src = pa
    other = pb
    if c - 2 * pair == 1:
        src = pb
        other = pa
    k_pair = key_of(k_gen, pair)
    link = int(-1)
    if uniform(k_pair, 0) < recombination:
        link = below(k_pair, 1, model.n_links)
    k_mut = key_of(key_of(key_of(images.key[b], PURPOSE_MUTATION), gen), c)
    # symmetry moves: the child's slots read through a slot map
    k_sym = key_of(k_mut, 1 << 20)
    n_maps = swap_maps.shape[0] - 1
    turn = False
    m = int(-1)
    if n_maps > 0:
        if uniform(k_sym, 0) < half_turn:
            turn = True
            m = 0
        elif uniform(k_sym, 1) < exchange:
            m = 1 + below(k_sym, 2, n_maps)
    t = s
    if m >= 0:
        t = swap_maps[m, s]
    v = child_slot(model, images, genome_inout, b, src, other, link, k_mut, mutation, t)
    if turn and s >= 3 and s < 7:  # the root turned half a turn about its own vertical (local +Z)
        q = wp.quat(child_slot(model, images, genome_inout, b, src, other, link, k_mut, mutation, 3),
                    child_slot(model, images, genome_inout, b, src, other, link, k_mut, mutation, 4),
                    child_slot(model, images, genome_inout, b, src, other, link, k_mut, mutation, 5),
                    child_slot(model, images, genome_inout, b, src, other, link, k_mut, mutation, 6))
        q = q * wp.quat(0.0, 0.0, 1.0, 0.0)
        v = q[s - 3]
    genome_inout[b, row, s] = v
    if s == 0:
        age_inout[b, row] = wp.max(age_inout[b, pa], age_inout[b, pb])
        if c - 2 * pair == 0:
            crossover_out[b, pair] = link
