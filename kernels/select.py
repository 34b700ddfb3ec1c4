"""Selection on the device: age-fitness Pareto selection (Algorithm 1 lines 16-19, [18]) and
ranking of rows by a key.

Age-fitness Pareto selection keeps individuals that no other one dominates, an individual
dominating another when it is no older and no less fit and better in one of the two (of
two identical ones the lower row dominates, so clones do not both survive). On the device
it is a Pareto ranking: every row counts the rows that dominate it
(:func:`domination_count`) and the rows are ordered by (count, fitness descending, row);
the first P survive, gathered into the other population buffer in that order
(:func:`select_gather`). A dominated row always has a larger count than every row that
dominates it, so it is never kept over them, and the non-dominated set comes first (cut
by fitness where it alone exceeds P). The generation's age increment is applied here: every
row but the newly inserted immigrant grows one generation older.

Row 0 of the survivors is therefore the fittest individual on the current predictor.
Fitness values that are not numbers rank last.
"""

import warp as wp

from .batch import Clock, active

__all__ = ["sortable", "domination_count", "select_gather", "top_rows", "gather_rows"]


@wp.func
def sortable(f: float) -> float:
    """A fitness for comparisons: NaN becomes the lowest value, so every order is total."""
    if wp.isnan(f):
        return -3.0e38
    return f


@wp.func
def effective_age(age: wp.array2d[wp.int32], b: int, i: int, immigrant_row: int) -> int:
    """Age after this generation: one more for every row but the new immigrant."""
    if i == immigrant_row:
        return age[b, i]
    return age[b, i] + 1


@wp.func
def dominates(aj: int, fj: float, j: int, ai: int, fi: float, i: int) -> bool:
    """Whether row j (age aj, fitness fj) dominates row i."""
    return aj <= ai and fj >= fi and (aj < ai or fj > fi or j < i)


@wp.kernel
def domination_count(
    # Model:
    clock: Clock,
    n_rows: int,  # rows taking part (M)
    immigrant_row: int,  # the row of this generation's immigrant (-1: none)
    # Data in:
    age_in: wp.array2d[wp.int32],  # (B, M)
    fitness_in: wp.array2d[float],  # (B, M)
    # Data out:
    count_out: wp.array2d[wp.int32],  # (B, M) rows that dominate each row
):
    b, i = wp.tid()
    if not active(clock, b):
        return
    ai = effective_age(age_in, b, i, immigrant_row)
    fi = sortable(fitness_in[b, i])
    c = int(0)
    for j in range(n_rows):
        if j != i:
            if dominates(effective_age(age_in, b, j, immigrant_row), sortable(fitness_in[b, j]), j, ai, fi, i):
                c += 1
    count_out[b, i] = c


@wp.kernel
def select_gather(
    # Model:
    clock: Clock,
    n_rows: int,  # M
    immigrant_row: int,
    target: int,  # P, survivors per image
    # Data in:
    count_in: wp.array2d[wp.int32],  # (B, M) from domination_count
    genome_in: wp.array3d[float],  # (B, M, G)
    age_in: wp.array2d[wp.int32],  # (B, M)
    fitness_in: wp.array2d[float],  # (B, M)
    # Data out (rows 0..P-1):
    genome_out: wp.array3d[float],
    age_out: wp.array2d[wp.int32],
    fitness_out: wp.array2d[float],
):
    """Row i goes to row rank(i) of the out buffers when rank(i) < target. An image past
    its last generation is copied as it is (rows 0..P-1 unchanged), so buffers can swap."""
    b, i = wp.tid()
    live = active(clock, b)
    rank = int(i)
    new_age = age_in[b, i]
    if live:
        rank = int(0)
        ci = count_in[b, i]
        fi = sortable(fitness_in[b, i])
        for j in range(n_rows):
            cj = count_in[b, j]
            if cj < ci:
                rank += 1
            elif cj == ci:
                fj = sortable(fitness_in[b, j])
                if fj > fi or (fj == fi and j < i):
                    rank += 1
        new_age = effective_age(age_in, b, i, immigrant_row)
    if rank < target:
        for s in range(genome_in.shape[2]):
            genome_out[b, rank, s] = genome_in[b, i, s]
        age_out[b, rank] = new_age
        fitness_out[b, rank] = fitness_in[b, i]


@wp.kernel
def top_rows(
    # Data in:
    key_in: wp.array2d[float],  # (B, n) larger is better
    n_rows: int,
    k: int,
    # Data out:
    rows_out: wp.array2d[wp.int32],  # (B, k) the rows of the k largest keys, best first
):
    """Ranks rows by (key descending, row) and writes the first k."""
    b, i = wp.tid()
    ki = sortable(key_in[b, i])
    rank = int(0)
    for j in range(n_rows):
        kj = sortable(key_in[b, j])
        if kj > ki or (kj == ki and j < i):
            rank += 1
    if rank < k:
        rows_out[b, rank] = i


@wp.kernel
def gather_rows(
    # Data in:
    genome_in: wp.array3d[float],  # (B, M, G)
    rows_in: wp.array2d[wp.int32],  # (B, n) the rows to gather (T trainers, H candidates or 1)
    # Data out:
    genome_out: wp.array3d[float],  # (B, n, G)
):
    b, t, s = wp.tid()
    genome_out[b, t, s] = genome_in[b, rows_in[b, t], s]
