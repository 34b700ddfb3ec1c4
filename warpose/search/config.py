"""Settings of a search and Table 1's variants, as data.

A :class:`Variant` says which parts a generation has (genetic operators and selection or
parallel hill-climbing alone; co-evolved, random or no predictors; capsules or line
segments); :mod:`warpose.search.step` reads these flags to decide which launches a
generation makes. :class:`SearchConfig` holds every setting, with the schedule in
evaluations so that it means the same at any population or step count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import OptionError

__all__ = ["Variant", "VARIANTS", "VARIANT_TABLE", "SearchConfig", "MAX_BUDGET", "MAX_SEED"]

MAX_BUDGET = 1e15  # evaluations per image: about a day of one GPU; more is a typo
MAX_SEED = 2**32 - 1  # seeds key 32-bit random streams
CLOUD_START_FITS = ("axes", "trunk")  # SearchConfig.cloud_start_fit


@dataclass(frozen=True)
class Variant:
    """One row of Table 1.

    Attributes:
        name: CEV, REV, CHV, CEL or Static.
        genetic: offspring, immigrants and age-fitness Pareto selection (E); False: the
            population only hill-climbs in parallel (H).
        predictors: "coevolved" (C), "random" (R: a fresh uniform sample each generation) or
            "none" (Static: no search).
        linear: every radius held at zero (L); False: capsules (V).
    """

    name: str
    genetic: bool
    predictors: str
    linear: bool = False

    @property
    def searches(self) -> bool:
        return self.predictors != "none"

    @property
    def coevolved(self) -> bool:
        return self.predictors == "coevolved"


VARIANT_TABLE = {
    "CEV": Variant("CEV", genetic=True, predictors="coevolved"),
    "REV": Variant("REV", genetic=True, predictors="random"),
    "CHV": Variant("CHV", genetic=False, predictors="coevolved"),
    "CEL": Variant("CEL", genetic=True, predictors="coevolved", linear=True),
    "Static": Variant("Static", genetic=False, predictors="none"),
}
VARIANTS = tuple(VARIANT_TABLE)


def canonical_variant(v) -> str:
    for name in VARIANTS:
        if str(v).lower() == name.lower():
            return name
    raise OptionError(f"unknown variant {v!r}: choose one of {', '.join(VARIANTS)}")


@dataclass(frozen=True)
class SearchConfig:
    """Settings of one search (the paper's values from Section 4.2 where it gives them).

    Attributes:
        variant: one of CEV, REV, CHV, CEL, Static (Table 1). REV by default since 2026-12-25 (c):
            with the local search in the loop, a fresh random sample of ``predictor_size``
            points each generation beat the co-evolved predictors at every budget tried (64
            tuning scenes on an H100, 16-point samples: Joint 0.136 against 0.411 m at 1e7 on
            the CPU; the paper's 64 points: 0.081 against 0.107 m at 1e8). CEV, the paper's
            co-evolution, stays one ``variant="CEV"`` away, and ``faithful()`` runs it as written.
        budget: pose-point fitness evaluations per image (one pose against one point counts
            one; the paper: 1e9).
        time_limit: optional wall-clock limit [s].
        population: individuals kept after selection (64; the paper: 256, as ``faithful()`` has it:
            with the local search a smaller population runs four times the generations).
        mutation: probability that a node of an offspring is redrawn (0.01).
        recombination: probability that a pair swaps a subgraph (0.5).
        exchange: probability that an offspring swaps the parameters of two identical sibling
            subtrees (a symmetry move; not in the paper; 0.05: on the paper's protocol at 1e9 it
            took the humanoid's mean joint error from 0.23 to 0.15 m, H200, 32 images).
        half_turn: probability that an offspring turns half a turn about its vertical with its
            limbs exchanged (a symmetry move; not in the paper; 0.05, measured with ``exchange``).
        hill_climb_steps: random steps per individual and generation; a generation scores
            every individual once and then takes these steps, (steps + 1) x rows x predictor
            size evaluations (8; 16 until 2026-12-25: with the local search, fewer random steps
            leave more generations of gradient steps; on an H100, 32 humanoid images at 1e8
            Joint 0.185 -> 0.090 m and Fit -0.0098 -> -0.0071, 1e7 0.536 -> 0.440, and on 64
            other scenes at 1e8 0.133 -> 0.107; at 1e9 0.009 -> 0.013, within the target,
            ``benchmarks/results/h100-2026-12-25b/``).
        local_steps: Levenberg-Marquardt steps of the gradient local search per individual and
            generation (:mod:`kernels.gauss_newton`), taken before the random steps on the
            current predictor's points and ``local_points`` points drawn from the cloud, each
            costing 2 x (predictor size + local_points) evaluations (2; 0: off; not in the paper:
            on 32 humanoid images at 1e8 on an H200 it took Joint from 0.38 m (off) to 0.20 m
            with one step of 192 points and 0.12 m with two of 64, the same evaluations; at 1e9
            one step of 192 reached 0.014 m, docs/paper.md).
        local_points: points drawn from the cloud for each individual's local search (16; 64
            until 2026-12-25 (c): with 16-point predictors, 16 points a step gave more steps for
            the same evaluations, the tuning grid's pick, ``benchmarks/results/h100-2026-12-25c/``).
        local_damping: the Levenberg-Marquardt damping of a call's first step (relative to
            the normal equations' diagonal).
        n_predictors, predictor_size, n_trainers: 8, 16, 8 (the paper: 8, 64, 8, as ``faithful()``
            has it). predictor_size is also the size of REV's fresh sample; 16 since 2026-12-25 (c):
            a smaller sample buys more generations for the same evaluations, and on 64 tuning
            scenes on an H100 REV's Joint at 1e7 went 0.510 (64 points) -> 0.388 (32) -> 0.300
            (16), at 1e8 0.081 -> 0.035 -> 0.017; 8 points was worse at 1e8 (0.027).
        predictor_every: evaluations of the population's search per round of predictor
            evolution (Algorithm 1 evolves the predictors once per iteration of about 1e5
            evaluations); a generation larger than this runs several rounds.
        trainer_every: evaluations between trainer refreshes (Section 4.2: every 100
            iterations, about 1e7).
        trainer_roll: instead of replacing all T trainers every ``trainer_every`` evaluations,
            roll one new trainer in every ``trainer_every / T``, in place of the oldest: the
            population's individual the predictors disagree on most (the predictor method's
            trainer population; issue 23, item 4). False: the paper's refresh.
        initial_predictor_rounds: rounds of predictor evolution on the first trainers.
        elite: keep an elite, the best pose ever scored on the full cloud: every generation the
            population's best (by predictor) is scored on the full cloud, and the trainers are
            too; the search returns the elite. Every part of a generation is independent of the
            budget, so with the same seed a larger budget runs the smaller one's generations
            first and never returns a worse pose. False (the paper): the search returns the
            final population's best by predictor.
        polish_fraction: share of the budget spent hill-climbing the elite with the whole cloud
            as its predictor, spread over the generations (0 turns it off; not part of the
            paper's algorithm; needs ``elite``).
        hypotheses: runner-up poses returned beside the best: at the end the final population's
            4 k best by predictor are scored on the full cloud and the k best that differ from
            the result and from each other by more than ``hypothesis_distance`` (mean joint
            distance [m]) are kept (0: none). Their scoring, min(4 k, P) x N evaluations, is paid
            from the budget like every other, so asking for them can cost the search its last
            generation; with the budget raised by that much the result is the same as without.
        hypothesis_distance: that threshold [m].
        arbitrate: poses whose symmetric images are tried at the arbitration marks (after 16,
            32, 64 and 128 generations, then every 128): the elite and the population's best by predictor, each
            relabelled left/right, turned half a turn about its vertical, and turned upside
            down about its centre; every image is hill-climbed ``arbitrate_steps`` steps on the
            current predictor and scored on the full cloud; the fittest enters the elite and
            the ``arbitrate_inject`` fittest replace the population's worst (age 0); then after
            every 128 generations. 2: the elite and the population's best; 0: off (the paper has
            no such step; off without ``elite``).
        arbitrate_steps: hill-climbing steps of each image at an arbitration.
        arbitrate_local_steps: Levenberg-Marquardt steps of each image at an arbitration, before
            its hill-climbing (on the current predictor and ``local_points`` cloud points).
        cloud_starts: share of the initial population whose root is read from the cloud (its
            centroid and principal axes, :mod:`search.starts`) instead of drawn as in the
            paper (0: none). 0.25 since 2026-12-25 (c): with REV's 16-point samples it helped at
            both 1e7 and 1e8 on 64 tuning scenes (H100: 0.203 -> 0.126 m and 0.019 -> 0.010 m);
            with the co-evolved 64-point predictors it had helped at 1e7 only (0.514 -> 0.428 m,
            1e8 0.107 -> 0.183 m), so it was off.
        cloud_start_fit: how the cloud starts read the root: ``"axes"`` (the cloud's centroid and
            principal axes, no evaluations counted) or ``"trunk"`` (the skeleton's trunk fitted to
            the cloud from many orientations, each kept one also turned half a turn about the
            body's three axes; :func:`search.starts.trunk_starts`, its evaluations,
            :func:`search.starts.trunk_start_cost`, about 9e5 an image, counted in the budget).
        arbitrate_inject: images put into the population at an arbitration.
        arbitrate_retarget: Levenberg-Marquardt steps (host, float64) that re-fit the image
            which relabels the limbs and turns the body half a turn, before its polish, so that
            its joints reach where the base's relabelled joints are (:mod:`search.retarget`);
            0: the rigid image.
        history_per_decade: checkpoints of the best full-cloud fitness per decade of evaluations.
        seed: the seed of everything random, 0 to 2**32 - 1.
        block_dim: threads per block of the hill-climb and the predictor scoring on a CUDA
            device, 1 to 1024 (32: one warp). It sets the order of a block's sums, so another
            size changes a CUDA search's fitness in the last bits, hence its results: a search
            setting, recorded with the others. Warp's CPU runs a block as one thread, so on
            the CPU it changes nothing.
    """

    variant: str = "REV"
    budget: float = 1e8
    time_limit: float | None = None
    population: int = 64
    mutation: float = 0.01
    recombination: float = 0.5
    exchange: float = 0.05
    half_turn: float = 0.05
    hill_climb_steps: int = 8
    local_steps: int = 2
    local_points: int = 16
    local_damping: float = 0.01
    n_predictors: int = 8
    predictor_size: int = 16
    n_trainers: int = 8
    predictor_every: float = 1e5
    trainer_every: float = 1e7
    trainer_roll: bool = False
    initial_predictor_rounds: int = 4
    elite: bool = True
    polish_fraction: float = 0.02
    hypotheses: int = 3
    hypothesis_distance: float = 0.1
    arbitrate: int = 2
    arbitrate_steps: int = 32
    arbitrate_local_steps: int = 8
    arbitrate_inject: int = 0
    arbitrate_retarget: int = 0
    cloud_starts: float = 0.25
    cloud_start_fit: str = "axes"
    history_per_decade: int = 10
    seed: int = 0
    block_dim: int = 32

    @classmethod
    def faithful(cls, **overrides) -> "SearchConfig":
        """Algorithm 1 and Section 4.2 as written: iterations of about 1e5 evaluations (a
        population of 256 scored once and hill-climbed two steps), the predictors evolved
        every iteration, trainers refreshed every 100 iterations, the best individual by the
        predictor returned, no elite archive, no refinement."""
        kw = dict(variant="CEV", predictor_size=64, local_points=64, population=256, hill_climb_steps=2, predictor_every=1e5, trainer_every=1e7, initial_predictor_rounds=1,
                  elite=False, polish_fraction=0.0, exchange=0.0, half_turn=0.0, hypotheses=0, arbitrate=0, cloud_starts=0.0,
                  local_steps=0, trainer_roll=False)
        kw.update(overrides)
        return cls(**kw)

    @property
    def variant_spec(self) -> Variant:
        return VARIANT_TABLE[canonical_variant(self.variant)]

    def validate(self) -> "SearchConfig":
        """The config with a canonical variant name; OptionError naming the first bad field."""
        v = canonical_variant(self.variant)

        def integer(x, lo):
            return isinstance(x, (int, np.integer)) and not isinstance(x, bool) and x >= lo

        def number(x):
            return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and math.isfinite(float(x))

        checks = [
            (number(self.budget) and self.budget > 0, f"budget must be a positive number of evaluations, got {self.budget!r}"),
            (not number(self.budget) or self.budget <= MAX_BUDGET,
             f"budget {float(self.budget):.3g} evaluations is above the most warpose takes, {MAX_BUDGET:.0e}"),
            (self.time_limit is None or (number(self.time_limit) and self.time_limit > 0),
             f"time limit must be positive seconds, got {self.time_limit!r}"),
            (integer(self.population, 2), f"population must be an integer of at least 2, got {self.population!r}"),
            (number(self.mutation) and 0.0 <= self.mutation <= 1.0, f"mutation probability must be in [0, 1], got {self.mutation!r}"),
            (number(self.recombination) and 0.0 <= self.recombination <= 1.0,
             f"recombination probability must be in [0, 1], got {self.recombination!r}"),
            (number(self.exchange) and 0.0 <= self.exchange <= 1.0, f"exchange probability must be in [0, 1], got {self.exchange!r}"),
            (number(self.half_turn) and 0.0 <= self.half_turn <= 1.0, f"half-turn probability must be in [0, 1], got {self.half_turn!r}"),
            (integer(self.hill_climb_steps, 0), f"hill-climb steps must be an integer >= 0, got {self.hill_climb_steps!r}"),
            (integer(self.local_steps, 0), f"local steps must be an integer >= 0, got {self.local_steps!r}"),
            (integer(self.local_points, 0), f"local points must be an integer >= 0, got {self.local_points!r}"),
            (number(self.local_damping) and self.local_damping > 0,
             f"local damping must be a positive number, got {self.local_damping!r}"),
            (integer(self.n_predictors, 2), f"predictors must be an integer of at least 2, got {self.n_predictors!r}"),
            (integer(self.predictor_size, 1), f"predictor size must be an integer of at least 1, got {self.predictor_size!r}"),
            (integer(self.n_trainers, 2), f"trainers must be an integer of at least 2, got {self.n_trainers!r}"),
            (number(self.predictor_every) and self.predictor_every > 0,
             f"predictor_every must be a positive number of evaluations, got {self.predictor_every!r}"),
            (number(self.trainer_every) and self.trainer_every > 0,
             f"trainer_every must be a positive number of evaluations, got {self.trainer_every!r}"),
            (integer(self.initial_predictor_rounds, 0),
             f"initial predictor rounds must be an integer >= 0, got {self.initial_predictor_rounds!r}"),
            (isinstance(self.elite, (bool, np.bool_)), f"elite must be true or false, got {self.elite!r}"),
            (isinstance(self.trainer_roll, (bool, np.bool_)),
             f"trainer roll must be true or false, got {self.trainer_roll!r}"),
            (not self.trainer_roll or VARIANT_TABLE[v].coevolved,
             f"trainer roll needs co-evolved predictors (CEV, CHV or CEL); {v} has no trainers"),
            (integer(self.hypotheses, 0), f"hypotheses must be an integer >= 0, got {self.hypotheses!r}"),
            (number(self.hypothesis_distance) and self.hypothesis_distance >= 0,
             f"hypothesis distance must be >= 0 m, got {self.hypothesis_distance!r}"),
            (integer(self.arbitrate, 0), f"arbitrate must be an integer >= 0, got {self.arbitrate!r}"),
            (integer(self.arbitrate_steps, 0), f"arbitrate steps must be an integer >= 0, got {self.arbitrate_steps!r}"),
            (integer(self.arbitrate_retarget, 0),
             f"arbitrate retarget must be an integer >= 0, got {self.arbitrate_retarget!r}"),
            (integer(self.arbitrate_local_steps, 0),
             f"arbitrate local steps must be an integer >= 0, got {self.arbitrate_local_steps!r}"),
            (integer(self.arbitrate_inject, 0), f"arbitrate inject must be an integer >= 0, got {self.arbitrate_inject!r}"),
            (number(self.cloud_starts) and 0.0 <= self.cloud_starts <= 1.0,
             f"cloud starts must be a share in [0, 1], got {self.cloud_starts!r}"),
            (self.cloud_start_fit in CLOUD_START_FITS,
             f"cloud start fit must be one of {', '.join(CLOUD_START_FITS)}, got {self.cloud_start_fit!r}"),
            (integer(self.history_per_decade, 1), f"history per decade must be an integer >= 1, got {self.history_per_decade!r}"),
            (number(self.polish_fraction) and 0.0 <= self.polish_fraction < 1.0,
             f"polish fraction must be in [0, 1), got {self.polish_fraction!r}"),
            (self.polish_fraction == 0 or self.elite, "polish_fraction needs elite=True (the polish works on the elite)"),
            (integer(self.seed, 0), f"seed must be a non-negative integer, got {self.seed!r}"),
            (not integer(self.seed, 0) or self.seed <= MAX_SEED, f"seed {self.seed!r} is above the largest seed, 2**32 - 1 = {MAX_SEED}"),
            (integer(self.block_dim, 1) and self.block_dim <= 1024,
             f"block_dim must be an integer from 1 to 1024 (threads per block on CUDA), got {self.block_dim!r}"),
        ]
        for ok, msg in checks:
            if not ok:
                raise OptionError(msg)
        return self if v == self.variant else replace(self, variant=v)
