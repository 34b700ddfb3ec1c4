"""Bad input, faults and determinism (issue "Bad input, faults and determinism").

One test per bad input. Each checks (a) the Python API raises warpose's own error type (a
``warpose.WarposeError`` subclass) whose message names the input and the problem, and (b) the
command line (``python -m warpose ...`` in a subprocess) prints ONE line on stderr,
``warpose: error: ...`` naming the input and the problem, exits non-zero without a traceback,
and writes nothing in the output folder (no result, no temporary file).
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from faultkit import run as scaled_run  # noqa: E402  (waits scaled by WARPOSE_TEST_TIMEOUT_SCALE)

import warpose
from warpose import io as wio
from warpose.camera import Intrinsics, load_intrinsics
from warpose.errors import DeviceError, InputError, OptionError, SkeletonError, WarposeError

SMALL = Intrinsics.from_fov(80, 60, 57.0, 48.0)
FAST = ["--skeleton", "spider", "--budget", "3e5", "--population", "16", "--device", "cpu"]
API_FAST = dict(budget=3e5, population=16, device="cpu")

try:
    import hypothesis
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st
except ImportError:  # pragma: no cover - hypothesis is part of .[test]
    hypothesis = None

needs_hypothesis = pytest.mark.skipif(hypothesis is None, reason="hypothesis not installed")


def _cuda_available() -> bool:
    import warp as wp

    wp.config.quiet = True
    return bool(wp.is_cuda_available())


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def warpose_cli(*args, cwd=None, timeout=300) -> subprocess.CompletedProcess:
    env = dict(os.environ, MPLBACKEND="Agg")
    return scaled_run([sys.executable, "-m", "warpose", *map(str, args)], cwd=cwd, env=env,
                      capture_output=True, text=True, timeout=timeout)


def _has(text: str, needles) -> None:
    low = text.lower()
    for n in needles:
        assert str(n).lower() in low, f"{n!r} not in {text!r}"


def cli_refuses(*args, out: Path | None = None, names=(), cwd=None) -> str:
    """Run the command line, expect the one-line refusal and nothing written in ``out`` (by
    default the ``--out`` folder of ``args``); return that line."""
    if out is None:
        out = args[list(args).index("--out") + 1]
    proc = warpose_cli(*args, cwd=cwd)
    assert proc.returncode != 0, f"exit 0\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got:\n{proc.stderr}"
    line = lines[0]
    assert line.startswith("warpose: error: "), line
    _has(line, names)
    out = Path(out)
    assert not out.exists() or not any(out.rglob("*")), f"written in {out}: {sorted(out.rglob('*'))}"
    return line


def api_refuses(exc_type, fn, *args, names=(), **kwargs) -> str:
    with pytest.raises(exc_type) as ei:
        fn(*args, **kwargs)
    assert isinstance(ei.value, WarposeError)
    _has(str(ei.value), names)
    return str(ei.value)


def infer_refuses(tmp_path, *inputs_and_options, names=()):
    return cli_refuses("infer", *FAST, *inputs_and_options, "--out", tmp_path / "out", names=names)


@pytest.fixture(scope="module")
def scene():
    from warpose.synth import random_scene

    return random_scene("spider", np.random.default_rng(11), intrinsics=SMALL, device="cpu")


@pytest.fixture(scope="module")
def good(tmp_path_factory, scene):
    """Valid inputs: a depth PNG with its intrinsics JSON, a PLY, a PCD."""
    d = tmp_path_factory.mktemp("good")
    wio.write_depth_png(d / "depth.png", scene.depth)
    (d / "intr.json").write_text(json.dumps(SMALL.to_dict()))
    wio.write_point_cloud(d / "cloud.ply", scene.points)
    wio.write_point_cloud(d / "cloud.pcd", scene.points)
    return d


def _png(path: Path, array: np.ndarray) -> Path:
    from PIL import Image

    Image.fromarray(array).save(path, format="PNG")
    return path


# --------------------------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------------------------


def test_missing_file(tmp_path):
    api_refuses(InputError, wio.read_point_cloud, tmp_path / "nope.ply", names=["nope.ply", "not found"])
    api_refuses(InputError, wio.load_cloud, tmp_path / "nope.png", names=["nope.png", "not found"])
    infer_refuses(tmp_path, tmp_path / "nope.ply", names=["nope.ply", "not found"])


def test_unreadable_file(tmp_path, good):
    locked = tmp_path / "locked.ply"
    locked.write_bytes((good / "cloud.ply").read_bytes())
    locked.chmod(0)
    try:
        try:
            with open(locked, "rb"):
                readable = True  # root reads it anyway
        except PermissionError:
            readable = False
        if readable:
            pytest.skip("running as root: a chmod 000 file is still readable (see the folder test)")
        api_refuses(InputError, wio.read_point_cloud, locked, names=["locked.ply", "cannot read"])
        infer_refuses(tmp_path, locked, names=["locked.ply", "cannot read"])
    finally:
        locked.chmod(0o644)


def test_a_folder_where_a_file_is_expected(tmp_path):
    folder = tmp_path / "cloud.ply"
    folder.mkdir()
    api_refuses(InputError, wio.read_point_cloud, folder, names=["cloud.ply", "not a regular file"])
    api_refuses(InputError, wio.read_depth_png, folder, names=["cloud.ply", "not a regular file"])
    infer_refuses(tmp_path, folder, names=["cloud.ply", "holds no depth png or point cloud"])


def test_corrupt_png(tmp_path, good):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"this is not a PNG at all")
    api_refuses(InputError, wio.read_depth_png, bad, names=["bad.png", "not a png"])
    infer_refuses(tmp_path, bad, "--intrinsics", good / "intr.json", names=["bad.png", "not a png"])
    cut = tmp_path / "cut.png"
    data = (good / "depth.png").read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    api_refuses(InputError, wio.read_depth_png, cut, names=["cut.png", "corrupt png", "truncated"])
    infer_refuses(tmp_path, cut, "--intrinsics", good / "intr.json", names=["cut.png", "corrupt png"])


def test_corrupt_ply(tmp_path, good):
    cut = tmp_path / "cut.ply"
    data = (good / "cloud.ply").read_bytes()
    cut.write_bytes(data[: len(data) - 100])
    api_refuses(InputError, wio.read_point_cloud, cut, names=["cut.ply", "truncated ply"])
    infer_refuses(tmp_path, cut, names=["cut.ply", "truncated ply"])
    junk = tmp_path / "junk.ply"
    junk.write_bytes(b"\x00\x01\x02 no header")
    api_refuses(InputError, wio.read_point_cloud, junk, names=["junk.ply", "corrupt ply"])
    infer_refuses(tmp_path, junk, names=["junk.ply", "corrupt ply"])


def test_corrupt_pcd(tmp_path, good):
    cut = tmp_path / "cut.pcd"
    data = (good / "cloud.pcd").read_bytes()
    cut.write_bytes(data[: len(data) - 100])
    api_refuses(InputError, wio.read_point_cloud, cut, names=["cut.pcd", "truncated pcd"])
    infer_refuses(tmp_path, cut, names=["cut.pcd", "truncated pcd"])
    junk = tmp_path / "junk.pcd"
    junk.write_text("VERSION 0.7\nFIELDS x y z\n")
    api_refuses(InputError, wio.read_point_cloud, junk, names=["junk.pcd", "corrupt pcd"])
    infer_refuses(tmp_path, junk, names=["junk.pcd", "corrupt pcd"])


def test_depth_png_of_8_bits(tmp_path, good):
    p = _png(tmp_path / "gray8.png", np.full((SMALL.height, SMALL.width), 100, np.uint8))
    api_refuses(InputError, wio.read_depth_png, p, names=["gray8.png", "8-bit", "16-bit"])
    infer_refuses(tmp_path, p, "--intrinsics", good / "intr.json", names=["gray8.png", "8-bit"])


def test_depth_png_with_three_channels(tmp_path, good):
    p = _png(tmp_path / "rgb.png", np.full((SMALL.height, SMALL.width, 3), 100, np.uint8))
    api_refuses(InputError, wio.read_depth_png, p, names=["rgb.png", "RGB", "single-channel"])
    infer_refuses(tmp_path, p, "--intrinsics", good / "intr.json", names=["rgb.png", "3 channel"])


def test_all_zero_depth(tmp_path, good):
    p = _png(tmp_path / "zero.png", np.zeros((SMALL.height, SMALL.width), np.uint16))
    api_refuses(InputError, wio.read_depth_png, p, names=["zero.png", "no valid pixel"])
    infer_refuses(tmp_path, p, "--intrinsics", good / "intr.json", names=["zero.png", "no valid pixel"])


def test_depth_png_and_intrinsics_of_different_sizes(tmp_path, good):
    depth = wio.read_depth_png(good / "depth.png")
    api_refuses(InputError, wio.depth_to_points, depth, "kinect", source="depth.png",
                names=["depth.png", "80x60", "640x480"])
    infer_refuses(tmp_path, good / "depth.png", "--intrinsics", "kinect", names=["depth.png", "80x60", "640x480"])


# --------------------------------------------------------------------------------------------
# intrinsics
# --------------------------------------------------------------------------------------------


def test_intrinsics_json_missing_a_field(tmp_path, good):
    d = SMALL.to_dict()
    del d["cy"]
    p = tmp_path / "no_cy.json"
    p.write_text(json.dumps(d))
    api_refuses(InputError, load_intrinsics, p, names=["no_cy.json", "missing", "cy"])
    infer_refuses(tmp_path, good / "depth.png", "--intrinsics", p, names=["no_cy.json", "missing", "cy"])


@pytest.mark.parametrize("field,value", [("fx", 0.0), ("fy", -50.0)])
def test_non_positive_focal_length(tmp_path, good, field, value):
    p = tmp_path / f"bad_{field}.json"
    p.write_text(json.dumps(dict(SMALL.to_dict(), **{field: value})))
    api_refuses(InputError, load_intrinsics, p, names=[p.name, "focal length", field, "positive"])
    api_refuses(InputError, Intrinsics, 80, 60, 0.0, 50.0, 40.0, 30.0, names=["fx", "positive"])
    infer_refuses(tmp_path, good / "depth.png", "--intrinsics", p, names=[p.name, "focal length", field])


def test_intrinsics_neither_preset_nor_file(tmp_path, good):
    api_refuses(InputError, load_intrinsics, "realsense9000", names=["realsense9000", "preset"])
    infer_refuses(tmp_path, good / "depth.png", "--intrinsics", "realsense9000", names=["realsense9000", "preset"])


# --------------------------------------------------------------------------------------------
# points
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_points_in_npy(tmp_path, scene, bad):
    pts = scene.points.copy()
    pts[[3, 17], 1] = bad
    p = tmp_path / "bad.npy"
    np.save(p, pts)
    api_refuses(InputError, wio.read_point_cloud, p, names=["bad.npy", "2 non-finite"])
    api_refuses(InputError, warpose.infer, pts, "spider", **API_FAST, names=["non-finite"])
    infer_refuses(tmp_path, p, names=["bad.npy", "2 non-finite"])


def test_non_finite_points_in_ply(tmp_path, scene):
    pts = scene.points.copy()
    pts[5, 0] = np.nan
    p = tmp_path / "nan.ply"  # written by hand: warpose's own writer refuses NaN
    p.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex %d\nproperty double x\n"
                  b"property double y\nproperty double z\nend_header\n" % len(pts) + pts.astype("<f8").tobytes())
    api_refuses(InputError, wio.read_point_cloud, p, names=["nan.ply", "1 non-finite"])
    api_refuses(InputError, wio.write_point_cloud, tmp_path / "w.ply", pts, names=["w.ply", "non-finite"])
    assert not (tmp_path / "w.ply").exists()
    infer_refuses(tmp_path, p, names=["nan.ply", "non-finite"])


def test_fewer_points_than_a_predictor_needs(tmp_path, scene):
    pts = scene.points[:10]
    p = tmp_path / "ten.npy"
    np.save(p, pts)
    api_refuses(InputError, warpose.infer, pts, "spider", **API_FAST, names=["10 points", "16", "predictor"])
    api_refuses(InputError, warpose.infer_batch, [scene.points, pts], "spider", sources=["a", "ten.npy"],
                **API_FAST, names=["ten.npy", "10 points"])
    line = infer_refuses(tmp_path, p, names=["ten.npy", "10 points", "predictor"])
    assert line.count("ten.npy") == 1


def test_cloud_left_empty_by_background_removal(tmp_path, scene):
    from warpose.clean import CleanConfig, clean_cloud

    far = scene.points + [0.0, 2.0, 0.0]  # the spider moved 2 m farther from the camera
    assert np.linalg.norm(far, axis=1).min() > 2.0
    p = tmp_path / "far.npy"
    np.save(p, far)
    api_refuses(InputError, clean_cloud, far, CleanConfig(max_range=0.5), names=["no points", "range"])
    infer_refuses(tmp_path, p, "--clean", "on", "--max-range", "0.5", names=["far.npy", "no points", "range"])


def test_batch_of_failures_names_each_input_and_writes_nothing(tmp_path, scene):
    np.save(tmp_path / "ten.npy", scene.points[:10])
    (tmp_path / "junk.ply").write_bytes(b"junk")
    proc = warpose_cli("infer", tmp_path / "ten.npy", tmp_path / "junk.ply", tmp_path / "nope.xyz", *FAST,
                       "--out", tmp_path / "out")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert [ln.split()[2].rstrip(":") for ln in lines[:3]] == [
        str(tmp_path / "ten.npy"), str(tmp_path / "junk.ply"), str(tmp_path / "nope.xyz")]
    assert all(ln.startswith("warpose: error: ") for ln in lines[:3])
    assert "3 input(s) failed, 0 done" in lines[3]
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------------------------
# skeletons
# --------------------------------------------------------------------------------------------

ARM = {"name": "arm", "root": "base", "epsilon": 0.1, "links": [
    {"name": "upper", "parent": "base", "length": [0.25, 0.35], "radius": [0.2, 0.4], "direction": [0, 0, 1],
     "rotation": [{"axis": [1, 0, 0], "range": [-90, 90]}]},
    {"name": "fore", "parent": "upper", "length": 0.3, "radius": [0.2, 0.3],
     "rotation": [{"lower": [0, 0, 0, 1], "upper": [0.7071068, 0, 0, 0.7071068]}]}]}


def _unknown_parent(d):
    d["links"][1]["parent"] = "shoulder"


def _cycle(d):
    d["links"][0]["parent"] = "fore"


def _two_roots(d):
    del d["links"][1]["parent"]


def _bounds(d):
    d["links"][0]["length"] = [0.5, 0.3]


def _negative_length(d):
    d["links"][1]["length"] = -0.3


def _radius(d):
    d["links"][1]["radius"] = [0.2, 1.5]


def _non_unit(d):
    d["links"][1]["rotation"][0]["upper"] = [1.0, 1.0, 0.0, 0.0]


def _zero_quat(d):
    d["links"][1]["rotation"][0]["lower"] = [0.0, 0.0, 0.0, 0.0]


SKELETON_RULES = [  # (break the file, link named, words of the rule)
    (_unknown_parent, "fore", ["unknown parent", "shoulder"]),
    (_cycle, "upper", ["cycle"]),
    (_two_roots, "fore", ["more than one root"]),
    (_bounds, "upper", ["lower bound", "above upper"]),
    (_negative_length, "fore", ["negative length"]),
    (_radius, "fore", ["radius fraction", "outside [0, 1]"]),
    (_non_unit, "fore", ["not a unit quaternion"]),
    (_zero_quat, "fore", ["zero quaternion"]),
]


def test_the_valid_skeleton_file_loads(tmp_path):
    p = tmp_path / "arm.json"
    p.write_text(json.dumps(ARM))
    assert warpose.load_skeleton(p).n_links == 2


@pytest.mark.parametrize("breaks,link,rule", SKELETON_RULES, ids=[r[0].__name__[1:] for r in SKELETON_RULES])
def test_skeleton_rule(tmp_path, breaks, link, rule):
    d = copy.deepcopy(ARM)
    breaks(d)
    p = tmp_path / f"{breaks.__name__[1:]}.json"
    p.write_text(json.dumps(d))
    api_refuses(SkeletonError, warpose.load_skeleton, p, names=[f"'{link}'", *rule])
    api_refuses(SkeletonError, warpose.load_skeleton, d, names=[f"'{link}'", *rule])
    cli_refuses("skeleton", p, out=tmp_path / "out", names=[p.name, f"'{link}'", *rule])


def test_skeleton_file_error_through_infer(tmp_path, scene):
    d = copy.deepcopy(ARM)
    _cycle(d)
    (tmp_path / "loop.toml").write_text(
        'name = "loop"\nroot = "base"\n' + "".join(
            f'[[links]]\nname = "{lk["name"]}"\nparent = "{lk["parent"]}"\nlength = {lk["length"]}\n'
            f'radius = {lk["radius"]}\n' for lk in d["links"]))
    np.save(tmp_path / "c.npy", scene.points)
    api_refuses(SkeletonError, warpose.infer, scene.points, tmp_path / "loop.toml", **API_FAST, names=["cycle"])
    cli_refuses("infer", tmp_path / "c.npy", *FAST, "--skeleton", tmp_path / "loop.toml", "--out", tmp_path / "out",
                names=["loop.toml", "cycle"])


def test_unknown_skeleton_preset(tmp_path):
    api_refuses(SkeletonError, warpose.load_skeleton, "octopus", names=["octopus", "not a preset"])
    cli_refuses("skeleton", "octopus", out=tmp_path / "out", names=["octopus", "not a preset"])


def test_skeleton_file_not_valid_json(tmp_path):
    p = tmp_path / "broken.json"
    p.write_text('{"name": "x", "links": [ {"name": "a",, } ]}')
    api_refuses(SkeletonError, warpose.load_skeleton, p, names=["broken.json", "not valid JSON", "line 1"])
    cli_refuses("skeleton", p, out=tmp_path / "out", names=["broken.json", "not valid JSON"])


def test_skeleton_file_not_valid_toml(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text('name = "x"\n[[links]\nname = "a"\n')
    api_refuses(SkeletonError, warpose.load_skeleton, p, names=["broken.toml", "not valid TOML"])
    cli_refuses("skeleton", p, out=tmp_path / "out", names=["broken.toml", "not valid TOML"])


def test_skeleton_file_missing(tmp_path):
    api_refuses(SkeletonError, warpose.load_skeleton, tmp_path / "gone.json", names=["gone.json", "not found"])
    cli_refuses("skeleton", tmp_path / "gone.json", out=tmp_path / "out", names=["gone.json", "not found"])


# --------------------------------------------------------------------------------------------
# devices and options
# --------------------------------------------------------------------------------------------


def test_unknown_device(tmp_path, good, scene):
    api_refuses(DeviceError, warpose.infer, scene.points, "spider", budget=3e5, population=16, device="tpu",
                names=["tpu", "cpu"])
    cli_refuses("infer", good / "cloud.ply", *FAST, "--device", "tpu", "--out", tmp_path / "out",
                names=["tpu", "unknown device", "cpu"])


@pytest.mark.skipif(_cuda_available(), reason="a CUDA device exists here")
def test_cuda_where_none_exists_says_how_to_choose_the_cpu(tmp_path, good, scene):
    api_refuses(DeviceError, warpose.infer, scene.points, "spider", budget=3e5, population=16, device="cuda:0",
                names=["cuda:0", "no cuda device", "cpu"])
    line = cli_refuses("infer", good / "cloud.ply", *FAST, "--device", "cuda:0", "--out", tmp_path / "out",
                       names=["cuda:0", "no cuda device"])
    assert "--device cpu" in line
    cli_refuses("demo", "--device", "cuda", "--skeleton", "spider", out=tmp_path / "out", names=["--device cpu"])


@pytest.mark.parametrize("value", ["0", "-5", "-1e6", "nan", "lots"])
def test_budget_zero_negative_or_not_a_number(tmp_path, good, scene, value):
    if value in ("0", "-5", "-1e6"):
        api_refuses(OptionError, warpose.infer, scene.points, "spider", budget=float(value), population=16,
                    device="cpu", names=["budget", "positive"])
    # --budget=VALUE: argparse takes "--budget -1e6" for two options (only -5 looks like a number to it)
    cli_refuses("infer", good / "cloud.ply", "--skeleton", "spider", f"--budget={value}", "--out", tmp_path / "out",
                names=["--budget", value])


def test_budget_too_small_for_one_generation(tmp_path, good, scene):
    api_refuses(OptionError, warpose.infer, scene.points, "spider", budget=100, population=16, device="cpu",
                names=["budget", "below"])
    # refused before any input is read: no cloud takes a budget this small
    infer_refuses(tmp_path, good / "cloud.ply", "--budget", "100", names=["budget", "below", "any search"])


def test_population_under_2(tmp_path, good, scene):
    api_refuses(OptionError, warpose.infer, scene.points, "spider", budget=3e5, population=1, device="cpu",
                names=["population", "at least 2"])
    infer_refuses(tmp_path, good / "cloud.ply", "--population", "1", names=["--population", "at least 2"])


def test_depth_scale_zero(tmp_path, good):
    api_refuses(OptionError, wio.read_depth_png, good / "depth.png", depth_scale=0, names=["depth_scale", "positive"])
    infer_refuses(tmp_path, good / "depth.png", "--intrinsics", good / "intr.json", "--depth-scale", "0",
                  names=["--depth-scale", "positive"])


def test_hill_climb_steps_negative(tmp_path, good, scene):
    api_refuses(OptionError, warpose.infer, scene.points, "spider", **API_FAST,
                config=warpose.SearchConfig(hill_climb_steps=-1), names=["hill-climb steps", ">= 0"])
    infer_refuses(tmp_path, good / "cloud.ply", "--hill-climb-steps", "-1", names=["--hill-climb-steps", "-1"])


def test_unknown_variant(tmp_path, good, scene):
    api_refuses(OptionError, warpose.infer, scene.points, "spider", variant="XYZ", **API_FAST,
                names=["XYZ", "variant"])
    infer_refuses(tmp_path, good / "cloud.ply", "--variant", "XYZ", names=["XYZ", "variant"])


@pytest.mark.parametrize("options,names", [
    (["--time-limit", "0"], ["--time-limit", "positive"]),
    (["--seed", "-1"], ["--seed", "at least 0"]),
    (["--batch-size", "0"], ["--batch-size", "at least 1"]),
    (["--voxel", "-0.01"], ["--voxel", ">= 0"]),
    (["--min-range", "3", "--max-range", "1"], ["--max-range", "--min-range", "greater"]),
    (["--clean", "sometimes"], ["--clean", "invalid choice"]),
    (["--no-such-option"], ["unrecognized arguments", "--no-such-option"]),
], ids=["time-limit", "seed", "batch-size", "voxel", "range", "clean", "unknown-option"])
def test_other_options_out_of_range(tmp_path, good, options, names):
    infer_refuses(tmp_path, good / "cloud.ply", *options, names=names)


def test_missing_required_arguments(tmp_path):
    cli_refuses("infer", out=tmp_path / "out", names=["required", "inputs"])
    cli_refuses("eval", tmp_path, out=tmp_path / "out", names=["required", "--data"])
    cli_refuses("frobnicate", out=tmp_path / "out", names=["invalid choice", "frobnicate"])


# --------------------------------------------------------------------------------------------
# atomic outputs and determinism
# --------------------------------------------------------------------------------------------


def test_every_output_is_written_atomically(tmp_path, good):
    out = tmp_path / "out"
    proc = warpose_cli("infer", good / "cloud.ply", *FAST, "--out", out, "--usd", "--histogram")
    assert proc.returncode == 0, proc.stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == ["cloud.png", "cloud.usda", "cloud_predictors.png", "cloud_result.json", "poses.usda",
                     "warpose-run.json"], names
    assert not [n for n in names if n.startswith(".") or ".tmp" in n]
    # a failing writer leaves neither a temporary file nor a changed target
    target = tmp_path / "keep.json"
    target.write_text("old")

    def failing(tmp):
        Path(tmp).write_text("half")
        raise OSError("disk full")

    api_refuses(InputError, wio.atomic_write, target, failing, "result", names=["keep.json", "disk full"])
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["keep.json", "out"]


def test_same_seed_inputs_and_device_give_identical_results_and_another_seed_differs(tmp_path, good):
    runs = {}
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        proc = warpose_cli("infer", good / "cloud.ply", *FAST, "--seed", seed, "--out", tmp_path / name,
                           "--no-picture", "--quiet")
        assert proc.returncode == 0, proc.stderr
        runs[name] = json.loads((tmp_path / name / "cloud_result.json").read_text())
    a, b, c = runs["a"], runs["b"], runs["c"]
    for key in ("genome", "fitness", "evals", "history", "generations", "joint_positions", "seed"):
        assert a[key] == b[key], key
    assert a["seed"] == 3 and c["seed"] == 4
    assert a["genome"] != c["genome"]
    # the Python API gives the same as the command line
    res = warpose.infer(wio.read_point_cloud(good / "cloud.ply"), "spider", seed=3, **API_FAST)
    assert res.genome.tolist() == a["genome"] and res.evals == a["evals"] and res.fitness == a["fitness"]


# --------------------------------------------------------------------------------------------
# properties
# --------------------------------------------------------------------------------------------

_HEADERS = [
    b"",
    b"ply\n",
    b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
    b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
    b"property float z\nend_header\n",
    b"ply\nformat binary_big_endian 1.0\nelement vertex 2\nproperty double x\nproperty double y\n"
    b"property double z\nproperty list uchar int face\nend_header\n",
    b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\n"
    b"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n",
    b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\n"
    b"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA binary\n",
    b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\n"
    b"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA binary_compressed\n",
]


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


if hypothesis is not None:
    _body = st.one_of(
        st.binary(max_size=300),
        st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), max_size=30).map(
            lambda xs: (" ".join(repr(x) for x in xs) + "\n").encode()),
        st.text(alphabet="0123456789 .-e\nnaif", max_size=200).map(str.encode),
    )
    _file_bytes = st.one_of(st.binary(max_size=500), st.tuples(st.sampled_from(_HEADERS), _body).map(b"".join))

    @needs_hypothesis
    @pytest.mark.parametrize("ext", [".ply", ".pcd"])
    @settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(data=_file_bytes)
    def test_random_bytes_never_crash_the_cloud_reader(fuzz_dir, ext, data):
        p = fuzz_dir / f"random{ext}"
        p.write_bytes(data)
        try:
            pts = wio.read_point_cloud(p)
        except InputError as e:
            assert str(p) in str(e)
        else:  # what it does accept is a valid cloud
            assert pts.ndim == 2 and pts.shape[1] == 3 and len(pts) >= 1 and np.isfinite(pts).all()

    @needs_hypothesis
    @settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(n=st.integers(1, 200), bad=st.sampled_from([np.nan, np.inf, -np.inf]), data=st.data())
    def test_clouds_with_non_finite_values_are_always_refused(fuzz_dir, n, bad, data):
        rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
        pts = rng.normal(size=(n, 3))
        k = data.draw(st.integers(1, 3 * n))
        pts.flat[rng.choice(3 * n, size=k, replace=False)] = bad
        n_bad = int(np.count_nonzero(~np.isfinite(pts).all(axis=1)))
        with pytest.raises(InputError, match=f"{n_bad} non-finite"):
            wio.validate_points(pts, source="cloud")
        with pytest.raises(InputError, match="non-finite"):
            warpose.infer(pts, "spider", **API_FAST)
        p = fuzz_dir / "bad.npy"
        np.save(p, pts)
        with pytest.raises(InputError, match="non-finite"):
            wio.read_point_cloud(p)
