"""Co-evolved rank predictors on the device (Section 3.3.1; Algorithm 1 lines 21-28).

A predictor is K point indices of an image's cloud; Q predictors per image. Their fitness is
how well the fitness they give T trainer poses ranks those poses as the full cloud does
(:func:`rank_agreement`). One round of predictor evolution: the predictors meet in random
pairs, a pair makes two children by one-point crossover of their index lists, each index of
a child is replaced by a random point with probability 1/8 (:func:`predictor_offspring`),
the children are scored on the trainers (the fitness kernels) and a child replaces its
parent when it ranks the trainers at least as well (:func:`predictor_replace`). The
population is scored with the best predictor (:func:`choose_predictor`), whose points are
counted in a usage histogram (Fig. 8). REV's predictor is instead a fresh uniform sample of
K points every generation (:func:`random_predictor`).
"""

import warp as wp

from .batch import Clock, Images, active
from .random import PURPOSE_PREDICTOR, PURPOSE_RANDOM_PREDICTOR, below, key_of, permute, uniform
from .select import sortable

__all__ = [
    "rank_agreement",
    "predictor_offspring",
    "predictor_scores",
    "predictor_replace",
    "choose_predictor",
    "random_predictor",
    "trainer_keys",
    "trainer_roll",
    "elite_update",
    "history_write",
]


@wp.func
def rank_agreement(pred: wp.array3d[float], b: int, q: int, exact: wp.array2d[float], n_trainers: int) -> float:
    """Fraction of trainer pairs that predictor q (column q of ``pred`` (B, T, Q)) orders as the
    exact fitness does, minus 1e-3 times its mean absolute error relative to the mean
    magnitude of the exact fitness (a tie-breaker)."""
    agree = float(0.0)
    pairs = float(0.0)
    err = float(0.0)
    mag = float(0.0)
    for t in range(n_trainers):
        pt = sortable(pred[b, t, q])
        et = exact[b, t]
        err += wp.abs(pt - et)
        mag += wp.abs(et)
        for u in range(t + 1, n_trainers):
            sp = wp.sign(pt - sortable(pred[b, u, q]))
            se = wp.sign(et - exact[b, u])
            if sp == se:
                agree += 1.0
            pairs += 1.0
    concord = float(1.0)
    if pairs > 0.0:
        concord = agree / pairs
    return concord - 1.0e-3 * err / (mag + 1.0e-12)


@wp.kernel
def predictor_offspring(
    # Model:
    images: Images,
    clock: Clock,
    half_bits: int,  # 4**half_bits >= Q
    # Data in:
    rounds_in: wp.array[wp.int32],  # (B,) rounds of predictor evolution the image has done (its stream)
    subsets_in: wp.array3d[wp.int32],  # (B, Q, K)
    # Data out:
    children_out: wp.array3d[wp.int32],  # (B, 2 (Q // 2), K)
    parent_out: wp.array2d[wp.int32],  # (B, 2 (Q // 2)) the parent each child may replace
):
    """One round's children. The round's stream is keyed on the image's count of rounds done
    (advanced by :func:`predictor_replace`), so no two rounds of an image draw the same
    numbers, wherever they run (the start or any generation)."""
    b, c, k = wp.tid()
    if not active(clock, b):
        return
    Q = subsets_in.shape[1]
    K = subsets_in.shape[2]
    k_gen = key_of(key_of(images.key[b], PURPOSE_PREDICTOR), rounds_in[b])
    pair = c // 2
    pa = permute(2 * pair, Q, half_bits, k_gen)
    pb = permute(2 * pair + 1, Q, half_bits, k_gen)
    first = pa
    second = pb
    if c - 2 * pair == 1:
        first = pb
        second = pa
    k_pair = key_of(k_gen, pair)
    cut = int(1)
    if K > 1:
        cut = 1 + below(k_pair, 0, K - 1)
    v = subsets_in[b, second, k]
    if k < cut:
        v = subsets_in[b, first, k]
    k_child = key_of(k_gen, 1 + Q + c)
    if uniform(k_child, 2 * k) < 0.125:
        v = below(k_child, 2 * k + 1, images.n_points[b])
    children_out[b, c, k] = v
    if k == 0:
        parent_out[b, c] = first


