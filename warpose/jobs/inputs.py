"""The inputs of a job: files or in-memory clouds, found, named and loaded.

* :class:`Input`: one input, a depth PNG or point-cloud file (:meth:`Input.file`) or an
  in-memory cloud with a name (:meth:`Input.cloud`); its ``name`` names its outputs.
* :func:`expand_inputs`: files from file names, folders and glob patterns (and the patterns that
  match nothing, as inputs that fail).
* :func:`output_names`: each file's output name (its stem, or ``stem_ext`` where two share one).
* :class:`LoadOptions` and :func:`load_input`: reading a file (the intrinsics of a depth PNG:
  given, else the ``intrinsics.json`` beside it, else the kinect preset), then the clean-up.

A new input format is read by :mod:`warpose.io` (a reader there, its extension in
:data:`INPUT_EXTENSIONS`); how a file becomes points (and what its result file records about
it, :attr:`Loaded.extra`) is :func:`load_input`'s.
"""

from __future__ import annotations

import glob
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..camera import Intrinsics, load_intrinsics
from ..clean import CleanConfig, clean_cloud
from ..errors import InputError, OptionError
from ..io import POINT_CLOUD_EXTENSIONS, depth_to_points, read_depth_png, read_json, read_point_cloud

__all__ = ["Input", "Loaded", "LoadOptions", "IntrinsicsFinder", "expand_inputs", "output_names", "load_input",
           "truth_skeleton_warnings", "cloud_scale_warning", "load_color", "INPUT_EXTENSIONS", "SIDECAR",
           "SCALE_FACTOR"]

#: File extensions an input may have (lower case, with the dot): depth PNGs and point clouds.
INPUT_EXTENSIONS = (".png",) + POINT_CLOUD_EXTENSIONS
#: The intrinsics file looked for beside a depth PNG (``warpose synth`` writes one).
SIDECAR = "intrinsics.json"
#: A cloud whose extent is more than this many times its skeleton's size, or less than its
#: inverse, gets a warning (:func:`cloud_scale_warning`): most likely not in meters.
SCALE_FACTOR = 100.0


@dataclass
class Input:
    """One input of a job.

    Attributes:
        name: what its outputs are named after: ``NAME_result.json``, ``NAME.png``, ... in the
            output folder; may hold sub-folders (``results/spider/CEV/0003``).
        path: the file (a depth PNG or a point cloud), or None for an in-memory cloud.
        points: (N, 3) world points [m] of an in-memory cloud.
        depth: (H, W) optional depth image [m] the points came from (pictures draw it).
        intrinsics: the camera of ``depth``.
        source: what its result records as ``source`` (default: the file's path; None in memory).
        title: the picture's title (default: the file's name, else ``name``).
        truth: optional true joint positions (L + 1, 3) [m] or a pose record holding them: the
            job's result then knows its joint error (and the picture's title says it).
        color: optional (H, W, 3) uint8 colour image drawn under a depth image's picture.
        initial: optional (P, G) initial population of its search.
        stream: optional random stream of its search (see :func:`warpose.api.infer_batch`).
        error: a reason known before loading (a pattern that matched no file): the input fails.
    """

    name: str
    path: Path | None = None
    points: np.ndarray | None = field(default=None, repr=False)
    depth: np.ndarray | None = field(default=None, repr=False)
    intrinsics: Intrinsics | None = None
    source: str | None = None
    title: str | None = None
    truth: object = field(default=None, repr=False)
    color: np.ndarray | None = field(default=None, repr=False)
    initial: np.ndarray | None = field(default=None, repr=False)
    stream: int | None = None
    error: str | None = None

    @classmethod
    def file(cls, path, name: str | None = None, **kw) -> "Input":
        """A file input, named after its stem unless ``name`` is given."""
        p = Path(path)
        return cls(name=p.stem if name is None else name, path=p, **kw)

    @classmethod
    def cloud(cls, name: str, points, **kw) -> "Input":
        """An in-memory cloud (N, 3) [m] named ``name``."""
        return cls(name=str(name), points=points, **kw)

    @property
    def label(self) -> str:
        """How messages name the input: its path, else its source where that is a URI (a file
        of an object store, read by a distributed job's worker), else its name."""
        if self.path is None and self.source and "://" in str(self.source):
            return str(self.source)
        return str(self.path) if self.path is not None else self.name

    @property
    def truth_joints(self) -> np.ndarray | None:
        """The true joint positions (L + 1, 3) [m], or None."""
        t = getattr(self.truth, "joint_positions", self.truth)
        return None if t is None else np.asarray(t, dtype=np.float64)


