"""Shared fixtures: every kernel test runs once per Warp device present (cpu, plus cuda:0 if any)."""

from __future__ import annotations

import os
import shutil
import signal
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faultkit import LIVE, run, stop, timeout_s  # noqa: E402

os.environ.setdefault("MPLBACKEND", "Agg")

#: Set in the child pytest of a test marked ``in_subprocess`` (the test runs there, not here).
CHILD = "WARPOSE_TEST_IN_SUBPROCESS"


def _junit_key(nodeid: str) -> tuple[str, str]:
    """(classname, name) of a test in pytest's JUnit XML, from its node id."""
    parts = nodeid.split("::")
    cls = parts[0].replace("/", ".").removesuffix(".py")
    return ".".join([cls, *parts[1:-1]]), parts[-1]


def _run_children(item) -> dict:
    """Run every selected ``in_subprocess`` test of ``item``'s file in one child pytest
    (``python -m pytest NODEID ...``, its JUnit XML read back): {(classname, name): (outcome,
    text)}."""
    import tempfile
    import xml.etree.ElementTree as ET

    path = item.nodeid.split("::")[0]
    ids = [i.nodeid for i in item.session.items
           if i.get_closest_marker("in_subprocess") is not None and i.nodeid.split("::")[0] == path]
    env = dict(os.environ, **{CHILD: "1"})
    with tempfile.TemporaryDirectory(prefix="warpose-child-") as d:
        xml = Path(d) / "junit.xml"
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts=", "--no-header",
               f"--junitxml={xml}", *ids]
        p = run(cmd, cwd=Path(item.config.rootpath), env=env, capture_output=True, text=True, timeout=600 + 60 * len(ids))
        tail = (p.stdout + p.stderr)[-6000:]
        results = {}
        if xml.is_file():
            for case in ET.parse(xml).getroot().iter("testcase"):
                outcome, text = "passed", ""
                for kind in ("failure", "error", "skipped"):
                    el = case.find(kind)
                    if el is not None:
                        outcome, text = kind, (el.get("message") or "") + "\n" + (el.text or "")
                        break
                key = (case.get("classname"), case.get("name"))
                if outcome != "passed" or key not in results:  # a failing teardown is a second entry
                    results[key] = (outcome, text)
    return {"results": results, "rc": p.returncode, "tail": tail}


def pytest_pyfunc_call(pyfuncitem):
    """A test marked ``in_subprocess`` runs, with the same assertions, in a child pytest (one
    child for the marked tests of a file): deep recursion there cannot leave this interpreter's
    recursion counters inconsistent for the tests after it (CPython issue 106905)."""
    if pyfuncitem.get_closest_marker("in_subprocess") is None or os.environ.get(CHILD):
        return None
    cache = pyfuncitem.config.__dict__.setdefault("_warpose_children", {})
    path = pyfuncitem.nodeid.split("::")[0]
    if path not in cache:
        cache[path] = _run_children(pyfuncitem)
    child = cache[path]
    got = child["results"].get(_junit_key(pyfuncitem.nodeid))
    if got is None:
        pytest.fail(f"the child pytest (exit {child['rc']}) did not run {pyfuncitem.nodeid}:\n{child['tail']}")
    outcome, text = got
    if outcome == "skipped":
        pytest.skip(f"in the child pytest: {text.strip()}")
    if outcome != "passed":
        pytest.fail(f"in the child pytest ({outcome}):\n{text[-8000:]}", pytrace=False)
    return True


@pytest.fixture(scope="session", autouse=True)
def _no_leaked_processes():
    """Every process a test started through faultkit.start / run and did not stop is ended
    (with its process group) when the session ends, however the tests ended."""
    try:
        yield
    finally:
        for p in list(LIVE):
            stop(p, signal.SIGKILL)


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
        b = pw.chromium.launch(executable_path=CHROMIUM, timeout=timeout_s(30_000),
                               args=["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"])
        try:
            yield b
        finally:
            b.close()
