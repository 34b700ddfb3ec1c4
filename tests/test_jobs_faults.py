"""Issue 22, the jobs pipeline's resume and run record: the lock of an output folder, synth into
an existing data set, a run record without settings, invalid result files on resume, and every
setting that changes results or outputs compared on resume (named with old and new values).

Each case through the command line (a subprocess: one ``warpose: error:`` line, exit 2, the
files left) and the API (warpose's own error naming the problem).
"""

from __future__ import annotations

import errno
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faultkit import (API_FAST, FAST, SMALL, api_refuses, files_under, first_line, one_line_error, spider_scene,  # noqa: E402
                      start, stop, timeout_s, warpose_cli)

from warpose import io as wio  # noqa: E402
from warpose.device import resolve_device  # noqa: E402
from warpose.errors import InputError, OptionError  # noqa: E402
from warpose.jobs import (LOCK_FILE, FolderInUseError, Input, LoadOptions, Outputs, expand_inputs,  # noqa: E402
                          output_lock, run_inputs, run_settings, with_config)
from warpose.jobs import lock as lockmod  # noqa: E402
from warpose.skeleton import load_skeleton  # noqa: E402

SKEL = load_skeleton("spider")
CFG = with_config(None, budget=API_FAST["budget"], population=API_FAST["population"], seed=1)
NO_FILES = Outputs(picture=False, usd=False)
QUIET = ["--no-picture", "--no-usd"]


@pytest.fixture(scope="module")
def scene():
    return spider_scene()


@pytest.fixture
def cloud(tmp_path, scene):
    p = tmp_path / "in" / "c.ply"
    p.parent.mkdir()
    wio.write_point_cloud(p, scene.points)
    return p


def _contents(d: Path) -> dict:
    d = Path(d)
    return {n: (d / n).read_bytes() for n in files_under(d) if (d / n).is_file()}


def _api_run(inputs, out, cfg=CFG, **kw):
    dev = resolve_device("cpu")
    load = kw.pop("load", LoadOptions())
    outputs = kw.pop("outputs", NO_FILES)
    settings = kw.pop("settings", run_settings(SKEL, cfg, dev, load, outputs))
    return list(run_inputs(inputs, SKEL, cfg, out, device=dev, load=load, outputs=outputs, settings=settings, **kw))


def _env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).resolve().parents[1])] +
                                                      [p for p in [os.environ.get("PYTHONPATH")] if p]))


_HOLD = """
import sys
from warpose.jobs import output_lock
with output_lock(sys.argv[1]):
    print("held", flush=True)
    sys.stdin.read()
"""


class Holder:
    """Another process holding the lock of a folder (``output_lock``) until closed or killed."""

    def __init__(self, folder: Path):
        self.proc = start([sys.executable, "-c", _HOLD, str(folder)], stdin=subprocess.PIPE,
                          stdout=subprocess.PIPE, text=True, env=_env())
        try:
            assert first_line(self.proc, 60).strip() == "held"
        except BaseException:
            stop(self.proc, signal.SIGKILL)
            raise
        self.pid = self.proc.pid

    def release(self):
        try:
            self.proc.stdin.close()
            assert self.proc.wait(timeout=timeout_s(30)) == 0
        finally:
            stop(self.proc, signal.SIGKILL)

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        stop(self.proc, signal.SIGKILL)


def _dead_pid() -> int:
    p = start([sys.executable, "-c", "pass"])
    try:
        p.wait(timeout=timeout_s(60))
    finally:
        stop(p, signal.SIGKILL)
    return p.pid


# --------------------------------------------------------------------------------------------
# 1. one run at a time in an output folder
# --------------------------------------------------------------------------------------------

_RUN_SEED_1 = """
import sys, time, pathlib
from warpose.device import resolve_device
from warpose.jobs import Input, LoadOptions, Outputs, run_inputs, run_settings, with_config
from warpose.skeleton import load_skeleton
src, out, ready, go = map(pathlib.Path, sys.argv[1:5])
skel, cfg, dev = load_skeleton("spider"), with_config(None, budget=3e5, population=16, seed=1), resolve_device("cpu")
load, outputs = LoadOptions(), Outputs(picture=False, usd=False)

def progress(label, done, total):  # hold the run inside its search until the test says go
    if not ready.exists():
        ready.write_text("searching")
        t = time.time()
        while not go.exists() and time.time() - t < float(sys.argv[5]):
            time.sleep(0.05)

for jr in run_inputs([Input.file(src)], skel, cfg, out, device=dev, load=load, outputs=outputs,
                     settings=run_settings(skel, cfg, dev, load, outputs), progress=progress):
    print(jr.status, flush=True)
"""


