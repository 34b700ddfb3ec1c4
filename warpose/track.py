"""Tracking a depth recording: one pose per frame, starting and recovering by itself.

The tracker (:class:`Tracker`, or the generators :func:`track` and :func:`track_batch`) runs
the search once per frame, through the search's one door (:func:`warpose.api.search_clouds`:
the clouds checked, the memory planned, the results built as ``infer``'s are):

* **the first frame** gets a full search (``full_budget`` evaluations, a random population);
* **every later frame** starts from the previous frame's final population, poses and ages
  carried over (``search_clouds`` with ``initial``, ``initial_age`` and
  ``keep_population``), at the much smaller per-frame ``budget``. Before it starts, the
  previous frame's best pose takes one row (age 0) and a fraction ``fresh_fraction``
  (default 10 %) of the rows, the last ones (the worst by predictor), is replaced by fresh
  random individuals of Section 3.3 rooted on the new cloud
  (:meth:`~warpose.skeleton.Skeleton.random_genomes`, age 0). The search's own immigrant
  joins in every generation as usual. The carried poses (the previous best among them) are
  moved by the shift of the cloud's centroid from the previous frame (a prediction of the
  body's translation). The previous pose also starts the search's elite
  (``search_clouds(initial_elite=...)``, scored on the new cloud first), so the elite's polish
  refines it on the full cloud from the first generation and a frame never returns a pose
  worse on its cloud than the previous one;
* **track loss** (:mod:`warpose.track_loss`, which holds the rules): a tracked frame whose
  fitness is below the recent good frames' level by more than their own spread (median and
  MAD over ``loss_window`` frames, or ``loss_factor`` x the median, at least ``loss_floor``) is *suspect*; it gets a
  short search from scratch (``probe_budget``, stream ``PROBE_STREAM + t``). The frame gets a
  full search again when that probe does ``loss_factor`` times better than the track, or after
  ``loss_frames`` suspect frames in a row; a hard frame (the probe no better than the
  track, or suspect once) keeps its tracked pose. The full search is seeded from the track (the last good pose, its
  symmetric and inverted images, the tracked and the probe's best, cloud-read starts) and the
  better of it and the track is the frame's; the window starts again from it. A start and a
  re-initialisation run ``full_searches`` such searches of the frame at once along the batch
  axis (2 on a GPU, 1 on the CPU by default): the first as described, the others on streams
  ``FULL_STREAM + MAX_FULL_SEARCHES t + k`` (a start's from their own random populations, a
  re-initialisation's from fresh random and cloud-read individuals); the fittest
  on the full cloud is kept and every one's evaluations count. Each
  re-initialisation's reason is written into its line (``reinit_reason``). No manual step;
* **temporal term** (off by default: ``temporal_weight`` 0 is the paper's fitness alone). It
  is a post-hoc selection among hypotheses, not a term inside the kernels: the frame's best
  pose and the ``temporal_candidates`` best of its final population (by predictor) are
  scored on the full cloud and the pose maximising ``fitness - w * mean_j |x_j - x'_j| /
  sigma`` is taken, ``x'`` the previous frame's joints [m] and sigma the cloud's (Eq. 1);
* **random numbers**: frame t's tracked search uses random stream ``2 t`` and its full
  search stream ``2 t + 1`` of the search's seed, its fresh individuals
  ``np.random.default_rng([seed, t, TRACK_STREAM])``: a frame's result depends only on its
  cloud, the carried population and t, so a resumed run gives what an uninterrupted one
  gives, and a recording tracks the same alone or among others;
* **several recordings** at once (:func:`track_batch`): the frames of step t of every
  recording are searched together along the kernels' batch axis (one search for the tracked
  frames, one for those that need a full search).

Its settings are :class:`~warpose.track_config.TrackConfig` (and the device budgets beside it,
re-exported here). The on-disk track job behind ``warpose track`` (folders, resume, outputs) is
:func:`warpose.jobs.track.run_track`; this module keeps nothing on disk.
"""

from __future__ import annotations

