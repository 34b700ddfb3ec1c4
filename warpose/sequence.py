"""Depth recordings in: a folder or glob of depth PNGs, a TUM RGB-D folder, a RealSense
``.bag`` or an ``.npy`` stack, read frame by frame.

:func:`open_recording` tells the kind from the input and returns a :class:`Recording`:

* a **folder of depth PNGs** (or a glob pattern of them): 16-bit single-channel PNGs in name
  order (natural order: ``frame2.png`` before ``frame10.png``), ``depth_scale`` units per
  meter (default 1000, millimetres); the intrinsics from ``intrinsics=``, else the
  ``intrinsics.json`` beside the images (``warpose synth`` writes one), else the ``kinect``
  preset; the rate from ``fps=``, else the ``"sequence": {"fps"}`` of a ``dataset.json`` beside
  them (``warpose synth --sequence``), else 30;
* a **TUM RGB-D folder** (it holds ``depth.txt``: ``timestamp filename`` lines, ``#``
  comments): the listed PNGs in the file's order at depth scale 5000, the frame times from
  the timestamps (the rate: one over their median step), the ``tum`` intrinsics preset
  unless others are given;
* a **RealSense recording** (``.bag``), read with Open3D's ``o3d.t.io.RSBagReader``: its
  intrinsics, depth scale and rate come from the file (Open3D aligns depth to the colour
  stream, so they are the colour camera's; it needs both streams); frame times from the
  reader's timestamps where they increase, else frame / rate (Open3D 0.20's can repeat).
  Open3D 0.20's reader does not deliver a recording's first frameset (a recording of T
  framesets gives T - 1 frames) and loses frames when they are asked for slowly, so the
  frames are copied once, in one pass, to a temporary file and played from there;
* an **.npy stack** (T, H, W): float values are meters, integer values raw units at
  ``depth_scale`` (default 1000); intrinsics and rate as for a PNG folder (beside the file).

Every frame is a :class:`DepthFrame` of depth in meters (0 = no measurement); bad input is an
:class:`~warpose.errors.InputError` naming the file.
"""

from __future__ import annotations

import glob as _glob
import math
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from .camera import Intrinsics, load_intrinsics
from .errors import InputError, OptionError
from .io import read_depth_png, read_json

__all__ = ["DepthFrame", "Recording", "open_recording", "recording_kind", "recording_name", "resolved_source",
           "natural_key", "check_rate", "TUM_DEPTH_SCALE", "KINDS", "MIN_FPS", "MAX_FPS"]

TUM_DEPTH_SCALE = 5000.0
DEFAULT_DEPTH_SCALE = 1000.0
DEFAULT_FPS = 30.0
KINDS = ("png", "tum", "bag", "npy")
MIN_FPS, MAX_FPS = 0.01, 10_000.0  # the frame rates a recording may have [1/s] (the USD's and the video's)
_GLOB = "*?["
_MAX_NAME = 100  # characters of an output-folder name


@dataclass
class DepthFrame:
    """One frame of a recording.

    Attributes:
        index: frame number, from 0.
        time: seconds since the recording's first frame [s].
        depth: (H, W) float64 depth [m], 0 where there is no measurement.
        name: where it came from (a file, or ``recording.bag#N``).
    """

    index: int
    time: float
    depth: np.ndarray
    name: str


def natural_key(name: str):
    """Sort key of a file name with its digit runs compared as numbers."""
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", str(name))]


