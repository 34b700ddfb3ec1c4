"""Result files whose arrays do not fit their skeleton (issue 22): ``link_length`` one short,
``link_origin`` of 10^6 rows, a genome one slot short or long, ... are refused by the result
reader (:meth:`warpose.result.InferResult.from_dict`) with the field and both shapes, so
``export`` and ``eval`` (and every reader of results) refuse them in one line instead of a
broadcast ``ValueError`` or a silent score. Also ``infer_batch`` with ``sources`` (or
``streams``) of another length than the clouds, and the warning for a cloud whose extent is
implausible for its skeleton (not in meters).
"""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faultkit import FAST, SMALL, api_refuses, files_under, has, one_line_error, warpose_cli  # noqa: E402

from warpose.dataset import Truth  # noqa: E402
from warpose.errors import InputError, OptionError  # noqa: E402
from warpose.io import to_json, write_atomic, write_point_cloud  # noqa: E402
from warpose.record import PoseRecord  # noqa: E402
from warpose.result import InferResult  # noqa: E402
from warpose.skeleton import load_skeleton  # noqa: E402


@pytest.fixture(scope="module")
def skel():
    return load_skeleton("spider")


@pytest.fixture(scope="module")
def genome(skel):
    return skel.random_genomes(np.random.default_rng(3), 1)[0]


def _result(skel, genome) -> InferResult:
    return InferResult(**PoseRecord.fields_of(skel, genome), variant="CHV", seed=0, device="cpu", fitness=0.5,
                       evals=100, history=[(100, 0.5)], generations=1, seconds=0.1, n_points=50, sigma=0.01,
                       hypotheses=[{"genome": genome.tolist(), "fitness": 0.6}])


def _cut(d: dict, key: str) -> dict:
    d[key] = d[key][:-1]
    return d


def _grow(d: dict, key: str) -> dict:
    d[key] = list(d[key]) + [0.5]
    return d


#: name -> (change to a good result's dict, words the refusal must hold)
BAD = {
    "link_length one short": (lambda d: _cut(d, "link_length"), ["'link_length'", "(7,)", "(8,)"]),
    "link_origin 10^6 rows": (lambda d: {**d, "link_origin": [[0.0, 0.0, 0.0]] * 10**6},
                              ["'link_origin'", "(1000000, 3)", "(8, 3)"]),
    "link_rotation 3 wide": (lambda d: {**d, "link_rotation": [r[:3] for r in d["link_rotation"]]},
                             ["'link_rotation'", "(8, 3)", "(8, 4)"]),
    "link_radius a matrix": (lambda d: {**d, "link_radius": [d["link_radius"]]}, ["'link_radius'", "(1, 8)", "(8,)"]),
    "joint_positions one short": (lambda d: _cut(d, "joint_positions"), ["'joint_positions'", "(8, 3)", "(9, 3)"]),
    "joint_names one short": (lambda d: _cut(d, "joint_names"), ["'joint_names'", "8 names", "9"]),
    "genome one short": (lambda d: _cut(d, "genome"), ["'genome'", "slots", "spider"]),
    "genome one long": (lambda d: _grow(d, "genome"), ["'genome'", "slots", "spider"]),
    "genome a scalar": (lambda d: {**d, "genome": 0.5}, ["'genome'", "()", "G >= 7"]),
    "links of another skeleton": (lambda d: {**d, "link_names": [n + "x" for n in d["link_names"]]},
                                  ["'link_names'", "not the links", "spider"]),
    "a hypothesis genome one short": (lambda d: {**d, "hypotheses": [{"genome": d["genome"][:-1], "fitness": 1.0}]},
                                      ["'hypotheses' [0]", "genome"]),
    "skeleton_def broken": (lambda d: {**d, "skeleton_def": {"name": "x", "links": "no"}}, ["skeleton_def"]),
}


def _bad_dict(skel, genome, case: str) -> dict:
    d = copy.deepcopy(_result(skel, genome).to_dict())
    return BAD[case][0](d)


