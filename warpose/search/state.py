"""Everything a search changes, on the device: :class:`SearchState` and the scratch of the
fitness kernels (:class:`Capsules`). Every array carries the image axis B first."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import warp as wp

from ..errors import OptionError
from ..kernels import batch as kbatch
from ..kernels import gauss_newton as kgn
from .launch import launch_threads
from .model import SearchModel

__all__ = ["Capsules", "SearchState", "make_state", "make_clock", "local_scratch", "as_int32", "FULL_CHUNK",
           "NO_FITNESS"]

FULL_CHUNK = 16  # points per thread of the full-cloud fitness (short chains: low latency on a GPU)
NO_FITNESS = -3.0e38  # the elite's fitness before anything was scored on the full cloud


@dataclass
class Capsules:
    """Posed capsules of n rows per image (forward kinematics output), with the buffers of
    their full-cloud and predictor fitness.

    Attributes:
        origin: (B, n, L) wp.vec3 link start [m]; rot (B, n, L) wp.quat; length (B, n, L) [m].
        seg_a, seg_b: (B, n, L) wp.vec3 capsule core segment [m]; radius (B, n, L) [m].
        collisions: (B, n) int32 intersecting link pairs.
        members: (B, n) int32 0..n-1 (the rows the full-cloud fitness scores).
        partial: (B, n, chunks) float32 partial sums of the full-cloud fitness.
        exact: (B, n) float32 full-cloud fitness (Eq. 1).
    """

    origin: wp.array
    rot: wp.array
    length: wp.array
    seg_a: wp.array
    seg_b: wp.array
    radius: wp.array
    collisions: wp.array
    members: wp.array
    partial: wp.array
    exact: wp.array

    @classmethod
    def zeros(cls, B: int, n: int, L: int, n_max: int, device) -> "Capsules":
        chunks = (n_max + FULL_CHUNK - 1) // FULL_CHUNK
        z = lambda shape, dtype: wp.zeros(shape, dtype=dtype, device=device)  # noqa: E731
        return cls(
            origin=z((B, n, L), wp.vec3), rot=z((B, n, L), wp.quat), length=z((B, n, L), float),
            seg_a=z((B, n, L), wp.vec3), seg_b=z((B, n, L), wp.vec3), radius=z((B, n, L), float),
            collisions=z((B, n), wp.int32),
            members=wp.array(np.tile(np.arange(n, dtype=np.int32), (B, 1)), dtype=wp.int32, device=device),
            partial=z((B, n, chunks), float), exact=z((B, n), float),
        )


@dataclass
class SearchState:
    """Every array of a search (B images, M rows, P parents, G genome slots, L links, K points
    per predictor, Q predictors, T trainers, H candidates, A arbitration rows: the table "Shape
    letters" of docs/architecture.md).

    Population (two buffers of each; selection gathers the survivors of ``genome`` into
    ``genome_next`` and the two swap):
        genome, genome_next: (B, M, G) float32: root position [m], root quaternion (x, y, z, w),
            link parameters in [0, 1].
        age, age_next: (B, M) int32 generations since the individual's line entered.
        fitness, fitness_next: (B, M) float32 Eq. 1 on the predictor current when it was scored.
        count: (B, M) int32 rows dominating each row (selection scratch).
        crossover: (B, P // 2) int32 the last generation's crossover link of each pair (-1 none).
    Predictors:
        subsets: (B, Q, K) int32 point indices; score: (B, Q) float32 rank agreement on the trainers.
        current: (B,) int32 the predictor the population is scored with.
        children, child_parent: (B, 2 (Q // 2), K) int32 and (B, 2 (Q // 2)) int32: one round's offspring.
        children_on_trainers: (B, T, 2 (Q // 2)) float32.
        usage: (B, N_max) int32 how often each point sat in the current predictor (Fig. 8).
        rounds: (B,) int32 rounds of predictor evolution done (the stream of the next round).
        trainer_rolls: (B,) int32 trainers rolled in one at a time so far (the next replaces
            the oldest, slot trainer_rolls % T); one_on_predictors: (B, 1, Q) float32 the
            rolled-in trainer on every predictor; no_row: (B, 1) int32 all -1 (no fittest row
            set first in a roll's disagreement keys).
    Trainers:
        trainer_genome: (B, T, G) float32; trainers: their capsules and exact fitness (B, T).
        trainer_on_predictors: (B, T, Q) float32.
        population_caps, population_on_predictors (B, P, Q), population_key (B, P): scratch of
        a trainer refresh; best_row (B, 1), trainer_rows (B, T) int32.
    Full-cloud scoring:
        one, one_caps: (B, 1, G) the population's best (by predictor) and its capsules and
            full-cloud fitness.
        candidates, candidate_caps, candidate_rows: (B, H, G) the final population's best by
            predictor, their capsules and full-cloud fitness, and their rows (hypotheses).
        elite_genome (B, 1, G) float32, elite_fitness (B, 1) float32: the best pose scored on
            the full cloud so far; polish_steps (B,) int32 its steps this generation and
            polish_rate (B,) int32 its steps per 1000 generations.
        history (B, history_slots) float32 checkpoint fitness; history_count (B,) int32.
    Arbitration (A rows, allocated when the model has them):
        arb_genome (B, A, G) float32 the symmetric images of the elite and the population's
            best; arb_fitness (B, A) float32 their fitness on the predictor; arb_caps their
            capsules and full-cloud fitness; arb_steps (B,) int32 their hill-climbing steps;
            arb_clock a Clock whose images are those taking part in the arbitration.
    The local search (allocated when the model takes local steps):
        local: :class:`kernels.gauss_newton.GaussNewtonScratch` of max(M, A) rows.
    Counting and the clock:
        evals: (B,) int64 pose-point evaluations done (counted on the device).
        thread_evals: (n_extra, B) int64 evaluations counted by CPU launch threads 1..n_extra of a
            hill-climb or a local search (Warp's CPU atomics are not atomic across threads;
            thread 0 counts into ``evals``), added into ``evals`` and zeroed after each launch;
            n_extra = the launch threads - 1 (0 on CUDA).
        clock: kernels.batch.Clock, generation (B,) int32 done and limit (B,) int32.
        steps: (B,) int32 hill-climbing steps of a generation; no_steps (B,) int32 zeros.
        forever: a Clock with no limit, for scoring after the last generation.
    """

    genome: wp.array
    genome_next: wp.array
    age: wp.array
    age_next: wp.array
    fitness: wp.array
    fitness_next: wp.array
    count: wp.array
    crossover: wp.array
    subsets: wp.array
    score: wp.array
    current: wp.array
    children: wp.array
    child_parent: wp.array
    children_on_trainers: wp.array
    usage: wp.array
    trainer_genome: wp.array
    trainers: Capsules
    trainer_on_predictors: wp.array
    population_caps: Capsules
    population_on_predictors: wp.array
    population_key: wp.array
    best_row: wp.array
    trainer_rows: wp.array
    one: wp.array
    one_caps: Capsules
    candidates: wp.array
    candidate_caps: Capsules
    candidate_rows: wp.array
    elite_genome: wp.array
    elite_fitness: wp.array
    polish_steps: wp.array
    polish_rate: wp.array
    history: wp.array
    history_count: wp.array
    evals: wp.array
    clock: kbatch.Clock
    forever: kbatch.Clock
    steps: wp.array
    no_steps: wp.array
    arb_genome: wp.array | None = None
    arb_fitness: wp.array | None = None
    arb_caps: Capsules | None = None
    arb_steps: wp.array | None = None
    arb_clock: kbatch.Clock | None = None
    local: kgn.GaussNewtonScratch | None = None
    rounds: wp.array | None = None
    trainer_rolls: wp.array | None = None
    one_on_predictors: wp.array | None = None
    no_row: wp.array | None = None
    history_slots: int = 0
    thread_evals: wp.array | None = None

    def swap(self) -> None:
        """After a genetic generation (the caller's: :func:`warpose.search.step.step` does not
        swap): the gathered survivors become the population."""
        self.genome, self.genome_next = self.genome_next, self.genome
        self.age, self.age_next = self.age_next, self.age
        self.fitness, self.fitness_next = self.fitness_next, self.fitness

    def swapped(self) -> "SearchState":
        """A view of this state as :meth:`swap` would leave it (the same arrays, the population
        buffers exchanged), leaving this one as it is: what a generation's launches after
        selection read."""
        return replace(self, genome=self.genome_next, genome_next=self.genome, age=self.age_next,
                       age_next=self.age, fitness=self.fitness_next, fitness_next=self.fitness)

    def read(self, name: str) -> np.ndarray:
        """A state array as NumPy (a device read: for results and tests, not inside the search)."""
        return getattr(self, name).numpy()


def local_scratch(B: int, R: int, L: int, E: int, G: int, device, *, n_sample: int = 1,
                  rows_fastest: bool | None = None) -> kgn.GaussNewtonScratch:
    """Scratch of the gradient local search for R rows per image (L links, E rotation
    entries, G genome slots, ``n_sample`` points a row's step reads):
    :class:`kernels.gauss_newton.GaussNewtonScratch`.

    Every array is indexed (image, row, entry); the per-point arrays (image, row, point[, dof])
    are stored so, in every layout: their threads are a row's points. With ``rows_fastest`` (the default on a CUDA
    device) it is stored (image, entry, row) and handed over as a transposed view, so that the
    threads of a warp (consecutive rows) touch consecutive addresses whenever they read the
    same entry: the factorization, the solve, the poses and the trial genome. On the CPU, where
    one thread runs a row's whole loop, each row's entries stay together. The kernel is the
    same either way (Warp arrays carry their strides) and so are its results."""
    D = G - 1
    dev = wp.get_device(device)
    fast = dev.is_cuda if rows_fastest is None else bool(rows_fastest)

    def z(shape, dtype):
        if not fast:
            return wp.zeros(shape, dtype=dtype, device=dev)
        return wp.zeros((shape[0], shape[2], shape[1]), dtype=dtype, device=dev).transpose((0, 2, 1))

    s = kgn.GaussNewtonScratch()
    for pre in ("", "t_"):
        setattr(s, pre + "origin", z((B, R, L), wp.vec3))
        setattr(s, pre + "rot", z((B, R, L), wp.quat))
        setattr(s, pre + "length", z((B, R, L), float))
        setattr(s, pre + "radius", z((B, R, L), float))
        setattr(s, pre + "seg_a", z((B, R, L), wp.vec3))
        setattr(s, pre + "seg_b", z((B, R, L), wp.vec3))
    s.axis = z((B, R, max(1, E)), wp.vec3)
    s.trial = z((B, R, G), float)
    s.normal = z((B, R, D * (D + 1) // 2), float)
    s.rhs = z((B, R, D), float)
    s.delta = z((B, R, D), float)
    n = max(1, int(n_sample))
    s.jac = wp.zeros((B, R, n, D), dtype=float, device=dev)
    s.link = wp.zeros((B, R, n), dtype=wp.int32, device=dev)
    s.jidx = wp.zeros((B, R, D), dtype=wp.int32, device=dev)
    for name in ("weight", "dist", "loss", "t_loss"):
        setattr(s, name, wp.zeros((B, R, n), dtype=float, device=dev))
    s.lam = wp.zeros((B, R), dtype=float, device=dev)
    s.f_cur = wp.zeros((B, R), dtype=float, device=dev)
    return s


def as_int32(values, what: str) -> np.ndarray:
    """``values`` as the int32 array a device counter holds (generations, steps per 1000
    generations), refused rather than wrapped round when one does not fit.

    Raises:
        OptionError: a value outside [0, 2**31 - 1].
    """
    v = np.asarray(values, dtype=np.int64)
    top = int(np.iinfo(np.int32).max)
    if v.size and (int(v.min()) < 0 or int(v.max()) > top):
        raise OptionError(f"{what}: {int(v.max()) if int(v.max()) > top else int(v.min())} does not fit the device's "
                          f"32-bit counter (0 to {top}); lower the budget or raise the population")
    return v.astype(np.int32)


def make_clock(B: int, limit, device) -> kbatch.Clock:
    """A clock of B images at generation 0 with ``limit`` (an int or (B,)) generations."""
    c = kbatch.Clock()
    c.generation = wp.zeros(B, dtype=wp.int32, device=device)
    c.limit = wp.array(np.broadcast_to(np.asarray(limit, dtype=np.int32), (B,)).copy(), dtype=wp.int32, device=device)
    return c


def make_state(model: SearchModel, *, history_slots: int = 1, threads: int | None = None) -> SearchState:
    """A zeroed state for ``model``; the clock's limits start at 0 (nothing runs until the
    schedule sets them) and the elite at :data:`NO_FITNESS`. ``threads``: the most CPU
    launches in parallel the state serves (:attr:`LaunchPolicy.threads`; default
    :func:`warpose.search.launch.launch_threads` of the model's device)."""
    B, P, M, G, L = model.B, model.P, model.M, model.G, model.L
    K, Q, T = model.K, model.Q, model.T
    d = model.device
    nmax = model.n_max
    n_children = 2 * (Q // 2)
    z = lambda shape, dtype: wp.zeros(shape, dtype=dtype, device=d)  # noqa: E731
    A = model.A
    C = max(0, (launch_threads(d) if threads is None else int(threads)) - 1)  # thread_evals's n_extra
    arb = {}
    if A > 0:
        arb = dict(arb_genome=z((B, A, G), float), arb_fitness=z((B, A), float),
                   arb_caps=Capsules.zeros(B, A, L, nmax, d), arb_steps=z(B, wp.int32), arb_clock=make_clock(B, 0, d))
    return SearchState(
        genome=z((B, M, G), float), genome_next=z((B, M, G), float),
        age=z((B, M), wp.int32), age_next=z((B, M), wp.int32),
        fitness=z((B, M), float), fitness_next=z((B, M), float),
        count=z((B, M), wp.int32), crossover=z((B, max(1, P // 2)), wp.int32),
        subsets=z((B, Q, K), wp.int32), score=z((B, Q), float), current=z(B, wp.int32),
        children=z((B, max(1, n_children), K), wp.int32), child_parent=z((B, max(1, n_children)), wp.int32),
        children_on_trainers=z((B, T, max(1, n_children)), float),
        usage=z((B, nmax), wp.int32),
        trainer_genome=z((B, T, G), float), trainers=Capsules.zeros(B, T, L, nmax, d),
        trainer_on_predictors=z((B, T, Q), float),
        population_caps=Capsules.zeros(B, P, L, nmax, d), population_on_predictors=z((B, P, Q), float),
        population_key=z((B, P), float), best_row=z((B, 1), wp.int32), trainer_rows=z((B, T), wp.int32),
        one=z((B, 1, G), float), one_caps=Capsules.zeros(B, 1, L, nmax, d),
        candidates=z((B, max(1, model.H), G), float), candidate_caps=Capsules.zeros(B, max(1, model.H), L, nmax, d),
        candidate_rows=z((B, max(1, model.H)), wp.int32),
        elite_genome=z((B, 1, G), float),
        elite_fitness=wp.array(np.full((B, 1), NO_FITNESS, dtype=np.float32), dtype=float, device=d),
        polish_steps=z(B, wp.int32), polish_rate=z(B, wp.int32),
        history=z((B, max(1, history_slots)), float), history_count=z(B, wp.int32),
        evals=z(B, wp.int64), thread_evals=z((C, B), wp.int64),
        clock=make_clock(B, 0, d), forever=make_clock(B, np.iinfo(np.int32).max, d),
        steps=wp.array(np.full(B, model.S, dtype=np.int32), dtype=wp.int32, device=d),
        no_steps=z(B, wp.int32),
        rounds=z(B, wp.int32),
        trainer_rolls=z(B, wp.int32), one_on_predictors=z((B, 1, Q), float),
        no_row=wp.array(np.full((B, 1), -1, dtype=np.int32), dtype=wp.int32, device=d),
        history_slots=int(history_slots),
        local=local_scratch(B, max(M, A), L, model.E, G, d, n_sample=K + model.X_local)
        if model.S_local > 0 or model.S_arb_local > 0 else None,
        **arb,
    )
