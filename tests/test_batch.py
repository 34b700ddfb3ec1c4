"""Batched inference reports, for every image, Eq. 1 on that image's own cloud.

A batch pads its clouds to the largest; the padding must never be scored as points of a
smaller cloud (issue 10, item 1).
"""

from __future__ import annotations

import numpy as np

from warpose.api import infer_batch
from warpose.metrics import capsules_of, collision_count, fitness_from_distances, surface_distances
from warpose.skeleton import load_skeleton
from warpose.geometry64 import cloud_sigma
from warpose.synth import surface_points


def _eq1_float64(result, points) -> float:
    """Eq. 1 in float64 of a result's genome, posed with the result's own skeleton."""
    skel = result.skeleton_object()
    pose = skel.pose(np.asarray(result.genome, dtype=np.float64))
    a, b, r = capsules_of(pose.origin, pose.rotation, pose.length, pose.radius)
    d = surface_distances(points, a, b, r, skel.table.geometric)
    c = collision_count(a, b, r, skel.table.pairs)
    return fitness_from_distances(d, cloud_sigma(points), skel.epsilon, c)


def test_batched_images_of_different_sizes_report_eq1_on_their_own_clouds(rng):
    """Three clouds of 300, 1100 and 2500 points searched in one batch: each reported fitness
    equals the float64 Eq. 1 of its genome on its own cloud (1e-5 relative), and the history's
    last entry is that same value."""
    skel = load_skeleton("humanoid")
    clouds = []
    for n in (300, 1100, 2500):
        g = skel.random_genomes(rng, 1, np.zeros((1, 3)))[0]
        clouds.append(surface_points(skel.pose(g), n, rng) + rng.normal(scale=0.01, size=(n, 3)))
    # a large polish share so the full-cloud hill-climb of the elite decides the reported pose
    from warpose.search import SearchConfig

    cfg = SearchConfig(population=16, budget=3e6, polish_fraction=0.5, seed=3)
    results = infer_batch(clouds, skel, config=cfg, device="cpu")
    assert [r.n_points for r in results] == [300, 1100, 2500]
    for res, pts in zip(results, clouds):
        want = _eq1_float64(res, pts)
        np.testing.assert_allclose(res.fitness, want, rtol=1e-5)
        assert res.history[-1][1] == res.fitness
