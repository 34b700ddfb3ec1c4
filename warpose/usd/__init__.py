"""Export inferred poses to OpenUSD: a UsdSkel skeleton with its animation, one capsule per
link, the point cloud, and the inference's own record, in one self-describing stage.

One :class:`~warpose.api.InferResult` gives a one-frame stage; a list of results (a batch or
a sequence of frames) gives ONE stage whose frame ``i`` is time code ``i`` (start 0, end
``n - 1``). Every result of a list must use the same skeleton (the same links and parents);
lengths and radii may change from frame to frame.

Stage layout (Z up, meters)::

    /Warpose                  Xform, the defaultPrim; warpose:* attributes (see below)
        Pose                  SkelRoot
            Skeleton          UsdSkel.Skeleton (SkelBindingAPI, skel:animationSource)
            Animation         UsdSkel.Animation: translations, rotations, scales per frame
        Capsules              Xform
            <link>            Xform following link k (translate to the capsule centre,
                              orient by the link's rotation), per frame
                <link>_capsule  UsdGeom.Capsule, axis Z, radius and height per frame
        Points                UsdGeom.Points (only with ``points=``)

Joints of the UsdSkel skeleton (see :func:`joint_paths_for`, parents first): the root joint at
the root frame, one joint per link at the point where the link STARTS, and one extra ``tip``
joint at the far end of every link whose far end is no child's start (a leaf link, or a link
whose children all attach part-way along it). So every joint of the result
(``InferResult.joint_positions``: the root, then each link's far end) is the world position of
one UsdSkel joint; :func:`result_joint_indices` gives that index:

* result joint 0 (the root) -> the root joint (UsdSkel index 0);
* result joint ``k + 1`` (the far end of link ``k``) -> the joint of the first child of ``k``
  that attaches at its end (``attach == 1``), which starts exactly there, else ``k``'s tip joint.

Joint orientation: Blender (and Blender's own USD exporter) builds a bone along the joint's
local +Y axis, while a warpose link's axis is its local +Z. Joint frames are therefore the
link frames turned by :data:`JOINT_FROM_LINK` (+90 degrees about the link's X axis, which takes
+Y onto +Z): ``joint_rotation = link_rotation * JOINT_FROM_LINK``, so a joint's local +Y is
the link's axis and every imported Blender bone runs from a link's start to its far end. The
root joint is the root frame turned the same way; tip joints take their link's orientation.
Bone lengths for Blender are authored as ``primvars:blender:bone_lengths`` (the importer's own
convention), from the first frame: the link length for link joints, the larger of radius and
a quarter length for tips, half the mean link length for the root, at least 5 mm each
(Blender drops shorter bones). Bones are rigid, so where lengths change from frame to frame
the posed heads (the joints) stay exact while a tail shows only the link's direction.

``bindTransforms`` are the world transforms of the joints in the FIRST frame, and
``restTransforms`` the local transforms of that frame; the animation holds the local
transforms of every frame (scales all 1).

``/Warpose`` carries custom attributes (namespace ``warpose:``): per frame (time samples, plus
frame 0 as the default value) ``fitness``, ``evals``, ``variant``, ``seed``, ``genome``,
``device``, ``budget``, ``nPoints``, ``sigma``, ``source``, ``jointPositions`` (the result's
joints, float64); and, for the whole stage,
``skeleton`` (name), ``skeletonDefinition`` (JSON, the skeleton file format), ``linkNames``,
``jointNames`` (the result's), ``usdJointOfResultJoint`` and ``format``.

The parts: :mod:`.base` (pxr, errors, the quaternion conversion), :mod:`.layout` (the joints
and their frames), :mod:`.check` (what is checked before writing), :mod:`.stage` (building the
stage), :mod:`.write` (writing it atomically). pxr (``usd-core``) is imported only when a
function first needs it (:func:`~warpose.usd.base.pxr_modules`).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from ..errors import InputError, OptionError
from ..io import check_output_file, load_cloud
from ..result import InferResult
from .base import (
    JOINT_FROM_LINK,
    JOINT_TOLERANCE,
    POINT_WIDTH,
    USD_EXTENSIONS,
    UsdUnavailableError,
    UsdWriteError,
    pxr_modules,
    quat_from_usd,
    usd_quat,
)
from .check import as_clouds, as_results, check_result, usd_format
from .layout import joint_layout, joint_paths_for, result_joint_indices
from .stage import build_stage, definition
from .write import write_stage

__all__ = [
    "USD_EXTENSIONS",
    "JOINT_FROM_LINK",
    "UsdUnavailableError",
    "UsdWriteError",
    "check_result",
    "JOINT_TOLERANCE",
    "export_usd",
    "export_results",
    "joint_paths_for",
    "result_joint_indices",
    "usd_quat",
    "quat_from_usd",
]


def export_usd(
    results,
    path: str | Path,
    *,
    points=None,
    fps: float = 24.0,
    skeleton=None,
    point_width: float = POINT_WIDTH,
) -> Path:
    """Write poses as one USD stage: skeleton + animation, capsules, cloud and the record.

    Args:
        results: one :class:`~warpose.api.InferResult`, or a list of them (frames: result ``i``
            at time code ``i``); all with the same skeleton.
        path: the file to write; the format follows the extension (``.usda``, ``.usdc``,
            ``.usd``, ``.usdz``).
        points: optional cloud, (N, 3) [m] shown for every frame, or a list of one cloud per
            frame (sizes may differ), written as ``/Warpose/Points``.
        fps: frames per second (``timeCodesPerSecond`` and ``framesPerSecond``).
        skeleton: optional skeleton (object, preset name, file or dict) giving the links'
            parents, for results that lack ``skeleton_def``.
        point_width: diameter of the cloud's points [m].

    Returns:
        The path written.

    Raises:
        InputError: results or points unusable, or results of different skeletons.
        OptionError: unknown extension or a bad ``fps``/``point_width``.
        UsdUnavailableError: usd-core is not installed.
        UsdWriteError: the file cannot be written (an :class:`~warpose.errors.InputError` and
            an ``OSError``): a folder that cannot be written (checked before any work), a full
            disk, a package that came out broken (a ``.usdz`` is read back as a zip first).
            Nothing is left at ``path`` nor beside it (an existing file there is kept) when
            anything fails.
        InputError: also for a result that disagrees with its own skeleton (:func:`check_result`).
    """
    target = Path(path)
    ext = usd_format(target)
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise OptionError(f"fps must be a positive number, got {fps!r}") from None
    if not (math.isfinite(fps) and fps > 0):
        raise OptionError(f"fps must be a positive number, got {fps!r}")
    if not (isinstance(point_width, (int, float)) and math.isfinite(point_width) and point_width > 0):
        raise OptionError(f"point_width must be a positive number [m], got {point_width!r}")
    res = as_results(results)
    lay = joint_layout(res[0], skeleton)
    for i, r in enumerate(res):
        check_result(r, skeleton=skeleton, source=f"results[{i}]" if len(res) > 1 else "result")
    clouds, per_frame = as_clouds(points, len(res))
    pxr_modules()
    check_target(target)
    stage = build_stage(res, lay, clouds, per_frame, fps, float(point_width), definition(res[0], skeleton))
    write_stage(stage, target, ext)
    return target


def check_target(target: Path) -> None:
    """The USD file can be written (checked before any work; see :func:`warpose.io.check_output_file`)."""
    check_output_file(target, what="USD file")


def export_results(result_paths, out_path: str | Path, *, points_paths=None, fps: float = 24.0, skeleton=None) -> Path:
    """Load result JSON files and export them as one stage (``warpose export R.json... --out F``).

    Args:
        result_paths: one path or a list of result JSON files (frames in the given order).
        out_path: the USD file to write (``.usda``, ``.usdc``, ``.usd``, ``.usdz``).
        points_paths: optional cloud files (``.ply``, ``.pcd``, ``.xyz``, ``.npy``, depth
            ``.png`` with the default intrinsics): one for all frames or one per frame.
        fps: frames per second.
        skeleton: see :func:`export_usd`.

    Returns:
        The path written.
    """
    if isinstance(result_paths, (str, os.PathLike)):
        result_paths = [result_paths]
    result_paths = list(result_paths)
    if not result_paths:
        raise InputError("give at least one result file to export")
    usd_format(Path(out_path))
    check_target(Path(out_path))
    results = [InferResult.load(p) for p in result_paths]
    for p, r in zip(result_paths, results):
        check_result(r, skeleton=skeleton, source=str(p))
    points = None
    if points_paths is not None:
        if isinstance(points_paths, (str, os.PathLike)):
            points_paths = [points_paths]
        pp = list(points_paths)
        if len(pp) not in (1, len(results)):
            raise InputError(f"{len(pp)} cloud files for {len(results)} results; give one, or one per result")
        clouds = [load_cloud(p) for p in pp]
        points = clouds[0] if len(clouds) == 1 else clouds
    return export_usd(results, out_path, points=points, fps=fps, skeleton=skeleton)
