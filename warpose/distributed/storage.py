"""Where a distributed job reads and writes: a local folder, or a URI of any ``fsspec`` file system.

* :class:`Location`: a folder given as a local path (or a ``file://`` URI) or as a URI such as
  ``s3://bucket/run1``; the workers open its file system themselves from the URI and the
  ``storage_options`` (credentials, an endpoint), so nothing unpicklable travels.
* Writing a result's files there (:meth:`Location.upload`): a local folder gets them through
  :func:`warpose.jobs.write_outputs` directly (each file written to a temporary name and renamed);
  a remote folder gets files written to a local staging folder first, then each copied up: one
  object PUT on object stores (which a reader sees whole or not at all), a temporary name moved
  onto the target elsewhere. The result file goes last, so that its presence marks the input done
  for a rerun, as in a local folder.
* Reading remote inputs (:class:`Fetcher`): a file is copied into a local staging folder with the
  ``intrinsics.json`` beside it (as ``warpose infer`` looks for it), and the names of the staged
  copies are mapped back to the URIs in everything a result or a message says.

``fsspec`` (and ``s3fs`` for ``s3://``) are imported at the top of the functions that need them.
"""

from __future__ import annotations

import hashlib
import os
import re
import uuid
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from ..errors import InputError, OptionError
from ..extras import MissingExtraError
from ..io import check_output_folder
from ..jobs import INPUT_EXTENSIONS
from ..jobs.inputs import SIDECAR

__all__ = ["Location", "Fetcher", "is_uri", "local_path", "expand_remote", "RESULT_SUFFIX", "OBJECT_STORES",
           "OUTPUT_PROTOCOLS"]

#: The result file of an input named NAME is NAME + this (see :mod:`warpose.jobs.outputs`).
RESULT_SUFFIX = "_result.json"
#: Protocols whose writes of one object are atomic (a reader sees the old object or the new one, whole).
OBJECT_STORES = frozenset({"s3", "s3a", "gs", "gcs", "abfs", "abfss", "az", "adl", "oss", "r2"})
#: Protocols an output folder of a distributed job may have, beside a local path and file://: file
#: systems whose files outlive the worker that wrote them and that every machine of a cluster
#: reaches (object stores, HDFS). Others are refused: memory:// keeps its files inside the one
#: process that wrote them (a worker), and caches, archives or HTTP hold no folder to write in.
OUTPUT_PROTOCOLS = OBJECT_STORES | frozenset({"hdfs", "webhdfs"})
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*://")
_FS_CACHE: dict = {}


def is_uri(where) -> bool:
    """Whether ``where`` is a URI (``scheme://...``) rather than a local path (``file://`` counts)."""
    return isinstance(where, str) and bool(_SCHEME.match(where))


def local_path(where) -> Path | None:
    """The local path of a path or a ``file://`` URI; None for a URI of another file system."""
    if isinstance(where, os.PathLike):
        return Path(where)
    if not isinstance(where, str):
        raise InputError(f"{where!r}: a location must be a path or a URI string")
    if where.startswith("file://"):
        rest = where[len("file://"):]
        if not rest.startswith("/"):
            raise InputError(f"{where}: a file:// URI needs an absolute path (file:///folder)")
        return Path(rest)
    return None if is_uri(where) else Path(where)


def _open_fs(uri: str, storage_options: dict):
    """(file system, path inside it) of a URI, cached per process and settings."""
    key = (uri.split("://", 1)[0], repr(sorted((storage_options or {}).items())))
    try:
        import fsspec
    except ImportError:
        raise MissingExtraError(f"{uri}: a URI needs fsspec (the ray extra): pip install 'warpose[ray]'") from None
    try:
        if key not in _FS_CACHE:
            fs, _ = fsspec.core.url_to_fs(uri, **(storage_options or {}))
            _FS_CACHE[key] = fs
        fs = _FS_CACHE[key]
        return fs, fs._strip_protocol(uri)
    except ImportError as e:  # fsspec names the package of the protocol (s3fs, gcsfs, ...)
        raise MissingExtraError(f"{uri}: {' '.join(str(e).split())}") from None
    except ValueError as e:
        raise InputError(f"{uri}: {' '.join(str(e).split())}") from None


def _protocols(fs) -> set:
    p = fs.protocol
    return set(p) if isinstance(p, (tuple, list)) else {p}


def _why(e: Exception) -> str:
    msg = " ".join(str(e).split())
    return f"{type(e).__name__}: {msg}" if msg else type(e).__name__


