"""Depth images: 16-bit single-channel PNGs in and out, and their back-projection into
world-frame points (the pinhole model in the camera frame, then
:func:`warpose.camera.camera_to_world`, the one place that conversion lives).

Pillow is imported at the top of the functions that need it.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np

from ..camera import Intrinsics, camera_to_world, load_intrinsics
from ..errors import InputError, OptionError
from .files import atomic_write, existing_file

__all__ = ["read_depth_png", "write_depth_png", "depth_to_points"]

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_COLOR_TYPES = {0: ("grayscale", 1), 2: ("RGB", 3), 3: ("palette", 1), 4: ("grayscale+alpha", 2), 6: ("RGBA", 4)}
_UINT16_MAX = 65535


def _check_scale(depth_scale, name: str = "depth_scale") -> float:
    try:
        s = float(depth_scale)
    except (TypeError, ValueError):
        raise OptionError(f"{name} must be a positive number [raw units per meter], got {depth_scale!r}") from None
    if not (math.isfinite(s) and s > 0.0):
        raise OptionError(f"{name} must be a positive finite number [raw units per meter], got {depth_scale!r}")
    return s


def _png_header(p: Path) -> tuple[int, int, int, int]:
    """(width, height, bit depth, color type) from a PNG's IHDR chunk; InputError if it is no PNG."""
    try:
        with open(p, "rb") as fh:
            head = fh.read(33)
    except OSError as e:
        raise InputError(f"{p}: cannot read depth image ({e})") from None
    if len(head) < 8 or head[:8] != _PNG_SIGNATURE:
        raise InputError(f"{p}: not a PNG file (bad signature); expected a 16-bit single-channel depth PNG")
    if len(head) < 33 or head[12:16] != b"IHDR":
        raise InputError(f"{p}: corrupt PNG (missing or truncated IHDR header)")
    width, height, bit_depth, color_type = struct.unpack(">IIBB", head[16:26])
    return width, height, bit_depth, color_type


def read_depth_png(path, *, depth_scale: float = 1000.0) -> np.ndarray:
    """Read a 16-bit single-channel depth PNG as depth in meters.

    Args:
        path: the PNG file.
        depth_scale: raw units per meter [1/m] (1000 for millimetre depth, 5000 for TUM); > 0.

    Returns:
        (H, W) float64 depth [m]; 0 marks an invalid pixel (raw value 0).

    Raises:
        InputError: the file is missing or unreadable, not a PNG or corrupt, not 16-bit, not
            single-channel, or holds no valid (non-zero) pixel. The message names the file.
        OptionError: ``depth_scale`` is not a positive finite number.
    """
    scale = _check_scale(depth_scale)
    p = existing_file(path, "depth image")
    _, _, bit_depth, color_type = _png_header(p)
    kind, channels = _PNG_COLOR_TYPES.get(color_type, (f"unknown color type {color_type}", 0))
    if color_type != 0:
        raise InputError(
            f"{p}: depth image is {kind} ({channels} channel(s)); expected a single-channel 16-bit depth PNG"
        )
    if bit_depth != 16:
        raise InputError(f"{p}: depth image is {bit_depth}-bit; expected a 16-bit single-channel depth PNG")

    from PIL import Image  # lazy: optional dependency

    try:
        with Image.open(p) as img:
            img.load()
            mode = img.mode
            if mode not in ("I;16", "I;16B", "I;16L", "I;16N", "I"):
                raise InputError(f"{p}: depth image has PIL mode {mode!r}; expected a 16-bit single-channel PNG")
            raw = np.asarray(img)
    except InputError:
        raise
    except (OSError, SyntaxError, ValueError, EOFError, Image.DecompressionBombError) as e:
        raise InputError(f"{p}: corrupt PNG, cannot decode depth image ({e})") from None
    if raw.ndim != 2:
        raise InputError(f"{p}: depth image decodes to shape {raw.shape}; expected (H, W)")
    raw = raw.astype(np.int64)
    if raw.size and (raw.min() < 0 or raw.max() > _UINT16_MAX):
        raise InputError(f"{p}: depth image values outside the 16-bit range 0..65535")
    if raw.size == 0 or not np.any(raw > 0):
        raise InputError(f"{p}: depth image has no valid pixel (all {raw.size} pixels are 0)")
    depth = raw.astype(np.float64) / scale
    depth[raw <= 0] = 0.0
    return depth