@wp.kernel
def predictor_scores(
    # Model:
    clock: Clock,
    # Data in:
    on_trainers_in: wp.array3d[float],  # (B, T, Q) fitness of the trainers on each predictor
    trainer_exact_in: wp.array2d[float],  # (B, T) their full-cloud fitness
    # Data out:
    score_out: wp.array2d[float],  # (B, Q)
):
    b, q = wp.tid()
    if not active(clock, b):
        return
    score_out[b, q] = rank_agreement(on_trainers_in, b, q, trainer_exact_in, trainer_exact_in.shape[1])


@wp.kernel
def predictor_replace(
    # Model:
    clock: Clock,
    # Data in:
    children_in: wp.array3d[wp.int32],  # (B, 2 (Q // 2), K)
    parent_in: wp.array2d[wp.int32],  # (B, 2 (Q // 2))
    children_on_trainers_in: wp.array3d[float],  # (B, T, 2 (Q // 2))
    trainer_exact_in: wp.array2d[float],  # (B, T)
    # Data out:
    subsets_out: wp.array3d[wp.int32],  # (B, Q, K) a parent's row replaced by its child's where it wins
    # Data in/out:
    score_inout: wp.array2d[float],  # (B, Q)
    rounds_inout: wp.array[wp.int32],  # (B,) rounds done: one more after this one
):
    """A child replaces its parent when it ranks the trainers at least as well (line 26).
    Every parent has one child, so no two threads write one predictor. The image's round
    count advances (the next round draws from a new stream)."""
    b, c = wp.tid()
    if not active(clock, b):
        return
    if c == 0:
        rounds_inout[b] = rounds_inout[b] + 1
    s = rank_agreement(children_on_trainers_in, b, c, trainer_exact_in, trainer_exact_in.shape[1])
    p = parent_in[b, c]
    if s >= score_inout[b, p]:
        for k in range(subsets_out.shape[2]):
            subsets_out[b, p, k] = children_in[b, c, k]
        score_inout[b, p] = s


@wp.kernel
def choose_predictor(
    # Model:
    clock: Clock,
    # Data in:
    subsets_in: wp.array3d[wp.int32],  # (B, Q, K)
    score_in: wp.array2d[float],  # (B, Q)
    # Data out:
    current_out: wp.array[wp.int32],  # (B,) the predictor the population is scored with
    # Data in/out:
    usage_inout: wp.array2d[wp.int32],  # (B, N_max) += 1 for each of its points
):
    """The best-scoring predictor (the first of equals) becomes the current one (line 28)."""
    b, k = wp.tid()
    if not active(clock, b):
        return
    best = int(0)
    for q in range(1, score_in.shape[1]):
        if sortable(score_in[b, q]) > sortable(score_in[b, best]):
            best = q
    if k == 0:
        current_out[b] = best
    wp.atomic_add(usage_inout, b, subsets_in[b, best, k], 1)


@wp.kernel
def random_predictor(
    # Model:
    images: Images,
    clock: Clock,
    # Data out:
    subsets_out: wp.array3d[wp.int32],  # (B, 1, K)
    current_out: wp.array[wp.int32],  # (B,)
    # Data in/out:
    usage_inout: wp.array2d[wp.int32],  # (B, N_max)
):
    """REV: a fresh uniform sample of K points (with replacement) every generation."""
    b, k = wp.tid()
    if not active(clock, b):
        return
    gen = clock.generation[b]
    key = key_of(key_of(images.key[b], PURPOSE_RANDOM_PREDICTOR), gen)
    i = below(key, k, images.n_points[b])
    subsets_out[b, 0, k] = i
    if k == 0:
        current_out[b] = 0
    wp.atomic_add(usage_inout, b, i, 1)


