"""A batch killed part-way leaves no partial file, and the rerun finishes the rest with the
results an uninterrupted run gives."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from faultkit import run as scaled_run, start, stop, timeout_s  # noqa: E402  (waits scaled by WARPOSE_TEST_TIMEOUT_SCALE)

from warpose.skeleton import load_skeleton
from warpose.synth import surface_points

ARGS = ["--skeleton", "spider", "--budget", "1.5e6", "--population", "16", "--device", "cpu", "--quiet",
        "--no-picture", "--seed", "3"]


def _clouds(folder: Path, n: int) -> list[Path]:
    skel = load_skeleton("spider")
    rng = np.random.default_rng(11)
    paths = []
    for i in range(n):
        g = skel.random_genomes(rng, 1)[0]
        g[0:3] = [0.0, 0.7, 0.0]
        pts = surface_points(skel.pose(g), 1500, rng)
        p = folder / f"cloud{i}.npy"
        np.save(p, pts)
        paths.append(p)
    return paths


def _run(inputs, out: Path, *extra) -> subprocess.CompletedProcess:
    return scaled_run([sys.executable, "-m", "warpose", "infer", *map(str, inputs), "--out", str(out), *ARGS, *extra],
                      capture_output=True, text=True, timeout=900)


def _leftovers(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if p.name.startswith(".") or p.suffix == ".tmp"]


@pytest.mark.slow
def test_killed_batch_leaves_no_partial_file_and_rerun_completes_it(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    inputs = _clouds(data, 4)
    # the reference: an uninterrupted run
    ref = tmp_path / "ref"
    done = _run(inputs, ref)
    assert done.returncode == 0, done.stderr
    # the same batch, killed once the first result exists
    out = tmp_path / "out"
    proc = start([sys.executable, "-m", "warpose", "infer", *map(str, inputs), "--out", str(out), *ARGS],
                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + timeout_s(600)
        while time.monotonic() < deadline and not (out.exists() and any(out.glob("*_result.json"))):
            if proc.poll() is not None:
                break
            time.sleep(0.05)
        killed = proc.poll() is None
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        stop(proc, signal.SIGKILL)
    assert killed, "the batch finished before it could be killed"
    finished = sorted(p.name for p in out.glob("*_result.json"))
    assert 1 <= len(finished) < len(inputs)
    assert _leftovers(out) == [".warpose.lock"]  # the killed run's stale lock: the rerun takes it over
    for p in out.glob("*_result.json"):  # every file there is whole
        json.loads(p.read_text())
    # the rerun skips what is done and finishes the rest
    again = _run(inputs, out)
    assert again.returncode == 0, again.stderr
    assert _leftovers(out) == []
    for p in inputs:
        a = json.loads((ref / f"{p.stem}_result.json").read_text())
        b = json.loads((out / f"{p.stem}_result.json").read_text())
        assert a["genome"] == b["genome"] and a["fitness"] == b["fitness"] and a["evals"] == b["evals"]
