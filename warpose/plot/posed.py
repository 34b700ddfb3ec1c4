"""What a picture needs of a pose and a cloud: the posed capsules of a result, a (skeleton,
genome) pair or a Pose (:func:`posed_of`), the projection into the camera's image, the cloud
as an image. NumPy only."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Intrinsics, load_intrinsics, world_to_camera
from ..errors import InputError
from ..geometry64 import link_ends
from ..skeleton import Pose, load_skeleton

__all__ = ["Posed", "posed_of", "project_points", "skeleton_pixels", "as_points", "subsample", "rasterize",
           "MAX_CLOUD_POINTS"]


#: At most this many cloud points are drawn in a 3D view (a fixed-seed random subset).
MAX_CLOUD_POINTS = 20_000
NEAR = 1e-3  # [m] camera-frame z below which a point is behind the camera and not projected


# --------------------------------------------------------------------------- projection


def project_points(points, intrinsics: Intrinsics | str | dict = "kinect") -> tuple[np.ndarray, np.ndarray]:
    """Project world points into the image of the warpose camera.

    Args:
        points: (N, 3) world points [m] (Z up, camera at the origin looking along +Y).
        intrinsics: an :class:`~warpose.camera.Intrinsics` or anything
            :func:`~warpose.camera.load_intrinsics` accepts (preset name, JSON path, dict).

    Returns:
        ``(uv, z)``: ``uv`` (N, 2) float64 pixel coordinates (column u, row v), pixel centres at
        integers; ``z`` (N,) camera-frame depth [m]. Points with ``z <= 1 mm`` (at or behind the
        camera) get ``uv = NaN``.
    """
    intr = load_intrinsics(intrinsics)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cam = world_to_camera(p)
    z = cam[:, 2]
    uv = np.full((len(p), 2), np.nan)
    ok = z > NEAR
    uv[ok, 0] = intr.fx * cam[ok, 0] / z[ok] + intr.cx
    uv[ok, 1] = intr.fy * cam[ok, 1] / z[ok] + intr.cy
    return uv, z


@dataclass
class Posed:
    """What the pictures need of one posed skeleton (all world, float64)."""

    name: str
    link_names: list
    origin: np.ndarray  # (L, 3)
    end: np.ndarray  # (L, 3)
    radius: np.ndarray  # (L,)
    joints: np.ndarray  # (J, 3)
    info: str  # the statistics line of a title
    parent: np.ndarray | None = None  # (L,) parent link of each link, -1 the root; None unknown


def posed_of(obj) -> Posed:
    """An InferResult, a (skeleton, genome) pair or a skeleton Pose -> :class:`Posed`."""
    if hasattr(obj, "link_origin") and hasattr(obj, "link_rotation"):  # an InferResult (duck-typed)
        try:
            origin = np.asarray(obj.link_origin, dtype=np.float64).reshape(-1, 3)
            rot = np.asarray(obj.link_rotation, dtype=np.float64).reshape(-1, 4)
            length = np.asarray(obj.link_length, dtype=np.float64).reshape(-1)
            radius = np.asarray(obj.link_radius, dtype=np.float64).reshape(-1)
            joints = np.asarray(obj.joint_positions, dtype=np.float64).reshape(-1, 3)
        except (TypeError, ValueError) as e:
            raise InputError(f"result: malformed link arrays ({e})") from None
        L = len(origin)
        if not (len(rot) == len(length) == len(radius) == L):
            raise InputError(
                f"result: link arrays disagree in length (origin {L}, rotation {len(rot)}, "
                f"length {len(length)}, radius {len(radius)})"
            )
        end = link_ends(origin, rot, length)
        names = list(getattr(obj, "link_names", None) or [f"link {k}" for k in range(L)])
        parent = None
        try:
            sk = obj.skeleton_object() if getattr(obj, "skeleton_def", None) else None
            if sk is not None and sk.n_links == L:
                parent = np.asarray(sk.table.parent)
        except Exception:  # noqa: BLE001 - the picture does without the tree (no tip labels)
            parent = None
        fit = getattr(obj, "fitness", float("nan"))
        info = (
            f"skeleton {getattr(obj, 'skeleton', '?')}  |  variant {getattr(obj, 'variant', '?')}  |  "
            f"fitness {float(fit):.5g}  |  {int(getattr(obj, 'evals', 0)):,} evaluations"
        )
        return Posed(str(getattr(obj, "skeleton", "?")), names, origin, end, radius, joints, info, parent)
    if isinstance(obj, Pose):
        if obj.origin.ndim != 2:
            raise InputError(f"pose: give the pose of one individual, got origin shape {obj.origin.shape}")
        L = obj.origin.shape[0]
        return Posed("pose", [f"link {k}" for k in range(L)], obj.origin, obj.end, obj.radius, obj.joints(), "pose")
    if isinstance(obj, (tuple, list)) and len(obj) == 2:
        skel = load_skeleton(obj[0])
        try:
            genome = np.asarray(obj[1], dtype=np.float64)
            pose = skel.pose(genome)
        except (TypeError, ValueError) as e:
            raise InputError(f"genome for skeleton {skel.name!r}: {e}") from None
        if pose.origin.ndim != 2:
            raise InputError(f"genome: give one individual (G,), got shape {genome.shape}")
        info = f"skeleton {skel.name}  |  {skel.n_links} links, {skel.dof_count} degrees of freedom"
        return Posed(skel.name, skel.link_names, pose.origin, pose.end, pose.radius, pose.joints(), info,
                      np.asarray(skel.table.parent))
    raise InputError(
        f"expected an InferResult, a (skeleton, genome) pair or a Pose, got {type(obj).__name__}"
    )


def skeleton_pixels(result_or_pose, intrinsics: Intrinsics | str | dict = "kinect"):
    """Where a posed skeleton lands in the image (what :func:`result_picture` overlays).

    Args:
        result_or_pose: an :class:`~warpose.api.InferResult`, a ``(skeleton, genome)`` pair
            (skeleton: a :class:`~warpose.skeleton.Skeleton`, preset name or file) or a one-individual
            :class:`~warpose.skeleton.Pose`.
        intrinsics: camera intrinsics (default the ``kinect`` preset).

    Returns:
        ``(start, end, joints)``: (L, 2) pixels (u, v) of each link's start and far end, and
        (J, 2) pixels of the joints (root first); NaN where a point is behind the camera.
    """
    p = posed_of(result_or_pose)
    return project_points(p.origin, intrinsics)[0], project_points(p.end, intrinsics)[0], project_points(p.joints, intrinsics)[0]


def as_points(points, what: str = "points") -> np.ndarray:
    """(N, 3) float64 with non-finite rows dropped; (0, 3) for None."""
    if points is None:
        return np.zeros((0, 3))
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{what}: not an array of numbers") from None
    if p.size == 0:
        return np.zeros((0, 3))
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{what}: points must have shape (N, 3), got {p.shape}")
    return p[np.isfinite(p).all(axis=1)]


def subsample(p: np.ndarray, n: int = MAX_CLOUD_POINTS) -> np.ndarray:
    if len(p) <= n:
        return p
    idx = np.sort(np.random.default_rng(0).choice(len(p), size=n, replace=False))
    return p[idx]


def rasterize(points: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """The nearest camera depth per pixel of the projected cloud, NaN where no point lands.

    A sparse cloud gets up to two hole-filling passes (an empty pixel takes the nearest depth of
    its 3 x 3 neighbours) so that it reads as a surface.
    """
    H, W = intr.height, intr.width
    img = np.full((H, W), np.inf)
    if len(points):
        uv, z = project_points(points, intr)
        ok = np.isfinite(uv).all(axis=1)
        u = np.rint(uv[ok, 0]).astype(np.int64)
        v = np.rint(uv[ok, 1]).astype(np.int64)
        z = z[ok]
        inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
        np.minimum.at(img, (v[inside], u[inside]), z[inside])
        filled = np.isfinite(img)
        if filled.any():
            rows, cols = np.nonzero(filled)
            box = (rows.max() - rows.min() + 1) * (cols.max() - cols.min() + 1)
            for _ in range(2):
                if filled.sum() >= 0.5 * box:
                    break
                pad = np.pad(img, 1, constant_values=np.inf)
                nb = np.min([pad[1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] for dr in (-1, 0, 1) for dc in (-1, 0, 1)], axis=0)
                img = np.where(filled, img, nb)
                filled = np.isfinite(img)
    img[~np.isfinite(img)] = np.nan
    return img
