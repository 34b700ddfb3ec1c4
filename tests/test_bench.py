"""The benchmark runs at a tiny size (it must not rot); no timing is asserted."""

from __future__ import annotations

import json
from faultkit import run as scaled_run  # noqa: E402  (waits scaled by WARPOSE_TEST_TIMEOUT_SCALE)
import sys


def test_bench_tiny_prints_tables_and_writes_its_report(tmp_path):
    out = tmp_path / "bench.json"
    p = scaled_run([sys.executable, "-m", "warpose", "bench", "--size", "tiny", "--device", "cpu", "--out", str(out)],
                   capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "evals/s" in p.stdout and "numpy" in p.stdout  # the tables are the result: stdout
    assert "CUDA driver" not in p.stderr and "evals/s" not in p.stderr
    rep = json.loads(out.read_text())
    for key in ("date", "device", "device_name", "warp", "numpy", "peak_flops", "hill_climb", "step", "fitness", "full",
                "baselines"):
        assert key in rep
    hc = rep["hill_climb"][0]
    assert hc["evals_per_s"] > 0 and 0 < hc["fraction_of_bound"] < 1 and hc["rows"] == 16
    assert rep["step"][0]["seconds_per_generation"] > 0
    row = rep["fitness"][0]
    assert row["evals_per_s"] > 0 and 0 < row["fraction_of_bound"] < 1 and row["flops_per_eval"] == 34 * 17 + 3
    assert rep["baselines"][0]["max_abs_diff_numpy"] < 1e-5  # Warp and NumPy compute the same fitness


def test_bench_json_prints_only_the_report_and_quiet_keeps_stderr_empty():
    p = scaled_run([sys.executable, "-m", "warpose", "bench", "--size", "tiny", "--device", "cpu", "--json", "--quiet"],
                   capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    rep = json.loads(p.stdout)  # nothing but the JSON report on stdout
    assert rep["size"] == "tiny" and rep["fitness"][0]["evals_per_s"] > 0
    assert p.stderr == ""