def write_depth_png(path, depth_m, *, depth_scale: float = 1000.0) -> Path:
    """Write depth in meters as a 16-bit single-channel PNG, atomically.

    The raw value is ``round(depth_m * depth_scale)`` clipped to 0..65535. Pixels that are 0,
    negative or non-finite are written as 0 (invalid); so is a depth so small it rounds to 0.
    The image goes to a temporary file in the same folder, then ``os.replace`` puts it in place.

    Args:
        path: the PNG file to write.
        depth_m: (H, W) depth [m].
        depth_scale: raw units per meter [1/m]; > 0.

    Returns:
        The written path.

    Raises:
        InputError: ``depth_m`` is not a non-empty 2-D numeric array, or the file cannot be written.
        OptionError: ``depth_scale`` is not a positive finite number.
    """
    scale = _check_scale(depth_scale)
    try:
        d = np.asarray(depth_m, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"{path}: depth to write is not numeric ({e})") from None
    if d.ndim != 2 or d.size == 0:
        raise InputError(f"{path}: depth to write must be a non-empty (H, W) array, got shape {d.shape}")
    valid = np.isfinite(d) & (d > 0.0)
    raw = np.zeros(d.shape, dtype=np.uint16)
    raw[valid] = np.clip(np.rint(d[valid] * scale), 0, _UINT16_MAX).astype(np.uint16)

    from PIL import Image  # lazy: optional dependency

    def write(tmp: str) -> None:
        Image.fromarray(raw).save(tmp, format="PNG")

    return atomic_write(path, write, "depth image")


def depth_to_points(
    depth_m,
    intrinsics: Intrinsics | str | dict | Path = "kinect",
    *,
    min_depth: float = 0.0,
    max_depth: float = math.inf,
    pixel_stride: int = 1,
    return_pixels: bool = False,
    source: str = "depth image",
):
    """Back-project a depth image into world-frame points.

    Pixel (row v, column u) with depth z [m] becomes the camera-frame point
    ``x = (u - cx) * z / fx``, ``y = (v - cy) * z / fy``, ``z`` (pixel centres at integer
    ``u, v``), then :func:`warpose.camera.camera_to_world` gives the Z-up world point. A pixel
    is used when its depth is finite, > 0 and within ``[min_depth, max_depth]``.

    Args:
        depth_m: (H, W) depth [m], 0 (or non-finite) where invalid; H, W must match the intrinsics.
        intrinsics: an :class:`~warpose.camera.Intrinsics`, a preset name, a JSON file or a dict.
        min_depth: nearest depth kept [m].
        max_depth: farthest depth kept [m].
        pixel_stride: use every ``pixel_stride``-th row and column (1 = all pixels).
        return_pixels: also return the (rows, cols) pixel indices of the points.
        source: name of the input used in error messages.

    Returns:
        (N, 3) float64 world points [m], ordered row-major; with ``return_pixels`` a tuple
        ``(points, (rows, cols))`` of the points and two (N,) int64 index arrays.

    Raises:
        InputError: the depth is not a 2-D array, its size differs from the intrinsics', or no
            pixel is valid within the depth limits.
        OptionError: bad ``min_depth``, ``max_depth`` or ``pixel_stride``.
    """
    intr = load_intrinsics(intrinsics)
    try:
        d = np.asarray(depth_m, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"{source}: depth is not numeric ({e})") from None
    if d.ndim != 2:
        raise InputError(f"{source}: depth must be an (H, W) array, got shape {d.shape}")
    if d.shape != (intr.height, intr.width):
        raise InputError(
            f"{source}: depth image is {d.shape[1]}x{d.shape[0]} (WxH) but the intrinsics are for "
            f"{intr.width}x{intr.height}"
        )
    if not (isinstance(pixel_stride, (int, np.integer)) and not isinstance(pixel_stride, bool) and pixel_stride >= 1):
        raise OptionError(f"pixel_stride must be an integer >= 1, got {pixel_stride!r}")
    lo, hi = float(min_depth), float(max_depth)
    if math.isnan(lo) or math.isnan(hi) or lo < 0.0 or hi <= lo:
        raise OptionError(f"depth limits must satisfy 0 <= min_depth < max_depth [m], got {min_depth!r}, {max_depth!r}")

    s = int(pixel_stride)
    sub = d[::s, ::s]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(sub) & (sub > 0.0) & (sub >= lo) & (sub <= hi)
    r_sub, c_sub = np.nonzero(valid)
    if r_sub.size == 0:
        raise InputError(
            f"{source}: no valid depth pixel within [{lo:g}, {hi:g}] m (stride {s}); the image is empty or out of range"
        )
    rows = (r_sub * s).astype(np.int64)
    cols = (c_sub * s).astype(np.int64)
    z = sub[r_sub, c_sub]
    x = (cols - float(intr.cx)) * z / float(intr.fx)
    y = (rows - float(intr.cy)) * z / float(intr.fy)
    points = camera_to_world(np.stack([x, y, z], axis=1))
    if return_pixels:
        return points, (rows, cols)
    return points
