"""Outputs follow the umask (issue 22, security 5): under ``umask 077`` every file warpose writes
(infer's result, picture, USD, cloud and depth, the run record and the stage; synth's images,
truth files and ``dataset.json``; track's ``track.jsonl``, ``track-state.npz``,
``track-run.json``, ``track.usda``, ``track.png`` and ``track.mp4``) is 0600 or stricter, as
``open()`` would make it; and no code changes the process's umask while it runs (it races with
other threads' files).
"""

from __future__ import annotations

import ast
import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faultkit import FAST, SMALL  # noqa: E402
from faultkit import run as scaled_run  # noqa: E402  (waits scaled by WARPOSE_TEST_TIMEOUT_SCALE)

ROOT = Path(__file__).resolve().parents[1]


def _cli_umask(umask: int, *args, cwd=None) -> subprocess.CompletedProcess:
    """``python -m warpose ARGS`` in a child whose umask is ``umask`` (set before exec)."""
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return scaled_run([sys.executable, "-m", "warpose", *map(str, args)], env=env, cwd=cwd, capture_output=True,
                      text=True, timeout=600, preexec_fn=lambda: os.umask(umask))


def _modes(folder: Path) -> dict:
    return {str(p.relative_to(folder)): stat.S_IMODE(p.stat().st_mode) for p in sorted(folder.rglob("*")) if p.is_file()}


def _too_open(modes: dict, allowed: int = 0o600) -> dict:
    return {k: oct(m) for k, m in modes.items() if m & ~allowed}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """Every command that writes files, run once under umask 077: {command: {file: mode}}."""
    base = tmp_path_factory.mktemp("umask")
    intr = base / "small.json"
    intr.write_text(json.dumps(SMALL.to_dict()))
    runs = {
        "synth": ["synth", "--skeleton", "spider", "-n", "2", "--intrinsics", intr, "--out", base / "synth"],
        "synth-sequence": ["synth", "--skeleton", "spider", "--sequence", "3", "--intrinsics", intr,
                           "--out", base / "rec"],
        "demo": ["demo", *FAST, "--budget", "1e6", "--out", base / "demo"],
    }
    out = {}
    for name, args in runs.items():
        proc = _cli_umask(0o077, *args, "--quiet")
        assert proc.returncode == 0, f"{name}: {proc.stderr}"
        out[name] = _modes(Path(args[args.index("--out") + 1]))
    proc = _cli_umask(0o077, "infer", base / "synth" / "0000_depth.png", *FAST, "--usd", "--histogram", "--out", base / "infer", "--quiet")
    assert proc.returncode == 0, proc.stderr
    out["infer"] = _modes(base / "infer")
    proc = _cli_umask(0o077, "track", base / "rec", "--skeleton", "spider", "--population", "16", "--budget", "2e5",
                      "--full-budget", "4e5", "--clean", "off", "--device", "cpu", "--out", base / "track", "--quiet")
    assert proc.returncode == 0, proc.stderr
    out["track"] = _modes(base / "track")
    return out


def test_every_file_written_under_umask_077_is_private(written):
    """Nothing group- or world-readable, and the outputs that issue 22 found 0644 are there."""
    for name, modes in written.items():
        assert modes, f"{name} wrote no file"
        assert not _too_open(modes), f"{name}: files more open than the umask allows: {_too_open(modes)}"
    synth = written["synth"]
    assert {"0000_truth.json", "0000_cloud.ply", "0000_depth.png", "dataset.json"} <= set(synth), sorted(synth)
    infer = written["infer"]
    assert {"0000_depth_result.json", "0000_depth.png", "0000_depth.usda", "0000_depth_predictors.png",
            "poses.usda", "warpose-run.json"} <= set(infer), sorted(infer)
    demo = written["demo"]
    assert any(k.endswith(".ply") for k in demo) and any(k.endswith("_result.json") for k in demo), sorted(demo)
    track = written["track"]
    want = {"track.jsonl", "track-state.npz", "track-run.json", "track.usda", "track.png"}
    try:
        import av  # noqa: F401

        want.add("track.mp4")
    except ImportError:
        pass
    assert want <= set(track), sorted(track)


def test_files_get_what_open_would_give_under_another_umask(tmp_path):
    """Under umask 027 a new file is 0640 (0666 & ~027), as open() makes it; an existing file
    written again keeps its own mode."""
    cloud = tmp_path / "c.npy"
    np.save(cloud, np.random.default_rng(0).normal(scale=0.3, size=(300, 3)))
    out = tmp_path / "out"
    proc = _cli_umask(0o027, "infer", cloud, *FAST, "--out", out, "--quiet")
    assert proc.returncode == 0, proc.stderr
    modes = _modes(out)
    assert modes and set(modes.values()) == {0o640}, modes
    res = out / "c_result.json"
    res.chmod(0o604)
    proc = _cli_umask(0o027, "infer", cloud, *FAST, "--out", out, "--quiet", "--force")
    assert proc.returncode == 0, proc.stderr
    assert stat.S_IMODE(res.stat().st_mode) == 0o604


def test_the_file_mode_is_read_without_changing_the_umask(tmp_path, monkeypatch):
    """file_mode reads the umask (from /proc on Linux) without calling os.umask, and writing a
    result, a picture and a USD stage never calls it."""
    from warpose.io import file_mode, write_atomic
    from warpose.io.files import process_umask
    from warpose.record import PoseRecord
    from warpose.result import InferResult
    from warpose.skeleton import load_skeleton
    from warpose.usd import export_results

    calls = []
    real = os.umask

    def spy(m):
        calls.append(m)
        return real(m)

    old = real(0o027)
    try:
        monkeypatch.setattr(os, "umask", spy)
        if Path("/proc/self/status").is_file():
            assert process_umask() == 0o027
        assert file_mode() == 0o640
        skel = load_skeleton("spider")
        g = skel.random_genomes(np.random.default_rng(0), 1)[0]
        r = InferResult(**PoseRecord.fields_of(skel, g), variant="CHV", seed=0, device="cpu", fitness=0.5, evals=1,
                        history=[(1, 0.5)], generations=1, seconds=0.1, n_points=10, sigma=0.01)
        p = r.save(tmp_path / "r_result.json")
        write_atomic(tmp_path / "x.txt", "x")
        export_results([p], tmp_path / "r.usda")
        if Path("/proc/self/status").is_file():
            assert calls == [], f"os.umask called with {calls}"
        for f in ("r_result.json", "x.txt", "r.usda"):
            assert stat.S_IMODE((tmp_path / f).stat().st_mode) == 0o640, f
    finally:
        real(old)


def test_no_module_calls_os_umask_but_once_at_import():
    """The source: os.umask appears only in warpose/io/files.py's import-time fallback (for a
    system without /proc), set and restored at once; nowhere at run time."""
    hits = []
    for p in sorted((ROOT / "warpose").rglob("*.py")):
        tree = ast.parse(p.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr == "umask":
                fn = next((f.name for f in ast.walk(tree) if isinstance(f, ast.FunctionDef)
                           and f.lineno <= node.lineno <= f.end_lineno), None)
                hits.append((p.relative_to(ROOT).as_posix(), fn))
    assert hits == [("warpose/io/files.py", "_umask_at_import")] * 2, hits
    src = (ROOT / "warpose" / "io" / "files.py").read_text()
    assert "_UMASK_AT_IMPORT = _umask_at_import()" in src
