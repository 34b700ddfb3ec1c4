"""Shared fixtures: every kernel test runs once per Warp device present (cpu, plus cuda:0 if any)."""

from __future__ import annotations

import os
import zlib

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


def _devices():
    import warp as wp

    wp.config.quiet = True
    wp.init()
    devs = ["cpu"]
    if wp.is_cuda_available():
        devs.append("cuda:0")
    return devs


DEVICES = _devices()


@pytest.fixture(params=DEVICES)
def device(request):
    """A Warp device name; tests using it run once on each device present."""
    return request.param


@pytest.fixture
def rng(request):
    """A fresh, per-test seeded NumPy generator (seed from the test's name, so failures repeat)."""
    seed = zlib.crc32(request.node.nodeid.encode())
    return np.random.default_rng(seed)
