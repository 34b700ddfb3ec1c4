"""The lock of an output folder: one warpose run writes in a folder at a time.

Two runs writing into one folder mix their results (every result of the second beside the
run record of the first), so a job takes :func:`output_lock` on its folder before it reads
the folder's run record or its results, and holds it until it ends. The lock is an advisory
``fcntl.flock`` on :data:`LOCK_FILE` in the folder (the file holds the holder's PID, host and
start time, for the refusal's words); the kernel drops it when the holder's process ends, so
the file of a run that was killed is a stale lock that the next run takes over. The file is
removed when the run ends; it is never an output (its name starts with a dot and ends in
``.lock``: no reader lists it).

On a file system without ``flock`` (some network file systems) the PID in the file decides: a
live process of this host holds the folder, anything else is stale.

The lock is re-entrant within a process (a job that holds it may call another that takes it,
as the track job may call :func:`~warpose.jobs.run_inputs`); it keeps other processes out, not
other threads of the same one.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import time
from contextlib import contextmanager
from pathlib import Path

from ..errors import InputError

__all__ = ["LOCK_FILE", "FolderInUseError", "output_lock", "lock_holder"]

#: The lock file in a locked folder.
LOCK_FILE = ".warpose.lock"

_HELD: dict[str, list] = {}  # real path of a folder -> [fd, depth] of the locks this process holds
_NO_FLOCK = (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL)


class FolderInUseError(InputError):
    """Another warpose run holds the output folder (the message names its PID)."""


def lock_holder(folder) -> dict | None:
    """What the lock file of ``folder`` says of its holder (``pid``, ``host``, ``started``,
    ``command``), or None (no lock file, or none readable). Says nothing of whether it is held."""
    try:
        with open(Path(folder) / LOCK_FILE, "rb") as f:
            return _parse(f.read(4096))
    except OSError:
        return None


def _parse(blob: bytes) -> dict | None:
    try:
        d = json.loads(blob.decode())
    except (UnicodeDecodeError, ValueError, RecursionError):
        return None
    return d if isinstance(d, dict) else None


def _describe(holder: dict | None) -> str:
    if not holder or not isinstance(holder.get("pid"), int):
        return "pid unknown"
    where = "" if holder.get("host") in (None, socket.gethostname()) else f" on {holder['host']}"
    since = f", since {holder['started']}" if isinstance(holder.get("started"), str) else ""
    return f"pid {holder['pid']}{where}{since}"


def _alive(holder: dict | None) -> bool:
    """Whether the holder named by a lock file is a live process of this host (the test where
    ``flock`` is missing)."""
    if not holder or not isinstance(holder.get("pid"), int) or holder.get("host") != socket.gethostname():
        return False
    if holder["pid"] == os.getpid():
        return False
    try:
        os.kill(holder["pid"], 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: it exists
        return True
    return True


def _refuse(folder: Path, holder, what: str):
    return FolderInUseError(f"{folder} is in use by another warpose run ({_describe(holder)}); one run at a time "
                            "writes in a folder: wait for it to end, or give another --out")


def _acquire(folder: Path, what: str, command: str | None) -> int:
    path = folder / LOCK_FILE
    for _ in range(20):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o666)
        except OSError as e:
            raise InputError(f"{path}: cannot create the lock file of the {what} ({e.strerror or e})") from None
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise _refuse(folder, _parse(os.pread(fd, 4096, 0)), what) from None
            except OSError as e:
                if e.errno not in _NO_FLOCK:
                    raise InputError(f"{path}: cannot lock the {what} ({e.strerror or e})") from None
                holder = _parse(os.pread(fd, 4096, 0))
                if _alive(holder):
                    raise _refuse(folder, holder, what) from None
            try:  # a run that released the lock meanwhile removed the file (and another may have made a new one)
                same = os.stat(path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            record = {"pid": os.getpid(), "host": socket.gethostname(),
                      "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "command": command}
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
            return fd
        except BaseException:
            try:
                os.close(fd)
            except OSError:
                pass
            raise
    raise InputError(f"{path}: cannot take the lock of the {what} (its lock file keeps being replaced)")


def _release(folder: Path, fd: int) -> None:
    path = folder / LOCK_FILE
    try:
        if os.stat(path).st_ino == os.fstat(fd).st_ino:
            os.unlink(path)  # while still held: a run that opened it meanwhile sees it gone and retries
    except OSError:
        pass
    try:
        os.close(fd)  # drops the flock
    except OSError:
        pass


@contextmanager
def output_lock(folder, *, what: str = "output folder", command: str | None = None):
    """Hold the lock of ``folder`` for the ``with`` block; yields the lock file's path.
    Re-entrant within a process. A folder that does not exist is created, and removed again
    at the end if nothing was written in it (a refused run leaves no trace).

    Raises:
        FolderInUseError: another process holds it (the message names the folder and the
            holder's PID); nothing is written.
        InputError: the lock file cannot be made.
    """
    folder = Path(folder)
    key = os.path.realpath(folder)
    held = _HELD.get(key)
    if held is not None:
        held[1] += 1
        try:
            yield folder / LOCK_FILE
        finally:
            held[1] -= 1
        return
    created = []
    q = folder
    while not q.exists() and q != q.parent:
        created.append(q)
        q = q.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"{folder}: cannot create {what} ({e.strerror or e})") from None
    try:
        fd = _acquire(folder, what, command)
        _HELD[key] = [fd, 1]
        try:
            yield folder / LOCK_FILE
        finally:
            del _HELD[key]
            _release(folder, fd)
    finally:
        for c in created:  # deepest first; only those left empty
            try:
                c.rmdir()
            except OSError:
                break
