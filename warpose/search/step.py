"""The launches of a search, one host function per domain, each only preparing and launching
kernels (no device reads): initialisation, offspring, hill-climbing, selection, predictor
co-evolution, trainer refresh, full-cloud scoring and checkpoints. :func:`step` is one
generation (Algorithm 1, lines 5-28); which launches it has follows from the variant's flags
(Table 1 as data, :class:`warpose.search.config.Variant`) and the generation's
:class:`GenerationPlan` from the schedule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from ..errors import OptionError
from ..kernels import batch as kbatch
from ..kernels import fitness as kfit
from ..kernels import gauss_newton as kgn
from ..kernels import kinematics as kkin
from ..kernels import operators as kops
from ..kernels import predictors as kpred
from ..kernels import random as krand
from ..kernels import select as ksel
from ..kernels.search import hill_climb_kernel, size_class
from .launch import LaunchPolicy
from .model import SearchModel
from .state import FULL_CHUNK, Capsules, SearchState, as_int32

__all__ = [
    "GenerationPlan",
    "init_population",
    "upload_population",
    "offspring",
    "hill_climb",
    "local_search",
    "gn_solve",
    "select",
    "random_predictor",
    "evolve_predictors",
    "refresh_trainers",
    "roll_trainer",
    "pose",
    "pose_capsules",
    "score_full",
    "full_fitness",
    "score_predictors",
    "score_best",
    "track_elite",
    "arbitrate",
    "record",
    "score_candidates",
    "advance",
    "step",
]


@dataclass(frozen=True)
class GenerationPlan:
    """What one generation does beyond offspring, hill-climbing and selection.

    Attributes:
        predictor_rounds: rounds of predictor evolution (0: none this generation).
        refresh: refresh the trainers after selection.
        record: score the best individual on the full cloud for the history.
    """

    predictor_rounds: int = 0
    refresh: bool = False
    record: bool = False


# ----------------------------------------------------------------------------- population


def init_population(model: SearchModel, state: SearchState) -> None:
    """Rows 0..P-1: individuals drawn as at initialisation (Section 3.3)."""
    wp.launch(kops.init_population, dim=(model.B, model.P, model.G), inputs=[model.images],
              outputs=[state.genome, state.age], device=model.device)


def upload_population(model: SearchModel, state: SearchState, genome) -> None:
    """Rows 0..P-1 from a given (B, P, G) array (the paper's shared initial populations)."""
    g = np.zeros((model.B, model.M, model.G), dtype=np.float32)
    g[:, : model.P] = genome
    state.genome.assign(g)
    state.age.zero_()


def offspring(model: SearchModel, state: SearchState, cfg) -> None:
    """Rows P..M-1: children of random pairs (Fig. 4) and one immigrant."""
    wp.launch(
        kops.offspring,
        dim=(model.B, model.n_children + 1, model.G),
        inputs=[model.skel, model.images, state.clock, model.P, model.pair_bits, float(cfg.recombination),
                float(cfg.mutation), float(cfg.exchange), float(cfg.half_turn), model.swap_maps],
        outputs=[state.genome, state.age, state.crossover],
        device=model.device,
    )


def hill_climb(model: SearchModel, state: SearchState, policy: LaunchPolicy, *, rows: int | None = None,
               genome=None, fitness=None, use_full: bool = False, score_first: bool = True, steps=None, clock=None,
               purpose: int = krand.PURPOSE_CLIMB, subsets=None, current=None) -> None:
    """Score rows 0..rows-1 of ``genome`` (default the population) on the current predictor
    (or the whole cloud; ``score_first=False``: ``fitness`` holds it already) and hill-climb
    them ``steps[b]`` steps. ``subsets`` (B, Q, K) int32 and ``current`` (B,) int32: the
    predictors and the one used (default the state's)."""
    rows = model.M if rows is None else rows
    subsets = state.subsets if subsets is None else subsets
    current = state.current if current is None else current
    genome = state.genome if genome is None else genome
    fitness = state.fitness if fitness is None else fitness
    steps = state.steps if steps is None else steps
    clock = state.clock if clock is None else clock
    block = policy.refine_block_dim if use_full else policy.block_dim
    parts = policy.split_rows(rows)

    # CPU launches in parallel threads count into separate counters (Warp's CPU atomics are
    # not atomic across threads), added up afterwards
    counters = _counters(state, len(parts))
    # every copy built and loaded here, before the launch threads start: building a kernel
    # parses its source, and Python 3.11's AST recursion counter is not thread-safe
    # (CPython issue 106905, "AST constructor recursion depth mismatch")
    kernels = [hill_climb_kernel(model.max_links, model.max_genome, c, policy.max_registers) for c in range(len(parts))]
    if len(parts) > 1:
        for k in kernels:
            wp.load_module(k.module, device=model.device, block_dim=block, max_workers=0)

    def launch(copy: int, r0: int, r1: int):
        wp.launch_tiled(
            kernels[copy],
            dim=(model.B, r1 - r0),
            inputs=[model.skel, model.images, clock, subsets, current, int(use_full), int(score_first),
                    steps, int(purpose), int(r0)],
            outputs=[genome, fitness, counters[copy]],
            block_dim=block,
            device=model.device,
        )

    policy.parallel([lambda c=c, a=a, b=b: launch(c, a, b) for c, (a, b) in enumerate(parts)])
    for c in counters[1:]:
        wp.launch(_add_counts, dim=model.B, inputs=[c], outputs=[state.evals], device=model.device)


def local_search(model: SearchModel, state: SearchState, policy: LaunchPolicy, cfg, *, rows: int | None = None,
                 genome=None, steps: int | None = None, clock=None) -> None:
    """The gradient local search of rows 0..rows-1 of ``genome`` (default the population's M)
    (:mod:`kernels.gauss_newton`): ``steps`` (default ``model.S_local``) Levenberg-Marquardt
    steps each on the current predictor's points and ``model.X_local`` points drawn from the
    cloud; six wide launches a step, or one thread a row for the call (``policy.wide_local``)."""
    rows = model.M if rows is None else rows
    genome = state.genome if genome is None else genome
    steps = model.S_local if steps is None else steps
    clock = state.clock if clock is None else clock
    parts = policy.split_rows(rows)
    counters = _counters(state, len(parts))
    wp.load_module(kgn, device=model.device)  # before any thread launches it
    sk, im, sc, d = model.skel, model.images, state.local, model.device
    n, D = sc.loss.shape[2], model.G - 1
    n_entries = int(sk.pair_x.shape[0]) + D  # gn_normal's: the structural pairs of J^T W J, then g
    purpose = int(krand.PURPOSE_LOCAL)

    def launch(copy: int, r0: int, r1: int):
        R = r1 - r0
        if not policy.wide_local:
            wp.launch(kgn.gn_rows, dim=(model.B, R),
                      inputs=[sk, im, clock, state.subsets, state.current, int(steps), float(cfg.local_damping), purpose,
                              r0], outputs=[genome, sc, counters[copy]], device=d)
            return
        for it in range(int(steps)):
            wp.launch(kgn.gn_begin, dim=(model.B, R), inputs=[sk, clock, genome, int(it == 0),
                                                               float(cfg.local_damping), r0], outputs=[sc], device=d)
            wp.launch(kgn.gn_points, dim=(model.B, R, n),
                      inputs=[sk, im, clock, state.subsets, state.current, genome, purpose, r0], outputs=[sc], device=d)
            wp.launch(kgn.gn_normal, dim=(model.B, R, n_entries), inputs=[sk, clock, r0], outputs=[sc], device=d)
            gn_solve(model, clock, genome, r0, R, sc)
            wp.launch(kgn.gn_trial_points, dim=(model.B, R, n),
                      inputs=[sk, im, clock, state.subsets, state.current, purpose, r0], outputs=[sc], device=d)
            wp.launch(kgn.gn_accept, dim=(model.B, R), inputs=[sk, clock, r0, sc], outputs=[genome, counters[copy]],
                      device=d)

    policy.parallel([lambda c=c, a=a, b=b: launch(c, a, b) for c, (a, b) in enumerate(parts)])
    for c in counters[1:]:
        wp.launch(_add_counts, dim=model.B, inputs=[c], outputs=[state.evals], device=model.device)


def gn_solve(model: SearchModel, clock, genome, r0: int, rows: int, scratch) -> None:
    """A local step's solve of rows r0..r0+rows-1: on a CUDA device a block a row with the
    normal equations in shared memory (``kernels.gauss_newton.gn_solve_tiled_kernel``) where
    they fit, else one thread a row (``gn_solve``: the same step). The CPU keeps the thread a
    row: its tile kernels keep their storage module-wide, and its launch threads run at once."""
    n_q = model.skel.pair_x.shape[0]
    if model.device.is_cuda and n_q <= kgn.SOLVE_MAX_PAIRS:
        kernel = kgn.gn_solve_tiled_kernel(size_class(n_q), size_class(model.G - 1))
        wp.launch_tiled(kernel, dim=(model.B, rows), inputs=[model.skel, clock, genome, int(r0)], outputs=[scratch],
                        block_dim=kgn.SOLVE_BLOCK, device=model.device)
    else:
        wp.launch(kgn.gn_solve, dim=(model.B, rows), inputs=[model.skel, clock, genome, int(r0)], outputs=[scratch],
                  device=model.device)


def _counters(state: SearchState, parts: int) -> list:
    """The (B,) evaluation counter of each of ``parts`` launch threads: ``state.evals``, then
    the rows of ``state.thread_evals``."""
    have = 0 if state.thread_evals is None else state.thread_evals.shape[0]
    if parts - 1 > have:
        raise OptionError(f"the search state counts for {have + 1} CPU launch threads, the launch policy runs {parts} "
                          f"(make_state(..., threads=policy.threads))")
    return [state.evals] + [state.thread_evals[c] for c in range(parts - 1)]


@wp.kernel
def _add_counts(
    # Data in/out:
    part_inout: wp.array[wp.int64],  # (B,) one launch thread's counts, zeroed
    total_inout: wp.array[wp.int64],  # (B,) += part_inout
):
    b = wp.tid()
    total_inout[b] = total_inout[b] + part_inout[b]
    part_inout[b] = wp.int64(0)


def select(model: SearchModel, state: SearchState) -> None:
    """Age-fitness Pareto selection of the M rows into P survivors of the other buffers
    (the caller swaps the buffers afterwards)."""
    dims = (model.B, model.M)
    wp.launch(ksel.domination_count, dim=dims,
              inputs=[state.clock, model.M, model.immigrant_row, state.age, state.fitness],
              outputs=[state.count], device=model.device)
    wp.launch(ksel.select_gather, dim=dims,
              inputs=[state.clock, model.M, model.immigrant_row, model.P, state.count, state.genome, state.age,
                      state.fitness],
              outputs=[state.genome_next, state.age_next, state.fitness_next], device=model.device)


# ----------------------------------------------------------------------------- scoring


def pose(model: SearchModel, genome: wp.array, caps: Capsules, rows: int) -> None:
    """Forward kinematics and collision counts of rows 0..rows-1 of ``genome`` into ``caps``."""
    pose_capsules(model.skel, genome, caps, rows, model.device)


def pose_capsules(skel: kkin.SkeletonModel, genome: wp.array, caps: Capsules, rows: int, device) -> None:
    """:func:`pose` without a search: the skeleton's device tables ``skel`` and rows 0..rows-1
    of ``genome`` (B, n, G) into ``caps`` (B images, the genome's first axis)."""
    B = genome.shape[0]
    wp.launch(kkin.forward_kinematics, dim=(B, rows), inputs=[skel, genome],
              outputs=[caps.origin, caps.rot, caps.length, caps.seg_a, caps.seg_b, caps.radius], device=device)
    wp.launch(kfit.collision_counts, dim=(B, rows),
              inputs=[skel, caps.seg_a, caps.seg_b, caps.radius, caps.length], outputs=[caps.collisions], device=device)


def score_full(model: SearchModel, state: SearchState, caps: Capsules, clock=None) -> None:
    """Eq. 1 on each image's whole cloud for every row of ``caps`` into ``caps.exact``."""
    full_fitness(model.skel, model.images, state.clock if clock is None else clock, caps, state.evals, model.device)


def full_fitness(skel: kkin.SkeletonModel, images: kbatch.Images, clock: kbatch.Clock, caps: Capsules,
                 evals: wp.array, device) -> None:
    """:func:`score_full` without a search: Eq. 1 on each image's whole cloud for the rows
    ``caps.members`` (B, n) of ``caps`` into ``caps.exact`` (B, n), the evaluations (n N_b an
    image) added to ``evals`` (B,) int64; images the clock leaves out are not scored."""
    B, n = caps.members.shape
    chunks = caps.partial.shape[2]
    wp.launch(kfit.full_fitness_partial, dim=(B, n, chunks),
              inputs=[skel, images, clock, caps.members, FULL_CHUNK, caps.seg_a, caps.seg_b, caps.radius, caps.length],
              outputs=[caps.partial], device=device)
    wp.launch(kfit.full_fitness_finish, dim=(B, n),
              inputs=[skel, images, clock, caps.members, caps.partial, caps.collisions],
              outputs=[caps.exact, evals], device=device)


def score_predictors(model: SearchModel, state: SearchState, policy: LaunchPolicy, caps: Capsules, rows: int,
                     subsets: wp.array, out: wp.array, clock=None) -> None:
    """Fitness (B, rows, Q') of the posed rows of ``caps`` on every predictor of ``subsets``."""
    clock = state.clock if clock is None else clock
    wp.launch_tiled(kfit.subset_fitness, dim=(model.B, rows, subsets.shape[1]),
                    inputs=[model.skel, model.images, clock, subsets, caps.seg_a, caps.seg_b, caps.radius,
                            caps.length, caps.collisions],
                    outputs=[out, state.evals], block_dim=policy.block_dim, device=model.device)


# ----------------------------------------------------------------------------- predictors


def random_predictor(model: SearchModel, state: SearchState) -> None:
    """REV: a fresh uniform sample of K points as the predictor."""
    wp.launch(kpred.random_predictor, dim=(model.B, model.K), inputs=[model.images, state.clock],
              outputs=[state.subsets, state.current, state.usage], device=model.device)


def choose_predictor(model: SearchModel, state: SearchState) -> None:
    wp.launch(kpred.choose_predictor, dim=(model.B, model.K), inputs=[state.clock, state.subsets, state.score],
              outputs=[state.current, state.usage], device=model.device)


def evolve_predictors(model: SearchModel, state: SearchState, policy: LaunchPolicy, rounds: int) -> None:
    """``rounds`` rounds of predictor evolution against the trainers (lines 21-28)."""
    n = 2 * (model.Q // 2)
    if n == 0 or rounds <= 0:
        return
    d = model.device
    # each round draws from the stream of the image's count of rounds done (state.rounds, on
    # the device): the start's rounds and every generation's get streams of their own
    for _ in range(rounds):
        wp.launch(kpred.predictor_offspring, dim=(model.B, n, model.K),
                  inputs=[model.images, state.clock, model.predictor_bits, state.rounds, state.subsets],
                  outputs=[state.children, state.child_parent], device=d)
        score_predictors(model, state, policy, state.trainers, model.T, state.children, state.children_on_trainers)
        wp.launch(kpred.predictor_replace, dim=(model.B, n),
                  inputs=[state.clock, state.children, state.child_parent, state.children_on_trainers,
                          state.trainers.exact],
                  outputs=[state.subsets, state.score, state.rounds], device=d)
    choose_predictor(model, state)


def _population_on_predictors(model: SearchModel, state: SearchState, policy: LaunchPolicy) -> None:
    """The population posed and scored on every predictor (state.population_on_predictors),
    where new trainers are chosen from."""
    pose(model, state.genome, state.population_caps, model.P)
    score_predictors(model, state, policy, state.population_caps, model.P, state.subsets,
                     state.population_on_predictors)


def _after_new_trainers(model: SearchModel, state: SearchState, offered, offered_exact) -> None:
    """After the trainers changed: the predictors re-scored on them, the elite offered the new
    ones (``offered`` (B, n, G), their full-cloud fitness ``offered_exact`` (B, n)), the current
    predictor chosen again."""
    d = model.device
    wp.launch(kpred.predictor_scores, dim=(model.B, model.Q),
              inputs=[state.clock, state.trainer_on_predictors, state.trainers.exact], outputs=[state.score], device=d)
    wp.launch(kpred.elite_update, dim=model.B, inputs=[state.clock, offered, offered_exact],
              outputs=[state.elite_genome, state.elite_fitness], device=d)
    choose_predictor(model, state)


def refresh_trainers(model: SearchModel, state: SearchState, policy: LaunchPolicy) -> None:
    """New trainers from the population: its fittest on the current predictor, then those the
    predictors disagree on most; their exact fitness; the predictors re-scored on them; the
    elite updated with them."""
    d = model.device
    B, P, T = model.B, model.P, model.T
    _population_on_predictors(model, state, policy)
    wp.launch(_column, dim=(B, P), inputs=[state.clock, state.population_on_predictors, state.current],
              outputs=[state.population_key], device=d)
    wp.launch(ksel.top_rows, dim=(B, P), inputs=[state.population_key, P, 1], outputs=[state.best_row], device=d)
    wp.launch(kpred.trainer_keys, dim=(B, P),
              inputs=[state.clock, state.population_on_predictors, state.current, state.best_row],
              outputs=[state.population_key], device=d)
    wp.launch(ksel.top_rows, dim=(B, P), inputs=[state.population_key, P, T], outputs=[state.trainer_rows], device=d)
    wp.launch(ksel.gather_rows, dim=(B, T, model.G), inputs=[state.genome, state.trainer_rows],
              outputs=[state.trainer_genome], device=d)
    pose(model, state.trainer_genome, state.trainers, T)
    score_full(model, state, state.trainers)
    score_predictors(model, state, policy, state.trainers, T, state.subsets, state.trainer_on_predictors)
    _after_new_trainers(model, state, state.trainer_genome, state.trainers.exact)


def roll_trainer(model: SearchModel, state: SearchState, policy: LaunchPolicy) -> None:
    """One new trainer in place of the oldest (the predictor method's trainer population,
    Schmidt and Lipson): the population's individual the predictors disagree on most (the
    largest spread of its Q predicted fitnesses), its exact fitness, its fitness on every
    predictor; the predictors re-scored on the trainers; the elite offered the new one.
    Costs P Q K + N + Q K evaluations, where :func:`refresh_trainers` costs P Q K + T N + T Q K."""
    d = model.device
    B, P, T = model.B, model.P, model.T
    _population_on_predictors(model, state, policy)
    wp.launch(kpred.trainer_keys, dim=(B, P),
              inputs=[state.clock, state.population_on_predictors, state.current, state.no_row],
              outputs=[state.population_key], device=d)
    wp.launch(ksel.top_rows, dim=(B, P), inputs=[state.population_key, P, 1], outputs=[state.best_row], device=d)
    wp.launch(ksel.gather_rows, dim=(B, 1, model.G), inputs=[state.genome, state.best_row], outputs=[state.one],
              device=d)
    pose(model, state.one, state.one_caps, 1)
    score_full(model, state, state.one_caps)
    score_predictors(model, state, policy, state.one_caps, 1, state.subsets, state.one_on_predictors)
    wp.launch(kpred.trainer_roll, dim=B,
              inputs=[state.clock, state.one, state.one_caps.exact, state.one_on_predictors],
              outputs=[state.trainer_rolls, state.trainer_genome, state.trainers.exact, state.trainer_on_predictors],
              device=d)
    pose(model, state.trainer_genome, state.trainers, T)
    _after_new_trainers(model, state, state.one, state.one_caps.exact)


@wp.kernel
def _column(
    # Model:
    clock: kbatch.Clock,
    # Data in:
    values_in: wp.array3d[float],  # (B, n, Q)
    column_in: wp.array[wp.int32],  # (B,)
    # Data out:
    picked_out: wp.array2d[float],  # (B, n)
):
    b, i = wp.tid()
    if kbatch.active(clock, b):
        picked_out[b, i] = values_in[b, i, column_in[b]]


# ----------------------------------------------------------------------------- the elite and checkpoints


def score_best(model: SearchModel, state: SearchState, policy: LaunchPolicy, clock=None) -> None:
    """The population's best on the current predictor into ``state.one``, scored on the full
    cloud (``state.one_caps.exact``) by :func:`pose` and :func:`score_full`: the one numeric
    path of every fitness the elite compares (trainers, arbitrations, the polished elite)."""
    d = model.device
    B, P = model.B, model.P
    wp.launch(ksel.top_rows, dim=(B, P), inputs=[state.fitness, P, 1], outputs=[state.best_row], device=d)
    wp.launch(ksel.gather_rows, dim=(B, 1, model.G), inputs=[state.genome, state.best_row], outputs=[state.one], device=d)
    pose(model, state.one, state.one_caps, 1)
    score_full(model, state, state.one_caps, clock=clock)


def track_elite(model: SearchModel, state: SearchState, policy: LaunchPolicy, *, polish: bool) -> None:
    """The elite after a generation: offered the population's best (scored on the full cloud),
    then a copy of it polished by this generation's share of hill-climbing steps on the full
    cloud (the hill-climb's fast-math scores), scored again by :func:`pose` and
    :func:`score_full` and offered to the elite: every fitness the elite holds comes from
    that one path (N evaluations more a generation)."""
    d = model.device
    score_best(model, state, policy)
    wp.launch(kpred.elite_update, dim=model.B, inputs=[state.clock, state.one, state.one_caps.exact],
              outputs=[state.elite_genome, state.elite_fitness], device=d)
    if polish:
        wp.launch(kbatch.spread_steps, dim=model.B, inputs=[state.clock, state.polish_rate],
                  outputs=[state.polish_steps], device=d)
        wp.copy(state.one, state.elite_genome)
        wp.copy(state.one_caps.exact, state.elite_fitness)
        hill_climb(model, state, policy, rows=1, genome=state.one, fitness=state.one_caps.exact,
                   use_full=True, score_first=False, steps=state.polish_steps, purpose=krand.PURPOSE_REFINE)
        pose(model, state.one, state.one_caps, 1)
        score_full(model, state, state.one_caps)
        wp.launch(kpred.elite_update, dim=model.B, inputs=[state.clock, state.one, state.one_caps.exact],
                  outputs=[state.elite_genome, state.elite_fitness], device=d)


def record(model: SearchModel, state: SearchState, policy: LaunchPolicy, *, elite: bool) -> None:
    """A history checkpoint: the elite's fitness (``elite``), or the population's best scored
    on the full cloud."""
    d = model.device
    if elite:
        value = state.elite_fitness
    else:
        score_best(model, state, policy)
        value = state.one_caps.exact
    wp.launch(kpred.history_write, dim=model.B, inputs=[state.clock, value], outputs=[state.history, state.history_count],
              device=d)


def score_candidates(model: SearchModel, state: SearchState) -> None:
    """After the last generation: the H best rows by predictor fitness into
    ``state.candidates``, scored on the full cloud (``state.candidate_caps.exact``)."""
    d = model.device
    B, H, P = model.B, model.H, model.P
    wp.launch(ksel.top_rows, dim=(B, P), inputs=[state.fitness, P, H], outputs=[state.candidate_rows], device=d)
    wp.launch(ksel.gather_rows, dim=(B, H, model.G), inputs=[state.genome, state.candidate_rows],
              outputs=[state.candidates], device=d)
    pose(model, state.candidates, state.candidate_caps, H)
    score_full(model, state, state.candidate_caps, clock=state.forever)


def arbitrate(model: SearchModel, state: SearchState, policy: LaunchPolicy, cfg, images: np.ndarray,
              active: np.ndarray, generation, steps: int) -> None:
    """An arbitration: the (B, A, G) ``images`` of the elite and the population's best, each
    given ``model.S_arb_local`` local steps and hill-climbed ``steps`` steps on the current
    predictor, then scored on the full cloud, for the images ``active`` (B,) bool at their
    ``generation`` (an int or (B,)); the fittest enters the elite (when fitter)."""
    d = model.device
    A = model.A
    c = state.arb_clock
    gen = np.broadcast_to(np.asarray(generation, dtype=np.int64), (model.B,))
    c.generation.assign(as_int32(gen, "arbitration generation"))
    c.limit.assign(as_int32(np.where(active, gen + 1, gen), "arbitration generation"))
    state.arb_genome.assign(images.astype(np.float32))
    state.arb_steps.fill_(int(steps))
    if model.S_arb_local > 0:
        local_search(model, state, policy, cfg, rows=A, genome=state.arb_genome, steps=model.S_arb_local, clock=c)
    hill_climb(model, state, policy, rows=A, genome=state.arb_genome, fitness=state.arb_fitness, use_full=False,
               score_first=True, steps=state.arb_steps, clock=c, purpose=krand.PURPOSE_ARBITRATE)
    pose(model, state.arb_genome, state.arb_caps, A)
    score_full(model, state, state.arb_caps, clock=c)
    wp.launch(kpred.elite_update, dim=model.B, inputs=[c, state.arb_genome, state.arb_caps.exact],
              outputs=[state.elite_genome, state.elite_fitness], device=d)


def advance(model: SearchModel, state: SearchState) -> None:
    wp.launch(kbatch.advance, dim=model.B, inputs=[state.clock], device=model.device)


def step(model: SearchModel, state: SearchState, policy: LaunchPolicy, cfg, plan: GenerationPlan) -> None:
    """One generation's launches, no host reads and no change to ``state`` on the host (the
    same arrays stay in the same fields), so that replaying a captured graph of it is the
    same as calling it.

    A genetic generation works on the population in ``state.genome``, ``state.age`` and
    ``state.fitness`` (offspring and hill-climbing change it in place) and selection writes
    the survivors into ``state.genome_next``, ``state.age_next`` and ``state.fitness_next``
    (the rest of the generation works on those, through :meth:`SearchState.swapped`); the caller
    swaps the buffers afterwards (:meth:`SearchState.swap`, :meth:`Search.generation`),
    whether this ran or a graph of it was replayed, as newton's solvers leave
    ``state_0, state_1 = state_1, state_0`` to the loop."""
    v = model.variant
    if v.genetic:
        offspring(model, state, cfg)
    if v.predictors == "random":
        random_predictor(model, state)
    if model.S_local > 0:
        local_search(model, state, policy, cfg)
    hill_climb(model, state, policy)
    if v.genetic:
        select(model, state)
        state = state.swapped()  # the survivors, for the rest of the generation (a view: the caller swaps)
    if cfg.elite:
        track_elite(model, state, policy, polish=cfg.polish_fraction > 0)
    if v.coevolved and plan.predictor_rounds:
        evolve_predictors(model, state, policy, plan.predictor_rounds)
    if v.coevolved and plan.refresh:
        if cfg.trainer_roll:
            roll_trainer(model, state, policy)
        else:
            refresh_trainers(model, state, policy)
    if plan.record:
        record(model, state, policy, elite=bool(cfg.elite))
    advance(model, state)
