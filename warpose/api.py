"""The Python API: :func:`infer` (one cloud) and :func:`infer_batch` (several at once), and the
one door to the search behind them, :func:`search_clouds` (:func:`search_chunks` a chunk at a
time): cloud validation, one memory plan, the per-chunk search and the one construction of
results (:func:`search_result`); the tracker and :mod:`warpose.jobs` walk through it too.

Results live in memory (:class:`~warpose.result.InferResult`); writing them, with resume,
batching and failure policy for many inputs, is :mod:`warpose.jobs`'s.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from typing import Iterator

import numpy as np

from .device import resolve_device
from .errors import InputError, OptionError, WarposeError
from .geometry64 import cloud_sigma
from .io import validate_cloud, validate_cloud_sigma, write_atomic
from .memory import available_bytes, plan_chunks, plan_search, search_bytes, too_large
from .record import PoseRecord
from .result import InferResult
from .search import VARIANTS, SearchConfig, run_search
from .search.launch import LaunchPolicy
from .skeleton import Skeleton, load_skeleton

__all__ = ["infer", "infer_batch", "search_clouds", "search_chunks", "check_clouds", "Found", "Chunk", "search_result",
           "InferResult", "SearchConfig", "VARIANTS", "validate_cloud",
           "write_atomic", "plan_chunks", "search_bytes", "available_bytes", "launch_settings", "launch_policy"]


def launch_settings() -> dict:
    """The launch settings the environment asks for, read here at the edge and nowhere in the
    search's core: ``use_graphs`` False where ``WARPOSE_GRAPHS=0`` (CUDA graphs off; the same
    results), None where unset (the policy's default: on). The block size changes results, so
    it is a search setting (:attr:`SearchConfig.block_dim`, ``--block-dim``), not an
    environment variable: a ``WARPOSE_BLOCK_DIM`` still set is refused, naming where it went.

    Raises:
        OptionError: ``WARPOSE_BLOCK_DIM`` is set.
    """
    raw = os.environ.get("WARPOSE_BLOCK_DIM")
    if raw is not None:
        raise OptionError(f"WARPOSE_BLOCK_DIM={raw!r} is no longer read: the block size changes a CUDA search's "
                          "results, so it is a search setting now (SearchConfig(block_dim=...), or --block-dim on the "
                          "command line); unset WARPOSE_BLOCK_DIM")
    graphs = os.environ.get("WARPOSE_GRAPHS")
    return {"use_graphs": None if graphs is None else graphs.strip() != "0"}


def launch_policy(device, config: SearchConfig | None = None, launch: dict | None = None) -> LaunchPolicy:
    """A fresh launch policy for one search of ``config`` (default :class:`SearchConfig`) on
    ``device``: its ``block_dim``, and ``launch`` (default :func:`launch_settings`, read now;
    the door's searches use it, so ``WARPOSE_GRAPHS`` works for the API, the CLI, jobs and the
    tracker)."""
    cfg = config or SearchConfig()
    return LaunchPolicy(device, block_dim=cfg.block_dim, **(launch_settings() if launch is None else launch))


def _config(config: SearchConfig | None, **overrides) -> SearchConfig:
    cfg = config or SearchConfig()
    kw = {k: v for k, v in overrides.items() if v is not None}
    return replace(cfg, **kw).validate()


def infer_batch(clouds, skeleton="humanoid", *, variant: str | None = None, budget: float | None = None,
                time_limit: float | None = None, population: int | None = None, seed: int | None = None,
                device: str | None = None, config: SearchConfig | None = None, initial=None,
                progress=None, sources: list | None = None, streams=None) -> list[InferResult]:
    """Infer one pose per cloud, all clouds searched together along the kernels' batch axis
    (through :func:`search_clouds`, the one door to the search).

    Args:
        clouds: a list of (N_b, 3) world point arrays [m] (Z up).
        skeleton: a :class:`Skeleton`, a preset name or a skeleton file.
        variant, budget, time_limit, population, seed: override fields of ``config``
            (see :class:`SearchConfig`); budget is in pose-point evaluations per image.
        device: ``cpu``, ``cuda`` or ``cuda:N``; default Warp's preferred device.
        initial: optional (B, P, G) initial populations.
        progress: optional callable(evals (B,), budget).
        streams: optional (B,) random stream number of each cloud (default a hash of the
            cloud's points: a cloud's result is the same whatever batch it is in, and different
            clouds draw independently; give distinct numbers to search identical clouds
            independently).

    Returns:
        One :class:`InferResult` per cloud, in order.

    Raises:
        WarposeError: bad points, skeleton, option or device.
    """
    cfg = _config(config, variant=variant, budget=budget, time_limit=time_limit, population=population, seed=seed)
    found = search_clouds(skeleton, clouds, cfg, device, initial=initial, progress=progress, sources=sources,
                          streams=streams)
    return [f.result for f in found]


@dataclass
class Found:
    """One cloud's search through the door (:func:`search_clouds`, :func:`search_chunks`).

    Attributes:
        result: its :class:`InferResult` (built by :func:`search_result`).
        searched: the skeleton the search ran on (CEL: the linear model).
        population, population_age, population_fitness: (P, G) float64, (P,) int64 and (P,)
            float64 the final population (best by predictor first), with ``keep_population``;
            else None.
    """

    result: InferResult
    searched: Skeleton
    population: np.ndarray | None = field(default=None, repr=False)
    population_age: np.ndarray | None = field(default=None, repr=False)
    population_fitness: np.ndarray | None = field(default=None, repr=False)


@dataclass
class Chunk:
    """Some clouds of a :func:`search_chunks` call: one search (one chunk of the memory plan),
    or one cloud refused before any search.

    Attributes:
        indices: the clouds' positions in the call's list, in order.
        found: one :class:`Found` per cloud (empty when ``error``).
        error: why these clouds have no result: a cloud refused (``refused``: a bad cloud, one
            too large for the device) or a search that failed; else None.
        refused: the error came before any search (of this one cloud).
    """

    indices: list
    found: list = field(default_factory=list)
    error: WarposeError | None = None
    refused: bool = False


def check_clouds(clouds, config: SearchConfig, sources: list | None = None) -> tuple[list, np.ndarray, list]:
    """The door's validation of a list of clouds: (points, sigma (B,) [m], names). Every
    caller of the search validates here (the tracker before it seeds its populations).

    Raises:
        InputError, OptionError: not a non-empty list, a bad cloud (naming it), ``sources``
            not one name per cloud.
    """
    pts, sigma, names, errors = _checked(clouds, config, sources)
    for e in errors:
        if e is not None:
            raise e
    return pts, np.array(sigma, dtype=np.float64), names


def _checked(clouds, cfg: SearchConfig, sources, streams=None) -> tuple[list, list, list, list]:
    """(points, sigma, names, error) per cloud: the list checks raise, a bad cloud is its error."""
    if not isinstance(clouds, (list, tuple)) or len(clouds) == 0:
        raise InputError("clouds: give a non-empty list of (N, 3) point arrays")
    if sources is not None:
        if isinstance(sources, (str, bytes)) or not hasattr(sources, "__len__"):
            raise OptionError(f"sources: give a list of one name per cloud, got {type(sources).__name__}")
        if len(sources) != len(clouds):
            raise OptionError(f"sources: {len(sources)} name(s) for {len(clouds)} cloud(s); give one name per cloud")
    if streams is not None and np.shape(streams) != (len(clouds),):
        raise OptionError(f"streams: shape {np.shape(streams)} for {len(clouds)} cloud(s); give one stream number "
                          "per cloud")
    if streams is not None:
        bad = [s for s in list(streams) if not (isinstance(s, (int, np.integer)) and not isinstance(s, bool)
                                                 and 0 <= int(s) < 1 << 32)]
        if bad:  # the stream keys hash 32 bits: a larger number would alias a smaller one's draws
            raise OptionError(f"streams: {bad[0]!r} is not an integer in [0, 2**32); give one stream number per cloud")
    names = list(sources) if sources is not None else [f"cloud {i}" for i in range(len(clouds))]
    pts, sigma, errors = [], [], []
    for i, c in enumerate(clouds):
        try:
            p, s = validate_cloud_sigma(c, min_points=cfg.predictor_size, source=names[i])
        except WarposeError as e:
            p, s = None, None
            errors.append(e)
        else:
            errors.append(None)
        pts.append(p)
        sigma.append(s)  # once per cloud: the search and the results use it
    return pts, sigma, names, errors


def search_clouds(skeleton, clouds, config: SearchConfig, device=None, *, initial=None, initial_age=None,
                  initial_elite=None, streams=None, keep_population: bool = False, progress=None,
                  sources: list | None = None) -> list[Found]:
    """The one door to the search: validate ``clouds``, plan the device's memory once, search
    each chunk of the plan along the kernels' batch axis and build every result
    (:func:`search_result`). :func:`infer_batch`, the tracker and (through
    :func:`search_chunks`) :func:`warpose.jobs.run_inputs` walk through it.

    Args:
        skeleton: a :class:`Skeleton`, a preset name or a skeleton file (its name is recorded;
            CEL's linear model is made by the search).
        clouds: B arrays (N_b, 3) of world points [m].
        config: the search's settings (validated here).
        device: a Warp device or its name (default Warp's preferred device).
        initial, initial_age, initial_elite: optional (B, P, G) initial populations, (B, P)
            their ages and (B, G) poses the elite starts from (:func:`~warpose.search.run_search`).
        streams: optional (B,) random stream number of each cloud (default a hash of its points).
        keep_population: return each cloud's final population (:class:`Found`).
        progress: optional callable(evals (b,), budget) during each chunk's search.
        sources: optional name of each cloud (errors name it, results record it).

    Returns:
        One :class:`Found` per cloud, in order.

    Raises:
        WarposeError: bad points, skeleton, option or device; a cloud too large for the
            device (before any search); a search that fails.
    """
    out: list = [None] * len(clouds) if isinstance(clouds, (list, tuple)) else []
    for ch in search_chunks(skeleton, clouds, config, device, initial=initial, initial_age=initial_age,
                            initial_elite=initial_elite, streams=streams, keep_population=keep_population,
                            progress=progress, sources=sources):
        if ch.error is not None:
            raise ch.error
        for i, f in zip(ch.indices, ch.found):
            out[i] = f
    return out


def search_chunks(skeleton, clouds, config: SearchConfig, device=None, *, initial=None, initial_age=None,
                  initial_elite=None, streams=None, keep_population: bool = False, progress=None,
                  sources: list | None = None, isolate: bool = False) -> Iterator[Chunk]:
    """:func:`search_clouds` a chunk at a time: yields one :class:`Chunk` per search of the
    memory plan, in order, as each finishes (arguments as :func:`search_clouds`).

    Without ``isolate`` every error is raised, and a cloud that is bad or too large for the
    device is raised before any search. With ``isolate`` (a job that keeps going past a failing
    input) those clouds come first, each a refused chunk of its own, the others are planned
    and searched without them, and a search that fails is its chunk's ``error``.
    """
    cfg = config.validate()
    launch = launch_settings()  # the environment's, refused before any search
    skel = load_skeleton(skeleton)
    pts, sigma, names, errors = _checked(clouds, cfg, sources, streams)
    B = len(pts)
    dev = resolve_device(device) if device is None or isinstance(device, str) else device
    if not isolate:
        for e in errors:
            if e is not None:
                raise e
    P, G = cfg.population, skel.n_genome
    for what, a, axes, want in (("initial population", initial, "images, population, genome", (B, P, G)),
                                ("initial ages", initial_age, "images, population", (B, P)),
                                ("initial elite", initial_elite, "images, genome", (B, G))):
        if a is not None and np.shape(a)[:1] != (B,):  # a row per cloud (the search checks the rest)
            raise OptionError(f"{what} has shape {np.shape(a)}; this search needs ({axes}) = {want}")
    ok = [i for i in range(B) if errors[i] is None]
    plan, big, free = plan_search(skel, cfg, [len(pts[i]) for i in ok], dev)  # the one memory plan
    if big and not isolate:
        k, need = next(iter(big.items()))
        raise OptionError(too_large(len(pts[ok[k]]), need, free, dev, index=ok[k]))
    refused = [Chunk([i], error=e, refused=True) for i, e in enumerate(errors) if e is not None]
    refused += [Chunk([ok[k]], error=OptionError(too_large(len(pts[ok[k]]), need, free, dev)), refused=True)
                for k, need in big.items()]
    yield from sorted(refused, key=lambda c: c.indices[0])
    for chunk in plan:
        idx = [ok[k] for k in chunk]
        try:
            yield Chunk(idx, found=_search_chunk(skel, [pts[i] for i in idx], np.array([sigma[i] for i in idx]), cfg,
                                                 dev, initial=_rows(initial, idx), initial_age=_rows(initial_age, idx),
                                                 initial_elite=_rows(initial_elite, idx),
                                                 streams=None if streams is None else [list(streams)[i] for i in idx],
                                                 keep_population=keep_population, progress=progress,
                                                 sources=None if sources is None else [names[i] for i in idx],
                                                 launch=launch))
        except WarposeError as e:
            if not isolate:
                raise
            yield Chunk(idx, error=e)


def _rows(a, idx: list):
    """Rows ``idx`` of an optional per-cloud array."""
    return None if a is None else np.asarray(a)[idx]


def _search_chunk(skel: Skeleton, pts: list, sigma: np.ndarray, cfg: SearchConfig, dev, *, initial, initial_age,
                  initial_elite, streams, keep_population, progress, sources, launch: dict) -> list[Found]:
    """One search of validated clouds (one chunk of the memory plan) and its results, launched
    with ``launch`` (:func:`launch_settings`) by a policy of its own; the poses of the results
    and of their hypotheses come from the search's batched kinematics."""
    out = run_search(skel, pts, cfg, dev, initial=initial, initial_age=initial_age, initial_elite=initial_elite,
                     progress=progress, streams=streams, keep_population=keep_population, sigma=sigma,
                     policy=launch_policy(dev, cfg, launch))
    searched = out.skeleton or skel
    poses = out.pose if out.pose is not None else searched.pose(out.genome)
    found = []
    for b, p in enumerate(pts):
        hyps = out.hypotheses[b] if out.hypotheses else ()
        res = search_result(
            skel, searched, out.genome[b], p, cfg, dev, fitness=out.fitness[b], evals=out.evals[b],
            history=out.history[b], generations=out.image_generations[b], seconds=out.seconds, budget=cfg.budget,
            source=sources[b] if sources else None, hypotheses=hyps,
            predictor_usage=out.predictor_usage[b] if out.predictor_usage else None, pose=poses.at(b),
            hypothesis_poses=out.hypothesis_poses[b] if out.hypothesis_poses else None, sigma=float(sigma[b]))
        kept = out.population is not None
        found.append(Found(res, searched, population=out.population[b] if kept else None,
                           population_age=out.population_age[b] if kept else None,
                           population_fitness=out.population_fitness[b] if kept else None))
    return found


def search_result(skel: Skeleton, searched: Skeleton, genome, points, cfg: SearchConfig, device, *, fitness, evals,
                  history, generations, seconds, budget, source=None, hypotheses=(), predictor_usage=None,
                  pose=None, hypothesis_poses=None, sigma: float | None = None) -> InferResult:
    """The one construction of an :class:`InferResult` from a search of one cloud: every caller
    of the search that returns results (:func:`infer_batch`, the tracker) builds them here, so
    a field added to the results is added here once.

    Args:
        skel: the skeleton as the caller gave it (its name is the one recorded).
        searched: the skeleton the search ran on (``SearchOutcome.skeleton``: CEL's linear
            model, made by the search alone); its definition and poses are recorded.
        genome: (G,) the pose found; points: (N, 3) the cloud searched [m].
        cfg, device: the search's settings (variant, seed) and device.
        fitness, evals, history, generations, seconds, budget, source: as in :class:`InferResult`.
        hypotheses: (genome (G,), fitness) runner-up poses, best first.
        predictor_usage: (N,) each point's use in a predictor, or None.
        pose, hypothesis_poses: ``searched.pose`` of the genome and of each hypothesis when
            computed already (a batched forward kinematics).
        sigma: the cloud's sigma of Eq. 1 [m] when computed already (the search's); default
            :func:`~warpose.geometry64.cloud_sigma` of ``points``.
    """
    hypotheses = list(hypotheses)
    if hypothesis_poses is None:
        hypothesis_poses = [searched.pose(g) for g, _ in hypotheses]
    return InferResult(
        **PoseRecord.fields_of(searched, genome, name=skel.name, pose=pose),
        variant=cfg.variant,
        seed=int(cfg.seed),
        device=str(device),
        fitness=float(fitness),
        evals=int(evals),
        history=history,
        generations=int(generations),
        seconds=float(seconds),
        n_points=int(len(points)),
        sigma=cloud_sigma(points) if sigma is None else float(sigma),
        budget=float(budget),
        source=source,
        hypotheses=[{"genome": np.asarray(g).tolist(), "fitness": float(f), "joint_positions": q.joints().tolist()}
                    for (g, f), q in zip(hypotheses, hypothesis_poses)],
        predictor_usage=predictor_usage,
    )


def infer(points, skeleton="humanoid", **kwargs) -> InferResult:
    """Infer the pose of ``skeleton`` that best explains ``points`` (N, 3) [m, Z up].

    Keyword arguments are those of :func:`infer_batch`. Same seed, inputs and device give
    the same result.
    """
    return infer_batch([points], skeleton, **kwargs)[0]
