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
  better of it and the track is the frame's; the window starts again from it. Each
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

:func:`run_track` is the job behind ``warpose track``: recordings in (:mod:`warpose.sequence`),
clean-up per frame as ``warpose infer`` does (:func:`warpose.clean.clean_cloud`), and per
recording a folder of outputs:

    track.jsonl      one result per line (an InferResult's JSON with a "track" record:
                     frame, time, mode start|track|reinit, lost, fitness of the tracked
                     search, reference, threshold, suspect, probe_fitness, evidence,
                     reinit_reason, seconds), appended and flushed as frames finish
    track-state.npz  the carried population after the last finished frame (for a resume)
    track-run.json   the settings the lines were made with (a resume must match them)
    track.usda       one SkelAnimation with a time sample per frame at the recording's rate,
                     the capsules and the cloud per frame as time-sampled Points
    track.mp4        the depth with the projected skeleton, one video frame per frame
    track.png        fitness and seconds per frame over the recording

A killed run is resumed by running the same command again: the finished lines are kept, the
state file gives the next frame its population, and the run ends with the lines an
uninterrupted run writes (the timing fields aside).
"""

from __future__ import annotations

import hashlib
import io as _io
import json
import math
import os
import sys as _sys
import time
import zipfile
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from .api import InferResult, check_clouds, search_clouds, search_result, write_atomic
from .clean import prepare_cloud
from .device import resolve_device
from .errors import InputError, OptionError
from .extras import require
from .io import check_output_folder, read_json, to_json
from .jobs.lock import output_lock
from .jobs.manifest import setting_differences
from .plot import track_plot
from .result import read_track
from .search import VARIANT_TABLE, SearchConfig
from .search.model import cloud_sigma
from .search.score import Scorer
from .sequence import Recording, open_recording, recording_name
from .skeleton import Skeleton, load_skeleton
from .track_loss import fresh_population, loss_threshold, probe_beats, probe_loses, reason_text, reinit_population
from .usd import export_usd
from .video import write_track_video

__all__ = ["TrackConfig", "TrackState", "FrameResult", "Tracker", "track", "track_batch", "run_track",
           "prepare_cloud", "read_track", "recording_folders", "TRACK_STREAM", "STATE_FORMAT", "RUN_FORMAT",
           "DEVICE_BUDGETS", "PAPER_FULL_BUDGET", "PROBE_BUDGETS", "USD_POINTS", "budget_note"]

TRACK_STREAM = 0x7EAC  # third word of the fresh individuals' generator
PROBE_STREAM = 1 << 40  # frame t's probe (a short search from scratch) searches on stream PROBE_STREAM + t
STATE_FORMAT = "warpose-track-state/1"
RUN_FORMAT = "warpose-track-run/1"
MODES = ("start", "track", "reinit")
#: The budgets a :class:`TrackConfig` left at None gets on each kind of device: on a GPU a full
#: search gets the paper's single-image budget; the CPU's is sized for a CPU (the humanoid's
#: first frame in about 20 s on two cores, where 1e9 took over 15 minutes).
DEVICE_BUDGETS = {"cuda": {"budget": 1e7, "full_budget": 1e9}, "cpu": {"budget": 1e7, "full_budget": 1e8}}


#: Most cloud points per frame in track.usda by default (``run_track(usd_points=...)``, ``--usd-points``).
USD_POINTS = 4096

#: A probe left at None gets this many tracked frames' budgets.
PROBE_BUDGETS = 5


#: The full search's budget of the paper (a single image's), the GPU's default.
PAPER_FULL_BUDGET = DEVICE_BUDGETS["cuda"]["full_budget"]


def budget_note(config: "TrackConfig", device) -> str | None:
    """The line ``warpose track`` prints on stderr when a CPU run takes the CPU's smaller full
    search by default (``config.full_budget`` None): ``CPU: full searches at 1e8; pass
    --full-budget 1e9 for the paper's budget``. None on a GPU or with a budget given."""
    if config.full_budget is not None or _device_kind(device) != "cpu":
        return None
    cpu = DEVICE_BUDGETS["cpu"]["full_budget"]
    if cpu >= PAPER_FULL_BUDGET:
        return None
    return f"CPU: full searches at {cpu:.0e}; pass --full-budget {PAPER_FULL_BUDGET:.0e} for the paper's budget".replace(
        "e+0", "e")


