"""The benchmark scripts refuse bad input the way the CLI does: one line naming what was wrong,
exit status 2, no traceback (warpose.errors.run_script)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest
from faultkit import run

from warpose.errors import OptionError, run_script

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ["ablation", "accuracy_curve", "cloud_starts_check", "local_step_bench", "track_bench", "tune"]


@pytest.mark.parametrize("name", SCRIPTS)
def test_a_benchmark_given_an_unknown_skeleton_says_so_in_one_line(name):
    env = dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    p = run([sys.executable, str(ROOT / "benchmarks" / f"{name}.py"), "--skeleton", "no-such-skeleton", "--device", "cpu"],
            timeout=120, capture_output=True, text=True, env=env, cwd=str(ROOT))
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert "Traceback" not in p.stderr, p.stderr[-2000:]
    assert f"{name}.py: error: unknown skeleton 'no-such-skeleton'" in p.stderr, p.stderr[-2000:]


@pytest.mark.parametrize("name", ["local_step_bench", "accuracy_curve", "demo_scenes", "retarget_probe", "host_overhead"])
def test_a_benchmark_given_an_unknown_device_says_so_in_one_line(name):
    env = dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    p = run([sys.executable, str(ROOT / "benchmarks" / f"{name}.py"), "--device", "no-such-device"],
            timeout=120, capture_output=True, text=True, env=env, cwd=str(ROOT))
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert "Traceback" not in p.stderr, p.stderr[-2000:]
    assert f"{name}.py: error: unknown device 'no-such-device'" in p.stderr, p.stderr[-2000:]


def test_run_script_passes_the_exit_status_through_and_turns_a_refusal_into_status_2(capsys):
    with pytest.raises(SystemExit) as e:
        run_script(lambda argv: 3, [])
    assert e.value.code == 3
    with pytest.raises(SystemExit) as e:
        run_script(lambda: None)
    assert e.value.code == 0

    def refuses(argv):
        raise OptionError("budget must be positive, got -1")

    with pytest.raises(SystemExit) as e:
        run_script(refuses, [])
    assert e.value.code == 2 and "error: budget must be positive, got -1" in capsys.readouterr().err

    def interrupted(argv):
        raise KeyboardInterrupt

    with pytest.raises(SystemExit) as e:
        run_script(interrupted, [])
    assert e.value.code == 130 and "interrupted" in capsys.readouterr().err


def test_accuracy_curve_replots_a_json_without_searching_and_refuses_another_file(tmp_path):
    """``accuracy_curve.py --replot JSON --plot PNG`` draws the plot of an earlier run (no search);
    a file that is not one of its JSON files is one line, exit 2, no PNG."""
    import json

    env = dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    good = tmp_path / "curve.json"
    good.write_text(json.dumps({"images": 2, "device_name": "a card", "date": "2026-12-25", "curves": [
        {"skeleton": "spider", "row": "default", "points": [{"budget": 1e7, "seconds": 0.5, "Joint": 0.3},
                                                            {"budget": 1e8, "seconds": 4.0, "Joint": 0.1}]}]}))
    png = tmp_path / "out" / "curve.png"
    script = str(ROOT / "benchmarks" / "accuracy_curve.py")
    p = run([sys.executable, script, "--replot", str(good), "--plot", str(png)], timeout=120, capture_output=True,
            text=True, env=env, cwd=str(ROOT))
    assert p.returncode == 0, p.stderr[-2000:]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"curves": [{"skeleton": "spider"}]}))
    p = run([sys.executable, script, "--replot", str(bad), "--plot", str(tmp_path / "no.png")], timeout=120,
            capture_output=True, text=True, env=env, cwd=str(ROOT))
    assert p.returncode == 2 and "not an accuracy_curve --json file" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "no.png").exists()
    for where, says in ((bad / "x.png", "cannot make its folder"), (tmp_path, "is a folder")):  # before any work
        p = run([sys.executable, script, "--replot", str(good), "--plot", str(where)], timeout=120,
                capture_output=True, text=True, env=env, cwd=str(ROOT))
        assert p.returncode == 2 and f"--plot {where}: {says}" in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_tune_pick_picks_the_row_best_over_every_budget_and_refuses_a_bad_file_in_one_line(tmp_path):
    env = dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"rows": [{"row": "default", "joint": [0.2, 0.4]}, {"row": "x=1", "joint": [0.3, 0.3]},
                                      {"row": "only-a", "joint": [0.01]}]}))
    b.write_text(json.dumps({"rows": [{"row": "default", "joint": [0.02]}, {"row": "x=1", "joint": [0.01]}]}))
    script = str(ROOT / "benchmarks" / "tune_pick.py")
    p = run([sys.executable, script, str(a), str(b)], capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == "x=1", (p.stdout, p.stderr)  # 1 + 1 against 1 + 2
    p = run([sys.executable, script, str(a), str(tmp_path / "missing.json")], capture_output=True, text=True,
            env=env, timeout=120)
    assert p.returncode == 2 and p.stderr.strip().splitlines()[-1].startswith("tune_pick.py: error: ") \
        and "missing.json: cannot read" in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_track_bench_takes_a_search_row_and_refuses_a_bad_one_in_one_line():
    """``track_bench.py --search ROW``: the tracker's searches take that row of ablation.py (a
    single image's default search, or overrides of it), its population unless --population
    says; without it the tracker's own settings (TRACK_SEARCH) at population 256, as before;
    a bad row is refused in one line, exit 2, before any recording is made."""
    from argparse import Namespace

    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import track_bench
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    from warpose.search import SearchConfig
    from warpose.track_config import TRACK_SEARCH

    own = track_bench.search_of(Namespace(search=None, population=None), 3)
    assert (own.variant, own.predictor_size, own.population, own.seed) == (TRACK_SEARCH["variant"], 64, 256, 3)
    single = track_bench.search_of(Namespace(search="default", population=None), 4)
    assert single == SearchConfig(seed=4)
    tuned = track_bench.search_of(Namespace(search="cloud_starts=0", population=32), 5)
    assert (tuned.variant, tuned.cloud_starts, tuned.population) == (SearchConfig().variant, 0.0, 32)
    env = dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    p = run([sys.executable, str(ROOT / "benchmarks" / "track_bench.py"), "--device", "cpu", "--search", "nosuch=1"],
            timeout=120, capture_output=True, text=True, env=env, cwd=str(ROOT))
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert "Traceback" not in p.stderr and "recording made" not in p.stdout, p.stderr[-2000:]
    assert "track_bench.py: error: row 'nosuch=1'" in p.stderr, p.stderr[-2000:]
