"""The schedule of a search, in evaluations: how many generations each image runs, which
generations evolve the predictors, refresh the trainers or record a checkpoint, and what
every part costs. Every cost follows from the shapes of what is launched, so the host keeps
the budget without reading the device (the device counts too, and the tests compare)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import OptionError
from .config import SearchConfig
from .model import SearchModel
from .starts import trunk_start_cost
from .step import GenerationPlan

__all__ = ["Schedule", "make_schedule", "checkpoints", "ARBITRATE_FIRST", "MAX_GENERATIONS"]

ARBITRATE_FIRST = 16  # generations before the first arbitration; then after 32, 64, 128, ...
ARBITRATE_EVERY = 128  # ... and after every 128 generations from there (256, 384, ...) up to 8192, then doubling
MAX_GENERATIONS = int(np.iinfo(np.int32).max)  # the device counts generations in int32 (kernels.batch.Clock)


def checkpoints(budget: float, per_decade: int) -> list[float]:
    """Evaluation counts of the history checkpoints: from 1e3, ``per_decade`` per decade."""
    out, e = [], 1e3
    while e < budget:
        out.append(e)
        e *= 10 ** (1.0 / per_decade)
    return out


@dataclass(frozen=True)
class Schedule:
    """Generations and costs of one search (B images).

    Attributes:
        limit: (B,) generations image b runs, at most :data:`MAX_GENERATIONS` (a budget that
            would need more spends only what that many generations cost).
        generation_cost: evaluations of one generation's local search and hill-climbing
            (rows x (2 local steps (K + local points) + (steps + 1) K)).
        predictor_rounds: rounds of predictor evolution in a generation that evolves them.
        evolve_every: generations between generations that evolve the predictors (0: never).
        refresh_every: generations between trainer refreshes, or between trainers rolled in
            one at a time (``trainer_roll``) (0: never).
        record_after: sorted generations after which a checkpoint is recorded.
        round_cost: evaluations of one predictor round (children x trainers x K).
        elite_cost: (B,) evaluations per generation of scoring the population's best on the
            full cloud for the elite, and the polished elite again when there is a polish
            (N_b or 2 N_b, or 0 without an elite).
        polish_rate: (B,) full-cloud hill-climbing steps of the elite per 1000 generations.
        start_cost: (B,) evaluations of reading the starts from the cloud (a trunk fit,
            :func:`search.starts.trunk_start_cost`; 0 otherwise), part of ``init_cost``.
        refresh_cost, record_cost, init_cost, final_cost: (B,) evaluations of a trainer
            refresh, a checkpoint, the start (first trainers and predictor rounds) and the end
            (scoring the final best on the full cloud, without an elite; the candidates of
            the runner-up hypotheses).
        counts: (B,) points per cloud.
        arbitrate_after: sorted generation counts m after which an arbitration runs (before
            generation m, for the images that run it): 16, 32, 64, 128, then every 128 up to
            8192, then doubling (empty without one). At fixed generations, so a larger budget runs a smaller one's
            arbitrations too and never returns a worse pose.
        arbitrate_cost: (B,) evaluations of one arbitration (A rows given local steps and
            hill-climbed on the predictor, then scored on the full cloud).
    """

    limit: np.ndarray
    generation_cost: int
    predictor_rounds: int
    evolve_every: int
    refresh_every: int
    record_after: np.ndarray
    round_cost: int
    elite_cost: np.ndarray
    polish_rate: np.ndarray
    refresh_cost: np.ndarray
    record_cost: np.ndarray
    init_cost: np.ndarray
    start_cost: np.ndarray
    final_cost: np.ndarray
    counts: np.ndarray
    arbitrate_after: np.ndarray = None
    arbitrate_cost: np.ndarray = None

    @property
    def generations(self) -> int:
        return int(self.limit.max()) if len(self.limit) else 0

    def plan(self, g: int) -> GenerationPlan:
        """What generation g (0-based) does beyond offspring, hill-climbing and selection."""
        rounds = self.predictor_rounds if self.evolve_every and g % self.evolve_every == 0 else 0
        refresh = bool(self.refresh_every) and (g + 1) % self.refresh_every == 0
        record = bool(len(self.record_after)) and bool(np.any(self.record_after == g))
        return GenerationPlan(predictor_rounds=rounds, refresh=refresh, record=record)

    def evals_after(self, g) -> np.ndarray:
        """(B,) evaluations done once generations 0..g-1 have run (with their predictor
        rounds, refreshes and checkpoints), the start included, the end not."""
        g = np.asarray(g, dtype=np.int64)
        n_evolve = -(-g // self.evolve_every) if self.evolve_every else np.zeros_like(g)
        n_refresh = g // self.refresh_every if self.refresh_every else np.zeros_like(g)
        n_record = np.searchsorted(self.record_after, g, side="left")
        polish = (g * self.polish_rate) // 1000 * self.counts
        n_arb = np.searchsorted(self.arbitrate_after, g, side="left") if self.arbitrate_after is not None else 0
        arb = n_arb * self.arbitrate_cost if self.arbitrate_cost is not None else 0
        return (arb + self.init_cost + g * (self.generation_cost + self.elite_cost) + polish
                + n_evolve * self.predictor_rounds * self.round_cost + n_refresh * self.refresh_cost
                + n_record * self.record_cost)

    def total(self, generations=None) -> np.ndarray:
        """(B,) evaluations of the whole search when image b runs ``generations[b]`` (default
        its limit)."""
        g = self.limit if generations is None else np.asarray(generations)
        return self.evals_after(g) + self.final_cost

    def record_evals(self) -> np.ndarray:
        """(B, len(record_after)) evaluations done when each checkpoint is recorded (after its
        generation)."""
        return np.stack([self.evals_after(np.full_like(self.limit, g + 1)) for g in self.record_after], axis=1) \
            if len(self.record_after) else np.zeros((len(self.limit), 0), dtype=np.int64)


def make_schedule(model: SearchModel, cfg: SearchConfig) -> Schedule:
    """The schedule of ``model``'s images under ``cfg``'s budget.

    Raises:
        OptionError: the budget does not cover the start, one generation and the end.
    """
    v = model.variant
    N = model.counts.astype(np.int64)
    B, P, M, K, Q, T = model.B, model.P, model.M, model.K, model.Q, model.T
    budget = float(cfg.budget)
    rows = M if v.genetic else P
    gen_cost = rows * (model.S + 1) * K + rows * model.S_local * 2 * (K + model.X_local)
    n_children = 2 * (Q // 2)
    coevolved = v.coevolved and n_children > 0
    round_cost = T * n_children * K
    if coevolved:
        every = float(cfg.predictor_every)
        if every <= gen_cost:
            rounds, evolve_every = max(1, int(round(gen_cost / every))), 1
        else:
            rounds, evolve_every = 1, max(1, int(round(every / gen_cost)))
        full_refresh = P * Q * K + T * N + T * Q * K
        if cfg.trainer_roll:  # one trainer at a time, T times as often (step.roll_trainer)
            refresh_every = max(1, int(round(float(cfg.trainer_every) / (T * gen_cost))))
            refresh_cost = P * Q * K + N + Q * K
        else:
            refresh_every = max(1, int(round(float(cfg.trainer_every) / gen_cost)))
            refresh_cost = full_refresh
        init_cost = full_refresh + int(cfg.initial_predictor_rounds) * round_cost
    else:
        rounds = evolve_every = refresh_every = 0
        refresh_cost = np.zeros(B, dtype=np.int64)
        init_cost = np.zeros(B, dtype=np.int64)
    n_cloud = int(round(float(cfg.cloud_starts) * P))
    start_cost = np.array([trunk_start_cost(int(n)) for n in N], dtype=np.int64) \
        if n_cloud > 0 and cfg.cloud_start_fit == "trunk" and v.searches else np.zeros(B, dtype=np.int64)
    init_cost = init_cost + start_cost
    elite = bool(cfg.elite)
    polish = elite and float(cfg.polish_fraction) > 0
    elite_cost = (2 * N if polish else N) if elite else np.zeros(B, dtype=np.int64)
    polish_rate = np.round(1000.0 * float(cfg.polish_fraction) * gen_cost / N).astype(np.int64) if elite \
        else np.zeros(B, dtype=np.int64)
    record_cost = np.zeros(B, dtype=np.int64) if elite else N.copy()
    A = model.A
    arb_cost = (A * (int(cfg.arbitrate_steps) + 1) * K + A * model.S_arb_local * 2 * (K + model.X_local)
                + A * N).astype(np.int64)
    final_cost = (np.zeros(B, dtype=np.int64) if elite else N.copy()) + model.H * N
    top = min(int(budget // gen_cost) + 2, MAX_GENERATIONS)
    geometric = ARBITRATE_FIRST * 2 ** np.arange(40, dtype=np.int64)
    arb_after = np.union1d(geometric, np.arange(ARBITRATE_EVERY, min(top, 64 * ARBITRATE_EVERY) + 1, ARBITRATE_EVERY,
                                                dtype=np.int64)) if A > 0 \
        else np.zeros(0, dtype=np.int64)
    arb_after = arb_after[arb_after <= top]
    marks = checkpoints(budget, int(cfg.history_per_decade))
    record_after = np.unique(np.maximum(0, np.ceil(np.array(marks) / gen_cost).astype(np.int64) - 1)) if marks \
        else np.zeros(0, dtype=np.int64)
    sched = Schedule(limit=np.zeros(B, dtype=np.int64), generation_cost=int(gen_cost), predictor_rounds=rounds,
                     evolve_every=evolve_every, refresh_every=refresh_every, record_after=record_after,
                     round_cost=int(round_cost), elite_cost=elite_cost.astype(np.int64), polish_rate=polish_rate,
                     refresh_cost=np.broadcast_to(refresh_cost, (B,)).astype(np.int64),
                     record_cost=record_cost, init_cost=np.broadcast_to(init_cost, (B,)).astype(np.int64),
                     start_cost=start_cost,
                     final_cost=final_cost.astype(np.int64), counts=N, arbitrate_after=arb_after,
                     arbitrate_cost=arb_cost)
    # the largest generation count that fits, per image (costs grow with g: bisection), at
    # most MAX_GENERATIONS (lo < hi throughout)
    lo = np.zeros(B, dtype=np.int64)
    hi = np.full(B, min(int(budget // gen_cost) + 2, MAX_GENERATIONS + 1), dtype=np.int64)
    while np.any(hi - lo > 1):
        mid = (lo + hi) // 2
        fits = sched.evals_after(mid) + final_cost <= budget
        lo = np.where(fits, mid, lo)
        hi = np.where(fits, hi, mid)
    if np.any(lo < 1):
        b = int(np.argmin(lo))
        need = int(sched.evals_after(np.ones(B, dtype=np.int64))[b] + final_cost[b])
        raise OptionError(
            f"budget {budget:.3g} evaluations is below the {need:.3g} that the start, one generation and the "
            f"final scoring need for {int(N[b])} points and a population of {P}; raise the budget or "
            f"down-sample the cloud")
    record_after = record_after[record_after < lo.max()]
    return Schedule(**{**sched.__dict__, "limit": lo, "record_after": record_after})
