"""The Python API: :func:`infer` (one cloud) and :func:`infer_batch` (several at once).

Results live in memory (:class:`~warpose.result.InferResult`); writing them, with resume,
batching and failure policy for many inputs, is :mod:`warpose.jobs`'s.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .device import resolve_device
from .errors import InputError, OptionError
from .geometry64 import cloud_sigma
from .io import validate_cloud, validate_cloud_sigma, write_atomic
from .memory import available_bytes, plan_chunks, search_bytes
from .record import PoseRecord
from .result import InferResult
from .search import VARIANTS, SearchConfig, run_search
from .skeleton import Skeleton, load_skeleton

__all__ = ["infer", "infer_batch", "search_result", "InferResult", "SearchConfig", "VARIANTS", "validate_cloud",
           "write_atomic", "plan_chunks", "search_bytes", "available_bytes"]


def _config(config: SearchConfig | None, **overrides) -> SearchConfig:
    cfg = config or SearchConfig()
    kw = {k: v for k, v in overrides.items() if v is not None}
    return replace(cfg, **kw).validate()


def infer_batch(clouds, skeleton="humanoid", *, variant: str | None = None, budget: float | None = None,
                time_limit: float | None = None, population: int | None = None, seed: int | None = None,
                device: str | None = None, config: SearchConfig | None = None, initial=None,
                progress=None, sources: list | None = None, streams=None) -> list[InferResult]:
    """Infer one pose per cloud, all clouds searched together along the kernels' batch axis.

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
    skel = load_skeleton(skeleton)
    if not isinstance(clouds, (list, tuple)) or len(clouds) == 0:
        raise InputError("clouds: give a non-empty list of (N, 3) point arrays")
    if sources is not None:
        if isinstance(sources, (str, bytes)) or not hasattr(sources, "__len__"):
            raise OptionError(f"sources: give a list of one name per cloud, got {type(sources).__name__}")
        if len(sources) != len(clouds):
            raise OptionError(f"sources: {len(sources)} name(s) for {len(clouds)} cloud(s); give one name per cloud")
        sources = list(sources)
    if streams is not None and np.shape(streams) != (len(clouds),):
        raise OptionError(f"streams: shape {np.shape(streams)} for {len(clouds)} cloud(s); give one stream number per cloud")
    names = sources or [f"cloud {i}" for i in range(len(clouds))]
    checked = [validate_cloud_sigma(c, min_points=cfg.predictor_size, source=names[i]) for i, c in enumerate(clouds)]
    pts = [p for p, _ in checked]
    sigma = np.array([s for _, s in checked], dtype=np.float64)  # once per cloud: the search and the results use it
    dev = resolve_device(device)
    out = []
    for a, b in plan_chunks(skel, cfg, [len(p) for p in pts], dev):
        init = None if initial is None else np.asarray(initial)[a:b]
        out.extend(_search_chunk(skel, pts[a:b], sigma[a:b], cfg, dev, initial=init, progress=progress,
                                 sources=names[a:b] if sources else None,
                                 streams=None if streams is None else list(streams)[a:b]))
    return out


def _search_chunk(skel: Skeleton, pts: list, sigma: np.ndarray, cfg: SearchConfig, dev, *, initial, progress, sources,
                  streams) -> list[InferResult]:
    """One search of validated clouds (one chunk of the memory plan) and its results; the
    poses of the results and of their hypotheses come from the search's batched kinematics."""
    out = run_search(skel, pts, cfg, dev, initial=initial, progress=progress, streams=streams, sigma=sigma)
    searched = out.skeleton or skel
    poses = out.pose if out.pose is not None else searched.pose(out.genome)
    results = []
    for b, p in enumerate(pts):
        hyps = out.hypotheses[b] if out.hypotheses else ()
        results.append(search_result(
            skel, searched, out.genome[b], p, cfg, dev, fitness=out.fitness[b], evals=out.evals[b],
            history=out.history[b], generations=out.generations, seconds=out.seconds, budget=cfg.budget,
            source=sources[b] if sources else None, hypotheses=hyps,
            predictor_usage=out.predictor_usage[b] if out.predictor_usage else None, pose=poses.at(b),
            hypothesis_poses=out.hypothesis_poses[b] if out.hypothesis_poses else None, sigma=float(sigma[b])))
    return results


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