def test_a_second_run_into_a_folder_a_running_one_holds_is_refused_and_writes_nothing(tmp_path, cloud):
    out, ready, go = tmp_path / "out", tmp_path / "ready", tmp_path / "go"
    first = start([sys.executable, "-c", _RUN_SEED_1, str(cloud), str(out), str(ready), str(go), str(timeout_s(120))],
                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    try:
        t = time.monotonic()
        while not ready.exists():
            assert first.poll() is None, first.communicate()
            assert time.monotonic() - t < timeout_s(240), "the first run never reached its search"
            time.sleep(0.05)
        assert (out / LOCK_FILE).is_file()
        holder = json.loads((out / LOCK_FILE).read_text())
        assert holder["pid"] == first.pid and holder["host"] == socket.gethostname()
        before = _contents(out)
        # the second writer, while the first is inside its search: refused in words, exit 2
        proc = warpose_cli("infer", cloud, *FAST, "--seed", "2", "--out", out, *QUIET)
        one_line_error(proc, [str(out), "in use by another warpose run", f"pid {first.pid}"])
        assert _contents(out) == before  # nothing written, nothing removed
        # the same through the API
        api_refuses(FolderInUseError, _api_run, [Input.file(cloud)], out, with_config(CFG, seed=2),
                    names=[str(out), f"pid {first.pid}"])
        assert _contents(out) == before
    finally:
        go.write_text("go")
        try:
            stdout, stderr = first.communicate(timeout=timeout_s(240))
        finally:
            stop(first, signal.SIGKILL)
    assert first.returncode == 0, stderr
    assert stdout.split() == ["done"]
    # every result is the first run's, as its record says; the lock is gone with it
    assert json.loads((out / "c_result.json").read_text())["seed"] == 1
    assert json.loads((out / "warpose-run.json").read_text())["settings"]["seed"] == 1
    assert not (out / LOCK_FILE).exists()
    # once it ended, a run of seed 2 is refused by the run record (not taken as done)
    proc = warpose_cli("infer", cloud, *FAST, "--seed", "2", "--out", out, *QUIET)
    one_line_error(proc, [str(out), "seed 1 there, 2 now", "--force"])


def test_synth_into_a_folder_another_run_holds_is_refused(tmp_path):
    d = tmp_path / "set"
    d.mkdir()
    h = Holder(d)
    try:
        proc = warpose_cli("synth", "-n", "1", "--skeleton", "spider", "--out", d, "--device", "cpu")
        one_line_error(proc, [str(d), "in use by another warpose run", f"pid {h.pid}"])
        assert files_under(d) == [LOCK_FILE]
        from warpose.synth import write_dataset

        api_refuses(FolderInUseError, write_dataset, "spider", 1, d, intrinsics=SMALL, device="cpu",
                    names=[str(d), f"pid {h.pid}"])
        assert files_under(d) == [LOCK_FILE]
    finally:
        h.release()
    assert files_under(d) == []  # the holder removed its lock file


def test_a_stale_lock_of_a_dead_run_is_taken_over(tmp_path, cloud):
    # a run killed with SIGKILL leaves its lock file; the kernel dropped its lock
    out = tmp_path / "out"
    out.mkdir()
    h = Holder(out)
    h.kill()
    assert (out / LOCK_FILE).is_file()
    done = _api_run([Input.file(cloud)], out)
    assert [j.status for j in done] == ["done"] and not (out / LOCK_FILE).exists()
    # a lock file naming a dead PID, through the command line
    (out / LOCK_FILE).write_text(json.dumps({"pid": _dead_pid(), "host": socket.gethostname()}))
    proc = warpose_cli("infer", cloud, *FAST, "--seed", "1", "--out", tmp_path / "cli", *QUIET)
    assert proc.returncode == 0, proc.stderr
    (tmp_path / "cli" / LOCK_FILE).write_text(json.dumps({"pid": _dead_pid(), "host": socket.gethostname()}))
    proc = warpose_cli("infer", cloud, *FAST, "--seed", "1", "--out", tmp_path / "cli", *QUIET, "--force")
    assert proc.returncode == 0, proc.stderr
    assert not (tmp_path / "cli" / LOCK_FILE).exists()


def test_without_flock_a_live_pid_holds_the_folder_and_a_dead_one_is_stale(tmp_path, monkeypatch, cloud):
    def no_flock(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(lockmod.fcntl, "flock", no_flock)
    out = tmp_path / "out"
    out.mkdir()
    live = start([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE)
    try:
        (out / LOCK_FILE).write_text(json.dumps({"pid": live.pid, "host": socket.gethostname()}))
        api_refuses(FolderInUseError, _api_run, [Input.file(cloud)], out, names=[str(out), f"pid {live.pid}"])
        assert files_under(out) == [LOCK_FILE]
    finally:
        live.stdin.close()
        try:
            live.wait(timeout=timeout_s(30))
        finally:
            stop(live, signal.SIGKILL)
    (out / LOCK_FILE).write_text(json.dumps({"pid": _dead_pid(), "host": socket.gethostname()}))
    assert [j.status for j in _api_run([Input.file(cloud)], out)] == ["done"]
    assert not (out / LOCK_FILE).exists()


def test_the_lock_is_reentrant_within_a_process_and_gone_after(tmp_path):
    d = tmp_path / "new" / "deep"
    with output_lock(d) as p:
        assert p == d / LOCK_FILE and p.is_file()
        with output_lock(d):
            assert p.is_file()
        assert p.is_file()
    assert not d.exists() and not d.parent.exists()  # a folder it made and nothing was written in


def test_a_left_lock_file_is_no_output(tmp_path, cloud):
    out = tmp_path / "out"
    proc = warpose_cli("infer", cloud, *FAST, "--seed", "1", "--out", out, *QUIET)
    assert proc.returncode == 0, proc.stderr
    h = Holder(out)
    h.kill()  # its lock file stays behind
    assert sorted(files_under(out)) == sorted([LOCK_FILE, "c_result.json", "warpose-run.json"])
    # a resume takes its input as done and the lock file for nothing
    proc = warpose_cli("infer", cloud, *FAST, "--seed", "1", "--out", out, *QUIET, "--json")
    assert proc.returncode == 0, proc.stderr
    assert [r.get("skipped") for r in json.loads(proc.stdout)["results"]] == [True]
    assert "already done" in proc.stderr
    assert files_under(out) == ["c_result.json", "warpose-run.json"]
    # no listing takes it for an input or a result
    (out / LOCK_FILE).write_text("{}")
    files, missing = expand_inputs([str(out)])
    assert files == [] and missing  # a folder of results holds no input
    from warpose.synth import claim_dataset_folder

    d = tmp_path / "set"
    d.mkdir()
    (d / LOCK_FILE).write_text("{}")
    claim_dataset_folder(d, {"format": "warpose-dataset/1", "images": 1})  # a lock file alone: an empty folder


# --------------------------------------------------------------------------------------------
# 2. synth into an existing data set
# --------------------------------------------------------------------------------------------


@pytest.fixture
def small_camera(tmp_path):
    p = tmp_path / "small.json"
    p.write_text(json.dumps(SMALL.to_dict()))
    return p


def _synth(out, cam, *extra):
    return warpose_cli("synth", "--skeleton", "spider", "--device", "cpu", "--intrinsics", cam, "--out", out, *extra)


def _images(d: Path) -> list[str]:
    return sorted(n for n in files_under(d) if n[:4].isdigit())


def test_synth_refuses_a_folder_holding_another_data_set_and_force_replaces_it(tmp_path, small_camera):
    d = tmp_path / "set"
    assert _synth(d, small_camera, "-n", "3", "--seed", "1").returncode == 0
    before = _contents(d)
    # another seed into it: refused, the old set left whole
    proc = _synth(d, small_camera, "-n", "2", "--seed", "2")
    one_line_error(proc, [str(d), "another data set", "seed 1 there, 2 now", "--force"])
    assert _contents(d) == before
    # the same seed but fewer images: refused (its images 0002 would stay)
    proc = _synth(d, small_camera, "-n", "2", "--seed", "1")
    one_line_error(proc, [str(d), "3 images there, 2 now", "--force"])
    assert _contents(d) == before
    # the same data set again, or grown: written (image i is the same image)
    proc = _synth(d, small_camera, "-n", "4", "--seed", "1")
    assert proc.returncode == 0, proc.stderr
    after = _contents(d)
    assert {n: b for n, b in after.items() if n in before and n[:4].isdigit()} == \
        {n: b for n, b in before.items() if n[:4].isdigit()}
    assert len(_images(d)) == 12
    # --force: the old set's files go, a file of the user's stays
    (d / "notes.txt").write_text("mine")
    proc = _synth(d, small_camera, "-n", "2", "--seed", "2", "--force")
    assert proc.returncode == 0, proc.stderr
    assert _images(d) == ["0000_cloud.ply", "0000_depth.png", "0000_truth.json",
                          "0001_cloud.ply", "0001_depth.png", "0001_truth.json"]
    assert sorted(files_under(d)) == sorted(_images(d) + ["dataset.json", "intrinsics.json", "notes.txt"])
    info = json.loads((d / "dataset.json").read_text())
    assert (info["seed"], info["images"], info["complete"]) == (2, 2, True)
    assert all(json.loads((d / f"{i:04d}_truth.json").read_text())["seed"] == 2 for i in range(2))


def test_synth_refuses_a_folder_of_other_files_and_a_recording_into_a_data_set(tmp_path, small_camera):
    from warpose.synth import write_dataset
    from warpose.synth_sequence import SequenceSpec, write_sequence

    d = tmp_path / "photos"
    d.mkdir()
    (d / "holiday.png").write_bytes(b"not mine to mix")
    proc = _synth(d, small_camera, "-n", "1")
    one_line_error(proc, [str(d), "not empty", "holiday.png", "--force"])
    assert files_under(d) == ["holiday.png"]
    api_refuses(OptionError, write_dataset, "spider", 1, d, intrinsics=SMALL, device="cpu", names=[str(d), "holiday.png"])
    assert files_under(d) == ["holiday.png"]
    # a recording into a data set's folder
    s = tmp_path / "set"
    write_dataset("spider", 1, s, intrinsics=SMALL, device="cpu")
    before = _contents(s)
    proc = _synth(s, small_camera, "--sequence", "2")
    one_line_error(proc, [str(s), "another data set", "--force"])
    api_refuses(OptionError, write_sequence, "spider", SequenceSpec(frames=2), s, intrinsics=SMALL, device="cpu",
                names=[str(s), "sequence"])
    assert _contents(s) == before
    # image files without a record are another data set too
    (s / "dataset.json").unlink()
    api_refuses(OptionError, write_dataset, "spider", 1, s, seed=3, intrinsics=SMALL, device="cpu",
                names=[str(s), "no dataset.json"])
    # --force through the API: replaced, the files of no data set kept
    write_dataset("spider", 1, d, intrinsics=SMALL, device="cpu", force=True)
    assert sorted(files_under(d)) == ["0000_cloud.ply", "0000_depth.png", "0000_truth.json", "dataset.json",
                                      "holiday.png", "intrinsics.json"]


# --------------------------------------------------------------------------------------------
# 3. a run record without settings matches nothing
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("record", [
    {"format": "warpose-run/1", "settings": {}},
    {"format": "warpose-run/1"},
    "cut",
])
def test_a_run_record_without_settings_or_unreadable_is_refused(tmp_path, cloud, record):
    out = tmp_path / "out"
    out.mkdir()
    rec = out / "warpose-run.json"
    rec.write_text('{"format": "warpose-run/1", "sett' if record == "cut" else json.dumps(record))
    before = _contents(out)
    proc = warpose_cli("infer", cloud, *FAST, "--out", out, *QUIET)
    one_line_error(proc, [str(rec), "--force"])
    assert _contents(out) == before
    api_refuses(InputError, _api_run, [Input.file(cloud)], out, names=[str(rec), "--force"])
    assert _contents(out) == before
    # --force replaces the record with this run's settings
    proc = warpose_cli("infer", cloud, *FAST, "--out", out, *QUIET, "--force")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(rec.read_text())["settings"]["seed"] == 0


def test_a_run_record_lacking_a_setting_is_refused_naming_it(tmp_path, cloud):
    out = tmp_path / "out"
    assert [j.status for j in _api_run([Input.file(cloud)], out)] == ["done"]
    rec = out / "warpose-run.json"
    d = json.loads(rec.read_text())
    del d["settings"]["seed"]
    rec.write_text(json.dumps(d))
    before = _contents(out)
    api_refuses(OptionError, _api_run, [Input.file(cloud)], out, names=["seed not recorded there, 1 now", "--force"])
    assert _contents(out) == before


# --------------------------------------------------------------------------------------------
# 4. a result file that is no finished result is redone on resume
# --------------------------------------------------------------------------------------------


def _nan(path: Path):
    d = json.loads(path.read_text())
    d["fitness"] = float("nan")
    path.write_text(json.dumps(d))  # json writes NaN


def _cut(path: Path):
    text = path.read_text()
    path.write_text(text[: len(text) // 2])


def _short_genome(path: Path):
    d = json.loads(path.read_text())
    d["genome"] = d["genome"][:-1]
    path.write_text(json.dumps(d))


@pytest.mark.parametrize("spoil", [_nan, _cut, _short_genome], ids=["nan", "cut", "short-genome"])
def test_a_spoilt_result_file_is_redone_on_resume_with_a_warning(tmp_path, cloud, spoil):
    out = tmp_path / "out"
    proc = warpose_cli("infer", cloud, *FAST, "--out", out, *QUIET)
    assert proc.returncode == 0, proc.stderr
    res = out / "c_result.json"
    good = json.loads(res.read_text())
    spoil(res)
    proc = warpose_cli("infer", cloud, *FAST, "--out", out, *QUIET, "--json")
    assert proc.returncode == 0, proc.stderr
    assert not json.loads(proc.stdout)["results"][0].get("skipped")
    warn = [ln for ln in proc.stderr.splitlines() if "warning" in ln and str(res) in ln]
    assert warn and "redoing" in warn[0], proc.stderr
    again = json.loads(res.read_text())
    assert np.isfinite(again["fitness"]) and again["genome"] == good["genome"]  # the same search, redone
    # the API: done, not skipped, with the warning through log
    spoil(res)
    notes = []
    (j,) = _api_run([Input.file(cloud)], out, cfg=with_config(CFG, seed=0), log=notes.append,
                    settings=None)
    assert j.status == "done" and any(str(res) in n and "redoing" in n for n in notes)
    assert np.isfinite(json.loads(res.read_text())["fitness"])


# --------------------------------------------------------------------------------------------
# 5. every setting that changes results or outputs is compared, named with both values
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("first, then, names", [
    ([], ["--time-limit", "60"], ["time-limit none there, 60.0 now"]),
    (["--time-limit", "60"], ["--time-limit", "30"], ["time-limit 60.0 there, 30.0 now"]),
    ([], ["--histogram", "--no-usd"], ["outputs result, picture there, result, picture, histogram now"]),
])
def test_a_resume_with_another_setting_is_refused_naming_old_and_new(tmp_path, cloud, first, then, names):
    out = tmp_path / "out"
    base = [cloud, *FAST, "--out", out, "--no-usd"]
    proc = warpose_cli("infer", *base, *first)
    assert proc.returncode == 0, proc.stderr
    before = _contents(out)
    proc = warpose_cli("infer", *base, *then)
    one_line_error(proc, [str(out), *names, "--force"])
    assert _contents(out) == before


def test_api_every_search_setting_is_compared(tmp_path, cloud):
    out = tmp_path / "out"
    _api_run([Input.file(cloud)], out)
    before = _contents(out)
    api_refuses(OptionError, _api_run, [Input.file(cloud)], out, with_config(CFG, mutation=0.02),
                names=["mutation 0.01 there, 0.02 now"])
    api_refuses(OptionError, _api_run, [Input.file(cloud)], out, outputs=Outputs(picture=False, usd=False, cloud=True),
                names=["outputs result there, result, cloud now"])
    assert _contents(out) == before
    # the USD stage of the whole job is no per-result output: adding it resumes
    done = _api_run([Input.file(cloud)], out, outputs=Outputs(picture=False, usd=False, stage="poses.usda"),
                    settings=run_settings(SKEL, CFG, resolve_device("cpu"), LoadOptions(), NO_FILES))
    assert [j.status for j in done] == ["skipped"]


def test_a_track_resume_with_only_usd_points_changed_is_refused_naming_both(tmp_path):
    from warpose.synth_sequence import SequenceSpec, write_sequence

    rec = tmp_path / "rec"
    write_sequence("spider", SequenceSpec(frames=2, key_every=10, motion=0.2, turn=0.3, wander=0.08), rec, seed=4,
                   intrinsics=SMALL)
    out = tmp_path / "track"
    args = ["track", rec, "--skeleton", "spider", "--population", "16", "--budget", "2e5", "--full-budget", "3e5",
            "--clean", "off", "--device", "cpu", "--no-video", "--no-plot", "--out", out]
    proc = warpose_cli(*args, "--no-usd")
    assert proc.returncode == 0, proc.stderr
    before = _contents(out)
    proc = warpose_cli(*args, "--no-usd", "--usd-points", "10")
    one_line_error(proc, [str(out), "usd-points 4096 there, 10 now", "--force"])
    assert _contents(out) == before
