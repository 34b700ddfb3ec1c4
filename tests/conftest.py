"""Shared fixtures: every kernel test runs once per Warp device present (cpu, plus cuda:0 if any)."""

from __future__ import annotations

import os
import shutil
import zlib

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


def _devices():
    """cpu, plus cuda:0 where CUDA exists; ``WARPOSE_TEST_DEVICES=cuda:0`` (comma-separated)
    restricts the kernel tests to the devices named (the GPU machine's quick runs)."""
    import warp as wp

    wp.config.quiet = True
    wp.init()
    devs = ["cpu"]
    if wp.is_cuda_available():
        devs.append("cuda:0")
    only = [d.strip() for d in os.environ.get("WARPOSE_TEST_DEVICES", "").split(",") if d.strip()]
    return [d for d in devs if d in only] if only else devs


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


# Optional dependencies: a test file that needs one is not collected where it is missing
# (the bare GPU machine has only Warp, NumPy and pytest). CI installs them all (.[test]).
_NEEDS = {
    "open3d": ["test_io.py", "test_clean.py", "test_cli.py", "test_faults.py"],
    "PIL": ["test_io.py", "test_synth.py", "test_paper.py", "test_cli.py", "test_faults.py"],
    "pxr": ["test_usd.py", "test_blender.py", "test_models_usd.py"],
    "trimesh": ["test_models.py", "test_models_usd.py"],
    "mujoco": ["test_models.py"],
    "matplotlib": ["test_plot.py", "test_paper.py", "test_cli.py"],
    "hypothesis": ["test_properties.py", "test_operators.py", "test_faults.py"],
    "viser": ["test_view.py"],
    "playwright": ["test_view.py"],
}
collect_ignore = []
for _mod, _files in _NEEDS.items():
    try:
        __import__(_mod)
    except ImportError:
        collect_ignore.extend(_files)


#: Debian's Chromium, which Playwright drives for the browser tests of ``warpose view``.
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture
def browser():
    """A headless Chromium (Playwright with Debian's browser: no browser download)."""
    if CHROMIUM is None:
        pytest.fail("Debian's chromium is not installed (apt-get install chromium; .ci/run installs it)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM,
                               args=["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"])
        try:
            yield b
        finally:
            b.close()
