"""Device memory of a search and the planner that cuts a batch into chunks that fit.

:func:`search_bytes` counts what one image's search holds on the device (see
:class:`warpose.search.state.SearchState`), :func:`available_bytes` what the device has free,
and :func:`plan_chunks` splits a batch of images into consecutive chunks that fit in a share of
it (:func:`plan_search`: the plan of the search's one door, :func:`warpose.api.search_chunks`,
where an image too large for the device is a chunk of its own, so a job's fails alone).
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import OptionError
from .search.config import SearchConfig
from .search.model import arbitration_images
from .skeleton import Skeleton

__all__ = ["search_bytes", "available_bytes", "plan_search", "plan_chunks", "too_large", "FRACTION"]

#: Share of the device's free memory a batch's searches may take.
FRACTION = 0.7


def search_bytes(skel: Skeleton, cfg: SearchConfig, n_points: int, device) -> int:
    """Device memory one image's search needs [bytes]: its cloud and predictor-usage counts,
    the two population buffers of 2P + 1 genomes, the posed capsules of the population,
    the trainers, the best and the arbitration's rows, the predictors and the local search's scratch (see :class:`warpose.search.state.SearchState`)."""
    G, L, P = skel.n_genome, skel.n_links, cfg.population
    M = 2 * P + 1
    Q, K, T, C = cfg.n_predictors, cfg.predictor_size, cfg.n_trainers, 2
    caps_row = L * (12 + 16 + 4 + 12 + 12 + 4) + 8  # origin, rot, length, seg_a, seg_b, radius; collisions, exact
    chunks = n_points // 16 + 1
    population = 2 * M * (4 * G + 8) + 4 * M + P * (caps_row + 4 * Q + 4)
    A = cfg.arbitrate * len(arbitration_images(skel)[0]) if cfg.elite and cfg.arbitrate else 0  # arbitration rows
    scoring = (T + C + 1 + A) * (caps_row + 8 * G + 4 * chunks)
    predictors = 4 * (2 * Q * K + Q + T * Q + T * Q)
    cloud = 16 * n_points
    E, D = int(skel.table.rot_start[-1]), G - 1
    local_rows = max(M, A) if (cfg.local_steps or (A and cfg.arbitrate_local_steps)) else 0
    n = K + cfg.local_points  # a row's sample in the local search
    local = local_rows * (2 * L * 60 + 12 * max(1, E) + 4 * G + 2 * D * (D + 1) + 8 * D + n * (4 * D + 16) + 8)
    return int(population + scoring + predictors + cloud + local + 64)


def available_bytes(device) -> int:
    """Free memory of a Warp device [bytes] (CUDA: the driver's count; CPU: MemAvailable)."""
    if getattr(device, "is_cuda", False):
        return int(device.free_memory)
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES"))


def plan_search(skel: Skeleton, cfg: SearchConfig, counts: list, device, *,
                fraction: float = FRACTION) -> tuple[list, dict, float]:
    """The memory plan of a batch: (chunks, too_large, free). ``chunks``: lists of image
    indices, in order, whose searches together fit in ``fraction`` of the device's free memory
    (``free`` [bytes]); ``too_large``: {index: bytes} of the images that alone do not fit, left
    out of the chunks (:func:`warpose.api.search_chunks` plans with it, once per call)."""
    free = available_bytes(device) * fraction
    chunks, big, current, used = [], {}, [], 0
    for i, n in enumerate(counts):
        b = search_bytes(skel, cfg, n, device)
        if b > free:
            big[i] = b
            continue
        if current and used + b > free:
            chunks.append(current)
            current, used = [], 0
        current.append(i)
        used += b
    if current:
        chunks.append(current)
    return chunks, big, free


def too_large(n_points: int, need: float, free: float, device, *, index: int | None = None) -> str:
    """The message of an image too large for the device (``index``: name it as image N)."""
    what = f"{n_points} points need" if index is None else f"image {index} ({n_points} points) needs"
    return (f"{what} {need / 2**20:.1f} MiB of device memory for {'the' if index is None else 'its'} search, more than "
            f"the {free / 2**20:.1f} MiB usable on {device}; down-sample the cloud or lower the population")


def plan_chunks(skel: Skeleton, cfg: SearchConfig, counts: list, device, *, fraction: float = FRACTION) -> list:
    """Split a batch into consecutive (start, stop) chunks whose searches fit in ``fraction`` of
    the device's free memory (:func:`plan_search`); refuse an image that alone does not fit.

    Raises:
        OptionError: naming the memory one image needs and what the device has free.
    """
    chunks, big, free = plan_search(skel, cfg, counts, device, fraction=fraction)
    for i, need in big.items():
        raise OptionError(too_large(counts[i], need, free, device, index=i))
    return [(c[0], c[-1] + 1) for c in chunks] or [(0, 0)]
