"""A harness of the search's kernels on given poses, for the tests and the benchmarks: posing,
collision counts, predictor and full-cloud fitness, and the hill-climbing kernel, launched
through :mod:`.step` on a small search's model and state (a CHV search of ``capacity`` rows
that never runs). To score poses, use :func:`warpose.search.score.score_poses`, which builds
no search. Each call reads its result back."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..skeleton import Skeleton
from . import step as st
from .config import SearchConfig
from .launch import LaunchPolicy
from .model import make_model
from .state import Capsules, make_clock, make_state

__all__ = ["KernelHarness"]


class KernelHarness:
    """The search's kernels on up to ``capacity`` poses per image of B clouds: a kernel harness
    built on a small search's state (``model``, ``state``, ``policy``), not the way to score
    poses (:func:`warpose.search.score.score_poses`).

    Attributes:
        genome: (B, capacity, G) float32 device array of the poses (:meth:`upload`).
        evals: (B,) int64 evaluations counted on the device so far.
    """

    def __init__(self, skel: Skeleton, clouds: list, device, capacity: int, *, block_dim: int | None = None,
                 seed: int = 0):
        cfg = SearchConfig(variant="CHV", population=max(2, int(capacity)), predictor_size=1, n_trainers=2,
                           seed=int(seed))
        self.model = make_model(skel, [np.asarray(c, dtype=np.float64) for c in clouds], cfg, device)
        self.policy = LaunchPolicy(self.model.device, block_dim=block_dim)
        self.state = make_state(self.model, threads=self.policy.threads)
        self.capacity = int(capacity)
        m = self.model
        self.genome = wp.zeros((m.B, self.capacity, m.G), dtype=float, device=m.device)
        self.caps = Capsules.zeros(m.B, self.capacity, m.L, m.n_max, m.device)

    @property
    def evals(self) -> np.ndarray:
        return self.state.evals.numpy().astype(np.int64)

    def upload(self, genome) -> None:
        """Poses (B, n, G) into rows 0..n-1."""
        g = np.zeros(self.genome.shape, dtype=np.float32)
        g[:, : np.shape(genome)[1]] = genome
        self.genome.assign(g)

    def pose(self, n: int) -> Capsules:
        st.pose(self.model, self.genome, self.caps, n)
        return self.caps

    def collisions(self, n: int) -> np.ndarray:
        """(B, n) intersecting link pairs of rows 0..n-1."""
        return self.pose(n).collisions.numpy()[:, :n]

    def score_subsets(self, n: int, subsets) -> np.ndarray:
        """Fitness (B, n, Q) of rows 0..n-1 on every predictor of ``subsets`` (B, Q, K)."""
        m = self.model
        sub = subsets if isinstance(subsets, wp.array) else wp.array(np.asarray(subsets, dtype=np.int32),
                                                                     dtype=wp.int32, device=m.device)
        self.pose(n)
        out = wp.zeros((m.B, n, sub.shape[1]), dtype=float, device=m.device)
        st.score_predictors(m, self.state, self.policy, self.caps, n, sub, out, clock=self.state.forever)
        return out.numpy().astype(np.float64)

    def score_full(self, members) -> np.ndarray:
        """Full-cloud fitness (B, T) of rows ``members`` (B, T)."""
        m = self.model
        members = np.asarray(members, dtype=np.int32)
        B, T = members.shape
        n = int(members.max()) + 1
        self.pose(n)
        caps = Capsules(origin=self.caps.origin, rot=self.caps.rot, length=self.caps.length, seg_a=self.caps.seg_a,
                        seg_b=self.caps.seg_b, radius=self.caps.radius, collisions=self.caps.collisions,
                        members=wp.array(members, dtype=wp.int32, device=m.device),
                        partial=wp.zeros((B, T, self.caps.partial.shape[2]), dtype=float, device=m.device),
                        exact=wp.zeros((B, T), dtype=float, device=m.device))
        st.score_full(m, self.state, caps, clock=self.state.forever)
        return caps.exact.numpy().astype(np.float64)

    def hill_climb(self, n: int, subset, steps: int, *, generation: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Score rows 0..n-1 on ``subset`` (B, K) point indices and hill-climb them ``steps``
        steps (the search's kernel, random streams of generation ``generation``); the rows are
        updated in place. Returns (genome (B, n, G), fitness (B, n)) float64."""
        m, s, d = self.model, self.state, self.model.device
        sub = np.asarray(subset, dtype=np.int32)
        clock = make_clock(m.B, np.iinfo(np.int32).max, d)
        clock.generation.assign(np.full(m.B, int(generation), dtype=np.int32))
        fit = wp.zeros((m.B, self.capacity), dtype=float, device=d)
        st.hill_climb(m, s, self.policy, rows=n, genome=self.genome, fitness=fit, clock=clock,
                      subsets=wp.array(sub[:, None, :], dtype=wp.int32, device=d),
                      current=wp.zeros(m.B, dtype=wp.int32, device=d),
                      steps=wp.array(np.full(m.B, int(steps), dtype=np.int32), dtype=wp.int32, device=d))
        return self.genome.numpy()[:, :n].astype(np.float64), fit.numpy()[:, :n].astype(np.float64)
