"""The built wheel ships kernels/ as warpose.kernels and runs an inference after a plain,
non-editable install into a fresh virtual environment."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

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


def test_wheel_installs_into_a_fresh_venv_and_infers(tmp_path):
    wheel_dir = tmp_path / "wheel"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheel_dir), str(ROOT)],
                   check=True, cwd=tmp_path)
    wheels = list(wheel_dir.glob("warpose-*.whl"))
    assert len(wheels) == 1
    names = zipfile.ZipFile(wheels[0]).namelist()
    for must in ("warpose/kernels/__init__.py", "warpose/kernels/fitness.py", "warpose/kernels/search.py",
                 "warpose/presets/humanoid.json", "warpose/presets/spider.json", "warpose/cli.py"):
        assert must in names, f"{must} missing from the wheel"
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    # warp-lang and numpy come from pip's cache after the first run
    subprocess.run([str(py), "-m", "pip", "install", "-q", str(wheels[0])], check=True, env=env, cwd=tmp_path)
    out = subprocess.run([str(py), "-c", SCRIPT], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "OK" in out.stdout and str(venv) in out.stdout
    cli = subprocess.run([str(venv / "bin" / "warpose"), "skeleton", "humanoid"], capture_output=True, text=True,
                         env=env, cwd=tmp_path)
    assert cli.returncode == 0 and "78 degrees of freedom" in cli.stdout
