"""The budget of a job: the default for each kind of device, and the least a search takes.

* :data:`DEVICE_BUDGETS` and :func:`default_budget`: the evaluations an image gets when a job
  (``warpose infer``, ``warpose demo``) is given no budget, by device kind; the one place these
  defaults live. :func:`budget_note` is the line a command prints when it took the CPU's.
* :func:`minimum_budget` and :func:`check_budget`: the fewest evaluations a search of a cloud
  of N points takes (its start, one generation and the final scoring), read from the search's
  own schedule, so that a command refuses a budget too small before it compiles, ray-traces or
  loads anything. Both build the search's model of a stand-in cloud of N points on the CPU
  (host arrays only: no kernel is compiled or launched).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..device import device_kind, resolve_device
from ..errors import OptionError
from ..search.config import MAX_BUDGET, SearchConfig
from ..search.model import make_model
from ..search.schedule import make_schedule
from ..skeleton import Skeleton, load_skeleton

__all__ = ["DEVICE_BUDGETS", "DEVICE_POPULATIONS", "DEVICE_HILL_CLIMB_STEPS", "PAPER_BUDGET", "default_budget",
           "default_population", "default_hill_climb_steps", "budget_note",
           "minimum_budget", "check_budget"]

#: The paper's budget for one image (Section 4.2), which a CPU note points to.
PAPER_BUDGET = 1e9
#: Evaluations an image gets when a job is given no budget, by device kind. A GPU keeps the
#: search's own default (``SearchConfig().budget``). The CPU's is sized for a CPU: 1e8 is one
#: humanoid depth image in about 22 s on one core of the 2-core development machine (load 2;
#: 4 images in about 1.5 minutes), where the paper's 1e9 takes ten times as long.
DEVICE_BUDGETS = {"cuda": SearchConfig().budget, "cpu": 1e8}
#: The population a job's search keeps when the job names none, by device kind: the search's own
#: default (``SearchConfig().population``, 64) on both since 2026-12-25 (c). The CPU kept 256
#: while the search scored 64-point co-evolved predictors (9 of the demo's seeds 0-9 within 0.15
#: m at 1e8, against 7 with 64, ``benchmarks/results/cpu-2026-12-25/``); with today's 16-point
#: samples the search's own 64 (and 8 steps) found all 10, at a mean Joint of 0.008 m, where 256
#: with 16 steps found all 10 at 0.014 m (``benchmarks/results/cpu-2026-12-25c/``).
DEVICE_POPULATIONS = {"cuda": SearchConfig().population, "cpu": SearchConfig().population}
#: The hill-climbing steps a generation of a job's search when the job names none, by device
#: kind: the search's own default (``SearchConfig().hill_climb_steps``, 8) on both since
#: 2026-12-25 (c); the CPU kept 16 with its population of 256 (above).
DEVICE_HILL_CLIMB_STEPS = {"cuda": SearchConfig().hill_climb_steps, "cpu": SearchConfig().hill_climb_steps}


def default_budget(device) -> float:
    """The evaluations an image gets on ``device`` (a Warp device or its name) when the job
    names no budget (:data:`DEVICE_BUDGETS`)."""
    return float(DEVICE_BUDGETS[device_kind(device)])


def default_population(device) -> int:
    """The population of a job's search on ``device`` when the job names none
    (:data:`DEVICE_POPULATIONS`)."""
    return int(DEVICE_POPULATIONS[device_kind(device)])


def default_hill_climb_steps(device) -> int:
    """The hill-climbing steps a generation of a job's search on ``device`` when the job names
    none (:data:`DEVICE_HILL_CLIMB_STEPS`)."""
    return int(DEVICE_HILL_CLIMB_STEPS[device_kind(device)])


def budget_note(device, *, budget: bool = True, population: bool = False, steps: bool = False) -> str | None:
    """The line a command prints when it took the CPU's default budget (``budget``), population
    (``population``) or hill-climbing steps (``steps``): what it searches at and how to ask for the
    paper's budget; None on a GPU or when it took none."""
    # a population or steps the CPU shares with the search's own default are not the CPU's to name
    population = population and default_population(device) != SearchConfig().population
    steps = steps and default_hill_climb_steps(device) != SearchConfig().hill_climb_steps
    if device_kind(device) != "cpu" or not (budget or population or steps):
        return None
    search = []
    if population:
        search.append(f"a population of {default_population(device)}")
    if steps:
        search.append(f"{default_hill_climb_steps(device)} hill-climbing steps a generation")
    text = " and ".join(search)
    if budget:
        head = f"searches at {_e(default_budget(device))} evaluations an image"
        text = f"{head} with {text}" if text else head
    what = "the CPU's default" + ("s" if int(budget) + int(population) + int(steps) > 1 else "")
    tail = f"; pass --budget {_e(PAPER_BUDGET)} for the paper's budget" if budget else ""
    return f"CPU: {text} ({what}){tail}"


def _e(x: float) -> str:
    """``1e8`` for 1e8, as a user types it."""
    mant, exp = f"{x:e}".split("e")
    return f"{mant.rstrip('0').rstrip('.')}e{int(exp)}"


def _stand_in(n_points: int) -> np.ndarray:
    """A cloud of ``n_points`` points for the schedule (only its size matters to it)."""
    return np.random.default_rng(0).normal(size=(int(n_points), 3)) * 0.3


def _schedule(skel: Skeleton, cfg: SearchConfig, n_points: int):
    model = make_model(skel, [_stand_in(n_points)], cfg, resolve_device("cpu"))
    return make_schedule(model, cfg)


def minimum_budget(skeleton, config: SearchConfig, n_points: int) -> int:
    """The fewest evaluations a search of one cloud of ``n_points`` takes under ``config``
    (its population, predictors, hypotheses...): the start, one generation and the final
    scoring, as the search's schedule counts them. 0 for a variant that does not search."""
    skel = load_skeleton(skeleton) if not isinstance(skeleton, Skeleton) else skeleton
    cfg = replace(config, budget=MAX_BUDGET).validate()
    if not cfg.variant_spec.searches:
        return 0
    sched = _schedule(skel, cfg, n_points)
    return int(sched.evals_after(np.ones(1, dtype=np.int64))[0] + sched.final_cost[0])


def check_budget(skeleton, config: SearchConfig, n_points: int | None = None) -> None:
    """Refuse ``config.budget`` where the search of a cloud of ``n_points`` could not run one
    generation; with no ``n_points``, where no cloud could (the smallest a search takes has
    ``config.predictor_size`` points), which a job checks before it reads its inputs.

    Raises:
        OptionError: naming the budget and the least it takes.
    """
    skel = load_skeleton(skeleton) if not isinstance(skeleton, Skeleton) else skeleton
    cfg = config.validate()
    if not cfg.variant_spec.searches:
        return
    n = int(cfg.predictor_size if n_points is None else n_points)
    try:
        _schedule(skel, cfg, n)
    except OptionError:
        if n_points is not None:
            raise  # the search's own words: the budget, the least, the points and the population
        need = minimum_budget(skel, cfg, n)
        raise OptionError(f"budget {cfg.budget:.3g} evaluations is below the {need:.3g} that any search of "
                          f"{skel.name} with a population of {cfg.population} takes (the start, one generation and "
                          f"the final scoring of the smallest cloud, {n} points); raise the budget") from None
