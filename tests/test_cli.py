"""The command line end to end (issue "From a real depth camera to a pose").

Every test runs ``python -m warpose ...`` in a subprocess on real files in ``tmp_path``, with
tiny budgets (spider skeleton, population 16, a few 1e5 evaluations) so each run takes seconds
on a CPU. Inputs are synthetic: :func:`warpose.synth.random_scene` with a small camera, a
hand-built standing body in front of a floor and a wall (ray-traced), and ``warpose synth``.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from faultkit import run as scaled_run  # noqa: E402  (waits scaled by WARPOSE_TEST_TIMEOUT_SCALE)

from warpose.camera import Intrinsics

SMALL = Intrinsics.from_fov(80, 60, 57.0, 48.0)  # a small camera: a spider gives ~250 points
FAST = ["--skeleton", "spider", "--budget", "3e5", "--population", "16", "--device", "cpu"]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SUBCOMMANDS = ("demo", "infer", "synth", "eval", "paper", "skeleton", "export", "bench", "view")


def warpose(*args, cwd=None, timeout=300) -> subprocess.CompletedProcess:
    """Run the command line; stdout and stderr as text."""
    env = dict(os.environ, MPLBACKEND="Agg")
    return scaled_run([sys.executable, "-m", "warpose", *map(str, args)], cwd=cwd, env=env,
                      capture_output=True, text=True, timeout=timeout)


def ok(proc: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert proc.returncode == 0, f"exit {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    assert "Traceback" not in proc.stderr
    return proc


def result(path: Path) -> dict:
    d = json.loads(Path(path).read_text())
    assert d["format"] == "warpose-result/1"
    return d


def sigma(points: np.ndarray) -> float:
    """The sigma a result stores: RMS distance of the points from their centroid [m]."""
    return float(np.sqrt(np.mean(np.sum((points - points.mean(0)) ** 2, axis=1))))


def no_temp_files(folder: Path) -> None:
    left = [p.name for p in Path(folder).rglob("*") if p.name.startswith(".") or ".tmp" in p.name]
    assert not left, f"temporary files left in {folder}: {left}"


# --------------------------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """One spider scene seen by an 80 x 60 camera, written in every input format."""
    from warpose import io as wio
    from warpose.synth import random_scene

    d = tmp_path_factory.mktemp("inputs")
    scene = random_scene("spider", np.random.default_rng(7), intrinsics=SMALL, device="cpu")
    (d / "intr.json").write_text(json.dumps(SMALL.to_dict()))
    wio.write_depth_png(d / "mm.png", scene.depth, depth_scale=1000.0)
    wio.write_depth_png(d / "tum.png", scene.depth, depth_scale=5000.0)
    for ext in ("ply", "pcd", "xyz", "npy"):
        wio.write_point_cloud(d / f"cloud_{ext}.{ext}", scene.points)
    return {"dir": d, "points": scene.points, "depth": scene.depth}


@pytest.fixture(scope="module")
def paper_png(tmp_path_factory):
    """A 640 x 480 depth PNG from the paper's camera (for the --intrinsics preset)."""
    from warpose import io as wio
    from warpose.synth import random_scene

    d = tmp_path_factory.mktemp("paper")
    scene = random_scene("spider", np.random.default_rng(3), intrinsics="paper", device="cpu")
    wio.write_depth_png(d / "frame.png", scene.depth)
    return d / "frame.png"


