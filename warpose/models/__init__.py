"""Robots and characters as they are already described: URDF, MJCF and UsdSkel files in,
warpose skeletons out, with capsules fitted to the link meshes.

``from_urdf``, ``from_mjcf`` and ``from_usdskel`` return a :class:`~warpose.skeleton.Skeleton`
(built through the skeleton file format, so every rule of it applies); :func:`import_model`
returns the :class:`~warpose.models.tree.ModelMap` behind it (the bodies, their meshes, where
each sits for a genome, the fitting report), which the mesh renderer of ``warpose synth
--render mesh`` uses. :func:`load_skeleton` accepts these files directly (by extension).

Needs the ``models`` extra (trimesh, SciPy, MuJoCo for MJCF; pybullet and dm_control bring
the public models): ``pip install 'warpose[models]'``; UsdSkel needs usd-core
(``'warpose[usd]'``). Those packages are imported at the top of the functions that need them.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import numpy as np

from ..errors import OptionError, SkeletonError
from .mjcf import read_mjcf
from .surface import GAIN, MAX_CAPSULES
from .tree import BuildOptions, build_skeleton
from .urdf import read_urdf
from .usdskel import read_usdskel

__all__ = ["from_urdf", "from_mjcf", "from_usdskel", "import_model", "model_kind", "MODEL_SUFFIXES", "FITS",
           "surface_warnings", "SURFACE_LIMIT"]

MODEL_SUFFIXES = {".urdf": "urdf", ".xml": "mjcf", ".mjcf": "mjcf", ".usd": "usdskel", ".usda": "usdskel",
                  ".usdc": "usdskel", ".usdz": "usdskel"}
_NEEDS = {"urdf": ("trimesh", "scipy"), "mjcf": ("mujoco", "trimesh", "scipy"), "usdskel": ("pxr", "scipy")}
_CACHE: dict = {}


def model_kind(path) -> str | None:
    """'urdf', 'mjcf' or 'usdskel' for a model file's extension, None for any other."""
    return MODEL_SUFFIXES.get(Path(str(path)).suffix.lower())


def _require(kind: str, path) -> None:
    for mod in _NEEDS[kind]:
        if importlib.util.find_spec(mod) is None:
            pkg, extra = ("usd-core", "usd") if mod == "pxr" else (mod, "models")
            raise SkeletonError(f"{path}: reading a {kind.upper() if kind != 'usdskel' else 'UsdSkel'} model needs "
                                f"{pkg}: pip install 'warpose[{extra}]'")


FITS = ("surface", "cover")
SURFACE_LIMIT = 0.01  # [m] a body whose mesh lies farther than this from its capsules on average is warned of


def _options(widen_length=0.0, widen_radius=0.0, max_ratio=1.5, split=True, ball_range=179.0, fit="surface",
             max_capsules=MAX_CAPSULES, gain=GAIN):
    if fit not in FITS:
        raise OptionError(f"fit must be one of {', '.join(FITS)}, got {fit!r}")
    if isinstance(max_capsules, bool) or not isinstance(max_capsules, (int, np.integer)) or not 1 <= max_capsules <= 8:
        raise OptionError(f"max_capsules must be an integer in 1..8, got {max_capsules!r}")
    if not (isinstance(gain, (int, float)) and not isinstance(gain, bool) and 0.0 <= gain < 1.0):
        raise OptionError(f"gain must be a fraction in [0, 1), got {gain!r}")
    return BuildOptions(widen_length=float(widen_length), widen_radius=float(widen_radius), max_ratio=float(max_ratio),
                        split=bool(split), ball_range=float(ball_range), fit=str(fit), max_capsules=int(max_capsules),
                        gain=float(gain))


