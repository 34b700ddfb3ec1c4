"""The tracker's settings: :class:`TrackConfig` and the budgets it takes on each kind of device.

:class:`TrackConfig` is what :class:`warpose.track.Tracker` (and ``warpose track``, whose options
take their defaults from it) is set by: the search's settings (:class:`~warpose.search.SearchConfig`)
and the tracker's own (budgets, the fresh share, the loss test, the temporal term). A budget
left at None is the device's (:data:`DEVICE_BUDGETS`, :meth:`TrackConfig.for_device`); a variant
that does not search (Static) is refused here, as every other bad setting is, by
:meth:`TrackConfig.validate`. :func:`with_overrides` sets keyword overrides (``warpose.track(...,
budget=1e7, variant="CEL")``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from .device import device_kind
from .errors import OptionError
from .search.config import VARIANT_TABLE, SearchConfig

__all__ = ["TrackConfig", "TRACK_HILL_CLIMB_STEPS", "TRACK_SEARCH", "track_search", "with_overrides", "budget_note", "device_kind", "DEVICE_BUDGETS", "PAPER_FULL_BUDGET",
           "PROBE_BUDGETS", "DEVICE_FULL_SEARCHES", "MAX_FULL_SEARCHES"]

#: The budgets a :class:`TrackConfig` left at None gets on each kind of device: on a GPU a full
#: search gets the paper's single-image budget; the CPU's is sized for a CPU (the humanoid's
#: first frame in about 20 s on two cores, where 1e9 took over 15 minutes).
DEVICE_BUDGETS = {"cuda": {"budget": 1e7, "full_budget": 1e9}, "cpu": {"budget": 1e7, "full_budget": 1e8}}

#: Independent full searches a start or a re-initialisation runs when ``full_searches`` is None:
#: on a GPU two, searched together along the batch axis (a GPU generation of 64 images took 6.3
#: times one image's on the H100, ``warpose bench --size quick`` on 2026-12-25, so the second adds
#: little time; a re-initialised frame took 12.2-12.6 s with two on the H200), so that a search
#: that lands in a wrong basin (one cut of nine did on the H100 on 2026-12-25) can be outvoted by
#: the other's fitness; on a CPU one, whose time a second would double.
DEVICE_FULL_SEARCHES = {"cuda": 2, "cpu": 1}

#: The most independent full searches a frame may run.
MAX_FULL_SEARCHES = 8


#: A probe left at None gets this many tracked frames' budgets.
PROBE_BUDGETS = 5


#: The full search's budget of the paper (a single image's), the GPU's default.
PAPER_FULL_BUDGET = DEVICE_BUDGETS["cuda"]["full_budget"]


def budget_note(config: "TrackConfig", device) -> str | None:
    """The line ``warpose track`` prints on stderr when a CPU run takes the CPU's smaller full
    search by default (``config.full_budget`` None): ``CPU: full searches at 1e8; pass
    --full-budget 1e9 for the paper's budget``. None on a GPU or with a budget given."""
    if config.full_budget is not None or device_kind(device) != "cpu":
        return None
    cpu = DEVICE_BUDGETS["cpu"]["full_budget"]
    if cpu >= PAPER_FULL_BUDGET:
        return None
    return f"CPU: full searches at {cpu:.0e}; pass --full-budget {PAPER_FULL_BUDGET:.0e} for the paper's budget".replace(
        "e+0", "e")


#: Hill-climbing steps a generation of a tracker's searches by default (its full searches, and its
#: tracked frames unless ``track_steps`` says otherwise): 16, the steps issue 28's figures were
#: measured with (README, Tracking); a single image's search takes 8 since 2026-12-25, chosen at
#: 1e7-1e8 on a GPU, where at 1e9, a tracker's full search, 16 was a little better (0.009 against
#: 0.013 m on 32 humanoid images, ``benchmarks/results/h100-2026-12-25b/``).
TRACK_HILL_CLIMB_STEPS = 16
#: The search settings a tracker's searches take by default, where they differ from a single
#: image's (:class:`~warpose.search.SearchConfig`): those issue 28's figures were measured with
#: (README, Tracking), the co-evolved predictors of 64 points, 64 cloud points a local step, no
#: cloud-read starts and :data:`TRACK_HILL_CLIMB_STEPS`. A single image's search takes a fresh
#: 16-point sample a generation since 2026-12-25 (c), chosen on a GPU at 1e7-1e8; a tracker's
#: searches have not been measured with it.
TRACK_SEARCH = dict(variant="CEV", predictor_size=64, local_points=64, cloud_starts=0.0,
                    hill_climb_steps=TRACK_HILL_CLIMB_STEPS)