def test_point_cloud_formats_ply_pcd_xyz_npy_are_read_and_json_summary_parses(small, tmp_path):
    d = small["dir"]
    names = [f"cloud_{e}" for e in ("ply", "pcd", "xyz", "npy")]
    proc = ok(warpose("infer", *[d / f"{n}.{n[6:]}" for n in names], *FAST, "--out", tmp_path / "out", "--json"))
    summary = json.loads(proc.stdout)  # --json: stdout is exactly one JSON document
    assert summary["failed"] == [] and len(summary["results"]) == 4
    for n in names:
        res = result(tmp_path / "out" / f"{n}_result.json")
        assert (tmp_path / "out" / f"{n}.png").read_bytes()[:8] == PNG_SIGNATURE
        assert res["n_points"] == len(small["points"])  # clouds are not cleaned by default
        assert res["skeleton"] == "spider" and res["evals"] > 0 and np.isfinite(res["fitness"])
        # PCD stores float32: the spread matches to float32 precision
        assert res["sigma"] == pytest.approx(sigma(small["points"]), rel=1e-5)
    assert {m["input"] for m in summary["results"]} == {str(d / f"{n}.{n[6:]}") for n in names}


def test_depth_png_with_intrinsics_json_is_read_and_quiet_prints_nothing_on_stderr(small, tmp_path):
    d = small["dir"]
    proc = ok(warpose("infer", d / "mm.png", *FAST, "--intrinsics", d / "intr.json", "--clean", "off",
                      "--out", tmp_path, "--quiet"))
    assert proc.stderr == ""
    res = result(tmp_path / "mm_result.json")
    assert (tmp_path / "mm.png").read_bytes()[:8] == PNG_SIGNATURE
    assert res["n_points"] == int(np.count_nonzero(small["depth"]))
    # back-projected with the JSON camera (depth rounded to the millimetre)
    assert res["sigma"] == pytest.approx(sigma(small["points"]), abs=2e-3)


def test_depth_scale_5000_reads_tum_style_png_in_meters(small, tmp_path):
    d = small["dir"]
    ok(warpose("infer", d / "tum.png", *FAST, "--intrinsics", d / "intr.json", "--clean", "off",
               "--depth-scale", "5000", "--out", tmp_path / "right"))
    right = result(tmp_path / "right" / "tum_result.json")
    assert right["n_points"] == int(np.count_nonzero(small["depth"]))
    assert right["sigma"] == pytest.approx(sigma(small["points"]), abs=1e-3)
    # the same file read as millimetres is 5 times too large: the option is applied
    ok(warpose("infer", d / "tum.png", *FAST, "--intrinsics", d / "intr.json", "--clean", "off",
               "--budget", "1e6", "--out", tmp_path / "wrong", "--quiet"))
    wrong = result(tmp_path / "wrong" / "tum_result.json")
    assert wrong["sigma"] == pytest.approx(5 * right["sigma"], rel=1e-3)


def test_depth_png_with_intrinsics_preset(paper_png, tmp_path):
    from warpose import io as wio

    ok(warpose("infer", paper_png, *FAST, "--intrinsics", "paper", "--clean", "off", "--budget", "6e5",
               "--out", tmp_path))
    res = result(tmp_path / "frame_result.json")
    expect = wio.depth_to_points(wio.read_depth_png(paper_png), "paper")
    assert res["n_points"] == len(expect)
    assert res["sigma"] == pytest.approx(sigma(expect), rel=1e-6)
    assert (tmp_path / "frame.png").read_bytes()[:8] == PNG_SIGNATURE


# --------------------------------------------------------------------------------------------
# clean-up through the command line
# --------------------------------------------------------------------------------------------

FLOOR_Z, WALL_Y, BODY_Y = -1.0, 3.5, 2.5  # camera at the origin, 1 m above the floor
BODY = [  # capsules (a, b, r) of a person standing on the floor, world [m]
    ((-0.10, BODY_Y, -0.95), (-0.10, BODY_Y, -0.50), 0.06), ((0.10, BODY_Y, -0.95), (0.10, BODY_Y, -0.50), 0.06),
    ((-0.10, BODY_Y, -0.50), (-0.10, BODY_Y, -0.05), 0.08), ((0.10, BODY_Y, -0.50), (0.10, BODY_Y, -0.05), 0.08),
    ((0.00, BODY_Y, 0.00), (0.00, BODY_Y, 0.50), 0.16), ((0.00, BODY_Y, 0.68), (0.00, BODY_Y, 0.72), 0.11),
    ((-0.22, BODY_Y, 0.45), (-0.30, BODY_Y, -0.05), 0.05), ((0.22, BODY_Y, 0.45), (0.30, BODY_Y, -0.05), 0.05),
]
ROOM = Intrinsics.from_fov(320, 240, 57.0, 48.0)