@dataclass(frozen=True)
class Location:
    """A folder of a job: a local path, or a URI of an ``fsspec`` file system.

    Attributes:
        uri: the folder as given (a path, ``file:///...``, ``s3://bucket/prefix``...).
        local: its local path, or None for a remote folder.
        storage_options: the file system's options (``fsspec.open``'s keyword arguments:
            credentials, ``client_kwargs={"endpoint_url": ...}``); ignored for local folders.
    """

    uri: str
    local: Path | None
    storage_options: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def of(cls, where, storage_options: dict | None = None) -> "Location":
        p = local_path(where)
        uri = str(where) if p is None else str(p)
        if p is None:
            uri = uri.rstrip("/")
        return cls(uri=uri, local=p, storage_options=dict(storage_options or {}))

    @property
    def remote(self) -> bool:
        return self.local is None

    def _fs(self):
        return _open_fs(self.uri, self.storage_options)

    def name_of(self, rel: str) -> str:
        """The path (local) or URI (remote) of ``rel`` inside the folder."""
        return str(self.local / rel) if self.local is not None else f"{self.uri}/{rel}"

    def check(self) -> None:
        """Before any work: can files be written here? (a local folder is created and probed as
        ``warpose infer`` does; a remote one gets a probe object written and removed).

        Raises:
            InputError: naming the folder and the reason.
            OptionError: a protocol whose files would not outlive the workers (not in
                :data:`OUTPUT_PROTOCOLS`: ``memory://``...).
        """
        if self.local is not None:
            check_output_folder(self.local)
            return
        scheme = self.uri.split("://", 1)[0].lower()
        if scheme not in OUTPUT_PROTOCOLS:
            why = (" (memory:// files live only inside the worker that wrote them)" if scheme == "memory" else "")
            raise OptionError(f"--out {self.uri}: a distributed job writes its results where they outlive its workers"
                              f"{why}; give a local path, a file:/// URI or one of "
                              f"{', '.join(p + '://' for p in sorted(OUTPUT_PROTOCOLS))}")
        fs, root = self._fs()
        probe = f"{root}/.warpose-probe-{uuid.uuid4().hex}"
        try:
            if not _protocols(fs) & OBJECT_STORES:
                fs.makedirs(root, exist_ok=True)
            fs.pipe_file(probe, b"warpose")
            fs.rm_file(probe)
        except Exception as e:  # every file system raises its own kinds
            raise InputError(f"{self.uri}: cannot write in the output folder ({_why(e)})") from None

    def exists(self, rel: str) -> bool:
        if self.local is not None:
            return (self.local / rel).exists()
        fs, root = self._fs()
        try:
            return bool(fs.exists(f"{root}/{rel}"))
        except Exception as e:
            raise InputError(f"{self.name_of(rel)}: cannot look for the file ({_why(e)})") from None

    def results(self) -> set:
        """Names of the inputs whose result file is in the folder (its sub-folders too), in one
        listing (a remote folder is listed once, not asked once an input)."""
        if self.local is not None:
            if not self.local.is_dir():
                return set()
            out = set()
            for dirpath, _, files in os.walk(self.local):
                for f in files:
                    if f.endswith(RESULT_SUFFIX) and not f.startswith("."):
                        rel = (Path(dirpath) / f).relative_to(self.local).as_posix()
                        out.add(rel[: -len(RESULT_SUFFIX)])
            return out
        fs, root = self._fs()
        try:
            found = fs.find(root)
        except FileNotFoundError:
            return set()
        except Exception as e:
            raise InputError(f"{self.uri}: cannot list the output folder ({_why(e)})") from None
        root = root.rstrip("/")
        names = set()
        for p in found:
            rel = p[len(root) + 1:] if p.startswith(root + "/") else None
            if rel and rel.endswith(RESULT_SUFFIX) and not PurePosixPath(rel).name.startswith("."):
                names.add(rel[: -len(RESULT_SUFFIX)])
        return names

    def read_text(self, rel: str) -> str | None:
        """The text of a file in the folder, or None where there is none."""
        if self.local is not None:
            p = self.local / rel
            return p.read_text() if p.is_file() else None
        fs, root = self._fs()
        try:
            with fs.open(f"{root}/{rel}", "rb") as f:
                return f.read().decode()
        except FileNotFoundError:
            return None
        except Exception as e:
            raise InputError(f"{self.name_of(rel)}: cannot read ({_why(e)})") from None

    def upload(self, files: list) -> None:
        """Copy local files up into the (remote) folder, in the order given (the result last):
        ``files`` is [(local path, path inside the folder)]. Each file appears whole or not at all.

        Raises:
            InputError: a file cannot be written (naming it and why).
        """
        fs, root = self._fs()
        atomic_put = bool(_protocols(fs) & OBJECT_STORES)
        for src, rel in files:
            dst = f"{root}/{rel}"
            try:
                parent = dst.rsplit("/", 1)[0]
                if not atomic_put:
                    fs.makedirs(parent, exist_ok=True)
                    tmp = f"{parent}/.{PurePosixPath(dst).name}.{uuid.uuid4().hex[:8]}.tmp"
                    fs.put_file(str(src), tmp)
                    fs.mv(tmp, dst)
                else:
                    fs.put_file(str(src), dst)
            except Exception as e:
                raise InputError(f"{self.name_of(rel)}: cannot write ({_why(e)})") from None


