"""Writing files so that a reader never sees half of one, and checking outputs before any work.

* :func:`atomic_write` (a writer callable) and :func:`write_atomic` (bytes or text): a
  temporary file beside the target, flushed to disk, then renamed onto it; on any failure the
  temporary file goes and an existing target is left untouched.
* :func:`check_output_folder`, :func:`check_output_file`: can the outputs be written at all
  (checked before a search whose results would otherwise be lost)?
* :func:`to_json`: strict JSON (no bare ``NaN``), the one serialiser of every JSON warpose writes;
  :func:`read_json` the one reader of warpose's own JSON files (results, truth files).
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

__all__ = ["atomic_write", "write_atomic", "check_output_folder", "check_output_file", "to_json", "read_json", "read_json_lines",
           "existing_file"]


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
        try:  # mkstemp makes the file 0600: give it the target's mode, or rw-r--r-- for a new file
            os.chmod(tmp, (p.stat().st_mode & 0o777) if p.exists() else 0o644)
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


def read_json(path, what: str):
    """The JSON in ``path``, a warpose ``what`` file (``result``, ``truth``, ...).

    Raises:
        InputError: ``{path}: {what} file not found`` or ``{path}: cannot read {what} JSON (...)``.
    """
    p = Path(path)
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise InputError(f"{p}: {what} file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{p}: cannot read {what} JSON ({e})") from None


def read_json_lines(path, what: str, *, complete_only: bool = False) -> list[tuple[int, object]]:
    """The JSON value of every non-blank line of a JSON-lines file, with its line number.

    Args:
        path: the file.
        what: what the file is (``track``, ``results``), for the messages.
        complete_only: leave out a last line without its newline (a writer killed part-way).

    Raises:
        InputError: ``{path}: {what} file not found``, an unreadable file, or
            ``{path}:{line}: not JSON (...)``.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise InputError(f"{p}: {what} file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{p}: cannot read ({e})") from None
    lines = text.split("\n")
    if lines and lines[-1] != "" and complete_only:
        lines = lines[:-1]
    out = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            out.append((n, json.loads(line)))
        except json.JSONDecodeError as e:
            raise InputError(f"{p}:{n}: not JSON ({e})") from None
    return out
