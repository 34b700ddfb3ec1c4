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
from .io import validate_cloud, write_atomic
from .memory import available_bytes, plan_chunks, search_bytes
from .record import PoseRecord
from .result import InferResult
from .search import VARIANTS, SearchConfig, run_search
from .skeleton import load_skeleton

__all__ = ["infer", "infer_batch", "InferResult", "SearchConfig", "VARIANTS", "validate_cloud", "write_atomic",
           "plan_chunks", "search_bytes", "available_bytes"]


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
        streams: optional (B,) random stream number of each cloud (default 0 for all: a
            cloud's result is the same whatever batch it is in; give distinct numbers to search
            identical clouds independently).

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
    pts = [validate_cloud(c, min_points=cfg.predictor_size, source=names[i]) for i, c in enumerate(clouds)]
    dev = resolve_device(device)
    chunks = plan_chunks(skel, cfg, [len(p) for p in pts], dev)
    if len(chunks) > 1:
        out = []
        for a, b in chunks:
            init = None if initial is None else np.asarray(initial)[a:b]
            out.extend(infer_batch(pts[a:b], skel, config=cfg, device=str(dev), initial=init, progress=progress,
                                   sources=names[a:b] if sources else None,
                                   streams=None if streams is None else list(streams)[a:b]))
        return out
    out = run_search(skel, pts, cfg, dev, initial=initial, progress=progress, streams=streams)
    results = []
    used = out.skeleton or skel  # CEL searches the linear model; the result records it, named as given
    for b, p in enumerate(pts):
        results.append(
            InferResult(
                **PoseRecord.fields_of(used, out.genome[b], name=skel.name),
                variant=cfg.variant,
                seed=int(cfg.seed),
                device=str(dev),
                fitness=float(out.fitness[b]),
                evals=int(out.evals[b]),
                history=out.history[b],
                generations=int(out.generations),
                seconds=float(out.seconds),
                n_points=int(len(p)),
                sigma=cloud_sigma(p),
                budget=float(cfg.budget),
                source=names[b] if sources else None,
                hypotheses=[{"genome": g.tolist(), "fitness": float(f), "joint_positions": used.pose(g).joints().tolist()}
                            for g, f in (out.hypotheses[b] if out.hypotheses else [])],
                predictor_usage=out.predictor_usage[b] if out.predictor_usage else None,
            )
        )
    return results


def infer(points, skeleton="humanoid", **kwargs) -> InferResult:
    """Infer the pose of ``skeleton`` that best explains ``points`` (N, 3) [m, Z up].

    Keyword arguments are those of :func:`infer_batch`. Same seed, inputs and device give
    the same result.
    """
    return infer_batch([points], skeleton, **kwargs)[0]
