"""``warpose track``'s faults of issue 22: output folders that left ``--out`` or collided, a
resume refused for another spelling of the same path, a corrupt state file, implausible TUM
frame rates and list paths, and the CPU's defaults and progress.

Every recording is a synthetic spider (``warpose.synth_sequence``) of one or two frames at
80 x 60 pixels, tracked at tiny budgets on the CPU.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faultkit import SMALL, api_refuses, files_under, lock_holder, one_line_error, warpose_cli  # noqa: E402,F401

from warpose.errors import InputError, OptionError  # noqa: E402
from warpose.search import SearchConfig  # noqa: E402
from warpose.sequence import MAX_FPS, MIN_FPS, open_recording, recording_name  # noqa: E402
from warpose.synth_sequence import SequenceSpec, write_sequence  # noqa: E402
from warpose.jobs.track import recording_folders, run_track  # noqa: E402
from warpose.track import DEVICE_BUDGETS, TrackConfig, Tracker  # noqa: E402
from warpose.track_config import track_search  # noqa: E402

TINY = ["--skeleton", "spider", "--budget", "3e5", "--full-budget", "3e5", "--population", "16", "--device", "cpu",
        "--clean", "off", "--no-usd", "--no-video", "--no-plot"]
# the settings TINY gives on the command line (a resume by the API matches a run by the CLI)
API = dict(skeleton="spider", config=TrackConfig(search=track_search(population=16, seed=0, budget=3e5),
                                                 budget=3e5, full_budget=3e5),
           device="cpu", usd=False, video=False, plot=False)


def _rec(folder: Path, frames: int = 1, seed: int = 4) -> Path:
    write_sequence("spider", SequenceSpec(frames=frames, key_every=10, motion=0.2, turn=0.3, wander=0.08), folder,
                   seed=seed, intrinsics=SMALL)
    return folder


def _sources(jsonl: Path) -> list:
    return [json.loads(x)["source"] for x in jsonl.read_text().splitlines()]


def _snapshot(folder: Path) -> dict:
    return {p: (folder / p).read_bytes() for p in files_under(folder) if (folder / p).is_file()}


# --------------------------------------------------------------------------- folder names


def test_a_recording_spelled_with_dot_dot_is_named_after_its_resolved_folder(tmp_path):
    """``a/rec/sub/.. b --out OUT/sub`` once named the first recording ``..`` and wrote its track
    into OUT/: the resolved path names it ``rec``, and every file lands inside --out."""
    _rec(tmp_path / "a" / "rec")
    (tmp_path / "a" / "rec" / "sub").mkdir()
    _rec(tmp_path / "b", seed=5)
    p = warpose_cli("track", "a/rec/sub/..", "b", "--out", "OUT/sub", *TINY, "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = tmp_path / "OUT"
    assert files_under(out) == sorted(["sub", "sub/b", "sub/rec"] + [f"sub/{r}/{f}" for r in ("b", "rec") for f in
                                                                      ("track-run.json", "track-state.npz",
                                                                       "track.jsonl")])
    assert _sources(out / "sub" / "rec" / "track.jsonl") == [str(Path("a/rec/sub/../0000_depth.png"))]
    assert recording_folders(["a/rec/sub/..", "b"], "OUT/sub") == [Path("OUT/sub/rec"), Path("OUT/sub/b")]


@pytest.mark.parametrize("source, name", [
    ("..", None), (".", None), ("/", "recording"), ("x\x01\ny", "x_y"), ("-rf", "rf"), (".hidden", "hidden"),
    ("...", "recording"), ("a b/c*.png", "a_b_c"), ("a b/*.png", "a_b"),
])
def test_every_recording_name_is_one_safe_path_component(tmp_path, monkeypatch, source, name):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a b").mkdir()
    got = recording_name(source)
    assert got == (name if name is not None else Path(source).resolve().name)
    assert got not in ("", ".", "..") and "/" not in got and not got.startswith((".", "-"))
    assert all(ch.isalnum() or ch in "._-" for ch in got) and got.isascii()


def test_recordings_that_share_a_name_get_collision_free_folders_through_the_cli(tmp_path):
    """``p/x``, ``q/x`` and ``x_1`` once got x_1, x_2 and x_1 (two recordings in one track.jsonl,
    and without --force a refusal that blamed "other settings"): now x_2, x_3 and x_1, each
    with its own recording's lines, with and without --force."""
    for d, seed in (("p/x", 1), ("q/x", 2), ("x_1", 3)):
        _rec(tmp_path / d, seed=seed)
    for extra in ([], ["--force"]):
        p = warpose_cli("track", "p/x", "q/x", "x_1", "--out", "OUT", *TINY, "--quiet", *extra, cwd=tmp_path)
        assert p.returncode == 0, p.stderr
        assert sorted(x for x in files_under(tmp_path / "OUT") if "/" not in x) == ["x_1", "x_2", "x_3"]
        for folder, src in (("x_2", "p/x"), ("x_3", "q/x"), ("x_1", "x_1")):
            assert _sources(tmp_path / "OUT" / folder / "track.jsonl") == [str(Path(src) / "0000_depth.png")]
    # the same function names the folders of warpose track --ray
    from warpose.distributed import track as dtrack

    assert dtrack.recording_folders is recording_folders
    assert recording_folders(["p/x", "q/X", "x_1", "x_2"], "O") == [Path("O/x_3"), Path("O/X_4"), Path("O/x_1"),
                                                                   Path("O/x_2")]  # names compared without case