import os
import sys as _sys
import time
from dataclasses import dataclass, field, replace
from typing import Iterable, Iterator

import numpy as np

from .api import InferResult, check_clouds, search_clouds, search_result
from .clean import prepare_cloud
from .device import resolve_device
from .errors import InputError, OptionError
from .io import to_json
from .result import read_track
from .search.model import cloud_sigma
from .search.score import score_poses
from .sequence import Recording, open_recording
from .skeleton import Skeleton, load_skeleton
from .track_config import (DEVICE_BUDGETS, MAX_FULL_SEARCHES, PAPER_FULL_BUDGET, PROBE_BUDGETS, TrackConfig, budget_note,
                           with_overrides)
from .track_loss import fresh_population, loss_threshold, probe_beats, probe_loses, reason_text, reinit_population

__all__ = ["TrackConfig", "TrackState", "FrameResult", "Tracker", "track", "track_batch", "read_track", "prepare_cloud",
           "TRACK_STREAM", "PROBE_STREAM", "FULL_STREAM", "DEVICE_BUDGETS", "PAPER_FULL_BUDGET", "PROBE_BUDGETS", "budget_note"]

TRACK_STREAM = 0x7EAC  # third word of the fresh individuals' generator
PROBE_STREAM = 1 << 31  # frame t's probe (a short search from scratch) searches on stream PROBE_STREAM + t
#: Frame t's extra full search k (1 .. full_searches - 1) searches on stream
#: ``FULL_STREAM + MAX_FULL_SEARCHES * t + k``. Stream numbers are below 2**32 (the keys hash 32
#: bits; the door refuses more): tracked 2 t, full 2 t + 1, probes and extra full searches above
#: 2**31, where no cloud's own stream (a CRC below 2**31) lies.
FULL_STREAM = 3 << 30


@dataclass
class TrackState:
    """What one recording's tracker carries from a frame to the next.

    Attributes:
        frame: frames finished (the next frame's number).
        population: (P, G) float64 the last frame's final population (best by predictor first).
        age: (P,) int64 their ages [generations].
        best: (G,) float64 the last frame's pose.
        window: fitness of the good frames since the last full search (the last ``loss_window``).
        centroid: (3,) the last frame's cloud centroid [m].
        anchor: fitness of the last full search's frame (recorded; the loss test does not use it).
        evidence: consecutive frames on which the evidence of a loss held (:mod:`warpose.track_loss`).
        good: (G,) the last good frame's pose (no evidence of a loss), the re-initialisation's
            first start; good_centroid: (3,) that frame's cloud centroid.
    """

    frame: int = 0
    population: np.ndarray | None = None
    age: np.ndarray | None = None
    best: np.ndarray | None = None
    window: list = field(default_factory=list)
    centroid: np.ndarray | None = None
    anchor: float | None = None
    evidence: int = 0
    good: np.ndarray | None = None
    good_centroid: np.ndarray | None = None

    def reference(self) -> float | None:
        """The loss test's level: the median fitness of the window (None: no window)."""
        if not self.window:
            return None
        return float(np.median(self.window))


