"""The one reader of every JSON warpose reads: results, truth files, intrinsics, run records,
tracks (JSON lines), data-set records and option texts.

A file larger than :data:`MAX_JSON_BYTES` (a JSON-lines file: :data:`MAX_JSON_LINES_BYTES`) is
refused before it is read, and a value nested deeper than :data:`MAX_JSON_DEPTH` before it is
parsed, by :func:`json_depth`, a linear scan of its brackets outside strings that never
recurses: no input reaches the parser's recursion limit (a ``RecursionError`` deep in C can
leave the interpreter unwell). Every refusal is an :class:`~warpose.errors.InputError` (or the
caller's error class) naming the file and the reason.

It sits below :mod:`warpose.io` (which re-exports it) so that :mod:`warpose.camera`, which
``warpose.io`` imports, reads intrinsics files through it too.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from .errors import InputError

__all__ = ["MAX_JSON_DEPTH", "MAX_JSON_BYTES", "MAX_JSON_LINES_BYTES", "json_depth", "loads_json", "read_json",
           "read_json_lines"]

#: The deepest nesting of arrays and objects warpose reads in a JSON value (its own files nest
#: about 6 deep); deeper is refused before parsing.
MAX_JSON_DEPTH = 64
#: The largest JSON file (or text, or line of a JSON-lines file) warpose reads [bytes]; a result
#: of a 1,000-link skeleton is about 1 MB.
MAX_JSON_BYTES = 64 * 2**20
#: The largest JSON-lines file (a track's ``track.jsonl``) warpose reads [bytes].
MAX_JSON_LINES_BYTES = 2**30

_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"')
_CHUNK = 1 << 20


def json_depth(text: str | bytes, limit: int | None = None) -> int:
    """The deepest nesting of arrays and objects in JSON ``text``, counted by a linear scan of its
    brackets outside strings (never recursing, whatever the input). With ``limit``, the scan
    stops as soon as the depth passes it (and returns that depth, above ``limit``). For text
    that is not JSON the count is of the part a parser would read before failing, or more.
    """
    b = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else text
    if limit is not None and b.count(b"[") + b.count(b"{") <= limit:
        limit = None  # too few brackets to pass the limit: scan it all
    if b"\"" in b:
        b = _STRING.sub(b'""', b)
    depth = best = 0
    for i in range(0, len(b), _CHUNK):
        c = np.frombuffer(b, dtype=np.uint8, count=min(_CHUNK, len(b) - i), offset=i)
        step = (c == 0x5B).astype(np.int64) + (c == 0x7B) - (c == 0x5D) - (c == 0x7D)
        run = np.cumsum(step) + depth
        best = max(best, int(run.max()))
        depth = int(run[-1])
        if limit is not None and best > limit:
            break
    return best


def _size(n: int) -> str:
    return f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n} bytes"


class _Refused(ValueError):
    """Why a JSON text is refused (its reason, for the caller's message)."""


def _parse(text: str | bytes, max_depth: int | None, max_bytes: int | None):
    max_depth = MAX_JSON_DEPTH if max_depth is None else max_depth
    max_bytes = MAX_JSON_BYTES if max_bytes is None else max_bytes
    b = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else text
    if len(b) > max_bytes:
        raise _Refused(f"{_size(len(b))}, more than the {_size(max_bytes)} warpose reads")
    if b.count(b"[") + b.count(b"{") > max_depth and json_depth(b, max_depth) > max_depth:
        raise _Refused(f"nested more than {max_depth} levels deep, deeper than any warpose file")
    try:
        if isinstance(text, (bytes, bytearray)):
            text = bytes(text).decode("utf-8")
        return json.loads(text)
    except UnicodeDecodeError:
        raise _Refused("not UTF-8 text") from None
    except RecursionError:  # not reached after the depth scan; kept so that no input gives a traceback
        raise _Refused("nested too deeply") from None
    except ValueError as e:  # a syntax error, or an integer beyond Python's digit limit
        raise _Refused(str(e)) from None


def loads_json(text: str | bytes, what: str = "", *, source: str = "JSON", error=InputError,
               max_depth: int | None = None, max_bytes: int | None = None):
    """The JSON value of ``text``, strictly: text longer than ``max_bytes`` (default
    :data:`MAX_JSON_BYTES`) or nested deeper than ``max_depth`` (default :data:`MAX_JSON_DEPTH`)
    is refused before parsing.

    Raises:
        ``error`` (InputError): ``{source}: cannot read {what} JSON ({reason})``, the reason a
        syntax error, the size or the depth.
    """
    try:
        return _parse(text, max_depth, max_bytes)
    except _Refused as e:
        raise error(f"{source}: cannot read {what + ' ' if what else ''}JSON ({e})") from None


def read_json(path, what: str, *, max_bytes: int | None = None, max_depth: int | None = None):
    """The JSON in ``path``, a warpose ``what`` file (``result``, ``truth``, ...), read through
    :func:`loads_json` (its size checked before it is read).

    Raises:
        InputError: ``{path}: {what} file not found`` or ``{path}: cannot read {what} JSON (...)``.
    """
    p = Path(path)
    max_bytes = MAX_JSON_BYTES if max_bytes is None else max_bytes
    try:
        size = p.stat().st_size
        if size > max_bytes:
            raise InputError(f"{p}: cannot read {what} JSON ({_size(size)}, more than the {_size(max_bytes)} warpose reads)")
        data = _read_bytes(p, max_bytes)
    except FileNotFoundError:
        raise InputError(f"{p}: {what} file not found") from None
    except OSError as e:
        raise InputError(f"{p}: cannot read {what} JSON ({e.strerror or e})") from None
    return loads_json(data, what, source=str(p), max_depth=max_depth, max_bytes=max_bytes)


def _read_bytes(p: Path, max_bytes: int) -> bytes:
    """At most ``max_bytes + 1`` bytes of ``p`` (a special file can outgrow its stat size)."""
    with open(p, "rb") as fh:
        return fh.read(max_bytes + 1)


def read_json_lines(path, what: str, *, complete_only: bool = False, max_bytes: int | None = None,
                    max_depth: int | None = None) -> list[tuple[int, object]]:
    """The JSON value of every non-blank line of a JSON-lines file, with its line number; the
    file is refused above ``max_bytes`` (default :data:`MAX_JSON_LINES_BYTES`), each line as
    :func:`loads_json` refuses a value.

    Args:
        path: the file.
        what: what the file is (``track``, ``results``), for the messages.
        complete_only: leave out a last line without its newline (a writer killed part-way).

    Raises:
        InputError: ``{path}: {what} file not found``, an unreadable or too large file, or
            ``{path}:{line}: not JSON (...)``.
    """
    p = Path(path)
    max_bytes = MAX_JSON_LINES_BYTES if max_bytes is None else max_bytes
    try:
        size = p.stat().st_size
        if size > max_bytes:
            raise InputError(f"{p}: cannot read {what} file ({_size(size)}, more than the {_size(max_bytes)} warpose reads)")
        data = _read_bytes(p, max_bytes)
        if len(data) > max_bytes:
            raise InputError(f"{p}: cannot read {what} file (more than the {_size(max_bytes)} warpose reads)")
        text = data.decode("utf-8")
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
            out.append((n, _parse(line, max_depth, None)))
        except _Refused as e:
            raise InputError(f"{p}:{n}: not JSON ({e})") from None
    return out
