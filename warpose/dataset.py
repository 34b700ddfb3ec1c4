"""Synthetic data sets on disk: the truth record of an image and the set's own record.

A data-set folder (written by :func:`warpose.synth.write_dataset`)::

    dataset.json             what the set is ("format": "warpose-dataset/1", images, seed,
                             skeleton, noise, intrinsics) and whether it is "complete": written
                             first with false, rewritten with true once every image is on disk
    intrinsics.json          the camera (width, height, fx, fy, cx, cy)
    NNNN_depth.png           16-bit depth, millimetres (depth_scale 1000), 0 = no hit
    NNNN_cloud.ply           the scene's world points [m], float64 (from the unquantised depth)
    NNNN_truth.json          the true pose ("format": "warpose-truth/1", see :class:`Truth`)

Reading a set needs no Warp (metrics read it); making one is :mod:`warpose.synth`'s.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .camera import Intrinsics
from .errors import InputError
from .io import read_json, read_point_cloud
from .record import PoseRecord
from .skeleton import Skeleton

__all__ = ["Truth", "load_truth", "check_dataset", "image_names", "reusable_image", "dataset_files", "TRUTH_FORMAT",
           "DATASET_FORMAT", "DEPTH_SCALE", "DATA_STREAM"]

TRUTH_FORMAT = "warpose-truth/1"
DATASET_FORMAT = "warpose-dataset/1"
DEPTH_SCALE = 1000.0  # raw PNG units per meter (millimetres)
DATA_STREAM = 0x5CE4E  # third word of every data-set image's seed sequence


@dataclass(kw_only=True)
class Truth(PoseRecord):
    """The true pose of one synthetic image, as stored in ``NNNN_truth.json``: a
    :class:`~warpose.record.PoseRecord` (skeleton, genome, posed capsules and joints) and where
    the image came from.

    Attributes:
        intrinsics: the camera; depth_scale: raw PNG units per meter (1000).
        noise: whether depth noise was added; seed, index: the image was drawn from
            ``default_rng([seed, index, DATA_STREAM])``; distance: camera-to-root [m].
        depth_file, cloud_file: names of the image's files beside the truth file.
        n_points: points in the cloud; path: where it was read from.
    """

    intrinsics: Intrinsics
    depth_scale: float = DEPTH_SCALE
    noise: bool = False
    seed: int = 0
    index: int = 0
    distance: float = 0.0
    depth_file: str = ""
    cloud_file: str = ""
    n_points: int = 0
    path: Path | None = None

    def cloud_path(self) -> Path:
        return Path(self.path).parent / self.cloud_file

    def depth_path(self) -> Path:
        return Path(self.path).parent / self.depth_file

    def load_points(self) -> np.ndarray:
        """The image's world points [m] from its PLY file (:func:`warpose.io.read_point_cloud`,
        which reads warpose's own PLY without open3d)."""
        return read_point_cloud(self.cloud_path())

    def to_dict(self) -> dict:
        return {
            "format": TRUTH_FORMAT,
            "skeleton": self.skeleton,
            "skeleton_def": self.skeleton_def,
            "genome": np.asarray(self.genome).tolist(),
            "link_names": list(self.link_names),
            "link_origin": np.asarray(self.link_origin).tolist(),
            "link_rotation": np.asarray(self.link_rotation).tolist(),
            "link_length": np.asarray(self.link_length).tolist(),
            "link_radius": np.asarray(self.link_radius).tolist(),
            "joint_names": list(self.joint_names),
            "joint_positions": np.asarray(self.joint_positions).tolist(),
            "intrinsics": self.intrinsics.to_dict(),
            "depth_scale": float(self.depth_scale),
            "noise": bool(self.noise),
            "seed": int(self.seed),
            "index": int(self.index),
            "distance": float(self.distance),
            "depth_file": self.depth_file,
            "cloud_file": self.cloud_file,
            "n_points": int(self.n_points),
            "units": "meters; world frame Z up, camera at the origin looking along +Y; quaternions (x, y, z, w)",
        }

    @classmethod
    def from_dict(cls, d: dict, *, source: str = "truth", path: Path | None = None) -> "Truth":
        if not isinstance(d, dict) or d.get("format") != TRUTH_FORMAT:
            raise InputError(f"{source}: not a warpose truth file (expected \"format\": \"{TRUTH_FORMAT}\")")
        try:
            arr = lambda k: np.asarray(d[k], dtype=np.float64)  # noqa: E731
            return cls(
                skeleton=str(d["skeleton"]),
                skeleton_def=d["skeleton_def"],
                genome=arr("genome"),
                link_names=list(d["link_names"]),
                link_origin=arr("link_origin"),
                link_rotation=arr("link_rotation"),
                link_length=arr("link_length"),
                link_radius=arr("link_radius"),
                joint_names=list(d["joint_names"]),
                joint_positions=arr("joint_positions"),
                intrinsics=Intrinsics.from_dict(d["intrinsics"], source=source),
                depth_scale=float(d.get("depth_scale", DEPTH_SCALE)),
                noise=bool(d.get("noise", False)),
                seed=int(d.get("seed", 0)),
                index=int(d.get("index", 0)),
                distance=float(d.get("distance", 0.0)),
                depth_file=str(d.get("depth_file", "")),
                cloud_file=str(d.get("cloud_file", "")),
                n_points=int(d.get("n_points", 0)),
                path=path,
            )
        except KeyError as e:
            raise InputError(f"{source}: truth file is missing {e.args[0]!r}") from None
        except (TypeError, ValueError) as e:
            raise InputError(f"{source}: malformed truth file ({e})") from None