def _body_distance(p: np.ndarray) -> np.ndarray:
    """Distance of each point to the nearest body capsule surface [m]."""
    a = np.array([c[0] for c in BODY]); b = np.array([c[1] for c in BODY]); r = np.array([c[2] for c in BODY])
    ab = b - a
    t = np.clip(((p[:, None, :] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    q = a + t[..., None] * ab
    return np.abs(np.linalg.norm(p[:, None, :] - q, axis=-1) - r).min(axis=1)


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    """The body ray-traced with a floor plane, a wall behind it and 300 flying-pixel outliers;
    written as a depth PNG (+ intrinsics JSON) and as a PLY of the back-projected points."""
    from warpose import io as wio
    from warpose.render import render_depth

    d = tmp_path_factory.mktemp("room")
    a = np.array([c[0] for c in BODY]); b = np.array([c[1] for c in BODY]); r = np.array([c[2] for c in BODY])
    body, link = render_depth(a, b, r, ROOM, device="cpu")
    body = body.astype(np.float64)
    v = np.mgrid[0:ROOM.height, 0:ROOM.width][0].astype(np.float64)
    dy = (v - ROOM.cy) / ROOM.fy  # camera-frame ray (.., dy, 1): world z = -dy * depth
    floor = np.where(dy > 0, -FLOOR_Z / np.where(dy > 0, dy, 1.0), np.inf)
    background = np.minimum(floor, WALL_Y)
    depth = np.where((body > 0) & (body < background), body, background)
    rng = np.random.default_rng(0)
    fly = rng.choice(depth.size, 300, replace=False)
    depth.flat[fly] *= rng.uniform(0.3, 0.85, fly.size)
    body_px = (link >= 0) & np.isin(np.arange(depth.size).reshape(depth.shape), fly, invert=True)
    wio.write_depth_png(d / "room.png", depth)
    (d / "room.json").write_text(json.dumps(ROOM.to_dict()))
    points = wio.depth_to_points(depth, ROOM)
    wio.write_point_cloud(d / "room.ply", points)
    body_points = wio.depth_to_points(np.where(body_px, depth, 0.0), ROOM)
    return {"dir": d, "points": points, "body": body_points}


def test_clean_on_removes_floor_wall_and_outliers_and_keeps_the_body(room, tmp_path):
    from warpose.clean import CleanConfig, clean_cloud, voxel_downsample

    proc = ok(warpose("infer", room["dir"] / "room.ply", *FAST, "--clean", "on", "--out", tmp_path / "on",
                      "--json", "--no-picture"))
    meta = json.loads(proc.stdout)["results"][0]
    res = result(tmp_path / "on" / "room_result.json")

    report = {}
    kept = clean_cloud(room["points"], CleanConfig(), report=report)
    assert res["n_points"] == len(kept) == meta["points"]  # the CLI runs exactly clean_cloud's defaults
    assert meta["clean"]["kept"] == len(kept)
    assert {k: meta["clean"][k] for k in ("range", "voxel", "floor", "walls", "outliers", "cluster")} == \
        {k: report[k] for k in ("range", "voxel", "floor", "walls", "outliers", "cluster")}
    assert meta["clean"]["floor"] > 5000 and meta["clean"]["walls"] > 30000 and meta["clean"]["outliers"] > 100
    assert {p["kind"] for p in meta["clean"]["planes"]} == {"floor", "wall"}
    assert "clean-up kept" in proc.stderr
    # what is left is the body: every point on a capsule surface, nearly all of the body there
    assert _body_distance(kept).max() < 0.02
    assert len(kept) >= 0.9 * len(voxel_downsample(room["body"], 0.01))
    assert res["n_points"] < 0.1 * len(room["points"])


def test_clean_options_are_wired_no_floor_keeps_more_points(room, tmp_path):
    from warpose.clean import CleanConfig, clean_cloud

    ok(warpose("infer", room["dir"] / "room.ply", *FAST, "--clean", "on", "--out", tmp_path / "default",
               "--no-picture", "--quiet"))
    proc = ok(warpose("infer", room["dir"] / "room.ply", *FAST, "--clean", "on", "--no-floor", "--out",
                      tmp_path / "floor", "--no-picture", "--json", "--budget", "1e6"))
    default = result(tmp_path / "default" / "room_result.json")["n_points"]
    floor = result(tmp_path / "floor" / "room_result.json")["n_points"]
    assert floor > default + 5000
    assert floor == len(clean_cloud(room["points"], CleanConfig(remove_floor=False)))
    assert json.loads(proc.stdout)["results"][0]["clean"]["floor"] == 0
    # --clean off on a cloud: every point goes to the search
    ok(warpose("infer", room["dir"] / "room.ply", *FAST, "--clean", "off", "--budget", "3e6",
               "--out", tmp_path / "off", "--no-picture", "--quiet"))
    assert result(tmp_path / "off" / "room_result.json")["n_points"] == len(room["points"])


def test_depth_png_is_cleaned_by_default(room, tmp_path):
    from warpose import io as wio
    from warpose.clean import CleanConfig, clean_cloud

    png = room["dir"] / "room.png"
    ok(warpose("infer", png, *FAST, "--intrinsics", room["dir"] / "room.json", "--out", tmp_path, "--no-picture"))
    expect = clean_cloud(wio.depth_to_points(wio.read_depth_png(png), ROOM), CleanConfig())
    assert result(tmp_path / "room_result.json")["n_points"] == len(expect)
    assert _body_distance(expect).max() < 0.02


# --------------------------------------------------------------------------------------------
# batches
# --------------------------------------------------------------------------------------------


def test_batch_with_a_corrupt_input_finishes_the_others_and_reruns_skip_done_ones(small, tmp_path):
    from warpose import io as wio

    batch = tmp_path / "batch"
    batch.mkdir()
    wio.write_point_cloud(batch / "a.ply", small["points"])
    wio.write_point_cloud(batch / "c.npy", small["points"] + [0.0, 0.2, 0.0])
    (batch / "b.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 100\nproperty float x\n"
                                  b"property float y\nproperty float z\nend_header\n0 1 2\n")
    (batch / "notes.txt").write_text("not an input")  # ignored: not a known extension
    out = tmp_path / "out"

    first = warpose("infer", batch, *FAST, "--out", out, "--no-picture")
    assert first.returncode == 1, first.stderr
    assert "Traceback" not in first.stderr
    assert (out / "a_result.json").is_file() and (out / "c_result.json").is_file()
    assert not (out / "b_result.json").exists()
    bad = [line for line in first.stderr.splitlines() if "b.ply" in line]
    assert len(bad) == 1 and bad[0].startswith("warpose: error: ") and "truncated PLY" in bad[0]
    assert "1 input(s) failed, 2 done" in first.stderr
    assert "a.ply: fitness" in first.stdout and "c.npy: fitness" in first.stdout
    stamp = {n: (out / n).stat().st_mtime_ns for n in ("a_result.json", "c_result.json")}

    # a glob: the same files; finished ones are skipped, the corrupt one fails again
    second = warpose("infer", str(batch / "[abc].*"), *FAST, "--out", out, "--no-picture")
    assert second.returncode == 1
    assert second.stderr.count("already done") == 2 and "b.ply" in second.stderr
    assert {n: (out / n).stat().st_mtime_ns for n in stamp} == stamp

    third = warpose("infer", batch, *FAST, "--out", out, "--force", "--no-picture")
    assert third.returncode == 1 and "already done" not in third.stderr
    assert all((out / n).stat().st_mtime_ns != t for n, t in stamp.items())
    no_temp_files(out)


# --------------------------------------------------------------------------------------------
# the other commands
# --------------------------------------------------------------------------------------------


def test_help_of_warpose_and_every_subcommand_exits_0_and_shows_defaults():
    top = ok(warpose("--help"))
    for cmd in SUBCOMMANDS:
        assert cmd in top.stdout
    for cmd in SUBCOMMANDS:
        proc = ok(warpose(cmd, "--help"))
        assert proc.stdout.startswith(f"usage: warpose {cmd}")
        text = " ".join(proc.stdout.split())  # help text wraps lines
        assert "(default:" in text or cmd == "skeleton", cmd  # skeleton's options have no default to show
        assert "(default: None)" not in text and text.count("(default: Warp's preferred device)") <= 1, cmd
        assert not re.search(r"\(default:[^)]*\) \(default:", text), cmd  # each default once
    infer = " ".join(warpose("infer", "--help").stdout.split())
    assert "(default: 1000)" in infer and "(default: humanoid)" in infer and "default: 1e8 on a GPU" in infer
    assert "intrinsics.json beside the images" in infer
    assert "(default: 1e9)" in " ".join(warpose("paper", "--help").stdout.split())


def test_skeleton_lists_dof_and_draws_a_png(tmp_path):
    proc = ok(warpose("skeleton", "humanoid"))
    assert "78 degrees of freedom" in proc.stdout
    assert "34 degrees of freedom" in ok(warpose("skeleton", "spider")).stdout
    # a skeleton file: validated, listed and drawn
    arm = {"name": "arm", "root": "base", "epsilon": 0.1, "links": [
        {"name": "upper", "parent": "base", "length": [0.25, 0.35], "radius": [0.2, 0.4], "direction": [0, 0, 1],
         "rotation": [{"axis": [1, 0, 0], "range": [-90, 90]}, {"axis": [0, 1, 0], "range": [-45, 45]}]},
        {"name": "fore", "parent": "upper", "length": 0.3, "radius": [0.2, 0.3], "attach": 1.0,
         "rotation": [{"lower": [0, 0, 0, 1], "upper": [0.7071068, 0, 0, 0.7071068]}]}]}
    (tmp_path / "arm.json").write_text(json.dumps(arm))
    proc = ok(warpose("skeleton", tmp_path / "arm.json", "--draw", tmp_path / "arm.png"))
    # 6 (root) + upper: length 1 + radius 1 + 2 rotations; fore: radius 1 + 1 rotation = 12
    assert "12 degrees of freedom" in proc.stdout and "upper" in proc.stdout and "fore" in proc.stdout
    assert (tmp_path / "arm.png").read_bytes()[:8] == PNG_SIGNATURE
    again = json.loads(ok(warpose("skeleton", tmp_path / "arm.json", "--json")).stdout)
    assert [lk["name"] for lk in again["links"]] == ["upper", "fore"]


@pytest.fixture(scope="module")
def synth_fits(tmp_path_factory):
    """``warpose synth -n 2`` then ``warpose infer`` on its clouds."""
    base = tmp_path_factory.mktemp("synth")
    data, fits = base / "data", base / "fits"
    ok(warpose("synth", "-n", "2", "--skeleton", "spider", "--out", data, "--seed", "5", "--device", "cpu"))
    ok(warpose("infer", str(data / "*_cloud.ply"), *FAST, "--budget", "1e6", "--out", fits, "--no-picture", "--no-usd", "--quiet"))
    return data, fits


def test_synth_then_eval_prints_the_four_metrics(synth_fits):
    data, fits = synth_fits
    assert sorted(p.name for p in data.iterdir()) == [
        "0000_cloud.ply", "0000_depth.png", "0000_truth.json",
        "0001_cloud.ply", "0001_depth.png", "0001_truth.json", "dataset.json", "intrinsics.json"]
    assert sorted(p.name for p in fits.iterdir()) == ["0000_cloud_result.json", "0001_cloud_result.json", "warpose-run.json"]
    proc = ok(warpose("eval", fits, "--data", data))
    assert "2 result(s)" in proc.stdout
    for metric in ("Fit", "Abs", "RMS", "Joint"):
        line = next(ln for ln in proc.stdout.splitlines() if ln.split() and ln.split()[0] == metric)
        assert "±" in line
    js = json.loads(ok(warpose("eval", *sorted(fits.glob("*_result.json")), "--data", data, "--json")).stdout)
    assert js["n"] == 2 and set(js["metrics"]) == {"Fit", "Abs", "RMS", "Joint", "JointSym"}
    assert all(np.isfinite(m["mean"]) for m in js["metrics"].values())


def test_export_writes_a_usda_stage(synth_fits, tmp_path):
    data, fits = synth_fits
    results = sorted(fits.glob("*_result.json"))
    ok(warpose("export", *results, "--out", tmp_path / "poses.usda",
               "--points", data / "0000_cloud.ply", data / "0001_cloud.ply"))
    text = (tmp_path / "poses.usda").read_text()
    assert text.startswith("#usda")
    no_temp_files(tmp_path)


def test_demo_spider_exits_0_and_prints_a_joint_error(tmp_path):
    proc = ok(warpose("demo", "--budget", "3e6", "--skeleton", "spider", "--device", "cpu", cwd=tmp_path))
    assert "mean joint error" in proc.stdout and " m over 9 joints" in proc.stdout
    assert list(tmp_path.iterdir()) == []  # without --out the demo writes nothing


def test_color_image_is_drawn_under_the_skeleton(small, tmp_path):
    """--color: the picture's first panel shows the registered colour image."""
    from PIL import Image

    h, w = small["depth"].shape
    rgb = np.zeros((h, w, 3), dtype=np.uint8)
    rgb[..., 0] = 200  # a red frame
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    out = tmp_path / "out"
    ok(warpose("infer", small["dir"] / "mm.png", *FAST, "--intrinsics", small["dir"] / "intr.json",
               "--color", tmp_path / "rgb.png", "--out", out))
    assert (out / "mm.png").read_bytes()[:8] == PNG_SIGNATURE
    bad = warpose("infer", small["dir"] / "mm.png", small["dir"] / "tum.png", *FAST, "--color", tmp_path / "rgb.png",
                  "--out", tmp_path / "out2")
    assert bad.returncode == 2 and "--color" in bad.stderr


def test_demo_refuses_a_budget_too_small_before_the_wait_for_the_searchs_kernels(tmp_path):
    """From an empty kernel cache: a budget no cloud takes is refused before anything is
    compiled or ray-traced; one too small for the demo's own cloud once the ray tracer alone
    has compiled and rendered it, before the search's kernels compile (the long wait)."""
    env = dict(os.environ, MPLBACKEND="Agg", WARP_CACHE_PATH=str(tmp_path / "cache"))

    def demo(*args):
        return subprocess.run([sys.executable, "-m", "warpose", "demo", "--device", "cpu", *args], cwd=tmp_path,
                              env=env, capture_output=True, text=True, timeout=900)

    def compiled():
        return sorted(p.name for p in (tmp_path / "cache").rglob("wp_*") if p.is_dir())

    p = demo("--budget", "1e4")
    assert p.returncode == 2 and p.stdout == "", p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warpose: error: budget 1e+04 evaluations is below the"), lines
    assert "any search of humanoid" in lines[0]
    assert compiled() == []  # nothing compiled, nothing ray-traced
    # above what any search of the default (REV, a population of 64) takes (about 3.6e4), below what the demo's
    # cloud needs (about 2.6e5)
    p = demo("--budget", "1e5")
    assert p.returncode == 2 and p.stdout == "", p.stderr
    err = p.stderr.strip().splitlines()
    assert err[-1].startswith("warpose: error: budget 1e+05 evaluations is below the") and " points " in err[-1], err
    assert any("compiling the ray tracer's kernels (first run only)" in line for line in err), err
    assert any(line.startswith("rendering") for line in err), err
    assert not any("compiling kernels" in line for line in err), err  # the search's kernels were never waited for
    assert compiled() and all(n.startswith("wp_warpose.kernels.raycast") for n in compiled()), compiled()
    assert list(tmp_path.glob("demo*")) == []


def test_demo_says_each_phase_on_stderr_in_order(tmp_path):
    proc = ok(warpose("demo", "--budget", "3e6", "--skeleton", "spider", "--device", "cpu", "--out", tmp_path / "d"))
    err = proc.stderr.splitlines()

    def at(words):
        hits = [i for i, line in enumerate(err) if words in line]
        assert hits, (words, err)
        return hits[0]

    start, render, search, write = at("demo of a random spider pose"), at("rendering"), at("searching"), at("writing: ")
    assert start < render < search < write, err
    compile_line = [i for i, line in enumerate(err) if "kernels: cached" in line or "compiling kernels" in line]
    assert compile_line and render < compile_line[0] < search, err  # the search's kernels: compiled or cached
    assert str(tmp_path / "d" / "demo_result.json") in err[write]
    assert "mean joint error" in proc.stdout and (tmp_path / "d" / "demo_result.json").is_file()
    assert "CPU: searches at" not in proc.stderr  # a budget was given: no note of the default


def test_infer_on_the_cpu_without_a_budget_takes_the_cpus_default_and_says_so(small, tmp_path):
    from warpose.jobs import DEVICE_BUDGETS

    args = ["infer", small["dir"] / "cloud_ply.ply", "--skeleton", "spider", "--population", "16", "--device", "cpu",
            "--no-picture", "--no-usd", "--time-limit", "1"]
    proc = ok(warpose(*args, "--out", tmp_path / "a"))
    notes = [line for line in proc.stderr.splitlines() if "CPU: searches at" in line]
    assert notes == ["warpose: note: CPU: searches at 1e8 evaluations an image (the CPU's default); pass --budget 1e9 "
                     "for the paper's budget"], proc.stderr
    assert result(tmp_path / "a" / "cloud_ply_result.json")["budget"] == DEVICE_BUDGETS["cpu"]
    proc = ok(warpose(*args, "--budget", "3e5", "--out", tmp_path / "b"))
    assert "CPU: searches at" not in proc.stderr
    assert result(tmp_path / "b" / "cloud_ply_result.json")["budget"] == 3e5


def test_infer_on_the_cpu_without_a_population_takes_the_searchs_and_records_it(small, tmp_path):
    """No --population on the CPU: the search's own (64, 8 steps; the CPU has none of its own
    since 2026-12-25 (c)), recorded in the folder's run record and not named in a note;
    --population given: that one, with the search's own steps."""
    from warpose.jobs import DEVICE_POPULATIONS

    args = ["infer", small["dir"] / "cloud_ply.ply", "--skeleton", "spider", "--budget", "3e6", "--device", "cpu",
            "--no-picture", "--no-usd", "--time-limit", "1"]
    proc = ok(warpose(*args, "--out", tmp_path / "a"))
    assert "a population" not in proc.stderr and "hill-climbing steps" not in proc.stderr, proc.stderr
    record = json.loads((tmp_path / "a" / "warpose-run.json").read_text())
    assert record["settings"]["population"] == DEVICE_POPULATIONS["cpu"] == 64
    assert record["settings"]["hill_climb_steps"] == 8
    proc = ok(warpose(*args, "--population", "16", "--out", tmp_path / "b"))
    assert "CPU: a population" not in proc.stderr and "hill-climbing steps" not in proc.stderr
    settings = json.loads((tmp_path / "b" / "warpose-run.json").read_text())["settings"]
    assert settings["population"] == 16 and settings["hill_climb_steps"] == 8
    ok(warpose(*args, "--hill-climb-steps", "4", "--out", tmp_path / "c"))  # its steps, the search's population
    settings = json.loads((tmp_path / "c" / "warpose-run.json").read_text())["settings"]
    assert settings["population"] == 64 and settings["hill_climb_steps"] == 4
