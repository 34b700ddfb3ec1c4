"""The test suite's own waits and processes (issue 26, tests/faultkit.py and tests/conftest.py):
one timeout scale, subprocesses ended with their whole process group however the wait ends,
and tests marked ``in_subprocess`` run in a child pytest."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faultkit import DEFAULT_TIMEOUT_SCALE, LIVE, interrupt, run, start, stop, timeout_s  # noqa: E402


def test_every_wait_scales_with_one_factor(monkeypatch):
    monkeypatch.delenv("WARPOSE_TEST_TIMEOUT_SCALE", raising=False)
    assert timeout_s(30) == 30 * DEFAULT_TIMEOUT_SCALE and DEFAULT_TIMEOUT_SCALE >= 4
    monkeypatch.setenv("WARPOSE_TEST_TIMEOUT_SCALE", "2.5")
    assert timeout_s(30) == 75.0
    for bad in ("fast", "0", "-1"):
        monkeypatch.setenv("WARPOSE_TEST_TIMEOUT_SCALE", bad)
        with pytest.raises(ValueError, match="WARPOSE_TEST_TIMEOUT_SCALE"):
            timeout_s(1)


def _gone(pid: int) -> bool:
    """Whether ``pid`` has ended (no such process, or a zombie waiting for its reaper)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


_SPAWNS = """
import subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
open(sys.argv[1], "w").write(str(child.pid))
time.sleep(600)
"""


def test_stop_ends_the_children_a_process_spawned(tmp_path):
    """stop() ends the process group: the children a subprocess spawned end with it."""
    pid_file = tmp_path / "grandchild.pid"
    p = start([sys.executable, "-c", _SPAWNS, pid_file])
    try:
        end = time.monotonic() + timeout_s(60)
        while not pid_file.exists() or not pid_file.read_text():
            assert p.poll() is None and time.monotonic() < end, "the script did not spawn its child"
            time.sleep(0.05)
    finally:
        stop(p)
    grandchild = int(pid_file.read_text())
    end = time.monotonic() + timeout_s(10)
    while not _gone(grandchild) and time.monotonic() < end:
        time.sleep(0.05)
    assert _gone(grandchild), "the grandchild outlived its parent's stop"
    assert p not in LIVE


def test_a_wait_that_times_out_kills_the_process(monkeypatch):
    """run() past its (scaled) wait raises TimeoutExpired and leaves nothing running."""
    monkeypatch.setenv("WARPOSE_TEST_TIMEOUT_SCALE", "1")
    before = set(LIVE)
    with pytest.raises(subprocess.TimeoutExpired):
        run([sys.executable, "-c", "import time; time.sleep(600)"], timeout=0.5, capture_output=True)
    assert set(LIVE) == before


def test_a_server_that_ignores_ctrl_c_is_killed_and_the_test_fails():
    p = start([sys.executable, "-c", "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
                                     "print('up', flush=True); time.sleep(600)"],
              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p in LIVE
    assert p.stdout.readline().strip() == "up"
    with pytest.raises(AssertionError, match="did not stop"):
        interrupt(p, 0.5)
    assert p.poll() is not None and p not in LIVE
    stop(p)  # a second stop is harmless


@pytest.mark.in_subprocess
def test_a_test_marked_in_subprocess_runs_in_a_child_pytest():
    assert os.environ.get("WARPOSE_TEST_IN_SUBPROCESS") == "1"
    sys.setrecursionlimit(10**6)  # whatever it does to its interpreter stays in the child


def test_a_child_gets_ctrl_c_even_when_pytest_was_started_ignoring_it():
    """A shell starts a background command (``cmd &``, ``nohup``) with SIGINT ignored, and that
    is inherited: a ``warpose view`` started from such a pytest ignored Ctrl-C and every test
    that stops a server that way timed out (seen on 2026-12-20). faultkit.start gives the child
    the default back, so Python raises KeyboardInterrupt in it."""
    import signal

    probe = "import signal, sys; sys.exit(0 if signal.getsignal(signal.SIGINT) is signal.default_int_handler else 3)"
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        plain = subprocess.run([sys.executable, "-c", probe], timeout=timeout_s(60))
        p = start([sys.executable, "-c", probe])
        rc = p.wait(timeout=timeout_s(60))
    finally:
        signal.signal(signal.SIGINT, old)
        stop(p)
    assert plain.returncode == 3  # inherited: the child of a plain Popen ignores Ctrl-C
    assert rc == 0