@dataclass
class Loaded:
    """An input read and cleaned, ready to search.

    Attributes:
        points: (N, 3) world points [m] to search.
        depth: (H, W) depth [m] of a depth image, else None.
        intrinsics: its camera, else None; ``intrinsics_from`` says where it came from.
        pixels: (rows, cols) of the points in the depth image (None once cleaned).
        clean_report: what the clean-up removed (see :func:`warpose.clean.clean_cloud`), or None.
        extra: keys written beside the result's own in its JSON file (what the job knows of
            the input: intrinsics, depth scale, clean-up settings).
    """

    points: np.ndarray
    depth: np.ndarray | None = None
    intrinsics: Intrinsics | None = None
    intrinsics_from: str | None = None
    pixels: tuple | None = None
    clean_report: dict | None = None
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class LoadOptions:
    """How files are read.

    Attributes:
        intrinsics: camera of depth PNGs (a preset name or a JSON file); None: the
            ``intrinsics.json`` beside each image, else the kinect preset (with a note).
        depth_scale: depth PNG units per meter (1000 Kinect/RealSense, 5000 TUM).
        clean: ``"auto"`` (clean-up on for depth images, off for point clouds), ``"on"``, ``"off"``.
        clean_config: the clean-up's settings.
    """

    intrinsics: str | None = None
    depth_scale: float = 1000.0
    clean: str = "auto"
    clean_config: CleanConfig = field(default_factory=CleanConfig)

    def cleans(self, path: Path) -> bool:
        return self.clean == "on" or (self.clean == "auto" and path.suffix.lower() == ".png")


class IntrinsicsFinder:
    """The intrinsics of each depth PNG: ``option`` when given, else the ``intrinsics.json``
    beside the image, else the ``kinect`` preset with a note through ``log`` (once).
    :meth:`of` gives ``(Intrinsics, where they came from)``, for the result JSON."""

    def __init__(self, option: str | None, log=None):
        self.option = option
        self.log = log
        self.given = load_intrinsics(option) if option is not None else None  # a bad one fails before any input
        self._folders: dict = {}
        self._noted = False

    def of(self, path: Path) -> tuple[Intrinsics, str]:
        if self.given is not None:
            return self.given, f"--intrinsics {self.option}"
        folder = path.parent.resolve()
        if folder not in self._folders:
            side = path.parent / SIDECAR
            if side.is_file():
                self._folders[folder] = (load_intrinsics(side), str(side))
            else:
                self._folders[folder] = (load_intrinsics("kinect"),
                                         "kinect (default: no --intrinsics and no intrinsics.json beside the image)")
                if not self._noted and self.log is not None:
                    self._noted = True
                    self.log(f"warpose: note: {path}: no {SIDECAR} beside the image and no --intrinsics; "
                             "using the kinect preset (give --intrinsics PRESET-OR-FILE if that is wrong)")
        return self._folders[folder]


def expand_inputs(patterns: list[str]) -> tuple[list[Path], list[tuple[str, str]]]:
    """Files from file names, folders and glob patterns, each once, in the order given (a
    folder's and a pattern's in name order); and (pattern, reason) for those that match nothing."""
    files, missing = [], []
    for pat in patterns:
        p = Path(pat)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in INPUT_EXTENSIONS and q.is_file())
            if not found:
                missing.append((pat, "folder holds no depth PNG or point cloud"))
            files.extend(found)
        elif any(ch in pat for ch in "*?["):
            found = sorted(Path(q) for q in glob.glob(pat) if Path(q).is_file())
            if not found:
                missing.append((pat, "pattern matches no file"))
            files.extend(found)
        else:
            files.append(p)
    seen, out = set(), []
    for f in files:
        if f.resolve() not in seen:
            seen.add(f.resolve())
            out.append(f)
    return out, missing


def output_names(files: list[Path]) -> dict:
    """Output name of each input: its stem, or stem_extension where two inputs share a stem
    (x.ply and x.png write x_ply_result.json and x_png_result.json)."""
    stems: dict[str, int] = {}
    for f in files:
        stems[f.stem] = stems.get(f.stem, 0) + 1
    return {f: (f.stem if stems[f.stem] == 1 else f"{f.stem}_{f.suffix.lstrip('.').lower()}") for f in files}


