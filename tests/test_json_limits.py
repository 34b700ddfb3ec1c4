"""JSON nested 200,000 deep, or larger than warpose reads, to every JSON reader (issue 22): one
clean :class:`~warpose.errors.InputError` (or OptionError for an option), refused before the
parser sees the text, and never a ``RecursionError``.

Every reader goes through :mod:`warpose.strict_json`, whose depth check is a linear scan that
never recurses. The tests that hand deep text to a reader in Python run in a child pytest of
their own (``in_subprocess``, tests/conftest.py): should a reader reach the parser's recursion
limit, the ``RecursionError`` deep in C leaves that process, not the suite's, broken (issue 26).
What they bound is work, not time: :func:`_refused_fast` checks that the parser never got a
value nested deeper than the limit, nor a text larger than it.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faultkit import SMALL, files_under, has, one_line_error, warpose_cli  # noqa: E402

from warpose import strict_json  # noqa: E402
from warpose.camera import load_intrinsics  # noqa: E402
from warpose.dataset import check_dataset, load_truth  # noqa: E402
from warpose.errors import InputError, OptionError, WarposeError  # noqa: E402
from warpose.io import loads_json, read_json, read_json_lines  # noqa: E402
from warpose.jobs import RUN_MANIFEST, check_manifest  # noqa: E402
from warpose.result import InferResult, read_track  # noqa: E402
from warpose.strict_json import MAX_JSON_BYTES, MAX_JSON_DEPTH, MAX_JSON_LINES_BYTES, json_depth  # noqa: E402

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

DEEP = 200_000


def _depth_reference(v) -> int:
    """The nesting depth of a parsed JSON value, without recursion."""
    best, stack = 0, [(v, 1)]
    while stack:
        x, d = stack.pop()
        if isinstance(x, (list, dict)):
            best = max(best, d)
            stack.extend((y, d + 1) for y in (x.values() if isinstance(x, dict) else x))
    return best


_leaf = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=False, allow_infinity=False),
                  st.text(alphabet='[]{}"\\ab,:\n\u00e9', max_size=8))
_values = st.recursive(_leaf, lambda kids: st.lists(kids, max_size=4) | st.dictionaries(
    st.text(alphabet='[]{}"\\k', max_size=4), kids, max_size=4), max_leaves=30)


@settings(max_examples=200, deadline=None)
@given(_values, st.sampled_from([None, 1]))
def test_the_depth_scan_counts_brackets_outside_strings(v, indent):
    text = json.dumps(v, indent=indent, ensure_ascii=False)
    assert json_depth(text) == _depth_reference(v)
    assert json_depth(text.encode()) == _depth_reference(v)
    assert loads_json(text) == v or v != v


def _deep(depth: int, kind: str) -> str:
    """A value nested ``depth`` deep: arrays, objects, or a mix with strings holding brackets."""
    if kind == "arrays":
        return "[" * depth + "]" * depth
    if kind == "objects":
        return '{"a":' * depth + "1" + "}" * depth
    if kind == "open":  # cut off: never closed
        return '[{"x":' * (depth // 2)
    return '[{"s": "]]}}\\"[", "k":' * (depth // 2) + "0" + "}]" * (depth // 2)


# --------------------------------------------------------------------------- every reader

def _result_text(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "x_result.json"
    p.write_text(text)
    return p


def _readers(tmp_path: Path):
    """(name, callable(text) -> None) of every JSON reader, each through its public function:
    the callable writes ``text`` where the reader looks for it, then calls the reader."""
    from warpose import metrics, view
    from warpose.usd import export_results

    data = tmp_path / "data"
    data.mkdir(exist_ok=True)

    def result(t):
        InferResult.load(_result_text(tmp_path, t))

    def export(t):
        export_results([_result_text(tmp_path, t)], tmp_path / "o.usda")

    def evaluate(t):
        metrics.evaluate_paths([_result_text(tmp_path, t)], data)

    def view_file(t):
        view.load_frames(_result_text(tmp_path, t))

    def view_jsonl(t):
        p = tmp_path / "v.jsonl"
        p.write_text(t + "\n")
        view.load_frames(p)

    def intrinsics(t):
        p = tmp_path / "intr.json"
        p.write_text(t)
        load_intrinsics(p)

    def truth(t):
        p = tmp_path / "0000_truth.json"
        p.write_text(t)
        load_truth(p)

    def track_jsonl(t):
        p = tmp_path / "track.jsonl"
        p.write_text(t + "\n")
        read_track(p)

    def eval_track(t):
        p = tmp_path / "track.jsonl"
        p.write_text(t + "\n")
        metrics.evaluate_track(p, data)

    def dataset_json(t):
        d = tmp_path / "ds"
        d.mkdir(exist_ok=True)
        (d / "dataset.json").write_text(t)
        check_dataset(d)

    def manifest(t):
        d = tmp_path / "run"
        d.mkdir(exist_ok=True)
        (d / RUN_MANIFEST).write_text(t)
        check_manifest(d, {"skeleton": "spider"}, force=False)

    return [("result", result), ("export", export), ("eval", evaluate), ("view", view_file),
            ("view-jsonl", view_jsonl), ("intrinsics", intrinsics), ("truth", truth), ("track.jsonl", track_jsonl),
            ("eval-track", eval_track), ("dataset.json", dataset_json), ("run-record", manifest)]


class _ParserWatch:
    """``json.loads`` and ``json.load`` watched while the block runs: what the parser was handed
    (its depth by the scan, its size), so a test can say it never saw a value too deep or too
    large (the work a refusal does, in place of a wall-clock limit)."""

    def __init__(self, mp):
        self.depths, self.sizes = [], []
        real_loads = json.loads

        def loads(s, *a, **k):
            b = s.encode("utf-8", "surrogatepass") if isinstance(s, str) else bytes(s)
            self.depths.append(json_depth(b))
            self.sizes.append(len(b))
            return real_loads(s, *a, **k)

        def load(fp, *a, **k):
            return loads(fp.read(), *a, **k)

        mp.setattr(json, "loads", loads)
        mp.setattr(json, "load", load)


def _refused_fast(fn, text: str, *names) -> str:
    """``fn(text)`` refuses with one clean InputError (or OptionError) naming ``names``, and the
    JSON parser never got a value nested deeper than MAX_JSON_DEPTH nor a text over the limit."""
    with pytest.MonkeyPatch.context() as mp:
        watch = _ParserWatch(mp)
        with pytest.raises(WarposeError) as ei:
            fn(text)
    assert isinstance(ei.value, (InputError, OptionError)), repr(ei.value)
    assert all(d <= MAX_JSON_DEPTH for d in watch.depths), f"the parser got a value {max(watch.depths)} deep"
    assert all(n <= strict_json.MAX_JSON_BYTES for n in watch.sizes), f"the parser got {max(watch.sizes)} bytes"
    msg = str(ei.value)
    assert "\n" not in msg and "Recursion" not in msg
    has(msg, names)
    return msg


@pytest.mark.in_subprocess
@pytest.mark.parametrize("kind", ["arrays", "objects", "mixed"])
def test_200000_deep_json_is_refused_by_every_reader(tmp_path, kind):
    text = _deep(DEEP, kind)
    for name, fn in _readers(tmp_path):
        _refused_fast(fn, text, "nested", str(MAX_JSON_DEPTH))


_deep_text = st.builds(_deep, st.integers(MAX_JSON_DEPTH + 1, 300_000), st.sampled_from(["arrays", "objects", "open",
                                                                                           "mixed"]))
_big_text = st.builds(lambda v, n: json.dumps([v] * n), _values, st.integers(200, 400))


@pytest.mark.in_subprocess
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(data=st.data())
def test_random_nested_or_oversized_json_to_every_reader_is_one_clean_error_before_parsing(tmp_path, data):
    readers = _readers(tmp_path)
    name, fn = readers[data.draw(st.integers(0, len(readers) - 1), label="reader")]
    if data.draw(st.booleans(), label="oversized"):
        text = data.draw(_big_text, label="text")
        limit = max(16, len(text.encode()) - data.draw(st.integers(1, 100), label="short by"))
        with pytest.MonkeyPatch.context() as mp:  # a small limit, so the test writes small files
            mp.setattr(strict_json, "MAX_JSON_BYTES", limit)
            mp.setattr(strict_json, "MAX_JSON_LINES_BYTES", limit)
            _refused_fast(fn, text, "more than")
    else:
        _refused_fast(fn, data.draw(_deep_text, label="text"), "nested")


@pytest.mark.parametrize("which", ["result", "eval", "view", "intrinsics", "truth", "dataset.json", "run-record",
                                   "track.jsonl"])
def test_a_file_larger_than_the_limit_is_refused_before_it_is_read(tmp_path, which):
    """A sparse file one byte over the limit (64 MiB; a JSON-lines file 1 GiB): refused by its
    size, without reading it."""
    readers = dict(_readers(tmp_path))
    size = (MAX_JSON_LINES_BYTES if which == "track.jsonl" else MAX_JSON_BYTES) + 1
    real_write = Path.write_text

    def write_sparse(self, text, *a, **k):
        real_write(self, "[", *a, **k)
        os.truncate(self, size)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Path, "write_text", write_sparse)
        _refused_fast(readers[which], "[", "more than the", "MiB warpose reads")


def test_the_limits_are_far_above_warposes_own_files(tmp_path):
    """A result file (a skeleton definition inside) nests well within the depth limit."""
    from warpose.record import PoseRecord
    from warpose.skeleton import load_skeleton

    skel = load_skeleton("humanoid")
    r = InferResult(**PoseRecord.fields_of(skel, skel.random_genomes(np.random.default_rng(0), 1)[0]), variant="CHV",
                    seed=0, device="cpu", fitness=1.0, evals=1, history=[(1, 1.0)], generations=1, seconds=0.1,
                    n_points=10, sigma=0.01)
    p = r.save(tmp_path / "r_result.json")
    assert json_depth(p.read_text()) <= 8 < MAX_JSON_DEPTH
    assert InferResult.load(p).link_names == skel.link_names
    assert read_json(p, "result")["format"] == "warpose-result/1"


@pytest.mark.in_subprocess
def test_json_lines_refuse_a_deep_line_by_its_number(tmp_path):
    p = tmp_path / "t.jsonl"
    p.write_text('{"a": 1}\n' + "[" * DEEP + "\n")
    with pytest.raises(InputError, match=r"t\.jsonl:2: not JSON \(nested more than 64"):
        read_json_lines(p, "track")
    p.write_text('{"a": 1}\n' + "[" * DEEP)  # a cut-off last line is left out when asked
    assert read_json_lines(p, "track", complete_only=True) == [(1, {"a": 1})]


@pytest.mark.in_subprocess
def test_readers_that_only_look_ignore_a_deep_file(tmp_path):
    """The truth-skeleton warning of infer and a recording's frame rate read what they can and
    pass over a file they cannot read (as before), without an error."""
    from warpose.jobs import truth_skeleton_warnings
    from warpose.sequence import open_recording

    (tmp_path / "0000_truth.json").write_text("[" * DEEP)
    assert truth_skeleton_warnings([tmp_path / "0000_cloud.ply"], "spider") == []
    rec = tmp_path / "rec"
    rec.mkdir()
    from warpose.io import write_depth_png

    for i in range(2):
        write_depth_png(rec / f"{i:04d}_depth.png", np.full((SMALL.height, SMALL.width), 1.5))
    (rec / "dataset.json").write_text('{"sequence": ' * DEEP)
    assert open_recording(rec, intrinsics=SMALL).fps == 30.0


@pytest.mark.in_subprocess
def test_a_deep_track_record_is_refused_on_resume(tmp_path, monkeypatch):
    """track-run.json of a track folder nested 200,000 deep: run_track refuses it in words (and
    says --force) before any frame, leaving the folder as it was."""
    from warpose.jobs import track as wtrack
    from warpose.io import write_depth_png
    from warpose.jobs.track import run_track

    def no_frame(*a, **k):
        raise AssertionError("a frame was prepared or searched before the record was checked")

    monkeypatch.setattr(wtrack, "prepare_cloud", no_frame)
    monkeypatch.setattr(wtrack.Tracker, "step", no_frame)

    rec = tmp_path / "rec"
    rec.mkdir()
    for i in range(2):
        write_depth_png(rec / f"{i:04d}_depth.png", np.full((SMALL.height, SMALL.width), 1.5))
    out = tmp_path / "out"
    out.mkdir()
    (out / "track-run.json").write_text("[" * DEEP)
    before = files_under(out)
    with pytest.MonkeyPatch.context() as mp:
        watch = _ParserWatch(mp)
        with pytest.raises(InputError, match=r"track-run\.json: cannot read track record JSON \(nested more than 64.*--force"):
            run_track([rec], out, "spider", device="cpu", video=False, usd=False, plot=False, intrinsics=SMALL)
    assert all(d <= MAX_JSON_DEPTH for d in watch.depths)  # the parser never saw the record
    assert files_under(out) == before


# --------------------------------------------------------------------------- the command line

def test_the_command_line_refuses_deep_json_in_one_line(tmp_path):
    deep = tmp_path / "deep_result.json"
    deep.write_text("[" * DEEP)
    line = one_line_error(warpose_cli("export", deep, "--out", tmp_path / "o.usda"), ["deep_result.json", "nested"])
    assert "64" in line and not (tmp_path / "o.usda").exists()
    jl = tmp_path / "track.jsonl"
    jl.write_text('{"a":' * DEEP + "\n")
    (tmp_path / "data").mkdir()
    one_line_error(warpose_cli("eval", jl, "--data", tmp_path / "data"), ["track.jsonl:1", "nested"])
    intr = tmp_path / "intr.json"
    intr.write_text("[" * DEEP)
    cloud = tmp_path / "c.npy"
    np.save(cloud, np.random.default_rng(0).normal(size=(200, 3)))
    out = tmp_path / "out"
    one_line_error(warpose_cli("infer", cloud, "--intrinsics", intr, "--out", out), ["intr.json", "nested"])
    assert files_under(out) == []


@pytest.mark.in_subprocess
def test_deep_storage_options_are_an_option_error(tmp_path):
    cloud = tmp_path / "c.npy"
    np.save(cloud, np.random.default_rng(0).normal(size=(200, 3)))
    out = tmp_path / "out"
    line = one_line_error(warpose_cli("infer", cloud, "--ray", "--storage-options", "[" * 100_000, "--out", out),
                          ["--storage-options", "nested"])
    assert files_under(out) == []
    assert "Recursion" not in line
    from warpose.cli.infer import _storage_options

    with pytest.raises(OptionError, match="--storage-options: cannot read JSON"):
        _storage_options('{"a": ' * DEEP)
    assert _storage_options('{"anon": true}') == {"anon": True}