@dataclass
class Recording:
    """A depth recording opened by :func:`open_recording`.

    Attributes:
        source: what was opened (a path or pattern).
        kind: ``png``, ``tum``, ``bag`` or ``npy``.
        intrinsics: the depth camera; ``intrinsics_from`` where they came from.
        fps: frames per second [1/s] (the rate of the USD time samples and the video).
        depth_scale: raw units per meter of the source (1.0 for a float .npy).
        n_frames: number of frames (a ``.bag``: counted when opened).
        files: the PNG files in frame order (png, tum); times: (T,) frame times [s].
    """

    source: str
    kind: str
    intrinsics: Intrinsics
    fps: float
    depth_scale: float
    n_frames: int
    intrinsics_from: str = ""
    files: list = field(default_factory=list, repr=False)
    times: np.ndarray | None = field(default=None, repr=False)
    _array: object = field(default=None, repr=False)
    _tmp: object = field(default=None, repr=False)  # a .bag's temporary copy of its frames

    @property
    def name(self) -> str:
        """A short name for output folders (:func:`recording_name`)."""
        return recording_name(self.source, self.kind)

    def frames(self, start: int = 0) -> Iterator[DepthFrame]:
        """The frames from ``start`` on, in order."""
        for i in range(int(start), self.n_frames):
            yield self.frame(i)

    def frame(self, i: int) -> DepthFrame:
        """Frame ``i``."""
        if not 0 <= i < self.n_frames:
            raise InputError(f"{self.source}: no frame {i} (the recording has {self.n_frames})")
        t = float(self.times[i])
        if self.kind == "bag":
            raw = np.asarray(self._array[i])
            depth = raw.astype(np.float64) / self.depth_scale
            return DepthFrame(i, t, depth, f"{self.source}#{i}")
        if self.kind == "npy":
            raw = np.asarray(self._array[i])
            depth = raw.astype(np.float64) / self.depth_scale
            depth[~np.isfinite(depth) | (depth < 0)] = 0.0
            return DepthFrame(i, t, depth, f"{self.source}[{i}]")

        f = self.files[i]
        return DepthFrame(i, t, read_depth_png(f, depth_scale=self.depth_scale), str(f))

    def describe(self) -> dict:
        """What decides the frames (for a run's record)."""
        src = self.source if self._array is not None and self.kind == "npy" and self.source == "array" else \
            resolved_source(self.source)  # every spelling of one path the same (a resume compares them)
        return {"source": src, "kind": self.kind, "frames": self.n_frames, "fps": self.fps,
                "depth_scale": self.depth_scale, "intrinsics": self.intrinsics.to_dict()}


def _split_glob(s: str) -> tuple[Path, str]:
    """(the folder part, the rest) of a glob pattern: the components before the first with a
    wildcard, and the components from it on."""
    parts = Path(s).parts
    k = next((i for i, c in enumerate(parts) if any(ch in c for ch in _GLOB)), len(parts))
    return Path(*parts[:k]) if k else Path("."), "/".join(parts[k:])


def resolved_source(source) -> str:
    """``source`` as an absolute path with links and ``..`` resolved (a glob pattern: its folder
    part resolved), so that every spelling of one recording (``./rec``, ``rec/``, an absolute
    path, a link to it) is one string."""
    s = str(source)
    if any(ch in s for ch in _GLOB):
        folder, rest = _split_glob(s)
        return str(folder.resolve() / rest)
    return str(Path(s).resolve())


def _safe_name(name: str) -> str:
    """One safe path component: letters, digits, ``.``, ``_`` and ``-`` (others, control
    characters included, become ``_``), no leading ``.`` or ``-`` (no ``.``, ``..`` or hidden
    name, nothing that reads as an option), at most 100 characters; ``recording`` if nothing
    is left."""
    n = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).lstrip(".-").rstrip(".")[:_MAX_NAME].rstrip(".")
    return n if n.strip("_") else "recording"


def recording_name(source, kind: str | None = None) -> str:
    """The output-folder name of a recording: its resolved path's last component (the stem of a
    ``.bag`` or ``.npy``; for a glob pattern its folder's name, plus what the pattern's file
    part says besides its wildcards), made one safe path component (``a/rec/sub/..`` is
    ``rec``, never ``..``). ``kind`` as :func:`recording_kind` gives it (default: asked)."""
    s = str(source)
    if kind is None:
        try:
            kind = recording_kind(s)
        except InputError:
            kind = "png"
    if any(ch in s for ch in _GLOB):
        folder, rest = _split_glob(s)
        extra = re.sub(r"[*?]|\[[^\]]*\]", "", Path(rest).stem).strip("._-")
        return _safe_name("_".join(x for x in (folder.resolve().name, extra) if x))
    p = Path(s).resolve()
    return _safe_name(p.stem if kind in ("bag", "npy") else p.name)


def check_rate(fps, what: str, exc=OptionError) -> float:
    """``fps`` as a float if it is a plausible frame rate (``MIN_FPS`` to ``MAX_FPS``), else
    ``exc`` naming ``what`` gave it."""
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.integer, np.floating)) or not (
            math.isfinite(fps) and fps > 0):
        raise exc(f"{what}: fps must be a positive number, got {fps!r}")
    if not MIN_FPS <= fps <= MAX_FPS:
        raise exc(f"{what}: {float(fps):.4g} frames per second is outside the plausible {MIN_FPS:g} to "
                  f"{MAX_FPS:g}")
    return float(fps)


