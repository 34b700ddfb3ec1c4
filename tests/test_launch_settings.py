"""The launch settings that may change results (issue 25): the search's core reads no
environment variable for them; ``WARPOSE_BLOCK_DIM`` and ``WARPOSE_GRAPHS`` are read at the
edge, :func:`warpose.api.launch_settings`, and reach every search through the door as the
launch policy's constructor arguments."""

from __future__ import annotations

import numpy as np
import pytest

import warpose
import warpose.api as api
from warpose.errors import OptionError
from warpose.search import SearchConfig
from warpose.search.launch import DEFAULT_BLOCK_DIM, LaunchPolicy

from faultkit import api_refuses, one_line_error, warpose_cli

CFG = SearchConfig(population=16, seed=0, budget=1e5)


def _cloud():
    rng = np.random.default_rng(4)
    return rng.normal(scale=0.1, size=(300, 3)) + [0.0, 2.0, 0.0]


def test_the_core_policy_reads_no_environment(monkeypatch):
    """``LaunchPolicy`` takes its settings from its arguments alone."""
    monkeypatch.setenv("WARPOSE_BLOCK_DIM", "64")
    monkeypatch.setenv("WARPOSE_GRAPHS", "0")
    p = LaunchPolicy("cpu")
    assert p.block_dim == DEFAULT_BLOCK_DIM == 32
    assert LaunchPolicy("cpu", block_dim=128).block_dim == 128


def test_launch_settings_come_from_the_environment_at_the_edge(monkeypatch):
    monkeypatch.delenv("WARPOSE_BLOCK_DIM", raising=False)
    monkeypatch.delenv("WARPOSE_GRAPHS", raising=False)
    assert api.launch_settings() == {"block_dim": None, "use_graphs": None}
    monkeypatch.setenv("WARPOSE_BLOCK_DIM", "64")
    monkeypatch.setenv("WARPOSE_GRAPHS", "0")
    assert api.launch_settings() == {"block_dim": 64, "use_graphs": False}
    monkeypatch.setenv("WARPOSE_GRAPHS", "1")
    assert api.launch_settings()["use_graphs"] is True
    assert api.launch_policy("cpu").block_dim == 64


def test_the_doors_searches_get_the_environments_block_size(monkeypatch):
    """Every search through the door is launched by a fresh policy built from the
    environment's settings (so ``WARPOSE_BLOCK_DIM`` still works for ``infer``, jobs, the
    tracker and the CLI)."""
    seen = []
    real = api.run_search

    def spy(*args, policy=None, **kwargs):
        seen.append(policy)
        return real(*args, policy=policy, **kwargs)

    monkeypatch.setattr(api, "run_search", spy)
    monkeypatch.setenv("WARPOSE_BLOCK_DIM", "64")
    a = warpose.infer(_cloud(), "spider", device="cpu", config=CFG)
    monkeypatch.delenv("WARPOSE_BLOCK_DIM")
    b = warpose.infer(_cloud(), "spider", device="cpu", config=CFG)
    assert [p.block_dim for p in seen] == [64, 32] and seen[0] is not seen[1]
    np.testing.assert_array_equal(a.genome, b.genome)  # the CPU runs a block as one thread


@pytest.mark.parametrize("bad", ["abc", "0", "-32"])
def test_a_bad_block_size_is_refused_before_any_search(monkeypatch, bad):
    monkeypatch.setenv("WARPOSE_BLOCK_DIM", bad)
    monkeypatch.setattr(api, "run_search", lambda *a, **k: pytest.fail("a search started"))
    api_refuses(OptionError, warpose.infer, _cloud(), "spider", device="cpu", config=CFG,
                names=["WARPOSE_BLOCK_DIM", "positive integer"])


def test_the_cli_refuses_a_bad_block_size_in_one_line(tmp_path):
    pts = tmp_path / "c.npy"
    np.save(pts, _cloud())
    out = tmp_path / "out"
    p = warpose_cli("infer", pts, "--skeleton", "spider", "--budget", "1e5", "--population", "16", "--device", "cpu",
                    "--out", out, "--no-picture", "--no-usd", "--quiet", env={"WARPOSE_BLOCK_DIM": "lots"})
    one_line_error(p, names=["WARPOSE_BLOCK_DIM"])
    assert not out.exists() or not any(out.rglob("*.json"))
