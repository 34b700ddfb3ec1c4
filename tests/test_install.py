"""The built wheel, installed with no extras into a fresh virtual environment, runs the README's
Quick start: every command exits 0 with its files, the first run says that it compiles the
kernels (and a second run does not), and a feature whose extra is missing is one line, exit 2,
with nothing written.

The first run on a machine downloads the dependencies (warp-lang, open3d, usd-core, ...) into
pip's cache; later runs install them from there.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faultkit import first_line, interrupt, run, start  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow

SCRIPT = r"""
import sys, numpy as np, warpose, warpose.kernels
from warpose.skeleton import load_skeleton
from warpose.synth import surface_points
assert "site-packages" in warpose.kernels.__file__, warpose.kernels.__file__
skel = load_skeleton("spider")
rng = np.random.default_rng(0)
g = skel.random_genomes(rng, 1)[0]; g[0:3] = [0.0, 0.7, 0.0]
pts = surface_points(skel.pose(g), 640, rng)
r = warpose.infer(pts, skel, budget=4e5, population=16, device="cpu", seed=0)
assert np.isfinite(r.fitness) and r.evals <= 4e5, (r.fitness, r.evals)
print("OK", warpose.kernels.__file__, r.fitness, r.evals)
"""

# A command that scales out over Ray (the `ray` extra, not installed here) checks its extra
# first thing, through warpose.extras.require, and must fail before it writes anything.
MISSING_EXTRA = r"""
import sys
from warpose import cli, extras

def cmd_ray(args, rep):
    extras.require("ray", "--ray")
    args.out.mkdir(parents=True)  # the work; never reached
    (args.out / "demo_result.json").write_text("{}")
    return 0