def recording_kind(path) -> str:
    """``png``, ``tum``, ``bag`` or ``npy`` for an input path or glob pattern.

    Raises:
        InputError: missing, or of no kind a recording can be.
    """
    s = str(path)
    if any(ch in s for ch in "*?["):
        return "png"
    p = Path(s)
    if not p.exists():
        raise InputError(f"{p}: recording not found")
    if p.is_dir():
        return "tum" if (p / "depth.txt").is_file() else "png"
    ext = p.suffix.lower()
    if ext == ".bag":
        return "bag"
    if ext == ".npy":
        return "npy"
    raise InputError(f"{p}: not a recording (expected a folder or glob of depth PNGs, a TUM RGB-D folder with "
                     "depth.txt, a RealSense .bag or an .npy stack (T, H, W))")


def _beside(folder: Path, intrinsics, fps, default_intr: str = "kinect"):
    """Intrinsics and rate for files in ``folder``: given ones, else its intrinsics.json and
    dataset.json, else the defaults."""
    if intrinsics is not None:
        intr, intr_from = load_intrinsics(intrinsics), f"given ({intrinsics if isinstance(intrinsics, (str, Path)) else 'object'})"
    elif (folder / "intrinsics.json").is_file():
        intr, intr_from = load_intrinsics(folder / "intrinsics.json"), str(folder / "intrinsics.json")
    else:
        intr, intr_from = load_intrinsics(default_intr), f"{default_intr} (default: no intrinsics given or beside the frames)"
    rate = fps
    if rate is None and (folder / "dataset.json").is_file():
        try:
            info = read_json(folder / "dataset.json", "data-set record")
        except InputError:  # an unreadable record: the default rate
            info = None
        r = (info.get("sequence") or {}).get("fps") if isinstance(info, dict) and isinstance(info.get("sequence"), dict) \
            else None
        if isinstance(r, (int, float)) and not isinstance(r, bool) and math.isfinite(r) and r > 0:
            rate = check_rate(r, f"{folder / 'dataset.json'}: sequence fps", InputError)
    return intr, intr_from, float(rate if rate is not None else DEFAULT_FPS)


def _check_fps(fps):
    return None if fps is None else check_rate(fps, "fps")


def _check_scale(scale):
    if scale is None:
        return None
    if isinstance(scale, bool) or not isinstance(scale, (int, float, np.integer, np.floating)) or not (
            math.isfinite(scale) and scale > 0):
        raise OptionError(f"depth scale must be a positive number of units per meter, got {scale!r}")
    return float(scale)


def open_recording(source, *, intrinsics=None, depth_scale: float | None = None, fps: float | None = None) -> Recording:
    """Open a recording (see the module docstring for the kinds and where their settings come from).

    Args:
        source: a folder, a glob pattern, a ``.bag`` or ``.npy`` file, or a (T, H, W) array.
        intrinsics: the camera (preset, file, dict or Intrinsics); a ``.bag`` brings its own
            and refuses others.
        depth_scale: raw units per meter (PNG and integer .npy; default 1000, TUM 5000).
        fps: frames per second (default: from the recording, else 30).

    Raises:
        InputError: the recording is missing, empty or unreadable.
        OptionError: a bad ``fps`` or ``depth_scale``, or intrinsics for a ``.bag``.
    """
    fps = _check_fps(fps)
    scale = _check_scale(depth_scale)
    if isinstance(source, np.ndarray):
        return _npy(source, "array", Path("."), intrinsics, scale, fps)
    if isinstance(source, Recording):
        return source
    kind = recording_kind(source)
    s = str(source)
    if kind == "bag":
        if intrinsics is not None or scale is not None:
            raise OptionError(f"{s}: a RealSense .bag brings its own intrinsics and depth scale; leave "
                              "--intrinsics and --depth-scale out")
        return _open_bag(Path(s), fps)
    if kind == "npy":
        p = Path(s)
        try:
            arr = np.load(p, mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError) as e:
            raise InputError(f"{p}: cannot read .npy stack ({e})") from None
        return _npy(arr, str(p), p.parent, intrinsics, scale, fps)
    if kind == "tum":
        return _open_tum(Path(s), intrinsics, scale, fps)
    return _open_pngs(s, intrinsics, scale, fps)


def _finish(rec: Recording) -> Recording:
    intr = rec.intrinsics
    if rec.kind in ("png", "tum") and rec.files:
        from PIL import Image

        try:
            with Image.open(rec.files[0]) as im:  # the header only
                w, h = im.size
        except (OSError, ValueError) as e:
            raise InputError(f"{rec.files[0]}: cannot read depth image ({e})") from None
        if (w, h) != (intr.width, intr.height):
            raise InputError(f"{rec.files[0]}: depth image is {w}x{h} (WxH) but the intrinsics ({rec.intrinsics_from}) "
                             f"are for {intr.width}x{intr.height}; give --intrinsics for this camera")
    return rec


