"""The drifts of issue 25 between the tracker's search and ``infer``'s, each pinned at its root.

* CEL's linear model is made by the search alone (``search.model.make_model``): a tracked CEL
  search runs on the skeleton an inferred one runs on, and both record it the same way;
* every result is built by one function (:func:`warpose.api.search_result`): a tracked frame's
  result carries the fields an inferred one carries (``predictor_usage`` among them);
* a variant that does not search (Static) is refused by :class:`~warpose.track.TrackConfig`
  itself: the library and ``warpose track`` give the same one-line :class:`OptionError`.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

import warpose
import warpose.search.run as search_run
from faultkit import api_refuses, files_under, one_line_error, warpose_cli
from warpose.api import infer
from warpose.camera import Intrinsics
from warpose.errors import OptionError
from warpose.result import InferResult
from warpose.search import SearchConfig
from warpose.synth_sequence import SequenceSpec, render_sequence
from warpose.track import TrackConfig, Tracker, track, track_batch

SMALL = Intrinsics.from_fov(80, 60, 57.0, 48.0)
KW = dict(population=16, seed=0)
BUDGET = 3e5


@pytest.fixture(scope="module")
def clouds():
    """Two frames of a synthetic spider recording (the first a full search, the second tracked)."""
    seq = render_sequence("spider", SequenceSpec(frames=2, motion=0.1), seed=1, intrinsics=SMALL)
    return list(seq.points)


@pytest.fixture(scope="module")
def cel(clouds):
    """(skeleton names the searches' models were made with: tracked, inferred; the tracked
    frames; the inferred result) for CEL."""
    seen: list[str] = []
    real = search_run.make_model

    def spy(*args, **kwargs):
        model = real(*args, **kwargs)
        seen.append(model.skeleton.name)
        return model

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(search_run, "make_model", spy)
        cfg = TrackConfig(search=SearchConfig(variant="CEL", **KW), budget=BUDGET, full_budget=BUDGET)
        frames = list(track(clouds, "spider", config=cfg, device="cpu"))
        n_tracked = len(seen)
        inferred = infer(clouds[0], "spider", variant="CEL", budget=BUDGET, device="cpu", **KW)
    return seen[:n_tracked], seen[n_tracked:], frames, inferred


def test_a_tracked_cel_search_runs_on_the_skeleton_that_infer_records(cel):
    tracked, inferred_models, frames, inferred = cel
    assert [f.mode for f in frames] == ["start", "track"]
    assert tracked and inferred_models == ["spider-linear"]
    assert set(tracked) == {"spider-linear"}, tracked  # not "spider-linear-linear": the rule is applied once
    for f in frames:
        r = f.result
        assert r.skeleton == inferred.skeleton == "spider"  # the name as given, in both
        assert r.skeleton_def == inferred.skeleton_def  # the model searched (the linear one), in both
        assert r.skeleton_def["name"] == "spider-linear" and np.all(r.link_radius == 0.0)


def _filled(result) -> set[str]:
    return {f.name for f in fields(result) if getattr(result, f.name) is not None}


def test_a_tracked_frame_result_carries_the_fields_of_an_inferred_one(cel, clouds):
    _, _, frames, inferred = cel
    assert "predictor_usage" in _filled(inferred)
    for f in frames:
        r = f.result
        assert type(r) is InferResult
        assert _filled(r) == _filled(inferred), _filled(r) ^ _filled(inferred)
        assert np.shape(r.predictor_usage) == (r.n_points,) and np.sum(r.predictor_usage) > 0
        d = f.to_dict()
        assert set(d) - {"track"} == set(inferred.to_dict())  # the same result file, plus the track record


def test_a_tracked_cev_frame_and_an_inferred_one_have_the_same_fields(clouds):
    """The same on the default variant (no linear model involved): every field an inferred
    result fills, a tracked frame's result fills, and no other."""
    cfg = TrackConfig(search=SearchConfig(**KW), budget=BUDGET, full_budget=BUDGET)
    frames = list(track(clouds, "spider", config=cfg, device="cpu"))
    inferred = infer(clouds[1], "spider", budget=BUDGET, device="cpu", **KW)
    assert [f.mode for f in frames] == ["start", "track"]
    for f in frames:
        assert _filled(f.result) == _filled(inferred), _filled(f.result) ^ _filled(inferred)
        assert set(f.to_dict()) - {"track"} == set(inferred.to_dict())


def test_track_with_static_is_the_librarys_one_line_option_error(clouds):
    names = ["Static", "cannot track", "CEV"]
    msg = api_refuses(OptionError, warpose.track, clouds, "spider", variant="Static", device="cpu", names=names)
    assert "\n" not in msg
    static = SearchConfig(variant="Static")
    assert api_refuses(OptionError, TrackConfig(search=static).validate, names=names) == msg
    assert api_refuses(OptionError, Tracker, "spider", TrackConfig(search=static), device="cpu", names=names) == msg
    assert api_refuses(OptionError, track_batch, [clouds], "spider", config=TrackConfig(search=static),
                       device="cpu", names=names) == msg
    # an override that is no setting at all is an OptionError too, not a TypeError
    api_refuses(OptionError, track, clouds, "spider", varient="CEV", device="cpu", names=["varient"])


def test_warpose_track_static_says_the_same_in_one_line(tmp_path, clouds):
    msg = str(pytest.raises(OptionError, TrackConfig(search=SearchConfig(variant="Static")).validate).value)
    out = tmp_path / "out"
    proc = warpose_cli("track", tmp_path / "missing.npy", "--variant", "Static", "--skeleton", "spider",
                       "--device", "cpu", "--out", out, cwd=tmp_path)
    line = one_line_error(proc, names=["Static", "cannot track"])
    assert line == f"warpose: error: {msg}"
    assert files_under(tmp_path) == []


def test_warpose_track_takes_every_default_from_track_config(monkeypatch):
    """``warpose track`` repeats none of the tracker's defaults, its search's included: with
    other defaults in ``TrackConfig`` the options left out give exactly those."""
    import warpose.cli.track as cli_track
    from warpose.cli import build_parser

    args = build_parser().parse_args(["track", "x"])
    assert cli_track.track_config(args) == TrackConfig().validate()
    other = TrackConfig(search=SearchConfig(variant="REV", population=48, seed=9, hill_climb_steps=3),
                        fresh_fraction=0.2, loss_factor=2.0, loss_window=7, loss_mad=3.0, loss_floor=2e-3,
                        loss_frames=4, probe_budget=0.0, reinit_cloud_starts=0.5, temporal_weight=0.5,
                        temporal_candidates=8, track_steps=5, budget=2e6, full_budget=3e7)
    monkeypatch.setattr(cli_track, "TRACK", other)
    args = build_parser().parse_args(["track", "x"])
    assert cli_track.track_config(args) == other.validate()
    assert args.usd_points == cli_track.USD_POINTS  # run_track's own default
    # an option given still wins over the default
    args = build_parser().parse_args(["track", "x", "--population", "20", "--loss-window", "3"])
    got = cli_track.track_config(args)
    assert (got.search.population, got.loss_window, got.search.seed) == (20, 3, 9)
