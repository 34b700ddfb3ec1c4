"""Outputs that cannot be written (issue 10): refused before any work, with one line, exit 2,
and nothing left behind; a full disk is an error that never replaces a good file; an
``infer --out`` folder records its settings and refuses a resume with other ones.

Every case runs through the command line (a subprocess) and through the API.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faultkit import (  # noqa: E402
    API_FAST, FAST, api_refuses, cloud_file, enospc, files_under, fill, has, one_line_error, readonly_dir,  # noqa: F401
    small_disk, spider_scene, timeout_s, warpose_cli)

import warpose  # noqa: E402
from warpose import io as wio  # noqa: E402
from warpose.errors import InputError  # noqa: E402

pytest.importorskip("PIL", reason="Pillow is needed for pictures and depth PNGs")


@pytest.fixture(scope="module")
def scene():
    return spider_scene()


@pytest.fixture(scope="module")
def result(scene):
    """One small spider result (the API), to export."""
    return warpose.infer(scene.points, "spider", **API_FAST)


@pytest.fixture(scope="module")
def result_file(tmp_path_factory, result):
    d = tmp_path_factory.mktemp("result")
    return result.save(d / "r_result.json")


def _infer_refused(tmp_path, scene, out, names):
    """``warpose infer`` refuses ``out`` at once: one line, exit 2, nothing written, no search."""
    src = cloud_file(tmp_path, scene)
    t0 = time.perf_counter()
    proc = warpose_cli("infer", src, *FAST, "--budget", "1e9", "--out", out)  # a search of minutes, were it run
    line = one_line_error(proc, names)
    assert time.perf_counter() - t0 < timeout_s(60), "the search ran before the output folder was checked"
    assert "fitness" not in proc.stdout
    return line


# --------------------------------------------------------------------------------------------
# output places checked before the work
# --------------------------------------------------------------------------------------------


def test_infer_out_naming_a_file_is_refused_before_the_search(tmp_path, scene):
    f = tmp_path / "taken.txt"
    f.write_text("mine")
    _infer_refused(tmp_path, scene, f, [str(f), "not a folder"])
    assert f.read_text() == "mine"
    api_refuses(InputError, wio.check_output_folder, f, names=[str(f), "not a folder"])


def test_infer_out_dev_null_is_refused(tmp_path, scene):
    _infer_refused(tmp_path, scene, "/dev/null", ["/dev/null", "not a folder"])
    api_refuses(InputError, wio.check_output_folder, "/dev/null", names=["/dev/null", "not a folder"])


def test_infer_out_read_only_folder_is_refused(tmp_path, scene, readonly_dir):
    _infer_refused(tmp_path, scene, readonly_dir, [str(readonly_dir), "cannot write"])
    assert files_under(readonly_dir) == []
    api_refuses(InputError, wio.check_output_folder, readonly_dir, names=[str(readonly_dir), "cannot write"])


def test_infer_out_folder_that_cannot_be_created_is_refused(tmp_path, scene, readonly_dir):
    f = tmp_path / "plain.txt"
    f.write_text("x")
    _infer_refused(tmp_path, scene, f / "sub", [str(f / "sub"), "cannot create", "is a file"])
    _infer_refused(tmp_path, scene, readonly_dir / "new" / "deeper", [str(readonly_dir / "new"), "cannot create"])
    assert files_under(readonly_dir) == []


def test_a_check_leaves_no_trace(tmp_path):
    """The check creates missing folders to probe them, then removes what it created."""
    target = tmp_path / "a" / "b" / "c"
    assert wio.check_output_folder(target) == target
    assert not (tmp_path / "a").exists()
    existing = tmp_path / "there"
    existing.mkdir()
    (existing / "old.json").write_text("{}")
    wio.check_output_folder(existing)
    assert files_under(existing) == ["old.json"]


def test_demo_out_read_only_is_refused(tmp_path, readonly_dir):
    proc = warpose_cli("demo", "--skeleton", "spider", "--budget", "1e9", "--device", "cpu", "--out", readonly_dir)
    one_line_error(proc, [str(readonly_dir), "cannot write"])
    assert files_under(readonly_dir) == []


def test_synth_out_read_only_is_refused(tmp_path, readonly_dir):
    from warpose.synth import write_dataset

    proc = warpose_cli("synth", "--skeleton", "spider", "-n", "2", "--device", "cpu", "--out", readonly_dir / "set")
    one_line_error(proc, [str(readonly_dir / "set"), "cannot create"])
    api_refuses(InputError, write_dataset, "spider", 2, readonly_dir, device="cpu", names=[str(readonly_dir), "cannot write"])
    assert files_under(readonly_dir) == []


def test_export_out_read_only_or_uncreatable_is_refused(tmp_path, result_file, readonly_dir):
    pytest.importorskip("pxr")
    proc = warpose_cli("export", result_file, "--out", readonly_dir / "poses.usda")
    one_line_error(proc, [str(readonly_dir), "cannot write"])
    f = tmp_path / "file.txt"
    f.write_text("x")
    proc = warpose_cli("export", result_file, "--out", f / "poses.usda")
    one_line_error(proc, [str(f), "cannot create", "is a file"])
    proc = warpose_cli("export", result_file, "--out", tmp_path)
    one_line_error(proc, ["extension"])
    assert files_under(readonly_dir) == [] and f.read_text() == "x"


def test_api_export_usd_to_read_only_or_a_folder_is_refused(tmp_path, result, readonly_dir):
    pytest.importorskip("pxr")
    from warpose.usd import export_usd

    api_refuses(InputError, export_usd, result, readonly_dir / "pose.usda", names=[str(readonly_dir), "cannot write"])
    folder = tmp_path / "pose.usda"
    folder.mkdir()
    api_refuses(InputError, export_usd, result, folder, names=[str(folder), "is a folder"])
    assert files_under(readonly_dir) == [] and files_under(folder) == []


# --------------------------------------------------------------------------------------------
# a full disk
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ext", [".usda", ".usdc", ".usdz"])
def test_export_to_a_full_disk_fails_and_keeps_the_good_file(tmp_path, result_file, small_disk, ext):
    """A real full disk (a small tmpfs): every USD format is an error, exit 2, one line, and the
    good file already there is kept byte for byte, with no temporary file left."""
    pytest.importorskip("pxr")
    target = small_disk / f"poses{ext}"
    good = warpose_cli("export", result_file, "--out", target)
    assert good.returncode == 0, good.stderr
    before = target.read_bytes()
    cloud = tmp_path / "big.npy"
    np.save(cloud, np.random.default_rng(0).normal(size=(60000, 3)))  # ~700 KB of points: does not fit
    fill(small_disk, leave=64 * 1024)
    proc = warpose_cli("export", result_file, "--points", cloud, "--out", target)
    one_line_error(proc, [str(target)])
    assert "wrote" not in proc.stdout
    assert target.read_bytes() == before
    assert files_under(small_disk) == [".filler", target.name]


def test_api_export_disk_full_keeps_the_good_file(tmp_path, result, monkeypatch):
    """Disk full simulated in the writer (runs everywhere): a failed layer export, and a usdz
    package that comes out as 4 KB of junk while reporting success, are both errors and the
    good file stays."""
    pxr = pytest.importorskip("pxr")
    from warpose import usd

    for ext in (".usda", ".usdc", ".usdz"):
        target = tmp_path / f"pose{ext}"
        usd.export_usd(result, target)
        before = target.read_bytes()
        with monkeypatch.context() as m:
            def failing(layer, path):
                raise pxr.Tf.ErrorException("Error in 'Write' at line 78 in file f.cpp : "
                                            "'Error occurred writing file: No space left on device'")
            if ext == ".usdz":
                def junk(asset, path):
                    Path(path).write_bytes(b"PK\x03\x04" + b"\0" * 4092)
                    return True
                m.setattr(pxr.UsdUtils, "CreateNewUsdzPackage", junk)
                api_refuses(usd.UsdWriteError, usd.export_usd, result, target, names=[str(target), "usdz", "broken"])
            else:
                m.setattr(usd.write, "export_layer", failing)
                api_refuses(usd.UsdWriteError, usd.export_usd, result, target,
                            names=[str(target), "No space left on device"])
        assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pose.usda", "pose.usdc", "pose.usdz"]


def test_api_result_and_point_writers_on_a_full_disk_keep_the_good_file(tmp_path, result, scene, monkeypatch):
    target = result.save(tmp_path / "r_result.json")
    before = target.read_bytes()
    with monkeypatch.context() as m:
        m.setattr(wio.clouds, "_write_ply", enospc)
        api_refuses(InputError, wio.write_point_cloud, tmp_path / "c.ply", scene.points,
                    names=["c.ply", "No space left on device"])
    with monkeypatch.context() as m:
        m.setattr(wio.os, "fsync", enospc)  # the data reaches the disk only at fsync
        api_refuses(InputError, result.save, target, names=["r_result.json", "No space left on device"])
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r_result.json"]


def test_synth_on_a_full_disk_is_an_error_and_the_set_says_incomplete(tmp_path, small_disk):
    out = small_disk / "set"
    proc = warpose_cli("synth", "--skeleton", "spider", "-n", "40", "--device", "cpu", "--out", out, "--quiet")
    line = one_line_error(proc, [str(out), "incomplete", "No space left on device", "rerun"])
    assert "of 40 images on disk" in line
    info = json.loads((out / "dataset.json").read_text())
    assert info["complete"] is False and info["images"] == 40
    assert not [n for n in files_under(out) if ".tmp" in n or n.startswith(".")]
    # nothing takes it for whole: evaluating against it is refused
    proc = warpose_cli("eval", tmp_path, "--data", out)
    one_line_error(proc, [str(out), "incomplete"])


def test_api_synth_disk_full_part_way_keeps_the_good_files_and_marks_the_set(tmp_path, monkeypatch):
    from warpose import synth

    out = tmp_path / "set"
    synth.write_dataset("spider", 3, out, device="cpu", intrinsics="paper")
    assert json.loads((out / "dataset.json").read_text())["complete"] is True
    before = {n: (out / n).read_bytes() for n in files_under(out) if n != "dataset.json"}
    calls = {"n": 0}
    real = wio.clouds._write_ply

    def full_after_one(tmp, pts):
        calls["n"] += 1
        if calls["n"] > 1:
            enospc()
        real(tmp, pts)

    monkeypatch.setattr(wio.clouds, "_write_ply", full_after_one)
    api_refuses(InputError, synth.write_dataset, "spider", 3, out, device="cpu", intrinsics="paper",
                names=[str(out), "incomplete", "No space left on device"])
    assert json.loads((out / "dataset.json").read_text())["complete"] is False
    assert {n: (out / n).read_bytes() for n in files_under(out) if n != "dataset.json"} == before  # same seed: same bytes
    api_refuses(InputError, synth.check_dataset, out, names=[str(out), "incomplete"])


def test_infer_results_on_a_full_disk_are_an_error_and_leave_no_partial_file(tmp_path, scene, small_disk):
    src = cloud_file(tmp_path, scene)
    fill(small_disk, leave=8 * 1024)  # room for the probe, not for a picture and a result
    proc = warpose_cli("infer", src, *FAST, "--out", small_disk / "out")
    one_line_error(proc, ["No space left on device"])
    left = [n for n in files_under(small_disk) if n != ".filler"]
    assert "out/cloud_result.json" not in left and not [n for n in left if ".tmp" in n]


def test_results_json_is_always_strict(tmp_path, result):
    """A NaN never reaches a result file: saving one is an error and writes nothing."""
    import copy

    bad = copy.copy(result)
    bad.fitness = float("nan")
    api_refuses(InputError, bad.save, tmp_path / "nan_result.json", names=["NaN"])
    assert not (tmp_path / "nan_result.json").exists()
    text = result.save(tmp_path / "ok_result.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert wio.to_json({"a": float("inf")}, nan_as_null=True) == '{\n "a": null\n}'


# --------------------------------------------------------------------------------------------
# the settings of an output folder
# --------------------------------------------------------------------------------------------


def test_resume_with_other_settings_is_refused_naming_the_difference(tmp_path, scene):
    src = cloud_file(tmp_path, scene)
    out = tmp_path / "out"
    first = warpose_cli("infer", src, *FAST, "--seed", "3", "--out", out, "--no-picture", "--quiet")
    assert first.returncode == 0, first.stderr
    record = json.loads((out / "warpose-run.json").read_text())
    assert record["format"] == "warpose-run/1"
    s = record["settings"]
    assert (s["seed"], s["budget"], s["population"], s["variant"], s["skeleton"], s["device"]) == (
        3, 3e5, 16, "REV", "spider", "cpu")
    before = {n: (out / n).read_bytes() for n in files_under(out)}

    src2 = tmp_path / "other.ply"
    src2.write_bytes(src.read_bytes())
    proc = warpose_cli("infer", src2, *FAST, "--seed", "4", "--budget", "4e5", "--out", out, "--no-picture")
    one_line_error(proc, [str(out), "other settings", "seed 3 there, 4 now", "budget 300000.0 there, 400000.0 now",
                          "--force"])
    assert {n: (out / n).read_bytes() for n in files_under(out)} == before  # nothing written

    # the same settings resume (an input already done is skipped)
    same = warpose_cli("infer", src, src2, *FAST, "--seed", "3", "--out", out, "--no-picture")
    assert same.returncode == 0, same.stderr
    assert "already done" in same.stderr and (out / "other_result.json").is_file()
    assert (out / "cloud_result.json").read_bytes() == before["cloud_result.json"]

    # --force redoes with the new settings and records them
    forced = warpose_cli("infer", src, *FAST, "--seed", "4", "--out", out, "--no-picture", "--force")
    assert forced.returncode == 0, forced.stderr
    assert "settings differ" in forced.stderr
    assert json.loads((out / "warpose-run.json").read_text())["settings"]["seed"] == 4
    assert json.loads((out / "cloud_result.json").read_text())["seed"] == 4


def test_a_failed_run_writes_no_settings_record(tmp_path, scene):
    np.save(tmp_path / "ten.npy", scene.points[:10])
    proc = warpose_cli("infer", tmp_path / "ten.npy", *FAST, "--out", tmp_path / "out")
    one_line_error(proc, ["10 points"])
    assert not (tmp_path / "out").exists()
