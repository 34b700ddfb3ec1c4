"""Depth images of posed meshes (host side of :mod:`warpose.kernels.mesh`).

Conventions are those of :mod:`warpose.render` (camera at ``cam_pos`` with world-from-camera
rotation ``cam_rot``, default warpose's camera at the origin looking along +Y, Z up; depth is
the camera-frame z [m], 0 where nothing is hit; the link image holds the hit part's index,
-1 where nothing is hit).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..camera import CAMERA_TO_WORLD, load_intrinsics
from ..errors import InputError
from ..kernels.mesh import ray_mesh_kernel, render_mesh_depth_kernel
from ..render import render_device

__all__ = ["render_mesh_depth", "ray_cast_mesh", "concat_parts"]

_MAX_T = 1.0e6  # [m] farthest hit considered


def concat_parts(parts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One (vertices (V, 3), faces (F, 3) int32, face part (F,) int32) of a list of
    (vertices, faces) pairs, part i's triangles labelled i."""
    verts, faces, label, n = [], [], [], 0
    for i, (v, f) in enumerate(parts):
        v = np.asarray(v, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
        if len(f) == 0:
            continue
        verts.append(v)
        faces.append(f + n)
        label.append(np.full(len(f), i, dtype=np.int32))
        n += len(v)
    if not faces:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int32), np.zeros(0, np.int32)
    return np.vstack(verts), np.vstack(faces).astype(np.int32), np.concatenate(label)


def _mesh(vertices, faces, device):
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
        raise InputError(f"mesh vertices must be a finite (V, 3) array, got shape {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or (len(f) and (f.min() < 0 or f.max() >= len(v))):
        raise InputError("mesh faces must be (F, 3) indices of its vertices")
    pts = wp.array(v.astype(np.float32), dtype=wp.vec3, device=device)
    idx = wp.array(f.astype(np.int32).ravel(), dtype=wp.int32, device=device)
    return wp.Mesh(points=pts, indices=idx), pts, idx


def _device(device):
    return render_device(device)


def ray_cast_mesh(vertices, faces, origins, directions, *, device=None) -> tuple[np.ndarray, np.ndarray]:
    """First hits of rays on a triangle mesh: (t (N,) [m] along the unit directions, -1 for a
    miss; face (N,) int32, -1 for a miss)."""
    dev = _device(device)
    o = np.asarray(origins, dtype=np.float32).reshape(-1, 3)
    d = np.asarray(directions, dtype=np.float32).reshape(-1, 3)
    if o.shape != d.shape:
        raise InputError(f"origins {o.shape} and directions {d.shape} must have the same shape")
    if len(faces) == 0 or len(o) == 0:
        return np.full(len(o), -1.0), np.full(len(o), -1, np.int32)
    mesh, _pts, _idx = _mesh(vertices, faces, dev)
    t = wp.zeros(len(o), dtype=wp.float32, device=dev)
    face = wp.zeros(len(o), dtype=wp.int32, device=dev)
    wp.launch(ray_mesh_kernel, dim=len(o), inputs=[mesh.id, _MAX_T, wp.array(o, dtype=wp.vec3, device=dev),
              wp.array(d, dtype=wp.vec3, device=dev)], outputs=[t, face], device=dev)
    return t.numpy().astype(np.float64), face.numpy()


def render_mesh_depth(vertices, faces, face_link, intrinsics, *, cam_rot=None, cam_pos=None,
                      device=None) -> tuple[np.ndarray, np.ndarray]:
    """Depth (H, W) float32 [m] and link (H, W) int32 images of one triangle mesh.

    Args:
        vertices: (V, 3) world [m]; faces: (F, 3) vertex indices; face_link: (F,) the link of
            each triangle.
        intrinsics: the camera (anything :func:`~warpose.camera.load_intrinsics` takes).
        cam_rot, cam_pos: the camera pose (default warpose's camera at the origin).
        device: Warp device.
    """
    intr = load_intrinsics(intrinsics)
    dev = _device(device)
    h, w = intr.height, intr.width
    depth = wp.zeros((h, w), dtype=wp.float32, device=dev)
    link = wp.full((h, w), -1, dtype=wp.int32, device=dev)
    fl = np.asarray(face_link, dtype=np.int32).ravel()
    if len(fl) != len(faces):
        raise InputError(f"face_link has {len(fl)} entries for {len(faces)} faces")
    if len(faces) == 0:
        return depth.numpy(), link.numpy()
    rot = CAMERA_TO_WORLD if cam_rot is None else np.asarray(cam_rot, dtype=np.float64)
    pos = np.zeros(3) if cam_pos is None else np.asarray(cam_pos, dtype=np.float64)
    mesh, _pts, _idx = _mesh(vertices, faces, dev)
    wp.launch(render_mesh_depth_kernel, dim=(h, w),
              inputs=[float(intr.fx), float(intr.fy), float(intr.cx), float(intr.cy),
                      wp.mat33(*rot.astype(np.float32).ravel()), wp.vec3(*pos.astype(np.float32)),
                      mesh.id, wp.array(fl, dtype=wp.int32, device=dev), _MAX_T],
              outputs=[depth, link], device=dev)
    return depth.numpy(), link.numpy()