def _open_pngs(s: str, intrinsics, scale, fps) -> Recording:
    p = Path(s)
    if p.is_dir():
        files = sorted((q for q in p.iterdir() if q.is_file() and q.suffix.lower() == ".png"), key=lambda q: natural_key(q.name))
        folder = p
        if not files:
            raise InputError(f"{p}: folder holds no depth PNG (and no depth.txt of a TUM RGB-D recording)")
    else:
        files = sorted((Path(q) for q in _glob.glob(s) if Path(q).is_file()), key=lambda q: natural_key(q.name))
        if not files:
            raise InputError(f"{s}: pattern matches no file")
        bad = [f for f in files if f.suffix.lower() != ".png"]
        if bad:
            raise InputError(f"{bad[0]}: not a depth PNG (a pattern must match only depth PNGs)")
        folder = files[0].parent
    intr, intr_from, rate = _beside(folder, intrinsics, fps)
    sc = DEFAULT_DEPTH_SCALE if scale is None else scale
    times = np.arange(len(files), dtype=np.float64) / rate
    return _finish(Recording(source=s, kind="png", intrinsics=intr, fps=rate, depth_scale=sc, n_frames=len(files),
                             intrinsics_from=intr_from, files=files, times=times))


def _open_tum(folder: Path, intrinsics, scale, fps) -> Recording:
    listing = folder / "depth.txt"
    try:
        lines = listing.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{listing}: cannot read ({e})") from None
    stamps, files = [], []
    for n, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) < 2:
            raise InputError(f"{listing}:{n}: expected 'timestamp filename', got {line!r:.60}")
        try:
            t = float(parts[0])
        except ValueError:
            raise InputError(f"{listing}:{n}: timestamp {parts[0]!r} is not a number") from None
        if not math.isfinite(t):
            raise InputError(f"{listing}:{n}: timestamp {parts[0]!r} is not finite")
        f = folder / parts[1]
        if Path(parts[1]).is_absolute() or ".." in Path(os.path.normpath(parts[1])).parts:
            raise InputError(f"{listing}:{n}: depth image {parts[1]!r} is outside the recording's folder {folder} "
                             "(a TUM list names files inside its folder)")
        if not f.is_file():
            raise InputError(f"{listing}:{n}: depth image {f} not found")
        stamps.append(t)
        files.append(f)
    if not files:
        raise InputError(f"{listing}: lists no depth image")
    st = np.asarray(stamps, dtype=np.float64)
    if np.any(np.diff(st) <= 0):
        k = int(np.flatnonzero(np.diff(st) <= 0)[0])
        raise InputError(f"{listing}: timestamps must increase ({st[k + 1]!r} follows {st[k]!r})")
    intr, intr_from, _ = _beside(folder, intrinsics, 1.0, default_intr="tum")
    rate = fps
    if rate is None and len(st) > 1:
        step = float(np.median(np.diff(st)))
        if not MIN_FPS <= 1.0 / step <= MAX_FPS:
            raise InputError(f"{listing}: its timestamps are a median {step:.4g} s apart ({1.0 / step:.4g} frames per "
                             f"second, outside the plausible {MIN_FPS:g} to {MAX_FPS:g}); timestamps are seconds "
                             f"(from {st[0]!r} to {st[-1]!r}); fix them or give --fps")
        rate = 1.0 / step
    rate = DEFAULT_FPS if rate is None else rate
    sc = TUM_DEPTH_SCALE if scale is None else scale
    return _finish(Recording(source=str(folder), kind="tum", intrinsics=intr, fps=rate, depth_scale=sc,
                             n_frames=len(files), intrinsics_from=intr_from, files=files, times=st - st[0]))


def _npy(arr, source: str, folder: Path, intrinsics, scale, fps) -> Recording:
    a = arr
    if a.ndim != 3 or a.shape[0] < 1 or a.shape[1] < 1 or a.shape[2] < 1:
        raise InputError(f"{source}: a depth stack must be a (T, H, W) array, got shape {a.shape}")
    if a.dtype.kind not in "iuf":
        raise InputError(f"{source}: a depth stack must hold numbers, got dtype {a.dtype}")
    if a.dtype.kind == "f":
        if scale is not None:
            raise OptionError(f"{source}: a float stack is in meters already; leave --depth-scale out")
        sc = 1.0
    else:
        sc = DEFAULT_DEPTH_SCALE if scale is None else scale
    intr, intr_from, rate = _beside(folder, intrinsics, fps)
    if (a.shape[2], a.shape[1]) != (intr.width, intr.height):
        raise InputError(f"{source}: frames are {a.shape[2]}x{a.shape[1]} (WxH) but the intrinsics ({intr_from}) are for "
                         f"{intr.width}x{intr.height}; give --intrinsics for this camera")
    return Recording(source=source, kind="npy", intrinsics=intr, fps=rate, depth_scale=sc, n_frames=int(a.shape[0]),
                     intrinsics_from=intr_from, times=np.arange(a.shape[0], dtype=np.float64) / rate, _array=a)


