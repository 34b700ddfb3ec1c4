"""What every part of the USD export shares: pxr (imported when first needed), the errors, the
constants of the joint frames and the one conversion of quaternions to USD's component order."""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError, WarposeError

__all__ = ["USD_EXTENSIONS", "JOINT_FROM_LINK", "JOINT_TOLERANCE", "MIN_BONE", "POINT_WIDTH", "UsdUnavailableError",
           "UsdWriteError", "pxr_modules", "usd_quat", "quat_from_usd"]

USD_EXTENSIONS = (".usda", ".usdc", ".usd", ".usdz")

#: (x, y, z, w): +90 degrees about X, taking +Y onto +Z. ``joint = link * JOINT_FROM_LINK``.
JOINT_FROM_LINK = np.array([math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)])

MIN_BONE = 0.005  # [m] Blender drops bones shorter than 1 mm
#: Default diameter of a cloud point [m].
POINT_WIDTH = 0.005  # [m] default diameter of a cloud point


class UsdUnavailableError(WarposeError, ImportError):
    """usd-core (the ``pxr`` package) is not installed."""


class UsdWriteError(InputError, OSError):
    """The USD file could not be written (a full disk, a folder that cannot be written, or a
    package that came out broken); the target is left as it was."""


#: Largest disagreement [m] between a result's recorded joints and those its genome gives with
#: its own skeleton, over which :func:`check_result` refuses the result.
JOINT_TOLERANCE = 1e-4


def pxr_modules():
    """(Gf, Sdf, Usd, UsdGeom, UsdSkel, UsdUtils, Vt), or :class:`UsdUnavailableError`."""
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, UsdUtils, Vt
    except ImportError as e:
        raise UsdUnavailableError(
            f"USD export needs usd-core (the pxr package, a dependency of warpose): pip install usd-core ({e})"
        ) from None
    return Gf, Sdf, Usd, UsdGeom, UsdSkel, UsdUtils, Vt


# --------------------------------------------------------------------------- quaternions


def usd_quat(q, *, double: bool = False):
    """Convert warpose quaternions (x, y, z, w) to USD's, which take the real part first.

    This is the one place the component order changes (``Gf.Quatf(w, x, y, z)``).

    Args:
        q: (4,) one quaternion, or (N, 4) several, (x, y, z, w).
        double: give ``Gf.Quatd``/``Vt.QuatdArray`` instead of the single-precision types.

    Returns:
        ``Gf.Quatf`` (or ``Gf.Quatd``) for one quaternion; ``Vt.QuatfArray`` (or
        ``Vt.QuatdArray``) for (N, 4).
    """
    Gf, _, _, _, _, _, Vt = pxr_modules()
    a = np.asarray(q, dtype=np.float64)
    Q = Gf.Quatd if double else Gf.Quatf
    V = Gf.Vec3d if double else Gf.Vec3f

    def one(x):
        return Q(float(x[3]), V(float(x[0]), float(x[1]), float(x[2])))

    if a.shape == (4,):
        return one(a)
    if a.ndim != 2 or a.shape[1] != 4:
        raise ValueError(f"quaternions must have shape (4,) or (N, 4), got {a.shape}")
    return (Vt.QuatdArray if double else Vt.QuatfArray)([one(x) for x in a])


def quat_from_usd(q) -> np.ndarray:
    """The inverse of :func:`usd_quat`: a ``Gf.Quat*`` (or a sequence of them) to (x, y, z, w).

    Returns:
        (4,) or (N, 4) float64.
    """
    if hasattr(q, "GetReal"):
        im = q.GetImaginary()
        return np.array([im[0], im[1], im[2], q.GetReal()], dtype=np.float64)
    return np.array([quat_from_usd(x) for x in q], dtype=np.float64).reshape(-1, 4)