def _device_kind(device) -> str:
    """``cuda`` or ``cpu`` for a Warp device or a device name."""
    cuda = getattr(device, "is_cuda", None)
    return "cuda" if (cuda if cuda is not None else str(device).startswith("cuda")) else "cpu"


@dataclass(frozen=True)
class TrackConfig:
    """Settings of a tracker.

    Attributes:
        search: the search's settings (variant, population, seed, operators; its ``budget``
            is not used: ``budget`` and ``full_budget`` are).
        budget: evaluations per tracked frame (None: the device's default, 1e7;
            :data:`DEVICE_BUDGETS`).
        full_budget: evaluations of a full search: the first frame and a lost one (None: the
            device's default, 1e9 on a GPU, the paper's single-image budget, and 1e8 on the CPU).
        fresh_fraction: share of the carried population replaced by fresh random individuals
            each frame (0.1).
        loss_factor: a frame is lost when its fitness is below ``loss_factor`` x the reference
            (fitness is <= 0, so 1.5 means half as bad again); ``math.inf`` never re-searches.
        loss_window: good frames since the last full search whose fitness median and MAD are the
            loss test's level (:mod:`warpose.track_loss`).
        loss_mad: the loss test's robust margin in scaled MADs: a frame is suspect below
            ``median - max(loss_mad x 1.4826 x MAD, (loss_factor - 1) x |median|, loss_floor)`` (4).
        loss_floor: the loss test's least margin in Eq. 1's units (1e-3): a track near the
            cloud's noise floor (fitness -1e-4) is not suspect at every small dip.
        loss_frames: consecutive suspect frames that re-initialise without a probe's verdict (3:
            a hard frame, and the frames its disturbed population takes to come back, do not);
            a probe that beats the track re-initialises at once, and one no better than the track
            clears the frame (a hard frame: it joins the window, the count resets).
        probe_budget: evaluations of the short search from scratch that a suspect frame gets
            (its fitness ``loss_factor`` times better than the track's: the track is lost);
            None: ``PROBE_BUDGETS`` (5) x ``budget``, at most ``full_budget``; 0: no probe (only
            ``loss_frames`` suspect frames re-initialise).
        reinit_cloud_starts: share of a re-initialisation's (and a probe's) starts from scratch
            whose root is read from the cloud (:func:`warpose.search.starts.cloud_starts`).
        temporal_weight: weight of the temporal term (0: off; see the module docstring).
        temporal_candidates: hypotheses of the population the temporal term chooses among.
        track_steps: hill-climb steps per individual and generation in a tracked frame (None:
            the search's ``hill_climb_steps``): more steps make fewer, longer generations for
            the same budget. Measured on an H200 (README, Tracking), 16, 32 and 64 steps track
            at the same frame rate: a tracked frame's time is not its generation count.
    """

    search: SearchConfig = field(default_factory=SearchConfig)
    budget: float | None = None
    full_budget: float | None = None
    fresh_fraction: float = 0.1
    loss_factor: float = 1.5
    loss_window: int = 10
    loss_mad: float = 4.0
    loss_frames: int = 3
    loss_floor: float = 1e-3
    probe_budget: float | None = None
    reinit_cloud_starts: float = 0.25
    temporal_weight: float = 0.0
    temporal_candidates: int = 16
    track_steps: int | None = None

    def validate(self) -> "TrackConfig":
        def number(x):
            return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and not math.isnan(x)

        def integer(x, lo):
            return isinstance(x, (int, np.integer)) and not isinstance(x, bool) and x >= lo

        search = self.search.validate()
        if not search.variant_spec.searches:  # Static: no population to carry from a frame to the next
            ok = [v for v, spec in VARIANT_TABLE.items() if spec.searches]
            raise OptionError(f"variant {search.variant} does not search, so it cannot track; track with "
                              f"{', '.join(ok[:-1])} or {ok[-1]}")
        for name in ("budget", "full_budget", "probe_budget"):
            if getattr(self, name) is not None and not (name == "probe_budget" and self.probe_budget == 0):
                try:  # None: the device's default (for_device); the search's own budget rules
                    replace(search, budget=getattr(self, name)).validate()
                except OptionError as e:
                    raise OptionError(f"{name.replace('_', ' ')}: {e}") from None
        checks = [
            (number(self.fresh_fraction) and 0.0 <= self.fresh_fraction < 1.0,
             f"fresh fraction must be in [0, 1), got {self.fresh_fraction!r}"),
            (number(self.loss_factor) and self.loss_factor > 1.0,
             f"loss factor must be a number above 1 (math.inf: never re-search), got {self.loss_factor!r}"),
            (integer(self.loss_window, 1), f"loss window must be an integer >= 1 frame, got {self.loss_window!r}"),
            (number(self.loss_mad) and math.isfinite(self.loss_mad) and self.loss_mad >= 0,
             f"loss MAD factor must be a number >= 0, got {self.loss_mad!r}"),
            (integer(self.loss_frames, 1), f"loss frames must be an integer >= 1 frame, got {self.loss_frames!r}"),
            (number(self.loss_floor) and math.isfinite(self.loss_floor) and self.loss_floor >= 0,
             f"loss floor must be a number >= 0 (Eq. 1's units), got {self.loss_floor!r}"),
            (number(self.reinit_cloud_starts) and 0.0 <= self.reinit_cloud_starts <= 1.0,
             f"re-initialisation cloud starts must be a share in [0, 1], got {self.reinit_cloud_starts!r}"),
            (number(self.temporal_weight) and math.isfinite(self.temporal_weight) and self.temporal_weight >= 0,
             f"temporal weight must be a number >= 0, got {self.temporal_weight!r}"),
            (integer(self.temporal_candidates, 0) and self.temporal_candidates <= search.population,
             f"temporal candidates must be an integer in 0..population ({search.population}), "
             f"got {self.temporal_candidates!r}"),
            (self.track_steps is None or integer(self.track_steps, 1),
             f"track steps must be an integer >= 1 (or None: the search's), got {self.track_steps!r}"),
        ]
        for ok, msg in checks:
            if not ok:
                raise OptionError(msg)
        return self if search is self.search else replace(self, search=search)

    def for_device(self, device) -> "TrackConfig":
        """This config with a budget left at None set to the device's default
        (:data:`DEVICE_BUDGETS`: a CPU gets budgets sized for a CPU)."""
        d = DEVICE_BUDGETS[_device_kind(device)]
        budget = d["budget"] if self.budget is None else self.budget
        full = d["full_budget"] if self.full_budget is None else self.full_budget
        return replace(self, budget=budget, full_budget=full,
                       probe_budget=min(PROBE_BUDGETS * budget, full) if self.probe_budget is None else self.probe_budget)

    def n_fresh(self) -> int:
        """Rows replaced by fresh individuals each tracked frame."""
        return int(math.ceil(self.fresh_fraction * self.search.population)) if self.fresh_fraction > 0 else 0

    def to_dict(self) -> dict:
        d = asdict(self)
        d["loss_factor"] = None if math.isinf(self.loss_factor) else float(self.loss_factor)
        return d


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


