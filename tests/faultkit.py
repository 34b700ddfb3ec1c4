"""Helpers of the fault tests (issue 10): the command line in a subprocess, one-line refusals,
read-only folders and a full disk.

Root ignores file permissions, so a read-only folder is a read-only tmpfs mounted there (root
may mount; a user may not, but then ``chmod`` works); a full disk is a small tmpfs. Where
neither can be made, the fixtures skip with the reason (the tests that monkeypatch a writer to
fail with ENOSPC run everywhere).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from warpose.camera import Intrinsics
from warpose.errors import WarposeError

SMALL = Intrinsics.from_fov(80, 60, 57.0, 48.0)
FAST = ["--skeleton", "spider", "--budget", "3e5", "--population", "16", "--device", "cpu"]
API_FAST = dict(budget=3e5, population=16, device="cpu")


def warpose_cli(*args, cwd=None, timeout=300, env=None) -> subprocess.CompletedProcess:
    e = dict(os.environ, MPLBACKEND="Agg", **(env or {}))
    return subprocess.run([sys.executable, "-m", "warpose", *map(str, args)], cwd=cwd, env=e,
                          capture_output=True, text=True, timeout=timeout)


def has(text: str, needles) -> None:
    low = text.lower()
    for n in needles:
        assert str(n).lower() in low, f"{n!r} not in {text!r}"


def one_line_error(proc: subprocess.CompletedProcess, names=(), code: int = 2) -> str:
    """The refusal: exit ``code``, no traceback, the last stderr line ``warpose: error: ...``
    naming ``names``, and no other error line."""
    assert proc.returncode == code, f"exit {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    assert "Traceback" not in proc.stderr, proc.stderr
    errors = [ln for ln in proc.stderr.strip().splitlines() if ln.startswith("warpose: error: ")]
    assert len(errors) == 1, f"expected one error line, got:\n{proc.stderr}"
    has(errors[0], names)
    return errors[0]


def files_under(d: Path) -> list[str]:
    d = Path(d)
    return sorted(str(p.relative_to(d)) for p in d.rglob("*")) if d.exists() else []


def api_refuses(exc_type, fn, *args, names=(), **kwargs) -> str:
    with pytest.raises(exc_type) as ei:
        fn(*args, **kwargs)
    assert isinstance(ei.value, WarposeError)
    has(str(ei.value), names)
    return str(ei.value)


def _mount(target: Path, options: str) -> bool:
    if os.geteuid() != 0:
        return False
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(target)], capture_output=True)
    return r.returncode == 0


def _umount(target: Path) -> None:
    subprocess.run(["umount", "-l", str(target)], capture_output=True)


@pytest.fixture
def readonly_dir(tmp_path):
    """A folder nothing can be written in (chmod 555, or as root a read-only tmpfs)."""
    d = tmp_path / "readonly"
    d.mkdir()
    if os.geteuid() != 0:
        d.chmod(0o555)
        yield d
        d.chmod(0o755)
        return
    if not _mount(d, "ro,size=64k"):
        pytest.skip("running as root where no read-only file system can be mounted")
    yield d
    _umount(d)


@pytest.fixture
def small_disk(tmp_path):
    """A folder on a 512 KiB tmpfs (a disk that fills up)."""
    d = tmp_path / "disk"
    d.mkdir()
    if not _mount(d, "size=512k"):
        pytest.skip("a small tmpfs cannot be mounted here (needs root); the monkeypatched ENOSPC tests cover the logic")
    yield d
    _umount(d)


def fill(d: Path, leave: int = 0) -> None:
    """Fill the file system of ``d`` up to ``leave`` free bytes with a filler file."""
    st = os.statvfs(d)
    free = st.f_bavail * st.f_frsize
    with open(d / ".filler", "wb") as fh:
        try:
            fh.write(b"\0" * max(0, free - leave))
        except OSError:
            pass


def enospc(*a, **k):
    import errno

    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def cloud_file(tmp_path: Path, scene) -> Path:
    from warpose import io as wio

    p = tmp_path / "cloud.ply"
    wio.write_point_cloud(p, scene.points)
    return p


def spider_scene():
    from warpose.synth import random_scene

    return random_scene("spider", np.random.default_rng(11), intrinsics=SMALL, device="cpu")


_HOLD_LOCK = """
import sys, time
from pathlib import Path
from warpose.jobs.lock import output_lock
with output_lock(sys.argv[1]):
    Path(sys.argv[2]).write_text("held")
    time.sleep(120)
"""


@pytest.fixture
def lock_holder(tmp_path):
    """A function that makes another process hold ``folder``'s output lock (jobs.lock) and
    returns that process (killed at the end of the test)."""
    import time

    procs = []

    def hold(folder):
        ready = tmp_path / f"lock-ready-{len(procs)}"
        p = subprocess.Popen([sys.executable, "-c", _HOLD_LOCK, str(folder), str(ready)])
        procs.append(p)
        t = time.time()
        while not ready.exists():
            assert p.poll() is None and time.time() - t < 60, "the lock holder did not start"
            time.sleep(0.05)
        return p

    yield hold
    for p in procs:
        p.kill()
        p.wait()
