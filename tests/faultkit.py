"""Helpers of the fault tests (issue 10): the command line in a subprocess, one-line refusals,
read-only folders and a full disk; and the waits and processes of every test (issue 26):
:func:`timeout_s` scales a wait by ``WARPOSE_TEST_TIMEOUT_SCALE``, :func:`run` / :func:`start`
/ :func:`stop` run a subprocess in a process group of its own and end the group however the
test ends.

Root ignores file permissions, so a read-only folder is a read-only tmpfs mounted there (root
may mount; a user may not, but then ``chmod`` works); a full disk is a small tmpfs. Where
neither can be made, the fixtures skip with the reason (the tests that monkeypatch a writer to
fail with ENOSPC run everywhere).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from warpose.camera import Intrinsics
from warpose.errors import WarposeError

SMALL = Intrinsics.from_fov(80, 60, 57.0, 48.0)
FAST = ["--skeleton", "spider", "--budget", "3e5", "--population", "16", "--device", "cpu"]
API_FAST = dict(budget=3e5, population=16, device="cpu")


# ----------------------------------------------------------------------------- waits and processes

#: Default of ``WARPOSE_TEST_TIMEOUT_SCALE``: generous enough for a load average of 8 on 2 cores.
DEFAULT_TIMEOUT_SCALE = 4.0


def timeout_scale() -> float:
    """The factor every subprocess or server wait of the tests is multiplied by:
    ``WARPOSE_TEST_TIMEOUT_SCALE`` (default :data:`DEFAULT_TIMEOUT_SCALE`)."""
    raw = os.environ.get("WARPOSE_TEST_TIMEOUT_SCALE", "")
    try:
        scale = float(raw) if raw.strip() else DEFAULT_TIMEOUT_SCALE
    except ValueError:
        raise ValueError(f"WARPOSE_TEST_TIMEOUT_SCALE={raw!r} is not a number") from None
    if not scale > 0:
        raise ValueError(f"WARPOSE_TEST_TIMEOUT_SCALE={raw!r} must be above 0")
    return scale


def timeout_s(seconds: float) -> float:
    """``seconds`` (what an idle machine needs) times :func:`timeout_scale`."""
    return float(seconds) * timeout_scale()


#: Processes started through :func:`start` that have not been stopped yet (conftest stops any
#: left at the end of the session).
LIVE: set = set()


def default_signals() -> None:
    """In a child before it runs: Ctrl-C (SIGINT) and SIGQUIT back to their defaults. A shell
    that starts a command in the background (``cmd &``, ``nohup``) ignores them for it, and an
    ignored SIGINT stays ignored in every process it starts: Python then never raises
    KeyboardInterrupt, and a test that stops a server with Ctrl-C would wait in vain."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGQUIT, signal.SIG_DFL)


def start(cmd, **kwargs) -> subprocess.Popen:
    """``subprocess.Popen(cmd, ...)`` in a process group of its own (so :func:`stop` ends the
    children it spawns too), remembered in :data:`LIVE` until stopped; Ctrl-C reaches it
    however pytest itself was started (:func:`default_signals`)."""
    kwargs.setdefault("preexec_fn", default_signals)
    p = subprocess.Popen([str(c) for c in cmd], start_new_session=True, **kwargs)
    LIVE.add(p)
    return p


def stop(p: subprocess.Popen, sig=signal.SIGTERM, grace: float = 10.0) -> None:
    """End ``p`` and its process group: ``sig`` to the group, SIGKILL after ``grace`` seconds
    (scaled), then reap it. Safe to call twice."""
    try:
        if p.poll() is None:
            try:
                os.killpg(p.pid, sig)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                p.wait(timeout=timeout_s(grace))
            except subprocess.TimeoutExpired:
                pass
        try:
            os.killpg(p.pid, signal.SIGKILL)  # whatever of the group is left
        except (ProcessLookupError, PermissionError):
            pass
        if p.poll() is None:
            p.kill()
        p.wait()
    finally:
        for f in (p.stdin, p.stdout, p.stderr):
            if f is not None:
                try:
                    f.close()
                except OSError:
                    pass
        LIVE.discard(p)


def run(cmd, *, timeout: float, check: bool = False, input=None, **kwargs) -> subprocess.CompletedProcess:
    """``subprocess.run`` with the wait scaled (:func:`timeout_s`) and the process group ended
    however the wait ends (done, timed out, interrupted). ``capture_output`` and ``text`` as
    for ``subprocess.run``."""
    if kwargs.pop("capture_output", False):
        kwargs.setdefault("stdout", subprocess.PIPE)
        kwargs.setdefault("stderr", subprocess.PIPE)
    if input is not None:
        kwargs.setdefault("stdin", subprocess.PIPE)
    p = start(cmd, **kwargs)
    try:
        out, err = p.communicate(input=input, timeout=timeout_s(timeout))
    finally:
        stop(p, signal.SIGKILL)
    done = subprocess.CompletedProcess(p.args, p.returncode, out, err)
    if check:
        done.check_returncode()
    return done


def first_line(p: subprocess.Popen, timeout: float) -> str:
    """The first line ``p`` writes on its stdout (a server's URL line), waiting at most
    ``timeout`` seconds (scaled); "" if it exits or stays silent that long."""
    got: list = []
    t = threading.Thread(target=lambda: got.append(p.stdout.readline()), daemon=True)
    t.start()
    t.join(timeout_s(timeout))
    return got[0] if got else ""


def interrupt(p: subprocess.Popen, timeout: float = 30.0) -> tuple[int, str, str]:
    """Ctrl-C (SIGINT) to ``p`` alone and its (returncode, stdout, stderr) once it exits; if it
    does not exit within ``timeout`` seconds (scaled), its process group is killed and the
    test fails saying so."""
    try:
        p.send_signal(signal.SIGINT)
        try:
            out, err = p.communicate(timeout=timeout_s(timeout))
        except subprocess.TimeoutExpired:
            stop(p, signal.SIGKILL)
            raise AssertionError(f"{p.args[:4]}... did not stop within {timeout_s(timeout):.0f} s of Ctrl-C") from None
        return p.returncode, out, err
    finally:
        stop(p, signal.SIGKILL)


def warpose_cli(*args, cwd=None, timeout=300, env=None) -> subprocess.CompletedProcess:
    """``python -m warpose ARGS`` in a subprocess; ``timeout`` seconds on an idle machine
    (scaled by :func:`timeout_scale`)."""
    e = dict(os.environ, MPLBACKEND="Agg", **(env or {}))
    return run([sys.executable, "-m", "warpose", *map(str, args)], cwd=cwd, env=e,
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
    time.sleep(float(sys.argv[3]))
"""


@pytest.fixture
def lock_holder(tmp_path):
    """A function that makes another process hold ``folder``'s output lock (jobs.lock) and
    returns that process (killed at the end of the test)."""
    import time

    procs = []

    def hold(folder):
        ready = tmp_path / f"lock-ready-{len(procs)}"
        p = start([sys.executable, "-c", _HOLD_LOCK, str(folder), str(ready), str(timeout_s(120))])
        procs.append(p)
        t = time.monotonic()
        while not ready.exists():
            assert p.poll() is None and time.monotonic() - t < timeout_s(60), "the lock holder did not start"
            time.sleep(0.05)
        return p

    try:
        yield hold
    finally:
        for p in procs:
            stop(p, signal.SIGKILL)