def _poses(skel: Skeleton, genomes: list) -> list:
    """The float64 :class:`~warpose.skel.model.Pose` of each genome (G,), in one batched
    forward kinematics (its Python loop over the links costs milliseconds a call)."""
    if not genomes:
        return []
    p = skel.pose(np.stack([np.asarray(g, dtype=np.float64) for g in genomes]))
    return [type(p)(p.origin[i], p.rotation[i], p.length[i], p.radius[i], p.root_pos[i], p.root_quat[i])
            for i in range(len(genomes))]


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
        """Frame t's generator number k (1: the re-initialisation's starts, 2: the probe's)."""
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
        sc = Scorer(run.skeleton, [points], self.device, len(cand), seed=int(self.config.search.seed))
        sc.upload(cand[None].astype(np.float32))
        fit = sc.score_full(np.arange(len(cand))[None])[0]
        fit[0] = run.fitness  # the search's own value of its best
        prev_j = self.skeleton.pose(previous).joints()
        dist = np.mean(np.linalg.norm(self.skeleton.pose(cand).joints() - prev_j[None], axis=-1), axis=1)
        score = np.where(np.isfinite(fit), fit - w * dist / cloud_sigma(points), -np.inf)
        k = int(np.argmax(score))
        return cand[k], float(fit[k]), int(sc.evals[0])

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
        for full, reseed in ((starts, False), (again, True)):
            if not full:
                continue
            what = (f"frame {frames[full[0]]}" if len(set(frames[i] for i in full)) == 1 else "frames") + (
                f", {len(full)} recordings" if len(full) > 1 else "")
            init = elite = None
            if reseed:  # the track's own poses, their images and cloud-read starts (track_loss.reinit_population)
                init = np.stack([self._reinit_population(self.states[idx[i]], pts[i], frames[i], runs[i], probe[i])
                                 for i in full])
                if cfg.search.elite:
                    elite = np.stack([runs[i].genome if probe[i] is None or runs[i].fitness >= probe[i].fitness
                                      else probe[i].genome for i in full])
            got = self._search([pts[i] for i in full], cfg.full_budget, [2 * frames[i] + 1 for i in full],
                               initial=init, initial_elite=elite,
                               label=f"{what}: full search" + (" again (track lost)" if reseed else ""))
            for i, o in zip(full, got):
                spent = (0 if runs[i] is None else runs[i].evals) + (0 if probe[i] is None else probe[i].evals)
                if runs[i] is None or o.fitness >= runs[i].fitness:
                    o.evals += spent
                    runs[i] = o
                else:
                    runs[i].evals += o.evals + (0 if probe[i] is None else probe[i].evals)
        seconds = time.perf_counter() - t0
        chosen = [self._temporal(runs[i], pts[i], self.states[idx[i]].best) for i in range(n)]
        moved = [i for i in range(n) if not np.array_equal(chosen[i][0], runs[i].genome)]  # the temporal term's pick
        poses = dict(zip(moved, _poses(runs[0].skeleton, [chosen[i][0] for i in moved])))  # one batched FK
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
    tr = Tracker(skeleton, _track_config(config, overrides), device=device)  # settings refused here, not at next()
    return (tr.step([cloud], times=[when], sources=[name] if name else None)[0]
            for t, cloud, when, name in _clouds_of(frames, fps))


