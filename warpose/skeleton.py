"""Kinematic skeletons of capsule links (paper Section 3.1): the model, its file format,
validation, the degree-of-freedom table and a float64 NumPy forward kinematics.

A skeleton is a tree of rigid capsule links under one free root frame (position [m] and
unit quaternion, unbounded). Each link has

* a length ``l`` [m], interpolated linearly between two bounds;
* a radius given as a fraction ``f`` in [0, 1] of half its length (``r = f * l / 2``), so a
  link spans from a line segment (f = 0) to a sphere (f = 1) while keeping its length;
* a joint rotation: up to three rotational degrees of freedom, each a SLERP between two
  bound rotations.

A bound pair with equal ends is fixed and is no free parameter. The capsule of a link is
the set of points within ``r`` of the segment from ``z = r`` to ``z = l - r`` along its
local +Z axis (Eq. 3), so it spans exactly ``[0, l]`` along the axis.

This module is the public face; the parts live in :mod:`warpose.skel`, one job a file:

* :mod:`warpose.quat`: quaternion math (x, y, z, w);
* :mod:`warpose.skel.model`: :class:`Link`, :class:`Skeleton` with its float64 reference
  kinematics, :class:`Pose`;
* :mod:`warpose.skel.format`: the file format (JSON or TOML) and its validation;
* :mod:`warpose.skel.table`: the degree-of-freedom table compiler, the collision pairs and the
  symmetry search;
* :mod:`warpose.models`: URDF, MJCF and UsdSkel import.

:func:`load_skeleton` takes any of them: a preset name, a skeleton file, a model file or a dict.
"""

from __future__ import annotations

import json
from pathlib import Path

from .errors import SkeletonError
from .models import from_mjcf, from_urdf, from_usdskel, import_model, model_kind
from .quat import quat_conj, quat_from_axis_angle, quat_mul, quat_normalize, quat_rotate
from .skel.format import MAX_FILE_BYTES, MAX_LINKS, read_skeleton_file, skeleton_from_dict
from .skel.model import JointDof, Link, Pose, Skeleton, build_skeleton
from .skel.table import ROOT_SLOTS, DofTable, collision_pairs

__all__ = [
    "JointDof",
    "Link",
    "Skeleton",
    "DofTable",
    "Pose",
    "load_skeleton",
    "skeleton_from_dict",
    "read_skeleton_file",
    "build_skeleton",
    "PRESETS",
    "quat_mul",
    "quat_rotate",
    "quat_conj",
    "quat_from_axis_angle",
    "quat_normalize",
    "ROOT_SLOTS",
    "MAX_LINKS",
    "MAX_FILE_BYTES",
    "collision_pairs",
    "from_urdf",
    "from_mjcf",
    "from_usdskel",
]

PRESETS = ("spider", "humanoid")
_PRESET_DIR = Path(__file__).parent / "presets"


def load_skeleton(spec: "str | Path | dict | Skeleton") -> Skeleton:
    """A skeleton from a preset name (``spider``, ``humanoid``), a JSON/TOML file, a robot or
    character model (.urdf, MJCF .xml, .usd/.usda/.usdc/.usdz, see :mod:`warpose.models`) or a dict.

    Raises:
        SkeletonError: unknown preset, unreadable or invalid file (naming the link and rule).
    """
    if isinstance(spec, Skeleton):
        return spec
    if isinstance(spec, dict):
        return skeleton_from_dict(spec)
    s = str(spec)
    if s in PRESETS:
        return skeleton_from_dict(json.loads((_PRESET_DIR / f"{s}.json").read_text()), source=s)
    p = Path(s)
    if model_kind(p) is not None:  # a URDF, MJCF or UsdSkel model: imported with default options
        return import_model(p).skeleton
    if p.suffix.lower() in (".json", ".toml") or p.exists():
        if not p.exists():
            raise SkeletonError(f"{p}: skeleton file not found")
        if p.is_dir():
            raise SkeletonError(f"{p}: is a folder, not a skeleton file")
        return skeleton_from_dict(read_skeleton_file(p), source=p.stem)
    raise SkeletonError(f"unknown skeleton {s!r}: not a preset ({', '.join(PRESETS)}) nor a .json/.toml file "
                        "nor a model (.urdf, MJCF .xml, .usd/.usda/.usdc/.usdz)")
