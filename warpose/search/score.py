"""Scoring given poses on given clouds, outside a search: Eq. 1 of each pose on its image's
whole cloud by the search's own launches (:func:`~.step.pose_capsules`, then
:func:`~.step.full_fitness`: forward kinematics, collision counts, ``full_fitness_partial``
and ``full_fitness_finish``), so a pose scores here exactly what the search reports for it.
It builds only the skeleton's device tables and the images; no search model or state."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import InputError
from ..skeleton import Skeleton
from . import step as st
from .model import make_images, skeleton_model
from .state import Capsules, make_clock

__all__ = ["score_poses"]


def score_poses(skeleton: Skeleton, clouds: list, genomes, device, *,
                sigma=None) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 1 of n poses per image on the image's whole cloud.

    Args:
        skeleton: the skeleton posed (as searched: a CEL search's is its linear version).
        clouds: B clouds, each (N_b, 3) [m] (N_b >= 1).
        genomes: (B, n, G) poses, the genome layout of ``skeleton`` (root position [m], root
            quaternion (x, y, z, w), link parameters in [0, 1]); posed in float32, as the
            search holds them.
        device: the Warp device to score on.
        sigma: each cloud's :func:`~.model.cloud_sigma` (B,) [m] when computed already.

    Returns:
        (fitness (B, n) float64: Eq. 1, at most 0, the float32 device values; evals (B,)
        int64: pose-point evaluations done, n N_b an image).

    Raises:
        InputError: genomes not (B, n, G) for B clouds, or a cloud not (N, 3) with N >= 1.
    """
    g = np.asarray(genomes, dtype=np.float32)
    B = len(clouds)
    if g.ndim != 3 or g.shape[0] != B or g.shape[2] != skeleton.n_genome:
        raise InputError(f"score_poses: genomes of shape {g.shape}, expected ({B}, n, {skeleton.n_genome}) "
                         f"for {B} clouds")
    pts = [np.asarray(c, dtype=np.float64) for c in clouds]
    if any(p.ndim != 2 or p.shape[1] != 3 or len(p) == 0 for p in pts):
        raise InputError("score_poses: every cloud must be (N, 3) with N >= 1")
    n = g.shape[1]
    if B == 0 or n == 0:
        return np.zeros((B, n), dtype=np.float64), np.zeros(B, dtype=np.int64)
    device = wp.get_device(device)
    # the stream keys are unused by Eq. 1: stream 0 spares hashing the clouds
    images, counts, _ = make_images(pts, device, streams=np.zeros(B, dtype=np.int64), sigma=sigma)
    skel = skeleton_model(skeleton, device)
    caps = Capsules.zeros(B, n, skeleton.n_links, int(counts.max()), device)
    evals = wp.zeros(B, dtype=wp.int64, device=device)
    st.pose_capsules(skel, wp.array(g, dtype=float, device=device), caps, n, device)
    st.full_fitness(skel, images, make_clock(B, np.iinfo(np.int32).max, device), caps, evals, device)
    return caps.exact.numpy().astype(np.float64), evals.numpy().astype(np.int64)