def track_batch(recordings: list, skeleton="humanoid", *, config: TrackConfig | None = None, device=None,
                fps: float = 30.0, **overrides) -> Iterator[list[FrameResult]]:
    """Track several recordings at once along the kernels' batch axis, yielding per step the
    list of the :class:`FrameResult` of every recording that has a frame at that step (in
    recording order; ``FrameResult.recording`` says whose). Arguments as :func:`track`."""
    cfg = _track_config(config, overrides)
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


def _track_config(config: TrackConfig | None, overrides: dict) -> TrackConfig:
    """``config`` (default :class:`TrackConfig`) with ``overrides`` set, each a field of the
    tracker's or of its search's (:class:`~warpose.search.SearchConfig`), validated."""
    cfg = config or TrackConfig()
    own, of_search = {f.name for f in fields(TrackConfig)}, {f.name for f in fields(SearchConfig)}
    unknown = sorted(set(overrides) - own - of_search)
    if unknown:
        raise OptionError(f"unknown tracker option {', '.join(unknown)}: give a field of TrackConfig or SearchConfig")
    kw = {k: v for k, v in overrides.items() if k in own}
    search_kw = {k: v for k, v in overrides.items() if k not in own}
    if search_kw:
        kw["search"] = replace(kw.get("search", cfg.search), **search_kw)
    return replace(cfg, **kw).validate()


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


# --------------------------------------------------------------------------- the job


