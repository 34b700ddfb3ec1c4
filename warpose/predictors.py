"""Co-evolved rank predictors (Section 3.3.1): small subsets of cloud points, evolved so the
fitness they give a few trainer poses ranks those poses as the full cloud does.

Host-side bookkeeping; the fitness itself is always computed by the kernels (through
:class:`warpose.state.Population`). All arrays carry the image axis B first.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .state import Population, new_scratch

__all__ = ["PredictorPool", "rank_agreement"]


def rank_agreement(predicted: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """Predictor fitness: the fraction of trainer pairs ordered as the exact fitness orders them,
    minus a small tie-breaker for the mean absolute error. Shapes (..., T) -> (...)."""
    p = np.asarray(predicted, dtype=np.float64)
    e = np.asarray(exact, dtype=np.float64)
    T = e.shape[-1]
    iu, ju = np.triu_indices(T, 1)
    sp = np.sign(p[..., iu] - p[..., ju])
    se = np.sign(e[..., iu] - e[..., ju])
    concord = np.mean(sp == se, axis=-1) if len(iu) else np.ones(p.shape[:-1])
    scale = np.mean(np.abs(e), axis=-1) + 1e-12
    mae = np.mean(np.abs(p - e), axis=-1) / scale
    return concord - 1e-3 * mae


class PredictorPool:
    """Q predictors of K point indices and T trainers per image.

    Attributes:
        subsets: (B, Q, K) int32 point indices.
        score: (B, Q) rank agreement on the current trainers.
        best: (B,) index of the predictor the population is scored with.
        trainer_genome: (B, T, G) float64; trainer_fitness: (B, T) exact full-cloud fitness.
        usage: list of B (N_b,) int64 counts of how often each point sat in the best predictor.
    """

    def __init__(self, pop: Population, rng: np.random.Generator, *, n_predictors: int, size: int, n_trainers: int):
        self.pop = pop
        self.rng = rng
        self.Q, self.K, self.T = int(n_predictors), int(size), int(n_trainers)
        counts = pop.cloud.counts
        B = pop.cloud.batch
        self.subsets = np.stack([self._random_subsets(int(counts[b]), self.Q) for b in range(B)]).astype(np.int32)
        self.score = np.zeros((B, self.Q))
        self.best = np.zeros(B, dtype=np.int64)
        G = pop.skel.n_genome
        self.trainer_genome = np.zeros((B, self.T, G))
        self.trainer_fitness = np.zeros((B, self.T))
        self._trainer_dev = wp.zeros((B, self.T, G), dtype=float, device=pop.device)
        self._trainer_scratch = new_scratch(B, self.T, G, pop.skel.n_links, pop.device)
        self.usage = [np.zeros(int(c), dtype=np.int64) for c in counts]
        self.current = None
        self._set_current(self.subsets[np.arange(B), self.best])

    def _random_subsets(self, n_points: int, n: int) -> np.ndarray:
        replace = n_points < self.K
        return np.stack([self.rng.choice(n_points, size=self.K, replace=replace) for _ in range(n)])

    # -- the current predictor ---------------------------------------------------------------
    def _set_current(self, subsets: np.ndarray) -> None:
        """subsets (B, K): the predictor the population is scored with."""
        data = np.ascontiguousarray(subsets[:, None, :], dtype=np.int32)
        if getattr(self, "current", None) is not None and self.current.shape == data.shape:
            self.current.assign(data)  # same array: a captured CUDA graph keeps reading it
        else:
            self.current = wp.array(data, dtype=wp.int32, device=self.pop.device)
        for b in range(len(self.usage)):
            np.add.at(self.usage[b], subsets[b], 1)

    def use_best(self) -> None:
        B = self.subsets.shape[0]
        self._set_current(self.subsets[np.arange(B), self.best])

    def use_random(self) -> None:
        """REV: a fresh uniform sample of K points for every image."""
        counts = self.pop.cloud.counts
        self._set_current(np.stack([self._random_subsets(int(c), 1)[0] for c in counts]))

    # -- co-evolution ----------------------------------------------------------------------
    def set_trainers(self, genome: np.ndarray, fitness: np.ndarray, n: int) -> None:
        """Choose T trainers among rows 0..n-1 of ``genome`` (B, n, G), ``fitness`` (B, n) on the
        current predictor: the best individual, then those the predictors disagree on most.
        Their exact fitness is computed on the full cloud."""
        pop = self.pop
        B = genome.shape[0]
        T = min(self.T, n)
        pred = pop.score_subsets(n, wp.array(self.subsets, dtype=wp.int32, device=pop.device))  # (B, n, Q)
        spread = pred.std(axis=2)
        chosen = np.zeros((B, T), dtype=np.int64)
        for b in range(B):
            first = int(np.argmax(fitness[b, :n]))
            order = [i for i in np.argsort(-spread[b]) if i != first]
            chosen[b] = [first] + order[: T - 1]
        self.trainer_genome = np.take_along_axis(genome[:, :n], chosen[:, :, None], axis=1)
        self._trainer_dev.assign(np.ascontiguousarray(self.trainer_genome[:, :, :], dtype=np.float32))
        self.trainer_fitness = pop.score_full(
            np.tile(np.arange(T, dtype=np.int32), (B, 1)), genome=self._trainer_dev, scratch=self._trainer_scratch
        )
        # the predictors' scores against the new trainers
        on_trainers = pred[np.arange(B)[:, None], chosen]  # (B, T, Q)
        self.score = rank_agreement(np.moveaxis(on_trainers, 1, 2), self.trainer_fitness[:, None, :])

    def _score(self, subsets: np.ndarray) -> np.ndarray:
        """Rank agreement (B, Q') of predictors ``subsets`` (B, Q', K) on the trainers."""
        T = self.trainer_genome.shape[1]
        f = self.pop.score_subsets(
            T, wp.array(subsets.astype(np.int32), dtype=wp.int32, device=self.pop.device),
            genome=self._trainer_dev, scratch=self._trainer_scratch,
        )  # (B, T, Q')
        return rank_agreement(np.moveaxis(f, 1, 2), self.trainer_fitness[:, None, :])

    def evolve(self, rounds: int = 1) -> None:
        """Alg. 1 lines 21-28: pairs of predictors recombine (one-point crossover of their index
        lists) and mutate (each index replaced by a random point with probability 1/8); an
        offspring replaces its parent when it ranks the trainers at least as well."""
        B, Q, K = self.subsets.shape
        counts = self.pop.cloud.counts
        for _ in range(rounds):
            perm = np.stack([self.rng.permutation(Q) for _ in range(B)])  # (B, Q)
            perm = perm[:, : 2 * (Q // 2)]  # pairs only: with Q odd, one predictor sits the round out
            pa, pb = perm[:, 0::2], perm[:, 1::2]
            npair = pa.shape[1]
            cut = self.rng.integers(1, K, size=(B, npair, 1)) if K > 1 else np.ones((B, npair, 1), int)
            mask = np.arange(K)[None, None, :] < cut
            A = np.take_along_axis(self.subsets, pa[:, :, None], axis=1)
            Bp = np.take_along_axis(self.subsets, pb[:, :, None], axis=1)
            off = np.concatenate([np.where(mask, A, Bp), np.where(mask, Bp, A)], axis=1)  # (B, 2 npair, K)
            mut = self.rng.random(off.shape) < 1.0 / 8.0
            rnd = (self.rng.random(off.shape) * counts[:, None, None]).astype(np.int64)
            off = np.where(mut, rnd, off).astype(np.int32)
            s = self._score(off)
            parents = np.concatenate([pa, pb], axis=1)
            for b in range(B):
                for o in range(off.shape[1]):
                    p = parents[b, o]
                    if s[b, o] >= self.score[b, p]:
                        self.subsets[b, p] = off[b, o]
                        self.score[b, p] = s[b, o]
        self.best = np.argmax(self.score, axis=1)
        self.use_best()