def load_input(inp: Input, options: LoadOptions, intrinsics: IntrinsicsFinder) -> Loaded:
    """Read one input and clean it as ``options`` say.

    An in-memory input is taken as it is (its points, depth and camera). A depth PNG is read
    with its intrinsics (``intrinsics.of``) and back-projected; a point-cloud file is read as
    world points. Its :attr:`Loaded.extra` records the clean-up settings (None when not
    cleaned) and, for a depth PNG, its intrinsics (with where they came from) and depth scale.

    Raises:
        InputError: the file is missing, of an unknown kind, unreadable, or nothing is left
            after the clean-up (the message names the file).
    """
    if inp.path is None:
        if inp.points is None:
            raise InputError(f"{inp.label}: an input needs a file or points")
        return Loaded(points=inp.points, depth=inp.depth, intrinsics=inp.intrinsics)
    path = inp.path
    if not path.exists():
        raise InputError(f"{path}: file not found")
    suffix = path.suffix.lower()
    depth = pixels = report = intr = intr_from = None
    if suffix == ".png":
        intr, intr_from = intrinsics.of(path)
        depth = read_depth_png(path, depth_scale=options.depth_scale)
        points, pixels = depth_to_points(depth, intr, return_pixels=True, source=str(path))
    elif suffix in POINT_CLOUD_EXTENSIONS:
        points = read_point_cloud(path)
    else:
        raise InputError(f"{path}: unknown input type {suffix!r} (expected .png, {', '.join(POINT_CLOUD_EXTENSIONS)})")
    if options.cleans(path):
        report = {}
        points = clean_cloud(points, options.clean_config, report=report, source=str(path))
        pixels = None
    extra = {"clean_config": asdict(options.clean_config) if report is not None else None}
    if intr is not None:
        extra.update(intrinsics={**intr.to_dict(), "from": intr_from}, depth_scale=options.depth_scale)
    return Loaded(points=points, depth=depth, intrinsics=intr, intrinsics_from=intr_from, pixels=pixels,
                  clean_report=report, extra=extra)


def clean_summary(report: dict) -> str:
    """One line of what the clean-up kept and removed."""
    steps = ", ".join(f"{k} {report[k]}" for k in ("range", "voxel", "floor", "walls", "outliers", "cluster")
                      if report.get(k))
    return f"clean-up kept {report.get('kept')} of {report.get('input')} points" + (f" (removed: {steps})" if steps else "")


def truth_skeleton_warnings(files: list[Path], skeleton_name: str) -> list[str]:
    """Warnings for input folders holding synthetic truth (``NNNN_truth.json`` of an input
    ``NNNN_*``) of another skeleton than the one fitted, read cheaply (only the name)."""
    out, seen = [], set()
    for f in files:
        folder = f.parent
        if folder in seen:
            continue
        m = re.match(r"^(\d+)_", f.name)
        t = folder / f"{m.group(1)}_truth.json" if m else None
        if t is None or not t.is_file():
            continue
        try:
            name = read_json(t, "truth").get("skeleton")
        except (InputError, AttributeError):
            continue
        if not isinstance(name, str):
            continue
        seen.add(folder)
        if name != skeleton_name:
            out.append(f"warpose: warning: {t} is the truth of a {name} pose but this run fits {skeleton_name}; "
                       f"give --skeleton {name} to fit the skeleton the data was made with")
    return out


def cloud_scale_warning(points, skel, label: str) -> str | None:
    """A warning when a cloud's extent (the diagonal of its bounding box) is implausible for the
    skeleton fitted to it: more than :data:`SCALE_FACTOR` times the skeleton's size (the sum of
    its links' longest lengths, the farthest it can reach) or less than its inverse. A cloud
    in millimeters read as meters, or scaled by 1e20, is searched all the same (the search
    cannot tell), but not silently.
    """
    try:
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    except (TypeError, ValueError):
        return None  # the search's own validation says what is wrong
    pts = pts[np.isfinite(pts).all(axis=1)]
    size = float(sum(link.length[1] for link in skel.links))
    if len(pts) < 2 or not size > 0.0:
        return None
    extent = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    if not (0.0 < extent < np.inf) or SCALE_FACTOR * size >= extent >= size / SCALE_FACTOR:
        return None  # no spread or beyond float64: the cloud's validation refuses it
    how = "larger" if extent > size else "smaller"
    return (f"warpose: warning: {label}: the cloud spans {extent:.3g} m, {max(extent / size, size / extent):.3g}x {how} "
            f"than the skeleton {skel.name!r} ({size:.3g} m, its links at their longest); is it in meters? "
            "(millimeters read as meters are 1000x too large)")


def load_color(path, files: list) -> np.ndarray:
    """The colour image (H, W, 3) uint8 drawn under the picture of a single depth-image input.

    Raises:
        OptionError: not exactly one depth PNG input.
        InputError: the image is missing or unreadable.
    """
    if len(files) != 1 or Path(files[0]).suffix.lower() != ".png":
        raise OptionError("--color: give exactly one depth PNG input with its registered colour image")
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: colour image not found")
    try:
        from PIL import Image

        with Image.open(p) as im:
            return np.asarray(im.convert("RGB"))
    except ImportError:
        raise InputError("--color needs Pillow (a dependency of warpose): pip install pillow") from None
    except Exception as e:  # PIL raises many types for corrupt files
        raise InputError(f"{p}: cannot read colour image ({e})") from None
