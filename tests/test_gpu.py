"""CUDA-only behaviour of the device-resident search: replayed CUDA graphs give exactly what
eager launches give, the block size changes nothing but rounding, and the GPU agrees with the
CPU on what a kernel computes. Skipped where no CUDA device exists (the CPU machine and CI);
run on the GPU machine with ``python -m pytest tests/test_gpu.py``."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from warpose.search import Search, SearchConfig, run_search
from warpose.search.launch import LaunchPolicy
from warpose.search.harness import KernelHarness
from warpose.skeleton import load_skeleton
from warpose.synth import surface_points

wp.init()
pytestmark = pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")


def _clouds(skel, sizes, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for n in sizes:
        g = skel.random_genomes(rng, 1)[0]
        g[0:3] = (0.0, 2.5, 0.0)
        out.append(surface_points(skel.pose(g), n, rng))
    return out


@pytest.mark.parametrize("variant", ["CEV", "REV", "CHV"])
def test_graph_replay_equals_eager_launches(variant):
    """The same search with every generation launched eagerly and replayed from captured
    CUDA graphs gives the identical genomes, fitness, history and evaluation counts."""
    skel = load_skeleton("humanoid")
    clouds = _clouds(skel, [3000, 5000])
    cfg = SearchConfig(variant=variant, budget=3e6, population=32, seed=3)
    eager = Search(skel, clouds, cfg, "cuda:0", policy=LaunchPolicy("cuda:0", use_graphs=False)).run()
    graphs = Search(skel, clouds, cfg, "cuda:0", policy=LaunchPolicy("cuda:0", use_graphs=True))
    replayed = graphs.run()
    assert graphs.policy._graphs, "no graph was captured"
    np.testing.assert_array_equal(eager.genome, replayed.genome)
    np.testing.assert_array_equal(eager.fitness, replayed.fitness)
    np.testing.assert_array_equal(eager.evals, replayed.evals)
    assert eager.history == replayed.history


def test_batch_independence_on_cuda():
    """An image alone and in a batch of 5 gives the identical result on the GPU too."""
    skel = load_skeleton("spider")
    clouds = _clouds(skel, [800, 2000, 1200, 800, 3000], seed=2)
    cfg = SearchConfig(budget=2e6, population=32, seed=1)
    batch = run_search(skel, clouds, cfg, "cuda:0")
    for b in (0, 2, 4):
        alone = run_search(skel, [clouds[b]], cfg, "cuda:0")
        np.testing.assert_array_equal(alone.genome[0], batch.genome[b])


@pytest.mark.parametrize("block_dim", [32, 64, 128, 256])
def test_hill_climb_scores_the_same_at_every_block_size(block_dim):
    """Scoring (no steps) with blocks of 32 to 256 threads gives the same fitness as the CPU
    (one thread per block) to float32 rounding."""
    skel = load_skeleton("humanoid")
    clouds = _clouds(skel, [4000, 2500])
    rng = np.random.default_rng(5)
    M, K = 64, 64
    g = np.stack([skel.random_genomes(rng, M, c) for c in clouds])
    sub = np.stack([rng.integers(0, len(c), size=K) for c in clouds]).astype(np.int32)
    got = {}
    for dev, bd in (("cpu", None), ("cuda:0", block_dim)):
        sc = KernelHarness(skel, clouds, dev, M, block_dim=bd)
        sc.upload(g)
        got[dev] = sc.hill_climb(M, sub, 0)[1]
    np.testing.assert_allclose(got["cuda:0"], got["cpu"], rtol=2e-5, atol=2e-6)


def test_a_long_climb_on_cuda_never_lowers_fitness_and_reports_a_fresh_evaluation():
    skel = load_skeleton("humanoid")
    clouds = _clouds(skel, [3000])
    rng = np.random.default_rng(7)
    M, K = 513, 64
    sc = KernelHarness(skel, clouds, "cuda:0", M)
    g = np.stack([skel.random_genomes(rng, M, c) for c in clouds])
    sc.upload(g)
    sub = rng.integers(0, 3000, size=(1, K)).astype(np.int32)
    before = sc.score_subsets(M, sub[:, None, :])[:, :, 0]
    _, fit = sc.hill_climb(M, sub, 40)
    assert np.all(fit >= before - 1e-6)
    np.testing.assert_allclose(fit, sc.score_subsets(M, sub[:, None, :])[:, :, 0], rtol=2e-5, atol=2e-6)
