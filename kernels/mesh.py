"""Synthetic depth images of triangle meshes: ray casting through Warp's mesh BVH (device code).

The scene is one ``wp.Mesh`` (world-frame vertices [m], triangles) whose BVH answers
``wp.mesh_query_ray``; every triangle carries the index of the link (body) it belongs to.
Camera conventions are those of :mod:`warpose.kernels.raycast`: camera frame x right, y down,
z forward; the ray of pixel ``(u, v)`` runs along ``((u - cx)/fx, (v - cy)/fy, 1)``; the depth
written is the camera-frame ``z`` of the first hit (0 for none, link -1).

This module imports nothing from warpose's host side.
"""

import warp as wp

__all__ = ["render_mesh_depth_kernel", "ray_mesh_kernel"]


@wp.kernel
def render_mesh_depth_kernel(
    # Model:
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    cam_rot: wp.mat33,
    cam_pos: wp.vec3,
    mesh: wp.uint64,
    face_link: wp.array[wp.int32],
    max_t: float,
    # Data out:
    depth_out: wp.array2d[float],
    link_out: wp.array2d[wp.int32],
):
    """One thread per (row v, column u): depth z_cam [m] (0 = miss) and the hit triangle's
    link (-1 = miss). Launch with ``dim = (height, width)``."""
    v, u = wp.tid()
    d_cam = wp.vec3((float(u) - cx) / fx, (float(v) - cy) / fy, 1.0)
    inv_len = 1.0 / wp.length(d_cam)
    rd = wp.normalize(cam_rot @ (d_cam * inv_len))
    q = wp.mesh_query_ray(mesh, cam_pos, rd, max_t)
    if q.result:
        depth_out[v, u] = q.t * inv_len
        link_out[v, u] = face_link[q.face]
    else:
        depth_out[v, u] = 0.0
        link_out[v, u] = -1


@wp.kernel
def ray_mesh_kernel(
    # Model:
    mesh: wp.uint64,
    max_t: float,
    # Data in:
    origins_in: wp.array[wp.vec3],
    directions_in: wp.array[wp.vec3],
    # Data out:
    t_out: wp.array[float],
    face_out: wp.array[wp.int32],
):
    """One thread per ray: the distance ``t`` [m] along the unit direction to the first
    triangle hit (-1 for a miss) and that triangle's index (-1 for a miss)."""
    i = wp.tid()
    q = wp.mesh_query_ray(mesh, origins_in[i], wp.normalize(directions_in[i]), max_t)
    if q.result:
        t_out[i] = q.t
        face_out[i] = q.face
    else:
        t_out[i] = -1.0
        face_out[i] = -1