@pytest.mark.parametrize("case", sorted(BAD))
def test_the_result_reader_refuses_arrays_that_do_not_fit_the_skeleton(tmp_path, skel, genome, case):
    d = _bad_dict(skel, genome, case)
    api_refuses(InputError, InferResult.from_dict, d, source="bad.json", names=["bad.json", *BAD[case][1]])
    p = tmp_path / "bad_result.json"
    p.write_text(json.dumps(d))
    api_refuses(InputError, InferResult.load, p, names=["bad_result.json", *BAD[case][1]])


def test_a_good_result_reads_back_and_one_without_a_skeleton_is_checked_against_its_links(tmp_path, skel, genome):
    r = _result(skel, genome)
    back = InferResult.load(r.save(tmp_path / "r_result.json"))
    np.testing.assert_allclose(back.genome, r.genome)
    d = r.to_dict()
    d.pop("skeleton_def")
    d["skeleton"] = "my-own"  # neither a definition nor a preset: only the shapes among its own fields
    assert InferResult.from_dict(d).skeleton == "my-own"
    api_refuses(InputError, InferResult.from_dict, _cut(d, "link_length"), names=["'link_length'"])
    d = r.to_dict()
    d.pop("skeleton_def")  # a preset's name: checked against the preset
    api_refuses(InputError, InferResult.from_dict, _cut(d, "genome"), names=["'genome'", "spider", str(skel.n_genome)])


@pytest.fixture(scope="module")
def data(tmp_path_factory, skel, genome):
    """A one-image data set written by hand (truth of ``genome`` and a cloud on its capsules)."""
    d = tmp_path_factory.mktemp("data")
    t = Truth(**PoseRecord.fields_of(skel, genome), intrinsics=SMALL, index=0, cloud_file="0000_cloud.ply",
              depth_file="0000_depth.png", n_points=400)
    pose = skel.pose(genome)
    a, b = pose.segments()
    rng = np.random.default_rng(0)
    k = rng.integers(0, len(a), 400)
    pts = a[k] + (b[k] - a[k]) * rng.random((400, 1)) + rng.normal(scale=0.01, size=(400, 3))
    write_point_cloud(d / "0000_cloud.ply", pts)
    write_atomic(d / "0000_truth.json", to_json(t.to_dict()))
    return d


@pytest.mark.parametrize("case", ["link_length one short", "genome one short", "genome one long"])
def test_export_and_eval_refuse_in_one_line(tmp_path, skel, genome, data, case):
    from warpose import metrics

    good = tmp_path / "0000_result.json"
    _result(skel, genome).save(good)
    assert len(metrics.evaluate_paths([good], data)) == 1  # the good one scores
    bad = tmp_path / "bad" / "0000_result.json"
    bad.parent.mkdir()
    bad.write_text(json.dumps(_bad_dict(skel, genome, case)))
    names = ["0000_result.json", *BAD[case][1]]
    api_refuses(InputError, metrics.evaluate_paths, [bad], data, names=names)
    one_line_error(warpose_cli("eval", bad, "--data", data), names)
    out = tmp_path / "o.usda"
    one_line_error(warpose_cli("export", bad, "--out", out), names)
    assert not out.exists() and files_under(tmp_path / "bad") == ["0000_result.json"]


def test_export_of_a_result_with_a_million_link_origins_is_one_line(tmp_path, skel, genome):
    bad = tmp_path / "big_result.json"
    bad.write_text(json.dumps(_bad_dict(skel, genome, "link_origin 10^6 rows")))
    out = tmp_path / "o.usda"
    one_line_error(warpose_cli("export", bad, "--out", out), ["big_result.json", *BAD["link_origin 10^6 rows"][1]])
    assert not out.exists()


