"""Every script in examples/ runs to the end at a tiny budget on the CPU (they must not rot)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from faultkit import run as scaled_run  # noqa: E402  (waits scaled by WARPOSE_TEST_TIMEOUT_SCALE)

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--budget", "8e5", "--population", "16", "--device", "cpu"]  # above the start, a generation and the final scoring
CASES = {
    "infer_synthetic.py": ["--skeleton", "spider", *TINY],
    "infer_depth_png.py": ["--skeleton", "spider", "--intrinsics", "paper", *TINY, "--out", "{tmp}/fit"],
    "batch_inference.py": ["--skeleton", "spider", "--images", "2", *TINY],
    "export_usd.py": ["--skeleton", "spider", "--frames", "2", *TINY, "--out", "{tmp}/seq.usda"],
    "custom_skeleton.py": TINY,
}

WRITES = {"infer_depth_png.py": ["fit/pose_result.json", "fit/pose.png", "fit/synthetic_depth.png"],
          "export_usd.py": ["seq.usda"]}


def test_every_example_is_tested():
    assert sorted(p.name for p in (ROOT / "examples").glob("*.py")) == sorted(CASES)


@pytest.mark.parametrize("script", sorted(CASES))
def test_example_runs(script, tmp_path):
    args = [a.replace("{tmp}", str(tmp_path)) for a in CASES[script]]
    p = scaled_run([sys.executable, str(ROOT / "examples" / script), *args], capture_output=True, text=True,
                   timeout=600, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    assert p.stdout.strip()
    for name in WRITES.get(script, ()):  # what the example says it writes is there
        assert (tmp_path / name).is_file(), name
