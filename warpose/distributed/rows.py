"""What a row of a distributed job's dataset may hold as its ``input``, and how the driver puts
an :class:`~warpose.jobs.Input` there: never a pickle.

A row of a dataset may come from anyone (a user's Parquet file, ``ray.data.from_items``), so a
worker never unpickles it: a pickle can run any code as it is read. The ``input`` column holds

* the bytes of a file warpose reads, told by its first bytes: a depth PNG, a PLY, PCD or XYZ
  cloud, an NPY array (read with ``allow_pickle=False``), or an NPZ archive of arrays (also
  without pickles) as :func:`encode_input` writes one, which is how the driver sends an
  ``Input`` (its fields as JSON text beside its arrays);
* or an array of points ((N, 3), or flat).

Anything else (a pickle, text, another format) fails its row alone, naming the row and what was
found (:func:`input_kind`).
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from ..camera import Intrinsics
from ..errors import InputError
from ..io import validate_points
from ..jobs import Input

__all__ = ["encode_input", "decode_input", "input_kind", "FILE_KINDS"]

#: The file formats an ``input`` column's bytes may be in: their extension, by kind.
FILE_KINDS = {"png": ".png", "ply": ".ply", "pcd": ".pcd", "xyz": ".xyz", "npy": ".npy"}
#: The arrays of an Input that travel in its NPZ encoding.
_ARRAYS = ("points", "depth", "color", "initial", "truth")
_META = "warpose_input"
_READABLE = "the bytes of a depth PNG, PLY, PCD, XYZ or NPY file, or an array of points"


def encode_input(inp: Input) -> bytes:
    """An Input as NPZ bytes: its arrays, and its other fields as JSON text (no pickle)."""
    meta = {"name": inp.name, "path": None if inp.path is None else str(inp.path), "source": inp.source,
            "title": inp.title, "stream": inp.stream, "error": inp.error,
            "intrinsics": None if inp.intrinsics is None else inp.intrinsics.to_dict()}
    arrays = {_META: np.array(json.dumps(meta))}
    for k in _ARRAYS:
        v = inp.truth_joints if k == "truth" else getattr(inp, k)
        if v is not None:
            arrays[k] = np.asarray(v)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _pickle_like(b: bytes) -> bool:
    # protocol 2 and later start with PROTO (0x80) and the protocol; 0 and 1 with an opcode
    # such as "(", "c" (GLOBAL), "]", "}" and end with "."
    return (len(b) >= 2 and b[0] == 0x80 and 1 <= b[1] <= 5) or (b[:1] in (b"(", b"c", b"]", b"}") and b.rstrip()[-1:] == b".")


def _xyz_like(b: bytes) -> bool:
    try:
        text = b[:4096].decode("ascii")
    except UnicodeDecodeError:
        return False
    for line in text.splitlines():
        parts = line.split("#", 1)[0].split()
        if not parts:
            continue
        try:
            return len(parts) >= 3 and [float(p) for p in parts[:3]] is not None
        except ValueError:
            return False
    return False


def input_kind(data) -> str:
    """What an ``input`` value is: ``npz`` (an Input as :func:`encode_input` writes it), a file
    kind of :data:`FILE_KINDS`, or ``array``.

    Raises:
        InputError: a pickle, or anything else (the message says what was found; the caller
            names the row).
    """
    if isinstance(data, (bytes, bytearray, memoryview)):
        b = bytes(data)
        if b.startswith(b"PK\x03\x04"):
            return "npz"
        if b.startswith(b"\x93NUMPY"):
            return "npy"
        if b.startswith(b"\x89PNG\r\n\x1a\n"):
            return "png"
        if b.startswith(b"ply\n") or b.startswith(b"ply\r\n"):
            return "ply"
        head = b[:256].lstrip()
        if head.startswith(b"# .PCD") or head.startswith(b"VERSION") or head.startswith(b"FIELDS"):
            return "pcd"
        if _pickle_like(b):
            raise InputError("its input is a Python pickle, which warpose never loads from a dataset (unpickling "
                             f"runs code); give {_READABLE}")
        if _xyz_like(b):
            return "xyz"
        raise InputError(f"its input ({len(b)} bytes, starting {b[:8]!r}) is in no format warpose reads; "
                         f"give {_READABLE}")
    if isinstance(data, str):
        raise InputError(f"its input is text ({data[:40]!r}); give a file's path in the path column, or {_READABLE}")
    arr = np.asarray(data) if isinstance(data, (np.ndarray, list, tuple)) else None
    if arr is not None and arr.dtype == object:
        try:
            arr = np.stack([np.asarray(p, dtype=np.float64) for p in arr])
        except (TypeError, ValueError):
            arr = None
    if arr is None or arr.dtype.kind not in "iuf":
        raise InputError(f"its input is a {type(data).__name__}, which warpose does not read; give {_READABLE}")
    return "array"


def _load_npz(b: bytes, what: str) -> dict:
    try:
        with np.load(io.BytesIO(b), allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError as e:  # an object array needs pickle: refused
        raise InputError(f"{what}: its input archive holds Python objects, which warpose never loads from a "
                         f"dataset ({' '.join(str(e).split())})") from None
    except (OSError, EOFError, zipfile.BadZipFile, KeyError) as e:
        raise InputError(f"{what}: its input is a corrupt NPZ archive ({e})") from None


def decode_input(data, *, name: str | None, what: str, stream: int | None, folder: Path) -> Input:
    """The Input of an ``input`` value (see :func:`input_kind`): an NPZ encoding is taken as
    the driver wrote it; a file's bytes are written into ``folder`` (a fresh folder of this row)
    as ``NAME.EXT`` to be read as that file; an array is a cloud named ``name``.

    Raises:
        InputError: naming the row (``what``) and what is wrong.
    """
    try:
        kind = input_kind(data)
    except InputError as e:
        raise InputError(f"{what}: {e}") from None
    if kind == "npz":
        z = _load_npz(bytes(data), what)
        if _META not in z:
            raise InputError(f"{what}: its input is an NPZ archive but not warpose's encoding of an input "
                             f"(no {_META} entry); give {_READABLE}")
        try:
            meta = json.loads(str(z.pop(_META)))
            if not isinstance(meta, dict) or not isinstance(meta.get("name"), str):
                raise ValueError("no name")
            intr = meta.get("intrinsics")
            inp = Input(name=meta["name"] if name is None else name,
                        path=None if meta.get("path") is None else Path(str(meta["path"])),
                        source=meta.get("source"), title=meta.get("title"),
                        stream=stream if stream is not None else meta.get("stream"), error=meta.get("error"),
                        intrinsics=None if intr is None else Intrinsics.from_dict(intr, source=what),
                        **{k: z[k] for k in _ARRAYS if k in z})
        except (ValueError, TypeError) as e:
            raise InputError(f"{what}: its input archive's fields are not warpose's ({e})") from None
        if inp.points is not None:
            inp.points = validate_points(inp.points, source=what)
        return inp
    if not name:
        raise InputError(f"{what}: an input given as bytes or an array needs a name column")
    if kind == "npy":  # read here, as the NPY reader does: without pickles
        try:
            data = np.load(io.BytesIO(bytes(data)), allow_pickle=False)
        except ValueError as e:
            raise InputError(f"{what}: its input NPY array holds Python objects, which warpose never loads from a "
                             f"dataset ({' '.join(str(e).split())})") from None
        except (OSError, EOFError) as e:
            raise InputError(f"{what}: its input is a corrupt NPY file ({e})") from None
        kind = "array"
    if kind == "array":
        try:
            pts = input_array(data)
        except (TypeError, ValueError):
            raise InputError(f"{what}: its input array is not numbers; give {_READABLE}") from None
        if pts.size % 3:
            raise InputError(f"{what}: its input array of shape {pts.shape} is no (N, 3) cloud")
        return Input.cloud(str(name), validate_points(pts.reshape(-1, 3), source=what), stream=stream)
    folder.mkdir(parents=True, exist_ok=True)
    local = folder / (Path(str(name)).name + FILE_KINDS[kind])
    local.write_bytes(bytes(data))
    return Input(name=str(name), path=local, stream=stream)


def input_array(data) -> np.ndarray:
    arr = np.asarray(data)
    if arr.dtype == object:
        arr = np.stack([np.asarray(p, dtype=np.float64) for p in arr])
    return np.asarray(arr, dtype=np.float64)
