"""The one door to the search (issue 25): :func:`warpose.api.search_clouds` and its chunk-at-a-time
form :func:`warpose.api.search_chunks` validate the clouds, plan the device's memory once, search
each chunk and build every result; ``infer_batch``, the tracker and ``jobs.run_inputs`` walk
through it (the search is started nowhere else)."""

from __future__ import annotations

import numpy as np
import pytest

import warpose
import warpose.api as api
from warpose import memory
from warpose.camera import Intrinsics
from warpose.errors import InputError, OptionError
from warpose.jobs import Input, run_inputs
from warpose.search import SearchConfig
from warpose.skeleton import load_skeleton
from warpose.synth_sequence import SequenceSpec, render_sequence
from warpose.track import TrackConfig, track

SMALL = Intrinsics.from_fov(80, 60, 57.0, 48.0)
CFG = SearchConfig(population=16, seed=0, budget=1e5)
SKEL = load_skeleton("spider")


@pytest.fixture(scope="module")
def clouds():
    seq = render_sequence("spider", SequenceSpec(frames=3, motion=0.1), seed=1, intrinsics=SMALL)
    return [np.asarray(p) for p in seq.points]


@pytest.fixture
def searches(monkeypatch):
    """The batch size of every search the engine starts (the door's run_search)."""
    seen: list[int] = []
    real = api.run_search

    def spy(skel, clouds, *args, **kwargs):
        seen.append(len(clouds))
        return real(skel, clouds, *args, **kwargs)

    monkeypatch.setattr(api, "run_search", spy)
    return seen


def _fit(monkeypatch, counts_that_fit: float, n_points: int) -> None:
    """A device whose usable memory holds ``counts_that_fit`` searches of ``n_points`` points."""
    need = memory.search_bytes(SKEL, CFG, n_points, None)
    monkeypatch.setattr(memory, "available_bytes", lambda device: int(counts_that_fit * need / memory.FRACTION))


def _too_large(cloud, counts_that_fit: float, n_points: int) -> np.ndarray:
    """``cloud`` repeated until one search of it needs more than ``counts_that_fit`` searches
    of ``n_points`` points (the fixed part of a search grows with its settings, not its cloud)."""
    need = memory.search_bytes(SKEL, CFG, n_points, None)
    k = 2
    while memory.search_bytes(SKEL, CFG, k * len(cloud), None) <= 1.2 * counts_that_fit * need:
        k *= 2
    return np.concatenate([cloud] * k)


def test_the_memory_plan_leaves_out_an_image_too_large_and_goes_on(monkeypatch):
    _fit(monkeypatch, 2.5, 200)
    plan, big, free = memory.plan_search(SKEL, CFG, [200, 200, 200, 90_000, 200, 200], "cpu")
    need = memory.search_bytes(SKEL, CFG, 90_000, None)
    assert plan == [[0, 1], [2, 4], [5]] and big == {3: need} and need > free  # left out, the chunk goes on
    assert memory.plan_chunks(SKEL, CFG, [200] * 5, "cpu") == [(0, 2), (2, 4), (4, 5)]
    with pytest.raises(OptionError, match=r"^image 3 \(90000 points\) needs [0-9.]+ MiB of device memory"):
        memory.plan_chunks(SKEL, CFG, [200, 200, 200, 90_000], "cpu")


def test_a_job_isolates_a_bad_cloud_and_one_too_large_before_any_search(monkeypatch, clouds, searches):
    """isolate: the clouds refused come first, each alone, and the others are searched as if
    they were alone (their results equal those of a door call of their own)."""
    bad = clouds[1].copy()
    bad[3] = np.nan
    big = _too_large(clouds[2], 3.0, len(clouds[0]))
    _fit(monkeypatch, 3.0, len(clouds[0]))
    got = list(api.search_chunks(SKEL, [clouds[0], bad, big, clouds[2]], CFG, "cpu", isolate=True,
                                 sources=["a", "bad", "big", "b"]))
    assert [c.indices for c in got] == [[1], [2], [0, 3]] and [c.refused for c in got] == [True, True, False]
    assert isinstance(got[0].error, InputError) and str(got[0].error).startswith("bad: ")
    assert isinstance(got[1].error, OptionError) and str(got[1].error).startswith(f"{len(big)} points need")
    assert searches == [2]  # one search, of the two clouds that can be searched
    alone = api.search_clouds(SKEL, [clouds[2]], CFG, "cpu", sources=["b"])
    np.testing.assert_array_equal(got[2].found[1].result.genome, alone[0].result.genome)
    assert [f.result.source for f in got[2].found] == ["a", "b"]


