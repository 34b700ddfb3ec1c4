"""Writing files so that a reader never sees half of one, and checking outputs before any work.

* :func:`atomic_write` (a writer callable) and :func:`write_atomic` (bytes or text): a
  temporary file beside the target, flushed to disk, then renamed onto it; on any failure the
  temporary file goes and an existing target is left untouched.
* :func:`check_output_folder`, :func:`check_output_file`: can the outputs be written at all
  (checked before a search whose results would otherwise be lost)?
* :func:`to_json`: strict JSON (no bare ``NaN``), the one serialiser of every JSON warpose writes;
  :func:`read_json` (a file), :func:`loads_json` (text) and :func:`read_json_lines` (JSON lines),
  from :mod:`warpose.strict_json`, the one reader of every JSON warpose reads: size and depth
  limits, checked before parsing.
* :func:`file_mode`: the mode a written file gets: an existing target's, else what ``open()``
  gives under the process's umask (``0o666 & ~umask``). The umask is read without changing it
  (Linux: ``/proc/self/status``; elsewhere set and restored once, at import, before any thread).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import InputError
from ..strict_json import (MAX_JSON_BYTES, MAX_JSON_DEPTH, MAX_JSON_LINES_BYTES, json_depth, loads_json, read_json,
                           read_json_lines)

__all__ = ["atomic_write", "write_atomic", "check_output_folder", "check_output_file", "to_json", "read_json", "read_json_lines",
           "loads_json", "json_depth", "file_mode", "process_umask", "MAX_JSON_DEPTH", "MAX_JSON_BYTES",
           "MAX_JSON_LINES_BYTES", "existing_file"]


def _umask_from_proc() -> int | None:
    """The process's umask from ``/proc/self/status`` (Linux 4.7+), or None where it cannot be read."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return None


def _umask_at_import() -> int:
    m = _umask_from_proc()
    if m is None:  # set and restored once, here, while the importing thread is the only one that writes files
        m = os.umask(0o022)
        os.umask(m)
    return m


_UMASK_AT_IMPORT = _umask_at_import()


def process_umask() -> int:
    """The process's file-mode creation mask, read without changing it (on Linux the current
    one, elsewhere the one at import)."""
    m = _umask_from_proc()
    return _UMASK_AT_IMPORT if m is None else m


def file_mode(target=None) -> int:
    """The permission bits a file written to ``target`` gets: an existing target keeps its own,
    a new file gets what ``open()`` gives under the umask, ``0o666 & ~umask``."""
    if target is not None:
        try:
            return Path(target).stat().st_mode & 0o777
        except (OSError, ValueError):
            pass
    return 0o666 & ~process_umask()


def existing_file(path, what: str) -> Path:
    if isinstance(path, (bytes, bytearray)):
        path = os.fsdecode(path)
    try:
        p = Path(path)
    except TypeError:
        raise InputError(f"{what} path must be a string or os.PathLike, got {type(path).__name__}") from None
    if not p.exists():
        raise InputError(f"{p}: {what} not found (no such file)")
    if not p.is_file():
        raise InputError(f"{p}: {what} is not a regular file")
    return p


def atomic_write(path, write: Callable[[str], None], what: str, suffix: str = ".tmp") -> Path:
    """Call ``write(tmp_name)`` for a temporary file beside ``path``, then ``os.replace`` it onto ``path``.

    A reader never sees a half-written ``path``; on any failure the temporary file is removed and
    an existing ``path`` is left untouched.
    """
    p = Path(path)
    folder = p.parent if str(p.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{p}: cannot write {what}: folder {folder} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=suffix, dir=folder)
    except OSError as e:
        raise InputError(f"{p}: cannot write {what} ({e})") from None
    os.close(fd)
    try:
        write(tmp)
        try:  # mkstemp makes the file 0600: give it the target's mode, or the umask's for a new file
            os.chmod(tmp, file_mode(p))
        except OSError:
            pass
        with open(tmp, "rb+") as fh:  # flush to disk before the rename makes it visible
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError):
            raise InputError(f"{p}: cannot write {what} ({e})") from None
        raise
    return p