@dataclass
class FrameResult:
    """One tracked frame.

    Attributes:
        result: the frame's pose (:class:`~warpose.api.InferResult`).
        frame: its number; time: seconds since the first frame [s]; recording: its index in
            a batch.
        mode: ``start`` (first frame, full search), ``track`` (started from the previous
            frame), ``reinit`` (track lost: a full search again).
        lost: the loss test re-initialised this frame (mode ``reinit``).
        tracked_fitness: fitness of the tracked search (before a re-search), or None.
        reference: the loss test's level (the window's median fitness), or None.
        threshold: the fitness below which the frame was suspect, or None.
        suspect: the tracked fitness was below ``threshold``.
        probe_fitness: fitness of the suspect frame's short search from scratch, or None.
        evidence: consecutive frames on which the evidence of a loss has held (this one included).
        reinit_reason: why the frame was re-initialised (None: it was not; ``start``: the first frame).
        seconds: wall-clock of the frame's step [s] (of the whole batch's step, clean-up
            excluded).
        points: (N, 3) the cloud searched (not saved).
    """

    result: object
    frame: int
    time: float
    mode: str
    lost: bool
    tracked_fitness: float | None
    reference: float | None
    seconds: float
    recording: int = 0
    points: np.ndarray | None = field(default=None, repr=False)
    threshold: float | None = None
    suspect: bool = False
    probe_fitness: float | None = None
    evidence: int = 0
    reinit_reason: str | None = None

    @property
    def fitness(self) -> float:
        return float(self.result.fitness)

    def to_dict(self) -> dict:
        d = self.result.to_dict()
        d["track"] = {"frame": int(self.frame), "time": float(self.time), "mode": self.mode, "lost": bool(self.lost),
                      "tracked_fitness": self.tracked_fitness, "reference": self.reference,
                      "seconds": float(self.seconds), "recording": int(self.recording),
                      "threshold": self.threshold, "suspect": bool(self.suspect), "probe_fitness": self.probe_fitness,
                      "evidence": int(self.evidence), "reinit_reason": self.reinit_reason}
        return d

    def line(self) -> str:
        return to_json(self.to_dict(), indent=None, source=f"frame {self.frame}")


# --------------------------------------------------------------------------- the tracker


@dataclass
class _Run:
    """One image's search outcome, unpacked (``evals`` grows with the frame's other searches)."""

    genome: np.ndarray
    fitness: float
    evals: int
    history: list
    generations: int
    population: np.ndarray
    age: np.ndarray
    pop_fitness: np.ndarray
    skeleton: Skeleton
    hypotheses: list = field(default_factory=list)
    predictor_usage: np.ndarray | None = None
    result: InferResult | None = None  # the search's own result (the door's), when it came from one


