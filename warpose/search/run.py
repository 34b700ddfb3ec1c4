"""A whole search: model, state and schedule, the generations replayed on the device, and
one read of the results at the end.

The host reads the device only at the end (and, when a progress callback or a time limit
asks for it, synchronises every few generations to know the wall-clock); everything in
between is launches, replayed as CUDA graphs on a GPU.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import warp as wp

from ..errors import OptionError
from ..skeleton import Skeleton
from . import step as st
from .config import SearchConfig
from .launch import LaunchPolicy
from .model import SearchModel, make_model, symmetric_images
from .retarget import relabelled_joints, retarget, retarget_rows
from .starts import cloud_starts, trunk_starts
from .schedule import Schedule, make_schedule
from .state import Capsules, SearchState, as_int32, make_state

__all__ = ["SearchOutcome", "Search", "run_search"]

SYNC_EVERY = 16  # generations between synchronisations when progress or a time limit is asked for


@dataclass
class SearchOutcome:
    """What a search returns per image (B images).

    Attributes:
        genome: (B, G) float64 best genome per image.
        fitness: (B,) its full-cloud fitness (Eq. 1 on the image's own cloud).
        evals: (B,) int64 pose-point evaluations spent, as counted on the device.
        planned_evals: (B,) int64 evaluations the schedule accounts for (equal to ``evals``).
        history: list of B lists of (evals, best full-cloud fitness) checkpoints.
        generations: generations run (the most of any image); ``image_generations`` (B,).
        seconds: wall-clock of the search [s].
        predictor_usage: list of B (N_b,) counts of each point's use in the current predictor.
        skeleton: the skeleton searched (CEL: the linear one).
        hypotheses: list of B lists of (genome (G,), full-cloud fitness) runner-up poses, best
            first, each differing from the result and the others by more than the config's
            hypothesis distance (mean joint distance [m]).
        population, population_age, population_fitness: (B, P, G) float64, (B, P) int64 and
            (B, P) float64, the final population (best by predictor first), when the search
            was asked to keep it (a tracker starts the next frame from it); else None.
        sigma: (B,) float64 each cloud's sigma of Eq. 1 [m], as the search used it.
        pose: the float64 :class:`~warpose.skel.model.Pose` of ``genome`` (leading axis B),
            one batched forward kinematics; ``hypothesis_poses``: B lists of the poses of
            ``hypotheses`` (rows of the batched kinematics that chose them).
    """

    genome: np.ndarray
    fitness: np.ndarray
    evals: np.ndarray
    planned_evals: np.ndarray
    history: list
    generations: int
    image_generations: np.ndarray
    seconds: float
    predictor_usage: list = field(default_factory=list)
    skeleton: Skeleton | None = None
    hypotheses: list = field(default_factory=list)
    population: np.ndarray | None = None
    population_age: np.ndarray | None = None
    population_fitness: np.ndarray | None = None
    sigma: np.ndarray | None = None
    pose: object = None
    hypothesis_poses: list = field(default_factory=list)


class Search:
    """A prepared search: ``model``, ``state``, ``schedule`` and the launch ``policy``. Use
    :meth:`run` (or :func:`run_search`); tests and tools may step it themselves."""

    def __init__(self, skel: Skeleton, clouds: list, cfg: SearchConfig, device, *, initial=None, initial_age=None,
                 streams=None, policy: LaunchPolicy | None = None, keep_population: bool = False, initial_elite=None,
                 sigma=None):
        self.cfg = cfg.validate()
        if initial is not None and self.cfg.cloud_starts > 0:
            self.cfg = replace(self.cfg, cloud_starts=0.0)  # a given population has no starts to read (nor count)
        self.model: SearchModel = make_model(skel, clouds, self.cfg, device, streams=streams, sigma=sigma)
        m = self.model
        self.policy = policy or LaunchPolicy(m.device, block_dim=self.cfg.block_dim)
        if self.policy.block_dim != self.cfg.block_dim:
            raise OptionError(f"the launch policy's block_dim {self.policy.block_dim} differs from the search "
                              f"configuration's {self.cfg.block_dim} (a setting that changes CUDA results: set it in "
                              "SearchConfig.block_dim)")
        self.schedule: Schedule | None = make_schedule(m, self.cfg) if m.variant.searches else None
        slots = len(self.schedule.record_after) if self.schedule is not None else 0
        self.initial = None
        self.keep_population = bool(keep_population)
        self.state: SearchState = make_state(m, history_slots=slots, threads=self.policy.threads)
        if initial is not None:
            initial = np.asarray(initial, dtype=np.float64)
            if initial.shape != (m.B, m.P, m.G):
                raise OptionError(f"initial population has shape {initial.shape}; this search needs (images, "
                                  f"population, genome) = {(m.B, m.P, m.G)}")
            st.upload_population(m, self.state, initial.astype(np.float32))
            self.initial = initial
            if initial_age is not None:
                age = np.asarray(initial_age)
                if age.shape != (m.B, m.P) or not np.all(np.isfinite(age)) or np.any(age < 0):
                    raise OptionError(f"initial ages must be (images, population) = {(m.B, m.P)} non-negative "
                                      f"integers, got shape {age.shape}")
                a = np.zeros((m.B, m.M), dtype=np.int32)
                a[:, : m.P] = age.astype(np.int32)
                self.state.age.assign(a)
        elif initial_age is not None:
            raise OptionError("initial ages need an initial population")
        else:
            st.init_population(m, self.state)
            n_cloud = int(round(float(self.cfg.cloud_starts) * m.P))
            if n_cloud > 0:
                self._cloud_starts(clouds, n_cloud)
        self.initial_elite = None  # (B, G): poses the elite starts from (scored on the full cloud at the start)
        if initial_elite is not None:
            e = np.asarray(initial_elite, dtype=np.float64)
            if e.shape != (m.B, m.G) or not np.all(np.isfinite(e)):
                raise OptionError(f"initial elite must be finite (images, genome) = {(m.B, m.G)} poses, got shape {e.shape}")
            if not self.cfg.elite:
                raise OptionError("an initial elite needs elite=True")
            self.initial_elite = e
        self._limit = None if self.schedule is None else self.schedule.limit.copy()  # (B,) generations, on the host
        if self.schedule is not None:
            self.state.clock.limit.assign(as_int32(self.schedule.limit, "generations"))
            self.state.polish_rate.assign(as_int32(self.schedule.polish_rate, "polish steps per 1000 generations"))

    def _cloud_starts(self, clouds, n: int) -> None:
        """Rows 0..n-1 of the initial population take their root from the cloud; a trunk fit's
        evaluations (the schedule's ``start_cost``) are added to the device's count."""
        m, s = self.model, self.state
        keys = m.images.key.numpy()
        g = s.genome.numpy()
        for b in range(m.B):
            rng = np.random.default_rng([int(self.cfg.seed), int(keys[b]), 23])
            read = trunk_starts if self.cfg.cloud_start_fit == "trunk" else cloud_starts
            g[b, :n, 0:7] = read(m.skeleton, clouds[b], n, rng).astype(np.float32)
        s.genome.assign(g)
        if self.schedule is not None and np.any(self.schedule.start_cost > 0):
            s.evals.assign(s.evals.numpy() + self.schedule.start_cost)

    # -- the phases -------------------------------------------------------------------------
    def start(self) -> None:
        """The first trainers and predictor rounds (co-evolved variants)."""
        m, s = self.model, self.state
        if m.variant.coevolved:
            st.refresh_trainers(m, s, self.policy)
            st.evolve_predictors(m, s, self.policy, int(self.cfg.initial_predictor_rounds))
        if self.initial_elite is not None:  # a tracker's previous pose: the elite to beat (N evaluations)
            wp.copy(s.one, wp.array(self.initial_elite[:, None].astype(np.float32), dtype=float, device=m.device))
            st.pose(m, s.one, s.one_caps, 1)
            st.score_full(m, s, s.one_caps)
            wp.copy(s.elite_genome, s.one)
            wp.copy(s.elite_fitness, s.one_caps.exact)

    def generation(self, g: int) -> None:
        """Generation g's launches (replayed from a CUDA graph where one was captured), then
        the swap of the population buffers (a genetic variant's), the one place it happens:
        :func:`step.step` reads the population and writes the next one, whether it ran
        eagerly or a graph of it was replayed. The graph's key holds the buffer parity."""
        m, s = self.model, self.state
        plan = self.schedule.plan(g)
        self.policy.run((plan, s.genome.ptr), lambda: st.step(m, s, self.policy, self.cfg, plan))
        if m.variant.genetic:
            s.swap()

    def stop_at(self, generations: int) -> None:
        """Stop every image after ``generations`` generations (a time limit)."""
        lim = as_int32(np.minimum(self.schedule.limit, generations), "generations")
        self._limit = lim.astype(np.int64)
        self.state.clock.limit.assign(lim)

    def arbitrate(self, g: int) -> None:
        """Before generation g, where the schedule has an arbitration: the symmetric images of
        the elite and of the population's best by predictor are polished and scored on the full
        cloud (:func:`step.arbitrate`); the fittest enters the elite when fitter, and the
        ``arbitrate_inject`` fittest images (the poses themselves left out) replace the
        population's worst by predictor, at age 0. Images whose search ends before g take no
        part (nothing of theirs changes and nothing is counted)."""
        m, s, cfg = self.model, self.state, self.cfg
        active = self._limit > g
        if not np.any(active):
            return
        B, P, T_a, nb = m.B, m.P, len(m.arb_maps), m.arb_bases
        idx = np.arange(B)[:, None]
        fit = s.fitness.numpy()[:, :P]
        fit = np.where(np.isfinite(fit), fit, -np.inf)
        order = np.argsort(-fit, axis=1, kind="stable")
        pop = s.genome.numpy()[:, :P].astype(np.float64)
        bases = np.concatenate([s.elite_genome.numpy()[:, :1].astype(np.float64), pop[idx, order[:, : nb - 1]]], axis=1)
        images = symmetric_images(m.skeleton, bases, m.arb_maps, m.arb_turns)  # (B, nb, T_a, G)
        rows = retarget_rows(m.arb_maps, m.arb_turns) if cfg.arbitrate_retarget else ()
        if len(rows):
            joints = m.skeleton.pose(bases).joints()  # (B, nb, L + 1, 3)
            for t in rows:
                perm = relabelled_joints(m.skeleton, m.arb_maps[t])
                images[:, :, t] = retarget(m.skeleton, images[:, :, t].reshape(B * nb, m.G),
                                           joints[:, :, perm].reshape(B * nb, -1, 3),
                                           int(cfg.arbitrate_retarget)).reshape(B, nb, m.G)
        images = images.reshape(B, nb * T_a, m.G)
        st.arbitrate(m, s, self.policy, cfg, images, active, g, int(cfg.arbitrate_steps))
        k = min(int(cfg.arbitrate_inject), P, nb * (T_a - 1))
        if k == 0:
            return
        exact = s.arb_caps.exact.numpy().astype(np.float64)
        exact = np.where(np.isfinite(exact), exact, -np.inf)
        exact[:, ::T_a] = -np.inf  # the poses themselves (image 0 of each) are not put in again
        best = np.argsort(-exact, axis=1, kind="stable")[:, :k]
        worst = order[:, P - k:]
        genome = s.genome.numpy()
        age = s.age.numpy()
        fitness = s.fitness.numpy()
        arb = s.arb_genome.numpy()
        arb_fit = s.arb_fitness.numpy()
        act = np.flatnonzero(active)
        genome[act[:, None], worst[act]] = arb[act[:, None], best[act]]
        age[act[:, None], worst[act]] = 0
        fitness[act[:, None], worst[act]] = arb_fit[act[:, None], best[act]]
        s.genome.assign(genome)
        s.age.assign(age)
        s.fitness.assign(fitness)

    def finish(self) -> None:
        """The result into ``state.one`` and ``state.one_caps.exact``: the elite, or (without
        one) the final population's best by predictor, scored on the full cloud."""
        m, s = self.model, self.state
        if self.cfg.elite:
            wp.copy(s.one, s.elite_genome)
            wp.copy(s.one_caps.exact, s.elite_fitness)
        else:
            st.score_best(m, s, self.policy, clock=s.forever)
        if m.H > 0:
            st.score_candidates(m, s)

    def run(self, progress=None) -> SearchOutcome:
        t0 = time.perf_counter()
        m, s, cfg = self.model, self.state, self.cfg
        if not m.variant.searches:
            return self._static(t0)
        self.start()
        G = self.schedule.generations
        watch = progress is not None or cfg.time_limit is not None
        done = G
        marks = set(int(x) for x in self.schedule.arbitrate_after) if m.A > 0 else set()
        for g in range(G):
            if g in marks:
                self.arbitrate(g)
            self.generation(g)
            if watch and ((g + 1) % SYNC_EVERY == 0 or g + 1 == G):
                wp.synchronize_device(m.device)
                if progress is not None:
                    progress(self.schedule.evals_after(np.minimum(self.schedule.limit, g + 1)), cfg.budget)
                if cfg.time_limit is not None and time.perf_counter() - t0 > cfg.time_limit and g + 1 < G:
                    done = g + 1
                    self.stop_at(done)
                    break
        self.finish()
        return self._outcome(t0, done)

    # -- results ----------------------------------------------------------------------------
    def _outcome(self, t0: float, done: int) -> SearchOutcome:
        m, s, sch = self.model, self.state, self.schedule
        genome = s.one.numpy()[:, 0].astype(np.float64)
        fitness = s.one_caps.exact.numpy()[:, 0].astype(np.float64)
        evals = s.evals.numpy().astype(np.int64)
        gens = s.clock.generation.numpy().astype(np.int64)
        hist = s.history.numpy().astype(np.float64)
        count = s.history_count.numpy()
        at = sch.record_evals()
        planned = sch.total(gens) + (m.counts if self.initial_elite is not None else 0)
        history = []
        for b in range(m.B):
            h = [(int(at[b, k]), float(hist[b, k])) for k in range(min(int(count[b]), at.shape[1]))]
            h.append((int(evals[b]), float(fitness[b])))
            history.append(h)
        usage = s.usage.numpy()
        best_pose = m.skeleton.pose(genome)  # (B, ...): the results' and the hypotheses' kinematics at once
        hypotheses, hypothesis_poses = self._hypotheses(genome, best_pose)
        pop = age = pfit = None
        if self.keep_population:
            pop = s.genome.numpy()[:, : m.P].astype(np.float64)
            age = s.age.numpy()[:, : m.P].astype(np.int64)
            pfit = s.fitness.numpy()[:, : m.P].astype(np.float64)
        return SearchOutcome(genome=genome, fitness=fitness, evals=evals, planned_evals=planned.astype(np.int64),
                             history=history, generations=int(gens.max()), image_generations=gens,
                             seconds=time.perf_counter() - t0,
                             predictor_usage=[usage[b, : int(m.counts[b])].astype(np.int64) for b in range(m.B)],
                             skeleton=m.skeleton, hypotheses=hypotheses,
                             population=pop, population_age=age, population_fitness=pfit, sigma=m.sigma.copy(),
                             pose=best_pose, hypothesis_poses=hypothesis_poses)

    def _hypotheses(self, best: np.ndarray, best_pose=None) -> tuple[list, list]:
        """The runner-up poses of every image: the candidates in order of full-cloud fitness,
        each kept when its mean joint distance to the result and to every pose kept already
        exceeds the threshold. Returns them (B lists of (genome, fitness)) and their poses."""
        m, s, cfg = self.model, self.state, self.cfg
        if m.H == 0:
            return [[] for _ in range(m.B)], [[] for _ in range(m.B)]
        cand = s.candidates.numpy().astype(np.float64)
        exact = s.candidate_caps.exact.numpy().astype(np.float64)
        skel = m.skeleton
        best_joints = (skel.pose(best) if best_pose is None else best_pose).joints()  # (B, J, 3)
        order = np.argsort(-np.where(np.isnan(exact), -np.inf, exact), axis=1, kind="stable")
        first = min(m.H, 4 * int(cfg.hypotheses))  # the best few candidates' poses in one batched call
        head = skel.pose(cand[np.arange(m.B)[:, None], order[:, :first]])  # (B, first, ...)
        head_joints = head.joints()  # (B, first, J, 3)
        out, poses = [], []
        for b in range(m.B):
            kept_joints = [best_joints[b]]
            chosen, chosen_poses = [], []
            for r, i in enumerate(order[b]):
                if len(chosen) >= int(cfg.hypotheses):
                    break
                q = head.at((b, r)) if r < first else skel.pose(cand[b, i])
                j = head_joints[b, r] if r < first else q.joints()
                if all(np.mean(np.linalg.norm(j - k, axis=1)) > cfg.hypothesis_distance for k in kept_joints):
                    chosen.append((cand[b, i], float(exact[b, i])))
                    chosen_poses.append(q)
                    kept_joints.append(j)
            out.append(chosen)
            poses.append(chosen_poses)
        return out, poses

    def _static(self, t0: float) -> SearchOutcome:
        """Static: the best of the initial population on the full cloud."""
        m, s = self.model, self.state
        caps = Capsules.zeros(m.B, m.P, m.L, m.n_max, m.device)
        st.pose(m, s.genome, caps, m.P)
        st.score_full(m, s, caps, clock=s.forever)
        f = caps.exact.numpy().astype(np.float64)
        g = self.initial if self.initial is not None else s.genome.numpy()[:, : m.P].astype(np.float64)
        best = np.argmax(np.where(np.isnan(f), -np.inf, f), axis=1)
        evals = s.evals.numpy().astype(np.int64)
        idx = np.arange(m.B)
        return SearchOutcome(genome=g[idx, best], fitness=f[idx, best], evals=evals, planned_evals=m.P * m.counts,
                             history=[[(int(evals[b]), float(f[b, best[b]]))] for b in range(m.B)], generations=0,
                             image_generations=np.zeros(m.B, dtype=np.int64), seconds=time.perf_counter() - t0,
                             predictor_usage=[], skeleton=m.skeleton)


def run_search(skel: Skeleton, clouds: list, cfg: SearchConfig, device, *, initial: np.ndarray | None = None,
               initial_age=None, progress=None, streams=None, keep_population: bool = False,
               initial_elite=None, sigma=None, policy: LaunchPolicy | None = None) -> SearchOutcome:
    """Run one search per cloud, all images at once along the batch axis.

    Args:
        skel: the skeleton (CEL uses its linear version).
        clouds: B arrays (N_b, 3) of world points [m].
        cfg: the settings.
        device: a Warp device.
        initial: optional (B, P, G) initial populations (default: drawn on the device from the
            seed, the same for every variant).
        progress: optional callable(evals (B,), budget), called every few generations.
        streams: optional (B,) random stream number of each image (default a hash of its
            cloud: an image's result does not depend on the batch it is in, and different
            images draw independently).
        initial_age: optional (B, P) ages of the initial individuals (default 0).
        keep_population: return the final population too (``SearchOutcome.population``).
        initial_elite: optional (B, G) poses the elite starts from (needs ``cfg.elite``): each is
            scored on its full cloud after the start (N_b more evaluations), so the search
            returns nothing worse than it (a tracker passes the previous frame's pose).
        sigma: optional (B,) sigma of Eq. 1 of each cloud [m] when computed already
            (:func:`warpose.io.validate_cloud_sigma`); default computed here.
        policy: optional :class:`LaunchPolicy` (a fresh one for this search: it holds the
            graphs captured on its buffers); default ``LaunchPolicy(device,
            block_dim=cfg.block_dim)`` (:func:`warpose.api.launch_policy` adds the environment's
            ``WARPOSE_GRAPHS``). A policy whose ``block_dim`` is not the config's is refused.
    """
    return Search(skel, clouds, cfg, device, initial=initial, initial_age=initial_age, streams=streams,
                  keep_population=keep_population, initial_elite=initial_elite, sigma=sigma,
                  policy=policy).run(progress)