def expand_remote(pattern: str, storage_options: dict | None = None) -> tuple[list[str], str | None]:
    """The input files of a URI: a file, a folder (its depth PNGs and clouds, in name order) or a
    glob pattern; and why it gave none (None when it gave some, or names a file: a missing file
    fails when it is read, naming it)."""
    fs, path = _open_fs(pattern, storage_options or {})
    scheme = pattern.split("://", 1)[0]

    def uri(p: str) -> str:
        return f"{scheme}://{p.lstrip('/')}" if scheme != "file" else f"file://{p}"

    def is_input(p: str) -> bool:
        return PurePosixPath(p).suffix.lower() in INPUT_EXTENSIONS

    try:
        if any(ch in pattern for ch in "*?["):
            found = sorted(p for p in fs.glob(path) if is_input(p) and fs.isfile(p))
            return [uri(p) for p in found], None if found else "pattern matches no file"
        if fs.isdir(path):
            found = sorted(p for p in fs.ls(path, detail=False) if is_input(p) and not PurePosixPath(p).name.startswith("."))
            return [uri(p) for p in found], None if found else "folder holds no depth PNG or point cloud"
    except Exception as e:
        return [], f"cannot list ({_why(e)})"
    return [pattern], None


class Fetcher:
    """Copies of remote inputs in a local folder, for :func:`warpose.jobs.load_input` to read, and
    the map from the copies' names back to the URIs (:meth:`unstage`)."""

    def __init__(self, folder: Path, storage_options: dict | None = None):
        self.folder = Path(folder)
        self.storage_options = dict(storage_options or {})
        self.names: dict[str, str] = {}  # staged name -> what messages and results call it

    def alias(self, staged, given) -> None:
        """Messages naming ``staged`` (a path) name ``given`` instead; and the ``intrinsics.json``
        beside it the one beside ``given``."""
        staged, given = str(staged), str(given)
        self.names[staged] = given
        side = str(Path(staged).parent / SIDECAR)
        if is_uri(given):
            self.names[side] = given.rsplit("/", 1)[0] + "/" + SIDECAR
        else:
            self.names[side] = str(Path(given).parent / SIDECAR)

    def fetch(self, uri: str) -> Path:
        """A local copy of the remote file ``uri`` (and of the ``intrinsics.json`` beside it, for a
        depth PNG), in a sub-folder of its own per remote folder.

        Raises:
            InputError: the file is missing or cannot be read (naming the URI).
        """
        fs, path = _open_fs(uri, self.storage_options)
        parent, name = path.rsplit("/", 1) if "/" in path else ("", path)
        folder = self.folder / hashlib.sha1(f"{uri.split('://', 1)[0]}:{parent}".encode()).hexdigest()[:16]
        folder.mkdir(parents=True, exist_ok=True)
        local = folder / name
        try:
            fs.get_file(path, str(local))
        except FileNotFoundError:
            raise InputError(f"{uri}: file not found") from None
        except Exception as e:
            raise InputError(f"{uri}: cannot read ({_why(e)})") from None
        if local.suffix.lower() == ".png" and not (folder / SIDECAR).exists():
            try:
                fs.get_file(f"{parent}/{SIDECAR}", str(folder / SIDECAR))
            except FileNotFoundError:
                pass  # none there: the kinect preset, with a note, as for a local image
            except Exception as e:
                raise InputError(f"{uri.rsplit('/', 1)[0]}/{SIDECAR}: cannot read ({_why(e)})") from None
        self.alias(local, uri)
        return local

    def unstage(self, text):
        """``text`` (a message, a path, or None) with the staged names replaced by the given ones."""
        if not isinstance(text, str) or not self.names:
            return text
        for staged in sorted(self.names, key=len, reverse=True):
            if staged in text:
                text = text.replace(staged, self.names[staged])
        return text
