"""The tracker's loss test and its re-initialisation's starts (issue 28).

A tracked frame whose fitness drops is either a **hard frame** (noise, an occlusion, a pose
the carried population reaches slowly: the tracked pose is still the best there is) or a
**cut** (the body is somewhere else: a search from scratch does better). The test tells them
apart in three steps, each recorded in ``track.jsonl``:

1. **suspect** (:func:`loss_threshold`): the tracked fitness F is below the recent level by
   more than the frames' own spread: ``F < median - max(loss_mad x 1.4826 x MAD, (loss_factor
   - 1) x |median|)``, median and MAD (median absolute deviation) over the fitness of the last
   ``loss_window`` good frames since the last full search, and never less than ``loss_floor``
   (1e-3 of Eq. 1: a mean distance 0.001 sigma further). A window of frames that vary a lot
   widens the margin; the relative term keeps a steady window from flagging a 1 % dip, and the
   floor a near-perfect track (fitness -1e-4, MAD 0, on a GPU at 1e7 a frame) from flagging noise.
2. **the probe**: a suspect frame gets a short search from scratch on its own cloud
   (``probe_budget`` evaluations, a population of random and cloud-read starts,
   :func:`fresh_population`). When the probe's fitness is ``loss_factor`` times better than the
   track's (:func:`probe_beats`), a fresh start does clearly better than the carried
   population: the track is not on the body, and the frame is re-initialised at once. A probe that does not beat the track leaves the frame suspect.
3. **persistence**: ``loss_frames`` consecutive suspect frames (3) re-initialise too (the
   evidence held: a cut the short probe could not see, or a level that moved for good, which
   the full search's fitness then resets). A single hard frame does neither: its probe clears
   it, or it is suspect once and the next good frame resets the count; a suspect frame that no
   probe cleared never joins the window (the level stays that of the good frames).

The re-initialisation's full search reuses the track (:func:`reinit_population`): its initial
population holds the last good pose (moved with the cloud's centroid), that pose's symmetric
and inverted images (:func:`warpose.search.model.symmetric_images`), the tracked search's and
the probe's best, a share ``reinit_cloud_starts`` of cloud-read starts
(:func:`warpose.search.starts.cloud_starts`) and random individuals of Section 3.3 for the
rest; the better of the tracked and the probe's pose starts its elite.

Host NumPy only (it runs no search); :mod:`warpose.track` calls it and runs the searches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .search.model import arbitration_images, symmetric_images
from .search.starts import cloud_starts
from .skeleton import Skeleton

__all__ = ["MAD_SCALE", "LossCheck", "loss_threshold", "probe_beats", "probe_loses", "fresh_population", "reinit_population", "reason_text"]

#: 1.4826 x MAD estimates the standard deviation of normally distributed values.
MAD_SCALE = 1.4826


@dataclass(frozen=True)
class LossCheck:
    """The loss test's numbers for one tracked frame.

    Attributes:
        median, mad: of the window's fitness (None: no window yet).
        threshold: the fitness below which the frame is suspect (None: no window).
        suspect: the tracked fitness is below ``threshold``.
    """

    median: float | None
    mad: float | None
    threshold: float | None
    suspect: bool


def loss_threshold(window, fitness: float, *, factor: float, mad_k: float, floor: float = 0.0) -> LossCheck:
    """Step 1 of the module docstring: is ``fitness`` (<= 0) suspect against ``window``?

    Args:
        window: recent good frames' fitness (may be empty: never suspect).
        fitness: the tracked search's fitness of this frame.
        factor: the relative margin's factor (``loss_factor``, > 1; ``math.inf``: never).
        mad_k: the robust margin in scaled MADs (``loss_mad``, >= 0).
        floor: the least margin, in Eq. 1's units (``loss_floor``, >= 0).
    """
    w = np.asarray(list(window), dtype=np.float64)
    w = w[np.isfinite(w)]
    if len(w) == 0 or not math.isfinite(factor):
        return LossCheck(None, None, None, False)
    med = float(np.median(w))
    mad = float(np.median(np.abs(w - med)))
    margin = max(float(mad_k) * MAD_SCALE * mad, (float(factor) - 1.0) * abs(med), float(floor), 1e-9)
    thr = med - margin
    return LossCheck(med, mad, thr, bool(not math.isfinite(fitness) or fitness < thr))


def probe_beats(probe: float, tracked: float, factor: float) -> bool:
    """The probe's fitness is ``factor`` times better than the track's (fitness <= 0: ``probe >
    tracked / factor``): a fresh start at a fraction of a full search's budget does clearly better
    than the carried population, so the track is not on the body."""
    return bool(math.isfinite(probe) and (not math.isfinite(tracked) or probe > tracked / float(factor)))


def probe_loses(probe: float, tracked: float) -> bool:
    """The probe, a fresh start, did no better than the carried population (``probe <=
    tracked``, fitness <= 0): the tracked pose is the best there is, so the suspect frame is a
    hard frame (noise, an occlusion), not a loss."""
    return bool(math.isfinite(tracked) and (not math.isfinite(probe) or probe <= tracked))


def fresh_population(skel: Skeleton, points: np.ndarray, n: int, rng: np.random.Generator,
                     cloud_share: float) -> np.ndarray:
    """(n, G) float64 starts from scratch: the first ``round(cloud_share x n)`` take their root
    from the cloud (:func:`~warpose.search.starts.cloud_starts`), their joints random; the rest
    are Section 3.3's random individuals rooted on the cloud."""
    g = skel.random_genomes(rng, n, points)
    k = min(n, int(round(float(cloud_share) * n)))
    if k > 0:
        g[:k, 0:7] = cloud_starts(skel, points, k, rng)
    return g