def _state_arrays(s: TrackState) -> dict:
    return {"frame": np.int64(s.frame), "population": s.population, "age": s.age, "best": s.best,
            "window": np.asarray(s.window, dtype=np.float64), "centroid": s.centroid,
            "anchor": np.float64(np.nan if s.anchor is None else s.anchor), "evidence": np.int64(s.evidence),
            "good": s.best if s.good is None else s.good,
            "good_centroid": s.centroid if s.good_centroid is None else s.good_centroid}


def save_state(path: Path, state: TrackState, last_line: str, settings_hash: str) -> None:
    """The tracker's state after frame ``state.frame - 1`` and that frame's line, atomically."""


    buf = _io.BytesIO()
    np.savez(buf, format=np.array(STATE_FORMAT), settings=np.array(settings_hash), last_line=np.array(last_line),
             **_state_arrays(state))
    write_atomic(path, buf.getvalue())


def load_state(path: Path) -> tuple[TrackState, str, str]:
    """(state, last line, settings hash) of a state file.

    Raises:
        InputError: not a tracker state file.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["format"]) != STATE_FORMAT:
                raise ValueError("not a warpose tracker state")
            st = TrackState(frame=int(z["frame"]), population=z["population"].astype(np.float64),
                            age=z["age"].astype(np.int64), best=z["best"].astype(np.float64),
                            window=[float(x) for x in z["window"]], centroid=z["centroid"].astype(np.float64),
                            anchor=None if np.isnan(float(z["anchor"])) else float(z["anchor"]),
                            evidence=int(z["evidence"]), good=z["good"].astype(np.float64),
                            good_centroid=z["good_centroid"].astype(np.float64))
            return st, str(z["last_line"]), str(z["settings"])
    except (OSError, ValueError, KeyError, EOFError, TypeError, IndexError, zipfile.BadZipFile) as e:
        # a cut or corrupt file (BadZipFile): refused, not guessed at; the lines stay as they are
        raise InputError(f"{path}: cannot read the tracker state ({type(e).__name__}: {e}); --force to start the "
                         "track over") from None


class _Output:
    """The files of one recording's track (see the module docstring) and its resume."""

    def __init__(self, folder: Path, settings: dict, *, force: bool):
        self.folder = Path(folder)
        self.jsonl = self.folder / "track.jsonl"
        self.state_path = self.folder / "track-state.npz"
        self.run_path = self.folder / "track-run.json"
        self.settings = settings
        self.hash = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()
        self.force = force
        self.lines: list[str] = []

    def resume(self) -> TrackState | None:
        """The state to continue from (None: start at frame 0); trims a cut-off last line."""

        self.folder.mkdir(parents=True, exist_ok=True)
        if self.force or not self.run_path.is_file():
            for p in (self.jsonl, self.state_path):
                if p.exists():
                    p.unlink()
            write_atomic(self.run_path, to_json({"format": RUN_FORMAT, "settings": self.settings, "hash": self.hash},
                                                source=str(self.run_path)))
            return None
        try:
            rec = read_json(self.run_path, "track record")
            old = rec["settings"]
        except InputError as e:
            raise InputError(f"{e}; --force to start over") from None
        except (KeyError, TypeError) as e:
            raise InputError(f"{self.run_path}: cannot read the track's record ({e}); --force to start over") from None
        if old != json.loads(json.dumps(self.settings)):
            rec_old = old.get("recording") if isinstance(old, dict) else None
            was = rec_old.get("source") if isinstance(rec_old, dict) else None
            if was != self.settings["recording"]["source"]:
                raise OptionError(f"{self.folder} holds the track of another recording ({was}); use another --out, "
                                  "or --force to replace it")
            diffs = setting_differences(old, self.settings) if isinstance(old, dict) else ["no settings recorded"]
            raise OptionError(f"{self.folder} holds a track of other settings ({'; '.join(diffs)}); use another "
                              "--out, the same settings, or --force to start the track over")
        raw = []
        if self.jsonl.exists():
            read_track(self.jsonl)  # every complete line must be a tracked frame
            text = self.jsonl.read_text()
            raw = [x for x in text.split("\n")[:-1] if x.strip()]  # the last piece: "" or a line cut off part-way
            if not text.endswith("\n") and text:

                write_atomic(self.jsonl, "".join(x + "\n" for x in raw))  # drop the cut-off line
        self.lines = raw
        if not self.state_path.is_file():
            if raw:
                raise InputError(f"{self.jsonl}: {len(raw)} frames but no {self.state_path.name} to continue from; "
                                 "--force to start the track over")
            return None
        st, last, h = load_state(self.state_path)
        if h != self.hash:
            raise InputError(f"{self.state_path}: state of other settings; --force to start the track over")
        if st.frame == len(raw) + 1:  # killed between the state and its line: the line is in the state
            self.append(last)
        elif st.frame != len(raw):
            raise InputError(f"{self.folder}: {len(raw)} lines in {self.jsonl.name} but the state is after frame "
                             f"{st.frame - 1}; --force to start the track over")
        return st

    def append(self, line: str) -> None:
        with open(self.jsonl, "a") as f:
            f.write(line + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.lines.append(line)

    def finish_frame(self, fr: FrameResult, state: TrackState) -> None:
        line = fr.line()
        save_state(self.state_path, state, line, self.hash)  # first: a kill after it still has the line
        self.append(line)


def _settings(rec, skel: Skeleton, cfg: TrackConfig, clean_cfg, dev, frames: int | None) -> dict:
    sdef = json.dumps(skel.to_dict(), sort_keys=True)
    return {"recording": rec.describe(), "skeleton": skel.name,
            "skeleton_sha256": hashlib.sha256(sdef.encode()).hexdigest(), "track": cfg.to_dict(),
            "clean": asdict(clean_cfg) if clean_cfg is not None else None,
            "device": "cuda" if getattr(dev, "is_cuda", False) else "cpu", "frames": frames}


def run_track(inputs: list, out, skeleton="humanoid", config: TrackConfig | None = None, *, device=None,
              clean_config=None, intrinsics=None, depth_scale=None, fps=None, frames: int | None = None,
              force: bool = False, usd: bool = True, video: bool = True, plot: bool = True, usd_points: int = USD_POINTS,
              progress=None, log=None, search_progress=None) -> list[dict]:
    """Track recordings into output folders (``warpose track``; see the module docstring).

    Args:
        inputs: recordings (anything :func:`~warpose.sequence.open_recording` opens).
        out: the output folder; with several recordings one sub-folder per recording (its name).
        skeleton, config, device: as for :class:`Tracker` (budgets left at None: the device's).
        clean_config: a :class:`~warpose.clean.CleanConfig` for each frame's cloud, or None.
        intrinsics, depth_scale, fps: as for :func:`~warpose.sequence.open_recording`.
        frames: track only the first ``frames`` frames of each recording.
        force: start over, discarding what the folders hold.
        usd, video, plot: write ``track.usda``, ``track.mp4`` (needs the video extra), ``track.png``.
        usd_points: most points of each frame's cloud in the USD file (0: all).
        progress: callable(done, total, frames_per_second) after every step.
        log: callable(message) for notes (and the output phases: the USD, the video).
        search_progress: callable(label, evals, budget) during a full search (:class:`Tracker`'s
            ``progress``): the first frame's too.

    Returns:
        One summary dict per recording (folder, frames, outputs, mean fitness, re-inits, fps).
    """

    cfg = (config or TrackConfig()).validate()
    skel = load_skeleton(skeleton)
    if frames is not None and not (isinstance(frames, int) and frames >= 1):
        raise OptionError(f"frames must be an integer >= 1, got {frames!r}")
    if not (isinstance(usd_points, int) and usd_points >= 0):
        raise OptionError(f"usd_points must be an integer >= 0, got {usd_points!r}")
    if video:

        require("video", "the track video (track.mp4; --no-video to go without)")
    recs = [open_recording(x, intrinsics=intrinsics, depth_scale=depth_scale, fps=fps) for x in inputs]
    out = Path(out)
    check_output_folder(out)
    with output_lock(out):  # one run writes in a folder at a time (jobs.lock)
        folders = recording_folders(recs, out)
        tracker = Tracker(skel, cfg, device=device, recordings=len(recs), progress=search_progress)
        dev = tracker.device
        if log:
            log(f"budgets on {'the CPU' if _device_kind(dev) == 'cpu' else 'the GPU'}: {tracker.config.full_budget:.3g} "
                f"evaluations for a full search (the first frame), {tracker.config.budget:.3g} a tracked frame")
        outs, states = [], []
        for rec, folder in zip(recs, folders):
            o = _Output(folder, {**_settings(rec, tracker.skeleton, tracker.config, clean_config, dev, frames),
                                 "usd_points": usd_points}, force=force)  # it changes track.usda: a resume must match
            st = o.resume()
            outs.append(o)
            states.append(st if st is not None else TrackState())
        tracker.states = states
        totals = [min(r.n_frames, frames) if frames else r.n_frames for r in recs]
        if log:
            for o, st, n in zip(outs, states, totals):
                if st.frame:
                    log(f"{o.folder}: resuming at frame {st.frame} of {n}")
        clouds: list[dict] = [dict() for _ in recs]  # frame -> cloud for the USD, of this run's frames
        its = [iter(r.frames(start=st.frame)) for r, st in zip(recs, states)]
        t_start, done_total = time.perf_counter(), sum(s.frame for s in states)
        grand = sum(totals)
        step_frames = 0
        while True:
            batch, who, times, names_ = [], [], [], []
            for r, (rec, st) in enumerate(zip(recs, states)):
                if st.frame >= totals[r]:
                    continue
                fr = next(its[r])
                batch.append(prepare_cloud(fr.depth, rec.intrinsics, clean_config, source=fr.name))
                who.append(r)
                times.append(fr.time)
                names_.append(fr.name)
            if not batch:
                break
            res = tracker.step(batch, recordings=who, times=times, sources=names_)
            for fr in res:
                outs[fr.recording].finish_frame(fr, tracker.states[fr.recording])
                clouds[fr.recording][fr.frame] = _subsample(fr.points, usd_points)
            step_frames += len(res)
            done_total += len(res)
            if progress is not None:
                el = time.perf_counter() - t_start
                progress(done_total, grand, step_frames / el if el > 0 else 0.0)
        summaries = []
        for r, (rec, o) in enumerate(zip(recs, outs)):
            summaries.append(_finish(rec, o, clouds[r], totals[r], tracker.skeleton, clean_config, usd=usd, video=video,
                                     plot=plot, usd_points=usd_points, log=log, redo=bool(clouds[r])))
        el = time.perf_counter() - t_start
        for s in summaries:
            s["frames_per_second"] = step_frames / el if step_frames and el > 0 else None
            s["frames_this_run"] = step_frames
        return summaries


def recording_folders(inputs: list, out) -> list[Path]:
    """The output folder of each recording (``warpose track``, with or without ``--ray``):
    ``out`` itself for one recording, else ``out/NAME``, NAME the recording's
    :func:`~warpose.sequence.recording_name` (its resolved path's last component, one safe path
    component: never ``..``, ``.``, empty, a ``/`` or a control character). A NAME several
    recordings share becomes ``NAME_1``, ``NAME_2``, ... in input order, skipping any name that
    another recording has as its own (``p/x``, ``q/x``, ``x_1`` give ``x_2``, ``x_3``, ``x_1``),
    names compared without case: collision-free, and the same for the same inputs.

    Args:
        inputs: the recordings: paths or patterns, :class:`~warpose.sequence.Recording` objects or arrays.
        out: the output folder.

    Raises:
        InputError: a folder would lie outside ``out`` (a link there leading elsewhere).
    """
    out = Path(out)
    if len(inputs) == 1:
        return [out]
    names = [recording_name(x.source, x.kind) if isinstance(x, Recording) else
             "array" if isinstance(x, np.ndarray) else recording_name(x) for x in inputs]
    count: dict = {}
    for n in names:
        count[n.lower()] = count.get(n.lower(), 0) + 1
    taken = {n.lower() for n in names if count[n.lower()] == 1}
    final, k = [], {}
    for n in names:
        if count[n.lower()] > 1:
            while True:
                k[n.lower()] = k.get(n.lower(), 0) + 1
                cand = f"{n}_{k[n.lower()]}"
                if cand.lower() not in taken:
                    break
            taken.add(cand.lower())
            n = cand
        final.append(n)
    base = Path(os.path.normpath(os.path.abspath(out)))
    folders = []
    for n in final:
        folder = out / n
        assert n not in ("", ".", "..") and "/" not in n and os.sep not in n, n  # recording_name's promise
        assert Path(os.path.normpath(os.path.abspath(folder))).parent == base, folder
        if not folder.resolve().is_relative_to(out.resolve()):
            raise InputError(f"{folder}: leads outside the output folder {out} (a link?); remove it or use another --out")
        folders.append(folder)
    return folders


def _subsample(points: np.ndarray, n: int) -> np.ndarray:
    """At most n points (every k-th, so the same cloud gives the same subset); n = 0: all."""
    p = np.asarray(points)
    if n == 0 or len(p) <= n:
        return p
    return p[:: int(math.ceil(len(p) / n))][:n]


def _finish(rec, o: _Output, clouds: dict, total: int, skel: Skeleton, clean_config, *, usd, video, plot, usd_points,
            log, redo: bool = True) -> dict:
    """The track's USD, video and plot from its lines (frames of an earlier run re-read and
    cleaned for the USD's cloud). Without ``redo`` (this run tracked no frame of it) an output
    already there is kept."""

    rows = [json.loads(x) for x in o.lines]
    results = [InferResult.from_dict(d, source=f"{o.jsonl}:{i + 1}") for i, d in enumerate(rows)]
    outputs = [str(o.jsonl)]
    keep = {name: not redo and (o.folder / name).is_file() for name in ("track.usda", "track.mp4", "track.png")}
    usd, video, plot = usd and not keep["track.usda"], video and not keep["track.mp4"], plot and not keep["track.png"]
    outputs += [str(o.folder / name) for name, kept in keep.items() if kept]
    if usd and results:
        if log:
            again = sum(i not in clouds for i in range(len(results)))
            log(f"{o.folder}: writing track.usda ({len(results)} frames"
                + (f", {again} of an earlier run read and cleaned again)" if again else ")"))
        pts = []
        for i in range(len(results)):
            if i not in clouds:
                fr = rec.frame(i)
                clouds[i] = _subsample(prepare_cloud(fr.depth, rec.intrinsics, clean_config, source=fr.name), usd_points)
            pts.append(clouds[i])
        outputs.append(str(export_usd(results, o.folder / "track.usda", points=pts, fps=rec.fps)))
    if video and results:
        if log:
            log(f"{o.folder}: writing track.mp4 ({len(results)} frames)")

        outputs.append(str(write_track_video(o.folder / "track.mp4", rec, results, fps=rec.fps)))
    if plot and results:

        outputs.append(str(track_plot(o.folder / "track.png", rows, title=f"{rec.name}: {skel.name}")))
    modes = [d["track"]["mode"] for d in rows]
    fit = np.array([d["fitness"] for d in rows], dtype=np.float64)
    return {"folder": str(o.folder), "recording": rec.source, "frames": len(rows), "of": total, "outputs": outputs,
            "mean_fitness": float(fit.mean()) if len(fit) else None, "reinits": modes.count("reinit"),
            "reinit_frames": [d["track"]["frame"] for d in rows if d["track"]["mode"] == "reinit"]}


class _CallableModule(type(os)):
    """``warpose.track`` is this module and also the function :func:`track`: importing the
    module (``from warpose.track import ...``) makes it the package attribute, which would
    otherwise hide the function. Calling the module calls :func:`track`."""

    def __call__(self, *args, **kwargs):
        return track(*args, **kwargs)



_sys.modules[__name__].__class__ = _CallableModule
