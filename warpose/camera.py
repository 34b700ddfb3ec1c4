"""Pinhole camera intrinsics and the one place where camera-frame points become world points.

Conventions:
  * camera frame (as OpenCV and Open3D give it): x right, y down, z forward [m];
  * world frame of warpose: Z up, meters, the camera at the origin looking along +Y:
    ``world = (x_cam, z_cam, -y_cam)``. :func:`camera_to_world` is the only conversion.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .strict_json import read_json

__all__ = ["Intrinsics", "INTRINSICS_PRESETS", "camera_to_world", "world_to_camera", "load_intrinsics"]

# Rotation taking camera-frame coordinates to world coordinates (rows: world x, y, z).
CAMERA_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a depth camera.

    Attributes:
        width: image width [pixels].
        height: image height [pixels].
        fx, fy: focal lengths [pixels].
        cx, cy: principal point [pixels], from the top-left pixel's corner.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self):
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not (isinstance(v, (int, np.integer)) and v > 0):
                raise InputError(f"intrinsics: {name} must be a positive integer, got {v!r}")
        for name in ("fx", "fy", "cx", "cy"):
            v = getattr(self, name)
            if (isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.floating, np.integer))
                    or not math.isfinite(float(v))):
                raise InputError(f"intrinsics: {name} must be a finite number, got {v!r}")
        for name in ("fx", "fy"):
            if float(getattr(self, name)) <= 0.0:
                raise InputError(f"intrinsics: focal length {name} must be positive, got {getattr(self, name)!r}")

    @classmethod
    def from_fov(cls, width: int, height: int, fov_x_deg: float, fov_y_deg: float) -> "Intrinsics":
        """Intrinsics of a centred pinhole camera with the given field of view [degrees]."""
        fx = 0.5 * width / math.tan(math.radians(fov_x_deg) / 2)
        fy = 0.5 * height / math.tan(math.radians(fov_y_deg) / 2)
        return cls(width, height, fx, fy, width / 2.0, height / 2.0)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict, *, source: str = "intrinsics") -> "Intrinsics":
        if not isinstance(d, dict):
            raise InputError(f"{source}: intrinsics must be a JSON object with width, height, fx, fy, cx, cy")
        missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy") if k not in d]
        if missing:
            raise InputError(f"{source}: intrinsics missing field(s) {', '.join(missing)}")
        # strict: a number must be a JSON number ("525" and true are refused), a size an integer
        for k in ("width", "height"):
            v = d[k]
            whole = isinstance(v, (int, np.integer)) or (isinstance(v, (float, np.floating)) and float(v).is_integer())
            if isinstance(v, (bool, np.bool_)) or not whole:
                raise InputError(f"{source}: intrinsics {k} must be a whole number of pixels, got {v!r}")
        for k in ("fx", "fy", "cx", "cy"):
            v = d[k]
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise InputError(f"{source}: intrinsics {k} must be a number, got {v!r}")
        try:
            return cls(int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]))
        except (TypeError, ValueError, OverflowError) as e:
            raise InputError(f"{source}: intrinsics field is not a number ({e})") from None
        except InputError as e:  # a rule of __post_init__: name the file, not just "intrinsics"
            msg = str(e)
            if source != "intrinsics" and msg.startswith("intrinsics: "):
                raise InputError(f"{source}: intrinsics {msg[len('intrinsics: '):]}") from None
            raise


INTRINSICS_PRESETS: dict[str, Intrinsics] = {
    # PrimeSense / Kinect v1 depth camera, 640 x 480 (the usual published calibration).
    "kinect": Intrinsics(640, 480, 525.0, 525.0, 319.5, 239.5),
    "primesense": Intrinsics(640, 480, 525.0, 525.0, 319.5, 239.5),
    # The paper's virtual sensor (Section 4.3): 640 x 480 rays over 57 x 48 degrees.
    "paper": Intrinsics.from_fov(640, 480, 57.0, 48.0),
    # the paper's field of view at twice the resolution: about 4x the points (40,000 and more on a
    # humanoid, the density of the paper's clouds; warpose paper --dense)
    "paper-dense": Intrinsics.from_fov(1280, 960, 57.0, 48.0),
    # TUM RGB-D freiburg1 depth camera.
    "tum": Intrinsics(640, 480, 517.3, 516.5, 318.6, 255.3),
}


def load_intrinsics(spec: str | Path | dict | Intrinsics) -> Intrinsics:
    """Intrinsics from a preset name, a JSON file path, a dict or an :class:`Intrinsics`."""
    if isinstance(spec, Intrinsics):
        return spec
    if isinstance(spec, dict):
        return Intrinsics.from_dict(spec)
    s = str(spec)
    if s.lower() in INTRINSICS_PRESETS:
        return INTRINSICS_PRESETS[s.lower()]
    p = Path(s)
    if not p.exists():
        raise InputError(
            f"intrinsics {s!r}: neither a preset ({', '.join(INTRINSICS_PRESETS)}) nor an existing file"
        )
    d = read_json(p, "intrinsics")
    if isinstance(d, dict) and "intrinsics" in d and isinstance(d["intrinsics"], dict):
        d = d["intrinsics"]
    return Intrinsics.from_dict(d, source=str(p))


def camera_to_world(points_cam: np.ndarray) -> np.ndarray:
    """Camera-frame points (x right, y down, z forward) [m], shape (N, 3) -> Z-up world points (N, 3)."""
    return np.asarray(points_cam, dtype=np.float64) @ CAMERA_TO_WORLD.T


def world_to_camera(points_world: np.ndarray) -> np.ndarray:
    """Inverse of :func:`camera_to_world`."""
    return np.asarray(points_world, dtype=np.float64) @ CAMERA_TO_WORLD