def import_model(path, *, kind: str | None = None, widen_length: float = 0.0, widen_radius: float = 0.0,
                 max_ratio: float = 1.5, split: bool = True, ball_range: float = 179.0, up: str | None = None,
                 root: str | None = None, geometry: str = "visual", groups=(0, 1, 2), joint_range: float = 90.0,
                 fit: str = "surface", max_capsules: int = MAX_CAPSULES, gain: float = GAIN):
    """Read a model file and build its skeleton: a :class:`~warpose.models.tree.ModelMap`.

    Args:
        path: a .urdf, MJCF .xml or .usd/.usda/.usdc/.usdz file.
        kind: 'urdf', 'mjcf' or 'usdskel' (default: from the extension).
        widen_length, widen_radius: widen every link's length and capsule radius bounds by this
            fraction (for a robot that differs from its file).
        fit: ``"surface"`` (default): up to ``max_capsules`` capsules per link fitted to its
            mesh's surface, a further one kept when it lowers the mean surface distance by at
            least ``gain`` (:mod:`warpose.models.surface`); ``"cover"``: the least-volume
            capsule covering the mesh (:mod:`warpose.models.fit`), split in two where it is
            more than ``max_ratio`` times the hull's volume.
        max_ratio, split: ``split=False``: one capsule per link, either fit.
        ball_range: [deg] range of each DOF of an unlimited ball joint.
        up: the model's up axis ('z', 'y', 'x'); default the file's convention (URDF and MJCF:
            z; USD: the stage's upAxis).
        root: the body (link, joint) to start from.
        geometry: URDF: 'visual' or 'collision' elements first. groups: MJCF geom groups.
        joint_range: UsdSkel: [deg] each joint turns within +-this about each axis.

    Raises:
        SkeletonError: one line naming the file and element at fault, or the missing package.
        OptionError: ``fit``, ``max_capsules`` or ``gain`` out of range.
    """
    p = Path(str(path))
    kind = kind or model_kind(p)
    if kind not in _NEEDS:
        raise SkeletonError(f"{p}: not a model file (expected .urdf, MJCF .xml, .usd/.usda/.usdc/.usdz)")
    if not p.is_file():
        raise SkeletonError(f"{p}: model file not found")
    _require(kind, p)
    opts = _options(widen_length, widen_radius, max_ratio, split, ball_range, fit, max_capsules, gain)
    key = (str(p.resolve()), os.stat(p).st_mtime_ns, kind, opts, up, root, geometry, tuple(groups), joint_range)
    if key in _CACHE:
        return _CACHE[key]
    if kind == "urdf":
        model = read_urdf(p, geometry=geometry, up=up or "z", root=root)
    elif kind == "mjcf":
        model = read_mjcf(p, groups=groups, up=up or "z", root=root)
    else:
        model = read_usdskel(p, up=up, joint_range=joint_range)
    mm = build_skeleton(model, opts)
    if len(_CACHE) > 8:
        _CACHE.clear()
    _CACHE[key] = mm
    return mm


def from_urdf(path, **options):
    """The warpose skeleton of a URDF robot (options: see :func:`import_model`)."""
    return import_model(path, kind="urdf", **options).skeleton


def from_mjcf(path, **options):
    """The warpose skeleton of an MJCF model, compiled by MuJoCo (options: see :func:`import_model`)."""
    return import_model(path, kind="mjcf", **options).skeleton


def from_usdskel(path, **options):
    """The warpose skeleton of a UsdSkel character (options: see :func:`import_model`)."""
    return import_model(path, kind="usdskel", **options).skeleton


def surface_warnings(mm, limit: float = SURFACE_LIMIT) -> list[str]:
    """One line per body of an imported model (a :class:`~warpose.models.tree.ModelMap`) whose
    mesh's surface lies more than ``limit`` [m] from its capsules' on average: its mean and
    worst distance and where the worst point is (the model's rest frame, the root body's
    origin at 0)."""
    src = mm.model.source or mm.model.name
    out = []
    for r in mm.fit_table():
        m = r.get("mean_surface_distance")
        if m is None or not m > limit:
            continue
        p = ", ".join(f"{x:.3f}" for x in r["worst_point"])
        out.append(f"{src}: body {r['body']!r}: its mesh lies {1000 * m:.1f} mm from its {r['fitted_capsules']} "
                   f"capsule(s) on average (worst {1000 * r['worst_surface_distance']:.1f} mm at ({p}) m), above "
                   f"{1000 * limit:g} mm: the capsule model is off there (try --max-capsules, or --fit)")
    return out