def track_search(**overrides) -> SearchConfig:
    """A tracker's default search settings (:data:`TRACK_SEARCH`) with ``overrides``."""
    return SearchConfig(**{**TRACK_SEARCH, **overrides})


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
        full_searches: independent full searches run for a start or a re-initialisation, searched
            together along the kernels' batch axis; the fittest on the full cloud is the frame's,
            and every one's evaluations count in its ``evals`` (None: the device's,
            :data:`DEVICE_FULL_SEARCHES`: 2 on a GPU, 1 on the CPU). The first is the one a
            single search would be (the same stream and starts); the others search on streams
            of their own (a start's from their own random populations, a re-initialisation's
            from fresh random and cloud-read individuals).
        reinit_cloud_starts: share of a re-initialisation's (and a probe's) starts from scratch
            whose root is read from the cloud (:func:`warpose.search.starts.cloud_starts`).
        temporal_weight: weight of the temporal term (0: off; see :mod:`warpose.track`).
        temporal_candidates: hypotheses of the population the temporal term chooses among.
        track_steps: hill-climb steps per individual and generation in a tracked frame (None:
            the search's ``hill_climb_steps``): more steps make fewer, longer generations for
            the same budget. Measured on an H200 (README, Tracking), 16, 32 and 64 steps track
            at the same frame rate: a tracked frame's time is not its generation count.
    """

    search: SearchConfig = field(default_factory=track_search)
    budget: float | None = None
    full_budget: float | None = None
    fresh_fraction: float = 0.1
    loss_factor: float = 1.5
    loss_window: int = 10
    loss_mad: float = 4.0
    loss_frames: int = 3
    loss_floor: float = 1e-3
    probe_budget: float | None = None
    full_searches: int | None = None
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
            (self.full_searches is None or (integer(self.full_searches, 1) and self.full_searches <= MAX_FULL_SEARCHES),
             f"full searches must be an integer in 1..{MAX_FULL_SEARCHES} (or None: the device's), "
             f"got {self.full_searches!r}"),
            (self.track_steps is None or integer(self.track_steps, 1),
             f"track steps must be an integer >= 1 (or None: the search's), got {self.track_steps!r}"),
        ]
        for ok, msg in checks:
            if not ok:
                raise OptionError(msg)
        return self if search is self.search else replace(self, search=search)

    def for_device(self, device) -> "TrackConfig":
        """This config with a budget (or the full searches) left at None set to the device's
        default (:data:`DEVICE_BUDGETS`, :data:`DEVICE_FULL_SEARCHES`: a CPU gets budgets sized
        for a CPU)."""
        kind = device_kind(device)
        d = DEVICE_BUDGETS[kind]
        budget = d["budget"] if self.budget is None else self.budget
        full = d["full_budget"] if self.full_budget is None else self.full_budget
        searches = DEVICE_FULL_SEARCHES[kind] if self.full_searches is None else self.full_searches
        return replace(self, budget=budget, full_budget=full, full_searches=searches,
                       probe_budget=min(PROBE_BUDGETS * budget, full) if self.probe_budget is None else self.probe_budget)

    def n_fresh(self) -> int:
        """Rows replaced by fresh individuals each tracked frame."""
        return int(math.ceil(self.fresh_fraction * self.search.population)) if self.fresh_fraction > 0 else 0

    def to_dict(self) -> dict:
        d = asdict(self)
        d["loss_factor"] = None if math.isinf(self.loss_factor) else float(self.loss_factor)
        return d


def with_overrides(config: TrackConfig | None, overrides: dict) -> TrackConfig:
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
