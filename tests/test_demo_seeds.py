"""The built-in demo finds the pose (issue 26): ``warpose demo --seed S --json --device cpu``
at its default budget and search (the CPU's: 1e8 evaluations, the search's defaults since
2026-12-25: REV's 16-point samples, a population of 64, 8 hill-climbing steps), run as a user
runs it, for seeds 0-9; Joint <= 0.15 m on the default seed and on at least 9 of the ten (all
ten were within 0.016 m when this was written, benchmarks/results/cpu-2026-12-25c/). About 30 s
a seed on the 2-core development machine."""

from __future__ import annotations

import json

import pytest

from faultkit import warpose_cli

SEEDS = range(10)
GOOD = 0.15  # [m], issue 26


@pytest.mark.slow
def test_the_demo_finds_the_pose_on_nine_of_seeds_0_to_9_at_its_cpu_defaults(tmp_path):
    errors = {}
    for seed in SEEDS:
        p = warpose_cli("demo", "--seed", str(seed), "--json", "--device", "cpu", "--quiet", cwd=tmp_path, timeout=300)
        assert p.returncode == 0, (seed, p.stderr)
        summary = json.loads(p.stdout)
        assert summary["evals"] <= 1e8 and summary["device"] == "cpu", summary
        errors[seed] = summary["joint_error_m"]
    assert errors[0] <= GOOD, errors  # the default seed (0), which the README's first screen shows
    good = [s for s, e in errors.items() if e <= GOOD]
    assert len(good) >= 9, errors