def reinit_population(skel: Skeleton, points: np.ndarray, P: int, rng: np.random.Generator, *,
                      good: np.ndarray | None, good_centroid: np.ndarray | None, seeds: list,
                      cloud_share: float) -> tuple[np.ndarray, int]:
    """The initial population (P, G) of a re-initialisation's full search and how many of its
    first rows come from the track.

    Args:
        skel: the skeleton searched.
        points: (N, 3) this frame's cloud.
        P: population size.
        rng: the frame's generator.
        good: (G,) the last good pose (None: none), moved by the shift of the cloud's centroid
            from ``good_centroid``; it and its symmetric and inverted images
            (:func:`~warpose.search.model.arbitration_images`) lead the population.
        seeds: more poses (G,) to include as they are (the tracked and the probe's best).
        cloud_share: share of the rest that are cloud-read starts.
    """
    rows = []
    if good is not None:
        g = np.array(good, dtype=np.float64)
        if good_centroid is not None:
            g[0:3] += np.mean(points, axis=0) - np.asarray(good_centroid, dtype=np.float64)
        maps, turns = arbitration_images(skel)
        rows += list(symmetric_images(skel, g, maps, turns))  # row 0: the pose itself
    rows += [np.asarray(s, dtype=np.float64) for s in seeds if s is not None]
    rows = rows[: max(0, P - 1)]  # at least one start from scratch
    n_rest = P - len(rows)
    rest = fresh_population(skel, points, n_rest, rng, cloud_share)
    pop = np.concatenate([np.stack(rows), rest]) if rows else rest
    return pop, len(rows)


def reason_text(*, fitness: float, check: LossCheck, probe: float | None, beaten: bool, frames: int,
                need: int) -> str:
    """Why a frame was re-initialised, in one line for ``track.jsonl``."""
    s = (f"tracked fitness {fitness:.4g} below {check.threshold:.4g} (window median {check.median:.4g}, "
         f"MAD {check.mad:.3g})")
    if probe is not None:
        s += f"; a short search from scratch reached {probe:.4g}" + (" (beats the track)" if beaten else "")
    return s + f"; suspect {frames} consecutive frame(s) (a persistent loss: {need})"