def test_eval_of_a_track_refuses_a_frame_that_does_not_fit(tmp_path, skel, genome, data):
    from warpose import metrics

    d = _bad_dict(skel, genome, "genome one long")
    d["track"] = {"frame": 0, "mode": "start"}
    jl = tmp_path / "track.jsonl"
    jl.write_text(json.dumps(d) + "\n")
    api_refuses(InputError, metrics.evaluate_track, jl, data, names=["track.jsonl:1", "'genome'", "slots"])
    one_line_error(warpose_cli("eval", jl, "--data", data), ["track.jsonl:1", "'genome'"])


# --------------------------------------------------------------------------- infer_batch sources

@pytest.mark.parametrize("n", [0, 1, 3])
def test_infer_batch_refuses_sources_of_another_length(n):
    import warpose

    clouds = [np.random.default_rng(i).normal(size=(300, 3)) for i in range(2)]
    api_refuses(OptionError, warpose.infer_batch, clouds, "spider", sources=[f"s{i}" for i in range(n)],
                budget=1e4, population=16, device="cpu", names=["sources", f"{n} name", "2 cloud"])
    api_refuses(OptionError, warpose.infer_batch, clouds, "spider", streams=list(range(n)), budget=1e4,
                population=16, device="cpu", names=["streams", f"({n},)", "2 cloud"])


@pytest.mark.parametrize("bad", [1 << 32, (1 << 40) + 3, -1, 2.5, True])
def test_infer_batch_refuses_a_stream_number_the_keys_cannot_tell_apart(bad):
    """The stream keys hash 32 bits (:func:`warpose.search.streams.image_keys`): 2**40 + 3 would
    draw what stream 3 draws, so a stream outside [0, 2**32), or not an integer, is refused."""
    import warpose

    clouds = [np.random.default_rng(i).normal(size=(300, 3)) for i in range(2)]
    api_refuses(OptionError, warpose.infer_batch, clouds, "spider", streams=[0, bad], budget=1e4,
                population=16, device="cpu", names=["streams", repr(bad), "2**32"])


def test_infer_batch_refuses_a_string_as_sources():
    import warpose

    clouds = [np.random.default_rng(i).normal(size=(300, 3)) for i in range(2)]
    api_refuses(OptionError, warpose.infer_batch, clouds, "spider", sources="ab", budget=1e4, population=16,
                device="cpu", names=["sources", "str"])


# --------------------------------------------------------------------------- implausible cloud scale

def test_the_scale_warning_measure(skel):
    from warpose.jobs.inputs import cloud_scale_warning

    pts = np.random.default_rng(0).normal(scale=0.3, size=(500, 3))
    assert cloud_scale_warning(pts, skel, "c") is None
    assert cloud_scale_warning(pts * 5, skel, "c") is None  # a room around it is plausible
    w = cloud_scale_warning(pts * 1e20, skel, "big.npy")
    assert w.startswith("warpose: warning: big.npy:") and "larger" in w and "meters" in w and "\n" not in w
    w = cloud_scale_warning(pts * 1000, skel, "mm.npy")  # millimetres read as meters
    assert w is not None and "larger" in w
    w = cloud_scale_warning(pts * 1e-4, skel, "tiny.npy")
    assert w is not None and "smaller" in w
    assert cloud_scale_warning(np.tile([[0.1, 2.0, 0.3]], (50, 1)), skel, "same.npy") is None  # refused as degenerate


@pytest.mark.parametrize("scale,warned", [(1.0, False), (1e20, True), (1000.0, True), (1e-4, True)])
def test_infer_warns_once_of_a_cloud_not_in_meters(tmp_path, data, scale, warned):
    from warpose.io import read_point_cloud

    pts = read_point_cloud(data / "0000_cloud.ply") * scale
    cloud = tmp_path / "c.npy"
    np.save(cloud, pts)
    out = tmp_path / "out"
    proc = warpose_cli("infer", cloud, *FAST, "--no-picture", "--no-usd", "--out", out)
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("warpose: warning:")]
    if warned:
        assert len(lines) == 1, proc.stderr
        has(lines[0], ["c.npy", "spider", "meters"])
    else:
        assert lines == [], proc.stderr
    assert (out / "c_result.json").is_file()