class Tracker:
    """Track R recordings frame by frame (see the module docstring).

    Args:
        skeleton: a Skeleton, preset name or file.
        config: the :class:`TrackConfig`.
        device: Warp device name (default Warp's preferred device).
        recordings: R, the recordings tracked together.
        states: optional R :class:`TrackState` to continue from (a resume).
        progress: optional callable(label, evals, budget) during every full search (the first
            frame's and a lost frame's): at its start (evals 0) and every few generations, so a
            long first frame shows how far it is.

    Budgets left at None in ``config`` are the device's defaults (:meth:`TrackConfig.for_device`);
    ``self.config`` holds the budgets used.
    """

    def __init__(self, skeleton="humanoid", config: TrackConfig | None = None, *, device=None, recordings: int = 1,
                 states: list | None = None, progress=None):

        self.config = (config or TrackConfig()).validate()
        self.skeleton = load_skeleton(skeleton)  # as given: the search makes CEL's linear model itself
        self.device = resolve_device(device)
        self.config = self.config.for_device(self.device)
        self.progress = progress
        if not (isinstance(recordings, int) and recordings >= 1):
            raise OptionError(f"recordings must be an integer >= 1, got {recordings!r}")
        self.states = list(states) if states is not None else [TrackState() for _ in range(recordings)]
        if len(self.states) != recordings:
            raise OptionError(f"{len(self.states)} states for {recordings} recordings")
        G, P = self.skeleton.n_genome, self.config.search.population
        for r, s in enumerate(self.states):
            if s.population is not None and (np.shape(s.population) != (P, G) or np.shape(s.age) != (P,)
                                             or np.shape(s.best) != (G,)):
                raise InputError(f"recording {r}: the saved tracker state is for another skeleton or population "
                                 f"(population {np.shape(s.population)}, this run needs {(P, G)})")

    # -- searches ---------------------------------------------------------------------------
    def _search(self, clouds: list, budget: float, streams: list, initial=None, initial_age=None,
                initial_elite=None, steps: int | None = None, label: str | None = None) -> list:
        """One search of ``clouds`` through the door (:func:`warpose.api.search_clouds`), its
        final populations kept: one :class:`_Run` per cloud."""
        cfg = replace(self.config.search, budget=float(budget))
        if steps is not None:
            cfg = replace(cfg, hill_climb_steps=int(steps))
        report = None
        if label is not None and self.progress is not None:
            self.progress(label, 0.0, float(budget))

            def report(evals, total):
                self.progress(label, float(np.min(evals)), float(total))
        found = search_clouds(self.skeleton, clouds, cfg, self.device, streams=streams, keep_population=True,
                              progress=report, initial=initial, initial_age=initial_age, initial_elite=initial_elite)
        return [_Run(genome=f.result.genome, fitness=f.result.fitness, evals=f.result.evals, history=f.result.history,
                     generations=f.result.generations, population=f.population, age=f.population_age,
                     pop_fitness=f.population_fitness, skeleton=f.searched,
                     hypotheses=[(np.asarray(h["genome"], dtype=np.float64), h["fitness"])
                                 for h in f.result.hypotheses],
                     predictor_usage=f.result.predictor_usage, result=f.result) for f in found]

    def _seeded_population(self, state: TrackState, points: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
        """The carried population with the previous best in one row and the fresh rows at the end."""
        pop = np.array(state.population, dtype=np.float64)
        age = np.array(state.age, dtype=np.int64)
        P = len(pop)
        n_fresh = min(self.config.n_fresh(), P - 1)
        rng = np.random.default_rng([int(self.config.search.seed), int(t), TRACK_STREAM])
        if n_fresh:
            pop[P - n_fresh:] = self.skeleton.random_genomes(rng, n_fresh, points)
            age[P - n_fresh:] = 0
        k = P - n_fresh - 1  # the previous frame's best joins (it may not be in the population)
        pop[k] = state.best
        age[k] = 0
        if state.centroid is not None:  # the carried poses move with the cloud's centroid
            pop[: P - n_fresh, 0:3] += np.mean(points, axis=0) - state.centroid
        return pop, age

    def _rng(self, t: int, k: int) -> np.random.Generator:
        """Frame t's generator number k (1: the re-initialisation's starts, 2: the probe's, 2 + j:
        the starts of a re-initialisation's extra full search j)."""
        return np.random.default_rng([int(self.config.search.seed), int(t), TRACK_STREAM, int(k)])

    def _reinit_population(self, state: TrackState, points: np.ndarray, t: int, tracked: _Run,
                           probe: _Run | None) -> np.ndarray:
        """A re-initialisation's initial population (:func:`warpose.track_loss.reinit_population`)."""
        pop, _ = reinit_population(self.skeleton, points, self.config.search.population, self._rng(t, 1),
                                   good=state.good if state.good is not None else state.best,
                                   good_centroid=state.good_centroid if state.good is not None else state.centroid,
                                   seeds=[tracked.genome, None if probe is None else probe.genome],
                                   cloud_share=self.config.reinit_cloud_starts)
        return pop

    def _temporal(self, run: _Run, points: np.ndarray, previous: np.ndarray | None) -> tuple[np.ndarray, float, int]:
        """(genome, fitness, extra evaluations) chosen by the temporal term."""
        w, C = float(self.config.temporal_weight), int(self.config.temporal_candidates)
        if w <= 0 or previous is None or C == 0:
            return run.genome, run.fitness, 0

        cand = np.concatenate([run.genome[None], run.population[:C]], axis=0)
        fits, evals = score_poses(run.skeleton, [points], cand[None], self.device)
        fit = fits[0]
        fit[0] = run.fitness  # the search's own value of its best
        prev_j = self.skeleton.pose(previous).joints()
        dist = np.mean(np.linalg.norm(self.skeleton.pose(cand).joints() - prev_j[None], axis=-1), axis=1)
        score = np.where(np.isfinite(fit), fit - w * dist / cloud_sigma(points), -np.inf)
        k = int(np.argmax(score))
        return cand[k], float(fit[k]), int(evals[0])

    # -- one step ---------------------------------------------------------------------------
    def step(self, clouds: list, *, recordings: list | None = None, times: list | None = None,
             sources: list | None = None) -> list[FrameResult]:
        """Track the next frame of each recording in ``recordings`` (default all, in order).

        Args:
            clouds: one (N, 3) world cloud [m] per recording named, cleaned already.
            recordings: indices of the recordings these frames belong to.
            times: frame times [s] (default frame / 30).
            sources: names of the frames (the results' ``source``).

        Returns:
            One :class:`FrameResult` per cloud, in order.
        """

        t0 = time.perf_counter()
        cfg = self.config
        idx = list(range(len(self.states))) if recordings is None else list(recordings)
        if len(idx) != len(clouds) or len(set(idx)) != len(idx):
            raise OptionError(f"{len(clouds)} clouds for recordings {idx}: one cloud per recording named")
        frames = [self.states[r].frame for r in idx]
        pts, _, _ = check_clouds(list(clouds), cfg.search, [sources[i] if sources else f"frame {frames[i]}"
                                                             for i in range(len(clouds))])  # the door's own check
        n = len(idx)
        runs: list = [None] * n
        tracked_fit: list = [None] * n
        lost = [False] * n
        refs = [self.states[r].reference() for r in idx]
        carry = [i for i in range(n) if self.states[idx[i]].population is not None]
        checks: list = [None] * n
        probe: list = [None] * n
        evidence = [0] * n
        reasons: list = [None] * n
        if carry:
            seeded = [self._seeded_population(self.states[idx[i]], pts[i], frames[i]) for i in carry]
            got = self._search([pts[i] for i in carry], cfg.budget, [2 * frames[i] for i in carry],
                               initial=np.stack([s[0] for s in seeded]), initial_age=np.stack([s[1] for s in seeded]),
                               initial_elite=np.stack([s[0][len(s[0]) - self.config.n_fresh() - 1] for s in seeded])
                               if cfg.search.elite else None, steps=cfg.track_steps)
            for i, o in zip(carry, got):
                runs[i] = o
                tracked_fit[i] = o.fitness
                checks[i] = loss_threshold(self.states[idx[i]].window, o.fitness, factor=cfg.loss_factor,
                                           mad_k=cfg.loss_mad, floor=cfg.loss_floor)
            suspects = [i for i in carry if checks[i].suspect]
            if suspects and cfg.probe_budget:  # step 2: a short search from scratch on each suspect frame
                P = cfg.search.population
                init = np.stack([fresh_population(self.skeleton, pts[i], P, self._rng(frames[i], 2),
                                                  cfg.reinit_cloud_starts) for i in suspects])
                for i, o in zip(suspects, self._search([pts[i] for i in suspects], cfg.probe_budget,
                                                       [PROBE_STREAM + frames[i] for i in suspects], initial=init)):
                    probe[i] = o
            for i in carry:  # step 3: a full search again on a probe that beats the track, or a persistent loss
                cleared = probe[i] is not None and probe_loses(probe[i].fitness, runs[i].fitness)
                evidence[i] = self.states[idx[i]].evidence + 1 if checks[i].suspect and not cleared else 0
                beaten = probe[i] is not None and probe_beats(probe[i].fitness, runs[i].fitness, cfg.loss_factor)
                if beaten or evidence[i] >= cfg.loss_frames:
                    lost[i] = True
                    reasons[i] = reason_text(fitness=runs[i].fitness, check=checks[i],
                                             probe=None if probe[i] is None else probe[i].fitness,
                                             beaten=beaten, frames=evidence[i], need=cfg.loss_frames)
                elif probe[i] is not None:
                    runs[i].evals += probe[i].evals
        starts = [i for i in range(n) if runs[i] is None]
        again = [i for i in range(n) if lost[i]]
        K = int(cfg.full_searches)
        for full, reseed in ((starts, False), (again, True)):
            if not full:
                continue
            what = (f"frame {frames[full[0]]}" if len(set(frames[i] for i in full)) == 1 else "frames") + (
                f", {len(full)} recordings" if len(full) > 1 else "")
            streams = [2 * frames[i] + 1 if k == 0 else FULL_STREAM + MAX_FULL_SEARCHES * frames[i] + k
                       for i in full for k in range(K)]
            init = elite = None
            if reseed:  # the first: the track's own poses, their images, cloud-read starts; the others fresh
                init, elite = [], []
                for i in full:
                    for k in range(K):
                        if k == 0:
                            pop = self._reinit_population(self.states[idx[i]], pts[i], frames[i], runs[i], probe[i])
                            best = (runs[i].genome if probe[i] is None or runs[i].fitness >= probe[i].fitness
                                    else probe[i].genome)
                        else:
                            pop = fresh_population(self.skeleton, pts[i], cfg.search.population,
                                                   self._rng(frames[i], 2 + k), cfg.reinit_cloud_starts)
                            best = pop[0]
                        init.append(pop)
                        elite.append(best)
                init, elite = np.stack(init), (np.stack(elite) if cfg.search.elite else None)
            label = f"{what}: " + (f"{K} full searches" if K > 1 else "full search") + (
                " again (track lost)" if reseed else "")
            got = self._search([pts[i] for i in full for _ in range(K)], cfg.full_budget, streams, initial=init,
                               initial_elite=elite, label=label)
            for j, i in enumerate(full):
                tries = got[j * K:(j + 1) * K]
                o = max(tries, key=lambda r: r.fitness)  # the fittest on the full cloud (the first on a tie)
                spent = (0 if runs[i] is None else runs[i].evals) + (0 if probe[i] is None else probe[i].evals)
                searched = sum(r.evals for r in tries)
                if runs[i] is None or o.fitness >= runs[i].fitness:
                    o.evals = searched + spent
                    runs[i] = o
                else:
                    runs[i].evals += searched + (0 if probe[i] is None else probe[i].evals)
        seconds = time.perf_counter() - t0
        chosen = [self._temporal(runs[i], pts[i], self.states[idx[i]].best) for i in range(n)]
        moved = [i for i in range(n) if not np.array_equal(chosen[i][0], runs[i].genome)]  # the temporal term's pick
        fk = runs[0].skeleton.pose(np.stack([chosen[i][0] for i in moved]).astype(np.float64)) if moved else None
        poses = {i: fk.at(k) for k, i in enumerate(moved)}  # one batched forward kinematics (Pose.at its rows)
        out = []
        for i in range(n):
            st = self.states[idx[i]]
            o = runs[i]
            mode = "start" if tracked_fit[i] is None else ("reinit" if lost[i] else "track")
            genome, fitness, extra = chosen[i]
            st.population, st.age, st.best = o.population.copy(), o.age.copy(), np.asarray(genome, dtype=np.float64)
            st.centroid = np.mean(pts[i], axis=0)
            st.evidence = evidence[i] if mode == "track" else 0
            if mode != "track":  # a full search: the window starts again from it
                st.window, st.anchor = [fitness], float(fitness)
            elif not evidence[i]:  # a good frame: the level follows it (a suspect frame never joins)
                st.window = (st.window + [fitness])[-cfg.loss_window:]
            if mode != "track" or not evidence[i]:  # a full search's pose, or a good frame's
                st.good, st.good_centroid = st.best.copy(), st.centroid.copy()
            st.frame = frames[i] + 1
            t = frames[i] / 30.0 if times is None else float(times[i])
            src = sources[i] if sources else None
            frame_of = dict(fitness=float(fitness), evals=int(o.evals + extra), seconds=float(seconds), source=src,
                            budget=float(cfg.full_budget if mode != "track" else cfg.budget))
            if i in moved or o.result is None:  # another pose than the search's: its result built for that pose
                res = search_result(self.skeleton, o.skeleton, genome, pts[i], cfg.search, self.device,
                                    history=o.history, generations=o.generations, predictor_usage=o.predictor_usage,
                                    hypotheses=() if i in moved else o.hypotheses, pose=poses.get(i), **frame_of)
            else:  # the search's own result (built by the door), with the frame's evaluations, time and budget
                res = replace(o.result, **frame_of)
            out.append(FrameResult(result=res, frame=frames[i], time=t, mode=mode, lost=lost[i],
                                   tracked_fitness=tracked_fit[i], reference=refs[i], seconds=seconds,
                                   recording=idx[i], points=pts[i],
                                   threshold=None if checks[i] is None else checks[i].threshold,
                                   suspect=bool(checks[i] is not None and checks[i].suspect),
                                   probe_fitness=None if probe[i] is None else float(probe[i].fitness),
                                   evidence=evidence[i], reinit_reason="start" if mode == "start" else reasons[i]))
        return out


def track(frames: Iterable, skeleton="humanoid", *, config: TrackConfig | None = None, device=None,
          fps: float = 30.0, **overrides) -> Iterator[FrameResult]:
    """Track one recording, yielding a :class:`FrameResult` as each frame finishes.

    Args:
        frames: world clouds (N, 3) [m], one per frame, in order (cleaned already); or a
            :class:`~warpose.sequence.Recording` or anything :func:`~warpose.sequence.open_recording`
            opens (its frames are back-projected, not cleaned: see :func:`warpose.clean.prepare_cloud`).
        skeleton: a Skeleton, preset name or file.
        config: a :class:`TrackConfig`; ``overrides`` replace its fields (``budget=1e7``...) or
            those of its search (``variant="CEL"``, ``population=64``, ``seed=1``...; ``budget`` is
            the tracker's).
        device: Warp device.
        fps: the rate of plain clouds (frame times t / fps).

    Raises:
        OptionError: an unknown override or a bad setting (a variant that does not search).
    """
    tr = Tracker(skeleton, with_overrides(config, overrides), device=device)  # settings refused here, not at next()
    return (tr.step([cloud], times=[when], sources=[name] if name else None)[0]
            for t, cloud, when, name in _clouds_of(frames, fps))


def track_batch(recordings: list, skeleton="humanoid", *, config: TrackConfig | None = None, device=None,
                fps: float = 30.0, **overrides) -> Iterator[list[FrameResult]]:
    """Track several recordings at once along the kernels' batch axis, yielding per step the
    list of the :class:`FrameResult` of every recording that has a frame at that step (in
    recording order; ``FrameResult.recording`` says whose). Arguments as :func:`track`."""
    cfg = with_overrides(config, overrides)
    if not isinstance(recordings, (list, tuple)) or not recordings:
        raise InputError("recordings: give a non-empty list of recordings")
    tr = Tracker(skeleton, cfg, device=device, recordings=len(recordings))
    return _steps(tr, [iter(_clouds_of(r, fps)) for r in recordings])


def _steps(tr: Tracker, its: list) -> Iterator[list[FrameResult]]:
    """:func:`track_batch`'s steps: the next frame of every recording that has one."""
    live = list(range(len(its)))
    while live:
        got, names, when, who = [], [], [], []
        for r in list(live):
            try:
                _, c, t, name = next(its[r])
            except StopIteration:
                live.remove(r)
                continue
            got.append(c)
            names.append(name or f"recording {r} frame {tr.states[r].frame}")
            when.append(t)
            who.append(r)
        if got:
            yield tr.step(got, recordings=who, times=when, sources=names)


def _clouds_of(frames, fps: float):
    """(t, cloud, time, name) of a recording or an iterable of clouds."""

    if isinstance(frames, (str, os.PathLike, Recording)) or (isinstance(frames, np.ndarray) and frames.ndim == 3
                                                             and frames.shape[-1] != 3):
        rec = open_recording(frames)
        for fr in rec.frames():
            yield fr.index, prepare_cloud(fr.depth, rec.intrinsics, None, source=fr.name), fr.time, fr.name
        return
    for t, c in enumerate(frames):
        yield t, c, t / float(fps), None


class _CallableModule(type(os)):
    """``warpose.track`` is this module and also the function :func:`track`: importing the
    module (``from warpose.track import ...``) makes it the package attribute, which would
    otherwise hide the function. Calling the module calls :func:`track`."""

    def __call__(self, *args, **kwargs):
        return track(*args, **kwargs)



_sys.modules[__name__].__class__ = _CallableModule