def test_without_isolate_a_cloud_too_large_is_refused_before_any_search(monkeypatch, clouds, searches):
    _fit(monkeypatch, 3.0, len(clouds[0]))
    big = _too_large(clouds[2], 3.0, len(clouds[0]))
    with pytest.raises(OptionError, match=rf"^image 1 \({len(big)} points\) needs"):
        api.search_clouds(SKEL, [clouds[0], big], CFG, "cpu")
    assert searches == []
    bad = clouds[1][:3]
    with pytest.raises(InputError, match="^cloud 1: 3 points, fewer than"):
        warpose.infer_batch([clouds[0], bad], "spider", config=CFG, device="cpu")
    assert searches == []


def test_the_door_keeps_the_final_population_when_asked(clouds):
    kept = api.search_clouds(SKEL, clouds[:2], CFG, "cpu", keep_population=True)
    G, P = SKEL.n_genome, CFG.population
    for f in kept:
        assert f.population.shape == (P, G) and f.population_age.shape == (P,) and f.population_fitness.shape == (P,)
        assert f.population_age.dtype == np.int64 and f.searched.name == "spider"
    plain = api.search_clouds(SKEL, clouds[:2], CFG, "cpu")
    assert all(f.population is None for f in plain)
    for a, b in zip(kept, plain):  # keeping the population changes no result
        np.testing.assert_array_equal(a.result.genome, b.result.genome)
        assert a.result.fitness == b.result.fitness and a.result.evals == b.result.evals


def test_infer_the_tracker_and_jobs_all_search_through_the_door(clouds, searches, tmp_path):
    warpose.infer(clouds[0], "spider", config=CFG, device="cpu")
    assert searches == [1]
    cfg = TrackConfig(search=SearchConfig(population=16, seed=0), budget=1e5, full_budget=2e5)
    frames = list(track(clouds[:2], "spider", config=cfg, device="cpu"))
    assert [f.mode for f in frames] == ["start", "track"] and len(searches) >= 3  # the first frame, the tracked one
    before = len(searches)
    jobs = list(run_inputs([Input.cloud("x", clouds[0])], SKEL, CFG, None, device="cpu"))
    assert jobs[0].status == "done" and len(searches) == before + 1


def test_a_job_plans_the_devices_memory_once_a_batch(monkeypatch, clouds):
    calls = []
    real = memory.available_bytes
    monkeypatch.setattr(memory, "available_bytes", lambda device: calls.append(1) or real(device))
    got = list(run_inputs([Input.cloud(f"c{i}", c) for i, c in enumerate(clouds[:2])], SKEL, CFG, None,
                          device="cpu", batch_size=2))
    assert [j.status for j in got] == ["done", "done"]
    assert len(calls) == 1  # one plan: not a check of its own in jobs, a plan there and another in infer_batch


def test_starts_for_another_number_of_clouds_are_one_option_error(clouds, searches):
    P, G = CFG.population, SKEL.n_genome
    two = clouds[:2]
    with pytest.raises(OptionError, match=r"^initial population has shape \(1, 16, \d+\); this search needs"):
        api.search_clouds(SKEL, two, CFG, "cpu", initial=np.zeros((1, P, G)))
    with pytest.raises(OptionError, match=r"^initial ages has shape \(3, 16\)"):
        api.search_clouds(SKEL, two, CFG, "cpu", initial=np.zeros((2, P, G)), initial_age=np.zeros((3, P)))
    with pytest.raises(OptionError, match=r"^initial elite has shape \(1, \d+\)"):
        api.search_clouds(SKEL, two, CFG, "cpu", initial_elite=np.zeros((1, G)))
    assert searches == []