# --------------------------------------------------------------------------- RealSense


def _bag_reader():
    """A fresh ``o3d.t.io.RSBagReader`` (one place, so tests can stand in for it)."""
    import open3d as o3d

    return o3d.t.io.RSBagReader()


def _bag_open(path: Path):
    r = _bag_reader()
    try:
        ok = r.open(str(path))
    except Exception as e:  # RuntimeError from librealsense
        raise InputError(f"{path}: cannot open RealSense recording ({' '.join(str(e).split())[:200]})") from None
    if ok is False or not r.is_opened():
        raise InputError(f"{path}: cannot open RealSense recording (not a RealSense .bag with a depth stream?)")
    return r


def _bag_intrinsics(md, path: Path) -> tuple[Intrinsics, float, float]:
    try:
        K = np.asarray(md.intrinsics.intrinsic_matrix, dtype=np.float64)
        w, h = int(md.intrinsics.width), int(md.intrinsics.height)
        scale = float(md.depth_scale)
        rate = float(md.fps)
    except (AttributeError, TypeError, ValueError) as e:
        raise InputError(f"{path}: RealSense recording without camera metadata ({e})") from None
    if not (math.isfinite(scale) and scale > 0):
        raise InputError(f"{path}: RealSense recording has depth scale {scale!r}; expected a positive number")
    intr = Intrinsics(w, h, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
    return intr, scale, rate if math.isfinite(rate) and MIN_FPS <= rate <= MAX_FPS else DEFAULT_FPS


def _bag_depth(img, path: Path, i: int) -> np.ndarray:
    try:
        dep = img.depth
        d = dep.as_tensor().cpu().numpy() if hasattr(dep, "as_tensor") else np.asarray(dep)
    except Exception as e:  # noqa: BLE001  (open3d raises RuntimeError and others)
        raise InputError(f"{path}: frame {i} has no depth image ({e})") from None
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[:, :, 0]
    if d.ndim != 2 or d.size == 0:
        raise InputError(f"{path}: frame {i} has an empty depth image")
    return d


def _open_bag(path: Path, fps) -> Recording:
    """Read the whole recording once, in one tight loop, into a temporary raw stack on disk.

    Open3D's reader fills a frame buffer from a thread of its own and loses frames (and reaches
    its end early) when frames are asked for slowly, as a tracker does between searches; so
    the frames are copied first and played from the copy (``T x H x W`` 16-bit values in the
    system's temporary folder, removed with the Recording)."""

    r = _bag_open(path)
    tmp = tempfile.TemporaryDirectory(prefix="warpose-bag-")
    raw_path = Path(tmp.name) / "depth.u16"
    times, shape = [], None
    try:
        intr, scale, rate = _bag_intrinsics(r.metadata, path)
        with open(raw_path, "wb") as f:
            while not r.is_eof():
                img = r.next_frame()
                if img is None or img.is_empty():
                    break
                raw = _bag_depth(img, path, len(times))
                if shape is None:
                    shape = raw.shape
                if raw.shape != shape or raw.shape != (intr.height, intr.width):
                    raise InputError(f"{path}: frame {len(times)} is {raw.shape[1]}x{raw.shape[0]}, its intrinsics "
                                     f"{intr.width}x{intr.height}")
                f.write(np.ascontiguousarray(raw, dtype="<u2").tobytes())
                times.append(float(r.get_timestamp()) * 1e-6)
    except OSError as e:
        tmp.cleanup()
        raise InputError(f"{path}: cannot copy the recording's frames to a temporary file ({e})") from None
    finally:
        r.close()
    if not times:
        tmp.cleanup()
        raise InputError(f"{path}: RealSense recording holds no frame")
    rate = float(fps if fps is not None else rate)
    t = np.asarray(times) - times[0]
    if len(t) > 1 and np.any(np.diff(t) <= 0):  # Open3D's timestamps can repeat: the rate then
        t = np.arange(len(t), dtype=np.float64) / rate
    stack = np.memmap(raw_path, dtype="<u2", mode="r", shape=(len(times),) + tuple(shape))
    rec = Recording(source=str(path), kind="bag", intrinsics=intr, fps=rate, depth_scale=scale, n_frames=len(times),
                    intrinsics_from=f"{path} (RealSense metadata)", times=t, _array=stack)
    rec._tmp = tmp  # the copy lives as long as the recording
    return rec
