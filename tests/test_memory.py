"""Large inputs: a 300,000-point cloud runs; a batch larger than the device's memory is split
into chunks that fit; an image that alone does not fit is refused naming the memory it needs."""

from __future__ import annotations

import numpy as np
import pytest

import warpose
from warpose import api, memory
from warpose.errors import OptionError
from warpose.search import SearchConfig
from warpose.skeleton import load_skeleton
from warpose.device import resolve_device
from warpose.synth import surface_points


def _cloud(n, seed=0):
    skel = load_skeleton("spider")
    rng = np.random.default_rng(seed)
    g = skel.random_genomes(rng, 1)[0]
    g[0:3] = [0.0, 0.7, 0.0]
    return surface_points(skel.pose(g), n, rng)


def test_a_300000_point_cloud_is_inferred():
    pts = _cloud(300_000)
    r = warpose.infer(pts, "spider", budget=2e7, population=16, device="cpu", seed=0)
    assert r.n_points == 300_000 and np.isfinite(r.fitness) and r.evals <= 2e7


def test_a_batch_larger_than_memory_is_split_into_chunks(monkeypatch):
    dev = resolve_device("cpu")
    skel = load_skeleton("spider")
    cfg = SearchConfig(population=16)
    one = api.search_bytes(skel, cfg, 2000, dev)
    monkeypatch.setattr(memory, "available_bytes", lambda device: int(2.5 * one / 0.7))
    assert api.plan_chunks(skel, cfg, [2000] * 5, dev) == [(0, 2), (2, 4), (4, 5)]
    clouds = [_cloud(2000, seed=s) for s in range(5)]
    chunked = warpose.infer_batch(clouds, "spider", budget=4e5, population=16, device="cpu", seed=1)
    assert len(chunked) == 5 and all(np.isfinite(r.fitness) for r in chunked)
    assert all(r.evals <= 4e5 for r in chunked)
    monkeypatch.undo()
    whole = warpose.infer_batch(clouds, "spider", budget=4e5, population=16, device="cpu", seed=1)
    for a, b in zip(chunked, whole):  # results do not depend on how a batch is cut
        np.testing.assert_array_equal(a.genome, b.genome)


def test_an_image_too_large_for_the_device_is_refused_naming_its_memory(monkeypatch):
    monkeypatch.setattr(memory, "available_bytes", lambda device: 1000)
    with pytest.raises(OptionError, match=r"needs [0-9.]+ MiB of device memory"):
        warpose.infer(_cloud(5000), "spider", budget=4e5, population=16, device="cpu")