cli.COMMANDS["demo"] = cmd_ray
sys.exit(cli.main(["demo", "--out", "ray-out"]))
"""


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    """(python, bin folder, environment, work folder) of a fresh venv holding the wheel only."""
    tmp = tmp_path_factory.mktemp("install")
    wheel_dir = tmp / "wheel"
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheel_dir), str(ROOT)],
        check=True, cwd=tmp, timeout=600)
    wheels = list(wheel_dir.glob("warpose-*.whl"))
    assert len(wheels) == 1
    names = zipfile.ZipFile(wheels[0]).namelist()
    for must in ("warpose/kernels/__init__.py", "warpose/kernels/fitness.py", "warpose/kernels/search.py",
                 "warpose/search/run.py", "warpose/kernels/operators.py",
                 "warpose/presets/humanoid.json", "warpose/presets/spider.json", "warpose/cli/__init__.py", "warpose/device.py",
                 "warpose/extras.py", "warpose/view.py"):
        assert must in names, f"{must} missing from the wheel"
    for info in zipfile.ZipFile(wheels[0]).infolist():  # the kernels as files, not the source tree's link
        if info.filename.startswith("warpose/kernels"):
            assert (info.external_attr >> 16) & 0o170000 in (0, 0o100000) and info.file_size > 0, info.filename
    assert {n.split("/")[2] for n in names if n.startswith("warpose/kernels/")} >= {
        p.name for p in (ROOT / "kernels").glob("*.py")}, "a kernels/ module is missing from the wheel"
    meta = zipfile.ZipFile(wheels[0]).read(next(n for n in names if n.endswith("METADATA"))).decode()
    for dep in ("warp-lang", "numpy", "open3d", "usd-core", "pillow", "matplotlib", "viser"):
        assert any(line.lower().startswith(f"requires-dist: {dep}") and "extra ==" not in line
                   for line in meta.splitlines()), f"{dep} is not a plain dependency"
    v = tmp / "venv"
    run([sys.executable, "-m", "venv", str(v)], check=True, timeout=300)
    py = v / "bin" / "python"
    env = {k: val for k, val in os.environ.items() if k not in ("PYTHONPATH", "WARP_CACHE_PATH")}
    env["MPLBACKEND"] = "Agg"
    run([str(py), "-m", "pip", "install", "-q", str(wheels[0])], check=True, env=env, cwd=tmp, timeout=3000)
    work = tmp / "work"
    work.mkdir()
    return py, v / "bin", env, work


def test_the_wheel_ships_the_kernels_and_infers_through_the_api(venv):
    py, _, env, work = venv
    out = run([str(py), "-c", SCRIPT], capture_output=True, text=True, env=env, cwd=work, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "OK" in out.stdout and str(py.parents[1]) in out.stdout
    for extra in ("ray", "models"):  # no extra came with it
        got = run([str(py), "-c", f"import warpose.extras as e; print(e.available({extra!r}))"],
                  capture_output=True, text=True, env=env, cwd=work, timeout=120)
        assert got.stdout.strip() == "False", (extra, got.stdout, got.stderr)


def test_the_quick_start_runs_after_a_plain_install(venv, tmp_path):
    py, bindir, env, work = venv
    env = dict(env, WARP_CACHE_PATH=str(tmp_path / "warp-cache"))  # an empty kernel cache: a first run

    def warpose(*args, first=False):
        p = run([str(bindir / "warpose"), *map(str, args)], capture_output=True, text=True, env=env, cwd=work,
                timeout=900)
        assert p.returncode == 0, (args, p.stderr[-3000:])
        assert "Traceback" not in p.stderr and "CUDA driver" not in p.stderr, (args, p.stderr[-3000:])
        if first:  # said before the wait, and how long it took after
            assert "warpose: compiling kernels (first run only" in p.stderr, p.stderr
            assert "kernel module(s) for cpu in" in p.stderr and str(tmp_path / "warp-cache") in p.stderr, p.stderr
        else:
            assert "compiling kernels" not in p.stderr, (args, p.stderr)  # the cache holds them now
        return p

    def files(folder, *names):
        for n in names:
            f = work / folder / n
            assert f.is_file() and f.stat().st_size > 0, f"{f} was not written"

    warpose("demo", "--out", "demo", "--budget", 2e6, first=True)
    files("demo", "demo_result.json", "demo.png", "demo.usda", "demo_cloud.ply", "demo_depth.png")
    warpose("synth", "-n", 2, "--out", "data")
    files("data", "0000_depth.png", "0000_cloud.ply", "0000_truth.json", "0001_truth.json", "intrinsics.json")
    warpose("infer", "data/0000_depth.png", "data/0001_cloud.ply", "--out", "fits", "--budget", 1e6, "--population", 64)
    files("fits", "0000_depth_result.json", "0000_depth.png", "0000_depth.usda", "0001_cloud_result.json",
          "0001_cloud.png", "0001_cloud.usda")
    png = json.loads((work / "fits" / "0000_depth_result.json").read_text())
    assert png["intrinsics"]["from"] == str(Path("data") / "intrinsics.json")  # synth's camera, not kinect
    ev = warpose("eval", "fits", "--data", "data")
    assert "2 result(s)" in ev.stdout and "Joint*" in ev.stdout and "JointSym" not in ev.stdout
    warpose("export", "fits/0000_depth_result.json", "fits/0001_cloud_result.json", "--out", "poses.usda",
        "--points", "data/0000_cloud.ply", "data/0001_cloud.ply")
    files(".", "poses.usda")
    warpose("skeleton", "humanoid", "--draw", "skeleton.png")
    files(".", "skeleton.png")
    # warpose view starts its server from the plain install too (viser is a dependency)
    v = start([str(bindir / "warpose"), "view", "fits", "--port", "0"], stdout=subprocess.PIPE,
              stderr=subprocess.PIPE, text=True, env=env, cwd=work)
    try:
        line = first_line(v, 60)
    finally:  # stopped however the wait ended (its process group killed if Ctrl-C does not end it)
        rc, _, err = interrupt(v, 60)
    assert line.startswith("warpose view: http://") and "(2 frames;" in line, (line, err[-3000:])
    assert rc == 0, err[-3000:]


def test_a_feature_whose_extra_is_missing_is_one_line_exit_2_and_writes_nothing(venv):
    py, _, env, work = venv
    p = run([str(py), "-c", MISSING_EXTRA], capture_output=True, text=True, env=env, cwd=work, timeout=120)
    assert p.returncode == 2, (p.returncode, p.stderr[-3000:])
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0] == "warpose: error: --ray needs the ray extra (ray not installed): pip install 'warpose[ray]'"
    assert not (work / "ray-out").exists()
