"""Synthetic depth images of posed capsule skeletons (host side of :mod:`warpose.kernels.raycast`).

Conventions (those of :mod:`warpose.camera`):
  * a capsule is the set of points within ``r`` of the segment ``a``-``b`` (world, meters);
    a zero-length segment is a sphere, ``r = 0`` is invisible;
  * pixel ``(u, v)`` (column, row) has its centre at integer coordinates, matching the
    back-projection ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy``;
  * the depth is the camera-frame ``z`` of the nearest hit [m] (as a depth sensor reports),
    ``0`` for no hit; the link image holds the index of the hit capsule, ``-1`` for no hit;
  * the camera pose is the world-from-camera rotation ``cam_rot`` and the camera centre
    ``cam_pos`` (world); by default warpose's camera: ``CAMERA_TO_WORLD`` at the origin
    (looking along world +Y, Z up). A camera inside a capsule does not see that capsule.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .camera import CAMERA_TO_WORLD, Intrinsics, load_intrinsics
from .device import init_warp
from .errors import DeviceError, InputError
from .kernels.raycast import render_depth_kernel

__all__ = ["render_depth", "render_device"]

_ROT_TOL = 1e-4


def render_device(device):
    """The Warp device of a ray tracer: a name, a Warp device or None (Warp's preferred one);
    Warp started (quiet, its kernel cache pinned) as every warpose entry point starts it."""
    init_warp()
    try:
        return wp.get_preferred_device() if device is None else wp.get_device(device)
    except Exception as e:  # Warp raises RuntimeError/ValueError for unknown devices
        raise DeviceError(f"render_depth: cannot use Warp device {device!r} ({e})") from None


def _as_segments(name: str, x, *, last3: bool) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"render_depth: {name} is not a numeric array ({e})") from None
    if not np.all(np.isfinite(arr)):
        raise InputError(f"render_depth: {name} contains NaN or infinite values")
    if last3 and (arr.ndim not in (2, 3) or arr.shape[-1] != 3):
        raise InputError(f"render_depth: {name} must have shape (n_images, L, 3) or (L, 3), got {arr.shape}")
    if not last3 and arr.ndim not in (1, 2):
        raise InputError(f"render_depth: {name} must have shape (n_images, L) or (L,), got {arr.shape}")
    return arr


def render_depth(
    seg_a,
    seg_b,
    radius,
    intrinsics: Intrinsics | str | dict,
    *,
    cam_rot=None,
    cam_pos=None,
    device=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Render depth and hit-link images of capsule skeletons by analytic ray casting.

    Args:
        seg_a: capsule start points, world [m], shape (n_images, L, 3), or (L, 3) for one image.
        seg_b: capsule end points, same shape as ``seg_a``.
        radius: capsule radii [m], >= 0, shape (n_images, L), or (L,) for one image.
        intrinsics: an :class:`~warpose.camera.Intrinsics` (or anything
            :func:`~warpose.camera.load_intrinsics` accepts: preset name, JSON path, dict).
        cam_rot: world-from-camera rotation (3, 3), camera-frame vectors to world; default
            :data:`~warpose.camera.CAMERA_TO_WORLD` (the pose :func:`~warpose.camera.camera_to_world`
            assumes). Must be a proper rotation to 1e-4.
        cam_pos: camera centre in the world (3,) [m]; default the origin.
        device: Warp device (name or ``wp.context.Device``) to render on; ``None`` = Warp's
            preferred device.

    Returns:
        ``(depth, link)``: ``depth`` float32 (n_images, H, W), camera-frame z of the nearest
        hit [m], 0 where no capsule is hit; ``link`` int32 (n_images, H, W), index of the hit
        capsule, -1 where none. For single-image input both are (H, W).

    Raises:
        InputError: the arrays have the wrong shapes, disagree, hold NaN/inf or negative radii,
            or the camera pose is not a rotation and a point.
        DeviceError: ``device`` is not a usable Warp device.
    """
    intr = load_intrinsics(intrinsics)
    a = _as_segments("seg_a", seg_a, last3=True)
    b = _as_segments("seg_b", seg_b, last3=True)
    r = _as_segments("radius", radius, last3=False)
    if a.shape != b.shape:
        raise InputError(f"render_depth: seg_a {a.shape} and seg_b {b.shape} must have the same shape")
    single = a.ndim == 2
    if single:
        a, b = a[None], b[None]
        if r.ndim != 1:
            raise InputError(f"render_depth: for single-image segments (L, 3), radius must be (L,), got {r.shape}")
        r = r[None]
    if r.shape != a.shape[:2]:
        raise InputError(f"render_depth: radius {r.shape} must match the segments' (n_images, L) = {a.shape[:2]}")
    if np.any(r < 0.0):
        raise InputError("render_depth: radius must be >= 0")

    rot = CAMERA_TO_WORLD if cam_rot is None else np.asarray(cam_rot, dtype=np.float64)
    if rot.shape != (3, 3) or not np.all(np.isfinite(rot)):
        raise InputError(f"render_depth: cam_rot must be a finite (3, 3) rotation, got shape {rot.shape}")
    if np.abs(rot @ rot.T - np.eye(3)).max() > _ROT_TOL or np.linalg.det(rot) < 0.0:
        raise InputError("render_depth: cam_rot must be a proper rotation (orthonormal, det +1)")
    pos = np.zeros(3) if cam_pos is None else np.asarray(cam_pos, dtype=np.float64)
    if pos.shape != (3,) or not np.all(np.isfinite(pos)):
        raise InputError(f"render_depth: cam_pos must be a finite 3-vector, got shape {pos.shape}")

    dev = render_device(device)
    n_img, n_links = a.shape[:2]
    h, w = intr.height, intr.width
    if n_img == 0:
        depth = np.zeros((0, h, w), np.float32)
        link = np.full((0, h, w), -1, np.int32)
    else:
        wa = wp.array(a.astype(np.float32), dtype=wp.vec3, device=dev)
        wb = wp.array(b.astype(np.float32), dtype=wp.vec3, device=dev)
        wr = wp.array(r.astype(np.float32), dtype=wp.float32, device=dev)
        depth_wp = wp.zeros((n_img, h, w), dtype=wp.float32, device=dev)
        link_wp = wp.zeros((n_img, h, w), dtype=wp.int32, device=dev)
        if n_links == 0:
            link_wp.fill_(-1)
        else:
            wp.launch(
                render_depth_kernel,
                dim=(n_img, h, w),
                inputs=[
                    float(intr.fx),
                    float(intr.fy),
                    float(intr.cx),
                    float(intr.cy),
                    wp.mat33(*rot.astype(np.float32).ravel()),
                    wp.vec3(*pos.astype(np.float32)),
                    wa,
                    wb,
                    wr,
                ],
                outputs=[depth_wp, link_wp],
                device=dev,
            )
        depth = depth_wp.numpy()
        link = link_wp.numpy()
    if single:
        return depth[0], link[0]
    return depth, link
