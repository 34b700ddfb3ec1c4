"""Reading and writing depth images and point clouds, and turning them into world-frame points.

Every point this module returns is in warpose's world frame: Z up, meters, the camera at
the origin looking along +Y (see :mod:`warpose.camera`).

* Depth images (16-bit single-channel PNG) are back-projected with the pinhole model in the
  camera frame and converted with :func:`warpose.camera.camera_to_world`, the one place that
  conversion lives.
* Point-cloud files (PLY, PCD, XYZ, NPY) are taken as **already in the world frame**; no
  conversion is applied to them.

One file a kind: :mod:`.depth` (depth PNGs, back-projection), :mod:`.clouds` (point-cloud files
and the validation of clouds), :mod:`.files` (atomic writes, output checks, strict JSON). open3d
and Pillow are imported at the top of the functions that need them, so ``import warpose.io``
works where only NumPy is installed. Every bad input raises
:class:`~warpose.errors.InputError` (bad options :class:`~warpose.errors.OptionError`) with a
message naming the file or input and the problem.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..camera import Intrinsics
from ..errors import InputError
from .clouds import (
    MIN_SPREAD,
    POINT_CLOUD_EXTENSIONS,
    check_spread,
    read_point_cloud,
    validate_cloud,
    validate_cloud_sigma,
    validate_points,
    write_point_cloud,
)
from .depth import depth_to_points, read_depth_png, write_depth_png
from .files import (atomic_write, check_output_file, check_output_folder, file_mode, loads_json, read_json, read_json_lines,
                    to_json, write_atomic)

__all__ = [
    "POINT_CLOUD_EXTENSIONS",
    "read_depth_png",
    "write_depth_png",
    "depth_to_points",
    "read_point_cloud",
    "write_point_cloud",
    "load_cloud",
    "validate_points",
    "validate_cloud",
    "validate_cloud_sigma",
    "check_spread",
    "check_output_folder",
    "check_output_file",
    "atomic_write",
    "write_atomic",
    "to_json",
    "read_json",
    "read_json_lines",
    "loads_json",
    "file_mode",
    "MIN_SPREAD",
]


def load_cloud(
    path_or_array,
    *,
    intrinsics: Intrinsics | str | dict | Path = "kinect",
    depth_scale: float = 1000.0,
    min_depth: float = 0.0,
    max_depth: float = math.inf,
    pixel_stride: int = 1,
) -> np.ndarray:
    """World-frame points from a depth PNG, a point-cloud file or an (N, 3) array.

    ``.png`` files are read with :func:`read_depth_png` and back-projected with
    :func:`depth_to_points` using ``intrinsics``; ``.ply``/``.pcd``/``.xyz``/``.npy`` files
    are read with :func:`read_point_cloud` (already world frame); arrays are validated with
    :func:`validate_points`.

    Args:
        path_or_array: a file path or an (N, 3) array-like [m].
        intrinsics: camera intrinsics for depth images (preset name, JSON file, dict or object).
        depth_scale: raw depth units per meter for depth images [1/m].
        min_depth: nearest depth kept from a depth image [m].
        max_depth: farthest depth kept from a depth image [m].
        pixel_stride: use every n-th row and column of a depth image.

    Returns:
        (N, 3) float64 world points [m].

    Raises:
        InputError: any unreadable, corrupt or empty input (see the functions above).
    """
    if isinstance(path_or_array, (str, os.PathLike, bytes)):
        p = Path(os.fsdecode(path_or_array))
        if p.suffix.lower() == ".png":
            depth = read_depth_png(p, depth_scale=depth_scale)
            return depth_to_points(
                depth,
                intrinsics,
                min_depth=min_depth,
                max_depth=max_depth,
                pixel_stride=pixel_stride,
                source=str(p),
            )
        if p.suffix.lower() not in POINT_CLOUD_EXTENSIONS:
            raise InputError(
                f"{p}: unknown input extension {p.suffix!r}; "
                f"expected .png or one of {', '.join(POINT_CLOUD_EXTENSIONS)}"
            )
        return read_point_cloud(p)
    return validate_points(path_or_array, source="points array")