def write_atomic(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` through :func:`atomic_write`, creating its
    folder, so a reader never sees a half-written file."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    blob = data.encode() if isinstance(data, str) else data

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            f.write(blob)

    return atomic_write(p, write, "file")


def check_output_folder(folder, *, what: str = "output folder") -> Path:
    """Check, before any work, that files can be written in ``folder``: create it (and missing
    parents), write and remove a probe file, then remove again the folders it created, so a
    check leaves no trace.

    Raises:
        InputError: the path is a file (or ``/dev/null``), a folder cannot be created, or
            files cannot be written in it; the message names the path and the reason.
    """
    p = Path(os.fsdecode(folder) if isinstance(folder, bytes) else folder)
    if p.exists() and not p.is_dir():
        raise InputError(f"{p}: {what} is not a folder (a file of that name exists)")
    created = []
    q = p
    while not q.exists() and q != q.parent:
        created.append(q)
        q = q.parent
    if q.exists() and not q.is_dir():
        raise InputError(f"{p}: cannot create {what}: {q} is a file, not a folder")
    try:
        try:
            p.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError(f"{p}: cannot create {what} ({e.strerror or e})") from None
        try:
            fd, probe = tempfile.mkstemp(prefix=".warpose-probe-", dir=p)
        except OSError as e:
            raise InputError(f"{p}: cannot write in {what} ({e.strerror or e})") from None
        try:
            os.write(fd, b"warpose")
            os.fsync(fd)
        except OSError as e:
            raise InputError(f"{p}: cannot write in {what} ({e.strerror or e})") from None
        finally:
            os.close(fd)
            try:
                os.unlink(probe)
            except OSError:
                pass
    finally:
        for c in created:  # deepest first
            try:
                c.rmdir()
            except OSError:
                pass
    return p


def check_output_file(path, *, what: str = "output file") -> Path:
    """Check, before any work, that ``path`` can be written: not a folder, and its folder can
    be created and written in (see :func:`check_output_folder`); an existing file is left as is.

    Raises:
        InputError: naming the path and the reason.
    """
    p = Path(os.fsdecode(path) if isinstance(path, bytes) else path)
    if p.is_dir():
        raise InputError(f"{p}: {what} is a folder; give a file name")
    if p.exists() and not p.is_file():
        raise InputError(f"{p}: {what} is not a regular file (a device or special file)")
    q = p.parent
    while not q.exists() and q != q.parent:
        q = q.parent
    if q.exists() and not q.is_dir():
        raise InputError(f"{p}: cannot create {what}: {q} is a file, not a folder")
    check_output_folder(p.parent if str(p.parent) else Path("."), what=f"folder of {what} {p.name}")
    return p


def to_json(obj, *, source: str = "JSON output", indent: int | None = 1, nan_as_null: bool = False) -> str:
    """``json.dumps`` that writes only strict JSON (no bare ``NaN`` or ``Infinity``).

    Args:
        obj: the data.
        source: what is written, for the error message.
        nan_as_null: write non-finite floats as ``null`` (for tables of metrics, where a
            missing value is normal); otherwise they are an error.

    Raises:
        InputError: ``obj`` holds a non-finite float and ``nan_as_null`` is off.
    """
    if nan_as_null:
        obj = _finite_or_none(obj)
    try:
        return json.dumps(obj, indent=indent, allow_nan=False)
    except ValueError as e:
        raise InputError(f"{source}: holds a NaN or infinite value, which JSON cannot store ({e})") from None


def _finite_or_none(x):
    if isinstance(x, float) or isinstance(x, np.floating):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_or_none(v) for v in x]
    if isinstance(x, np.ndarray):
        return _finite_or_none(x.tolist())
    return x