def load_truth(path) -> Truth:
    """Read a ``NNNN_truth.json`` file.

    Raises:
        InputError: missing, unreadable or not a warpose truth file.
    """
    p = Path(path)
    return Truth.from_dict(read_json(p, "truth"), source=str(p), path=p)


def image_names(index: int) -> tuple[str, str, str]:
    """(depth PNG, cloud PLY, truth JSON) file names of image ``index``."""
    stem = f"{index:04d}"
    return f"{stem}_depth.png", f"{stem}_cloud.ply", f"{stem}_truth.json"


_IMAGE_FILE = re.compile(r"^(\d{4,})_(depth\.png|cloud\.ply|truth\.json)$")
_RECORDS = ("dataset.json", "intrinsics.json")


def dataset_files(data_dir) -> dict:
    """The files of ``data_dir`` that are a data set's (the layout above): ``{path: image index}``,
    None for ``dataset.json`` and ``intrinsics.json``; temporary files a writer left (``.NAME.*``
    of those names) count too, with the index of their image."""
    d = Path(data_dir)
    out = {}
    if not d.is_dir():
        return out
    for p in sorted(d.iterdir()):
        name = p.name
        if name.startswith(".") and p.is_file():  # a temporary file of an atomic write: .NAME.XXXX.tmp
            name = next((n for n in _temp_names(name)), "")
        m = _IMAGE_FILE.match(name)
        if m and p.is_file():
            out[p] = int(m.group(1))
        elif name in _RECORDS and p.is_file():
            out[p] = None
    return out


def _temp_names(name: str):
    rest = name[1:]
    for n in _RECORDS:
        if rest.startswith(n + "."):
            yield n
    m = re.match(r"^(\d{4,}_(?:depth\.png|cloud\.ply|truth\.json))\.", rest)
    if m:
        yield m.group(1)


def check_dataset(data_dir) -> None:
    """Refuse a data set that ``write_dataset`` did not finish (its ``dataset.json`` says
    ``"complete": false``); a folder without ``dataset.json`` (an older data set) passes.

    Raises:
        InputError: naming the folder and how many of its images are on disk.
    """
    d = Path(data_dir)
    m = d / "dataset.json"
    if not m.is_file():
        return
    info = read_json(m, "data-set record")
    if not isinstance(info, dict) or info.get("format") != DATASET_FORMAT:
        raise InputError(f"{m}: not a warpose data-set record (expected \"format\": \"{DATASET_FORMAT}\")")
    if info.get("complete") is not True:
        n = info.get("images")
        have = len(list(d.glob("*_truth.json")))
        raise InputError(f"{d}: the data set is incomplete ({have} of {n} images on disk; its writing stopped); "
                         "rerun warpose synth with the same options to finish it")


def reusable_image(tpath: Path, skel: Skeleton, intr: Intrinsics, seed: int, noise: bool, index: int) -> bool:
    """Whether image ``index`` at truth file ``tpath`` is on disk whole (its truth, depth and
    cloud files) and was made with this skeleton, camera, seed and noise (so a rerun keeps it)."""
    if not tpath.is_file():
        return False
    try:
        t = load_truth(tpath)
    except InputError:
        return False
    return (
        t.skeleton_def == json.loads(json.dumps(skel.to_dict()))
        and t.intrinsics == intr
        and t.seed == int(seed)
        and t.noise == bool(noise)
        and t.index == index
        and t.depth_path().is_file()
        and t.cloud_path().is_file()
    )
