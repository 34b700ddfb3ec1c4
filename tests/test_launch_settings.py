"""The launch settings (issue 25): the search's core reads no environment variable. The block
size changes a CUDA search's results, so it is a search setting (``SearchConfig.block_dim``,
``--block-dim``), recorded with the others; ``WARPOSE_GRAPHS`` (the same results either way)
is read at the edge, :func:`warpose.api.launch_settings`, and reaches every search through the
door as the launch policy's constructor argument. A ``WARPOSE_BLOCK_DIM`` left set is refused
in one line that says where the setting went."""

from __future__ import annotations

import json

import numpy as np
import pytest

import warpose
import warpose.api as api
from warpose.errors import OptionError
from warpose.search import Search, SearchConfig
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
    assert p.block_dim == DEFAULT_BLOCK_DIM == SearchConfig().block_dim == 32
    assert LaunchPolicy("cpu", block_dim=128).block_dim == 128


def test_graphs_come_from_the_environment_at_the_edge(monkeypatch):
    monkeypatch.delenv("WARPOSE_BLOCK_DIM", raising=False)
    monkeypatch.delenv("WARPOSE_GRAPHS", raising=False)
    assert api.launch_settings() == {"use_graphs": None}
    monkeypatch.setenv("WARPOSE_GRAPHS", "0")
    assert api.launch_settings() == {"use_graphs": False}
    monkeypatch.setenv("WARPOSE_GRAPHS", "1")
    assert api.launch_settings()["use_graphs"] is True
    assert api.launch_policy("cpu", SearchConfig(block_dim=64)).block_dim == 64
    assert api.launch_policy("cpu").block_dim == 32


def test_the_doors_searches_get_the_configurations_block_size(monkeypatch):
    """Every search through the door is launched by a fresh policy with the configuration's
    block size (the CPU runs a block as one thread, so the result is the same)."""
    monkeypatch.delenv("WARPOSE_BLOCK_DIM", raising=False)
    seen = []
    real = api.run_search

    def spy(*args, policy=None, **kwargs):
        seen.append(policy)
        return real(*args, policy=policy, **kwargs)

    monkeypatch.setattr(api, "run_search", spy)
    a = warpose.infer(_cloud(), "spider", device="cpu", config=SearchConfig(block_dim=64, population=16, seed=0,
                                                                           budget=1e5))
    b = warpose.infer(_cloud(), "spider", device="cpu", config=CFG)
    assert [p.block_dim for p in seen] == [64, 32] and seen[0] is not seen[1]
    np.testing.assert_array_equal(a.genome, b.genome)


def test_a_search_refuses_a_policy_of_another_block_size():
    with pytest.raises(OptionError, match="block_dim 64 differs"):
        Search(warpose.load_skeleton("spider"), [_cloud()], CFG, "cpu", policy=LaunchPolicy("cpu", block_dim=64))


@pytest.mark.parametrize("bad", [0, -32, 1025, 2.5, True, "64"])
def test_a_bad_block_size_is_refused_naming_it(bad):
    with pytest.raises(OptionError, match="block_dim must be an integer from 1 to 1024"):
        SearchConfig(block_dim=bad).validate()


def test_the_old_environment_variable_is_refused_before_any_search(monkeypatch):
    monkeypatch.setenv("WARPOSE_BLOCK_DIM", "64")
    monkeypatch.setattr(api, "run_search", lambda *a, **k: pytest.fail("a search started"))
    api_refuses(OptionError, warpose.infer, _cloud(), "spider", device="cpu", config=CFG,
                names=["WARPOSE_BLOCK_DIM", "SearchConfig(block_dim", "--block-dim"])


def test_the_cli_takes_block_dim_and_records_it(tmp_path):
    """``--block-dim`` reaches the search and the folder's run record; a bad one, and the
    old environment variable, are refused in one line with nothing written."""
    pts = tmp_path / "c.npy"
    np.save(pts, _cloud())
    args = ["infer", pts, "--skeleton", "spider", "--budget", "1e5", "--population", "16", "--device", "cpu",
            "--no-picture", "--no-usd", "--quiet"]
    out = tmp_path / "out"
    p = warpose_cli(*args, "--out", out, "--block-dim", "64")
    assert p.returncode == 0, p.stderr
    record = json.loads((out / "warpose-run.json").read_text())
    assert record["settings"]["block_dim"] == 64
    bad = tmp_path / "bad"
    one_line_error(warpose_cli(*args, "--out", bad, "--block-dim", "0"), names=["--block-dim"])
    old = tmp_path / "old"
    one_line_error(warpose_cli(*args, "--out", old, env={"WARPOSE_BLOCK_DIM": "64"}), names=["WARPOSE_BLOCK_DIM"])
    for d in (bad, old):
        assert not d.exists() or not any(d.rglob("*.json"))