def test_a_link_in_out_leading_elsewhere_is_refused(tmp_path):
    _rec(tmp_path / "r1")
    _rec(tmp_path / "r2", seed=5)
    (tmp_path / "OUT").mkdir()
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "OUT" / "r1").symlink_to(tmp_path / "elsewhere")
    one_line_error(warpose_cli("track", "r1", "r2", "--out", "OUT", *TINY, cwd=tmp_path),
                   ["OUT/r1", "outside the output folder"])
    assert files_under(tmp_path / "elsewhere") == [] and files_under(tmp_path / "OUT") == ["r1"]
    api_refuses(InputError, run_track, [tmp_path / "r1", tmp_path / "r2"], tmp_path / "OUT", **API,
                names=["r1", "outside the output folder"])
    assert files_under(tmp_path / "elsewhere") == []


# --------------------------------------------------------------------------- resume


def test_the_same_recording_by_another_spelling_resumes(tmp_path):
    """./rec, rec/, an absolute path and a link to it are one recording: a resume accepts
    them (it once refused them as "other settings") and rewrites nothing."""
    _rec(tmp_path / "rec", frames=2)
    (tmp_path / "link").symlink_to(tmp_path / "rec")
    p = warpose_cli("track", "rec", "--out", "OUT", *TINY, "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    before = _snapshot(tmp_path / "OUT")
    p = warpose_cli("track", "./rec/", "--out", "OUT", *TINY, "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert _snapshot(tmp_path / "OUT") == before
    for spelling in (tmp_path / "rec", tmp_path / "link", str(tmp_path / "rec") + "/"):
        run_track([spelling], tmp_path / "OUT", **API)
        assert _snapshot(tmp_path / "OUT") == before
    (tmp_path / "OUT" / "track.jsonl").write_text((tmp_path / "OUT" / "track.jsonl").read_text().splitlines()[0]
                                                  + "\n{\"cut off")  # killed in frame 1's line
    run_track([tmp_path / "link"], tmp_path / "OUT", **API)  # resumed through the link
    assert _snapshot(tmp_path / "OUT") == before


def test_another_recording_into_a_folder_says_so_not_other_settings(tmp_path):
    _rec(tmp_path / "one")
    _rec(tmp_path / "two", seed=5)
    assert warpose_cli("track", "one", "--out", "OUT", *TINY, "--quiet", cwd=tmp_path).returncode == 0
    before = _snapshot(tmp_path / "OUT")
    line = one_line_error(warpose_cli("track", "two", "--out", "OUT", *TINY, cwd=tmp_path),
                          ["OUT", "another recording", str((tmp_path / "one").resolve()), "--force"])
    assert "other settings" not in line
    assert _snapshot(tmp_path / "OUT") == before
    api_refuses(OptionError, run_track, [tmp_path / "two"], tmp_path / "OUT", **API, names=["another recording"])


def test_the_track_record_is_jobs_manifests_and_a_foreign_or_empty_one_is_refused(tmp_path):
    """track-run.json is written and read by jobs.manifest (write_record, read_settings): the
    format, the settings and their hash; a record of another format, or without settings, is
    refused naming the file and --force, before any frame, and the folder is left as it was."""
    from warpose.jobs.manifest import read_settings
    from warpose.jobs.track import RUN_FORMAT

    _rec(tmp_path / "rec")
    run_track([tmp_path / "rec"], tmp_path / "OUT", **API)
    path = tmp_path / "OUT" / "track-run.json"
    rec = json.loads(path.read_text())
    assert list(rec) == ["format", "settings", "hash"] and rec["format"] == RUN_FORMAT == "warpose-track-run/1"
    assert read_settings(path, "track record", RUN_FORMAT) == rec["settings"]
    for bad, why in (({**rec, "format": "warpose-run/1"}, "not a warpose track record"),
                     ({**rec, "settings": {}}, "the track record holds no settings")):
        path.write_text(json.dumps(bad))
        before = _snapshot(tmp_path / "OUT")
        api_refuses(InputError, run_track, [tmp_path / "rec"], tmp_path / "OUT", **API,
                    names=[str(path), why, "--force"])
        assert _snapshot(tmp_path / "OUT") == before


@pytest.mark.parametrize("damage", ["garbage", "cut", "empty"])
def test_a_corrupt_state_file_is_one_clean_error_naming_it_and_force(tmp_path, damage):
    """A corrupt track-state.npz once raised zipfile.BadZipFile: now one error naming the file
    and --force (a choice: refused, not discarded, so the lines are not lost silently); the
    folder is left as it was, and --force starts over."""
    _rec(tmp_path / "rec", frames=2)
    run_track([tmp_path / "rec"], tmp_path / "OUT", **API)
    state = tmp_path / "OUT" / "track-state.npz"
    raw = state.read_bytes()
    state.write_bytes({"garbage": b"PK\x03\x04 not a zip at all" * 10, "cut": raw[: len(raw) // 2],
                       "empty": b""}[damage])
    before = _snapshot(tmp_path / "OUT")
    one_line_error(warpose_cli("track", "rec", "--out", "OUT", *TINY, cwd=tmp_path),
                   ["track-state.npz", "cannot read the tracker state", "--force"])
    assert _snapshot(tmp_path / "OUT") == before
    api_refuses(InputError, run_track, [tmp_path / "rec"], tmp_path / "OUT", **API,
                names=["track-state.npz", "--force"])
    assert _snapshot(tmp_path / "OUT") == before
    p = warpose_cli("track", "rec", "--out", "OUT", *TINY, "--quiet", "--force", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert len((tmp_path / "OUT" / "track.jsonl").read_text().splitlines()) == 2


# --------------------------------------------------------------------------- TUM folders and rates


def _tum(folder: Path, stamps, names=None) -> Path:
    from warpose.io import write_depth_png

    src = _rec(folder.parent / (folder.name + "-src"), frames=len(stamps))
    (folder / "depth").mkdir(parents=True)
    for i in range(len(stamps)):
        write_depth_png(folder / "depth" / f"{i}.png", open_recording(src).frame(i).depth, depth_scale=5000.0)
    names = names or [f"depth/{i}.png" for i in range(len(stamps))]
    (folder / "depth.txt").write_text("".join(f"{t!r} {n}\n" for t, n in zip(stamps, names)))
    (folder / "intrinsics.json").write_text(json.dumps(SMALL.to_dict()))
    return folder


@pytest.mark.parametrize("step", [1e-12, 1e300], ids=["1e-12s", "1e300s"])
def test_tum_stamps_of_an_implausible_rate_are_refused_naming_the_file(tmp_path, step):
    """Stamps 1e-12 s apart once gave a 1e12 fps USD and an OverflowError in the video; 1e300
    s apart a 1e-300 fps USD. Both are refused when the recording opens, naming depth.txt and
    the stamps; --fps overrides the rate."""
    from warpose.extras import available

    tum = _tum(tmp_path / "tum", [100.0, 100.0 + step])
    video = [] if available("video") else ["--no-video"]  # the video on: it once overflowed
    one_line_error(warpose_cli("track", tum, "--out", tmp_path / "OUT", *TINY[:-3], *video),
                   ["depth.txt", "frames per second", f"{MIN_FPS:g} to {MAX_FPS:g}", "100.0", "--fps"])
    assert files_under(tmp_path / "OUT") == []
    api_refuses(InputError, open_recording, tum, names=["depth.txt", "apart"])
    assert open_recording(tum, fps=30).fps == 30.0


def test_an_implausible_rate_from_fps_or_dataset_json_is_refused(tmp_path):
    rec = _rec(tmp_path / "rec")
    one_line_error(warpose_cli("track", rec, "--fps", "1e12", "--out", tmp_path / "OUT", *TINY),
                   ["fps", "1e+12", "plausible"])
    api_refuses(OptionError, open_recording, rec, fps=1e-6, names=["fps", "plausible"])
    info = json.loads((rec / "dataset.json").read_text())
    info["sequence"]["fps"] = 1e12
    (rec / "dataset.json").write_text(json.dumps(info))
    api_refuses(InputError, open_recording, rec, names=["dataset.json", "fps", "plausible"])
    assert files_under(tmp_path / "OUT") == []


def test_the_video_refuses_an_implausible_rate_without_overflow(tmp_path):
    pytest.importorskip("av", reason="the video extra (PyAV) is not installed")
    from warpose.video import write_video

    frames = [np.zeros((8, 8, 3), np.uint8)] * 2
    for fps in (1e12, 1e-300):
        api_refuses(OptionError, write_video, tmp_path / "v.mp4", frames, fps=fps, names=["video", "plausible"])
    assert files_under(tmp_path) == []


@pytest.mark.parametrize("entry", ["../outside.png", "depth/../../outside.png", "/etc/outside.png"])
def test_a_tum_list_naming_a_file_outside_its_folder_is_refused(tmp_path, entry):
    """A choice: depth.txt names files inside the recording's folder (TUM's own lists always
    do); one that leaves it, by ``..`` or an absolute path, is refused naming the line."""
    tum = _tum(tmp_path / "tum", [1.0, 1.05])
    (tmp_path / "outside.png").write_bytes((tum / "depth" / "0.png").read_bytes())
    (tum / "depth.txt").write_text(f"1.0 depth/0.png\n1.05 {entry}\n")
    one_line_error(warpose_cli("track", tum, "--out", tmp_path / "OUT", *TINY),
                   ["depth.txt:2", entry, "outside the recording's folder"])
    assert files_under(tmp_path / "OUT") == []
    api_refuses(InputError, open_recording, tum, names=["depth.txt:2", entry])


# --------------------------------------------------------------------------- CPU defaults and progress


def test_the_cpu_defaults_are_smaller_than_the_gpus_and_come_from_track_config(tmp_path):
    cpu, gpu = TrackConfig().for_device("cpu"), TrackConfig().for_device("cuda:0")
    assert cpu.full_budget < gpu.full_budget and cpu.budget <= gpu.budget
    assert (cpu.full_budget, gpu.full_budget) == (DEVICE_BUDGETS["cpu"]["full_budget"],
                                                  DEVICE_BUDGETS["cuda"]["full_budget"])
    assert Tracker("spider", device="cpu").config.full_budget == cpu.full_budget
    assert TrackConfig(full_budget=3e5).for_device("cpu").full_budget == 3e5  # given: kept
    from warpose.cli import build_parser

    args = build_parser().parse_args(["track", "x"])
    assert (args.budget, args.full_budget) == (None, None)  # the CLI repeats no default
    assert args.fresh == TrackConfig().fresh_fraction and args.loss_factor == TrackConfig().loss_factor
    text = " ".join(warpose_cli("track", "--help").stdout.split())
    assert f"{gpu.full_budget:.0e} on a GPU" in text and f"{cpu.full_budget:.0e} on the CPU" in text


def test_the_first_frames_full_search_shows_its_progress(tmp_path):
    rec = _rec(tmp_path / "rec")
    seen = []
    tr = Tracker("spider", API["config"], device="cpu", progress=lambda *a: seen.append(a))
    tr.step([_cloud(rec)])
    assert seen[0] == ("frame 0: full search", 0.0, 3e5) and len(seen) >= 2
    assert all(label == "frame 0: full search" for label, _, _ in seen)
    assert 0 < seen[-1][1] <= 3e5 and [e for _, e, _ in seen] == sorted(e for _, e, _ in seen)
    p = warpose_cli("track", rec, "--out", tmp_path / "OUT", *TINY)
    assert p.returncode == 0, p.stderr
    err = p.stderr.splitlines()
    assert any(ln.startswith("frame 0: full search: 0 of 3e+05 evaluations") for ln in err), p.stderr
    assert any("budgets on the CPU" in ln for ln in err), p.stderr


def _cloud(rec: Path) -> np.ndarray:
    from warpose.clean import prepare_cloud

    r = open_recording(rec)
    return prepare_cloud(r.frame(0).depth, r.intrinsics)



# --------------------------------------------------------------------------- the folder lock

def test_a_track_into_a_folder_another_run_holds_is_refused_and_writes_nothing(tmp_path, lock_holder):
    """The track job takes the output folder's lock (jobs.lock) like infer and synth: a second
    writer is refused in one line naming the holder's PID, and the folder is left as it was."""
    _rec(tmp_path / "rec")
    out = tmp_path / "OUT"
    holder = lock_holder(out)
    before = _snapshot(out)
    one_line_error(warpose_cli("track", "rec", "--out", "OUT", *TINY, cwd=tmp_path),
                   ["OUT", "in use by another warpose run", f"pid {holder.pid}"])
    assert _snapshot(out) == before
    holder.kill()
    holder.wait()
    assert warpose_cli("track", "rec", "--out", "OUT", *TINY, "--quiet", cwd=tmp_path).returncode == 0
    assert (out / "track.jsonl").is_file() and not (out / ".warpose.lock").exists()


@pytest.mark.parametrize("uri", ["memory://x", "s3://bucket/t", "file:///tmp/t"])
def test_a_uri_as_tracks_out_is_refused_by_name(tmp_path, uri):
    """warpose track writes into a local folder: a URI given as --out (with or without --ray) is
    refused in one line naming it, instead of becoming a local folder such as ``memory:/x``."""
    _rec(tmp_path / "rec")
    for extra in ([], ["--ray"]):
        one_line_error(warpose_cli("track", "rec", "--out", uri, *TINY, *extra, cwd=tmp_path), [uri, "local folder"])
        assert sorted(p.name for p in tmp_path.iterdir()) == ["rec"]