@wp.kernel
def trainer_keys(
    # Model:
    clock: Clock,
    # Data in:
    on_predictors_in: wp.array3d[float],  # (B, P, Q) the population on every predictor
    current_in: wp.array[wp.int32],  # (B,)
    best_in: wp.array2d[wp.int32],  # (B, 1) the fittest row on the current predictor
    # Data out:
    key_out: wp.array2d[float],  # (B, P)
):
    """Trainer choice: the fittest individual first, then those the predictors disagree on
    most (largest spread of their Q predicted fitnesses)."""
    b, i = wp.tid()
    if not active(clock, b):
        return
    Q = on_predictors_in.shape[2]
    mean = float(0.0)
    for q in range(Q):
        mean += sortable(on_predictors_in[b, i, q])
    mean = mean / float(Q)
    var = float(0.0)
    for q in range(Q):
        d = sortable(on_predictors_in[b, i, q]) - mean
        var += d * d
    k = wp.sqrt(var / float(Q))
    if i == best_in[b, 0]:
        k = 3.0e38
    key_out[b, i] = k


@wp.kernel
def trainer_roll(
    # Model:
    clock: Clock,
    # Data in:
    genome_in: wp.array3d[float],  # (B, 1, G) the new trainer
    exact_in: wp.array2d[float],  # (B, 1) its full-cloud fitness
    on_predictors_in: wp.array3d[float],  # (B, 1, Q) its fitness on every predictor
    # Data in/out:
    rolls_inout: wp.array[wp.int32],  # (B,) trainers rolled in so far
    trainer_genome_inout: wp.array3d[float],  # (B, T, G)
    trainer_exact_inout: wp.array2d[float],  # (B, T)
    trainer_on_predictors_inout: wp.array3d[float],  # (B, T, Q)
):
    """One trainer rolled in: the new one takes the oldest's slot (rolls % T), with its exact
    fitness and its fitness on every predictor; the count of rolls goes up by one."""
    b = wp.tid()
    if not active(clock, b):
        return
    T = trainer_genome_inout.shape[1]
    t = rolls_inout[b] % T
    for s in range(genome_in.shape[2]):
        trainer_genome_inout[b, t, s] = genome_in[b, 0, s]
    for q in range(on_predictors_in.shape[2]):
        trainer_on_predictors_inout[b, t, q] = on_predictors_in[b, 0, q]
    trainer_exact_inout[b, t] = exact_in[b, 0]
    rolls_inout[b] = rolls_inout[b] + 1


@wp.kernel
def elite_update(
    # Model:
    clock: Clock,
    # Data in:
    candidates_in: wp.array3d[float],  # (B, n, G) n poses (T trainers, 1 or A arbitration rows)
    exact_in: wp.array2d[float],  # (B, n) their full-cloud fitness
    # Data out:
    elite_genome_out: wp.array3d[float],  # (B, 1, G) the best pose ever scored on the full cloud (where it improves)
    # Data in/out:
    elite_fitness_inout: wp.array2d[float],  # (B, 1)
):
    b = wp.tid()
    if not active(clock, b):
        return
    best = int(0)
    for t in range(1, exact_in.shape[1]):
        if sortable(exact_in[b, t]) > sortable(exact_in[b, best]):
            best = t
    f = sortable(exact_in[b, best])
    if f > elite_fitness_inout[b, 0]:
        elite_fitness_inout[b, 0] = f
        for s in range(elite_genome_out.shape[2]):
            elite_genome_out[b, 0, s] = candidates_in[b, best, s]


@wp.kernel
def history_write(
    # Model:
    clock: Clock,
    # Data in:
    value_in: wp.array2d[float],  # (B, 1) the fitness to record
    # Data out:
    history_out: wp.array2d[float],  # (B, history_slots) entry history_count_inout[b] written
    # Data in/out:
    history_count_inout: wp.array[wp.int32],  # (B,)
):
    b = wp.tid()
    if not active(clock, b):
        return
    h = history_count_inout[b]
    if h < history_out.shape[1]:
        history_out[b, h] = value_in[b, 0]
    history_count_inout[b] = h + 1
