"""Synthetic depth images of capsule skeletons: analytic ray-capsule casting (device code).

A capsule is the set of points within ``r`` of the segment ``a``-``b`` (world frame, meters);
a zero-length segment is a sphere and a capsule with ``r <= 0`` is invisible to rays.

Camera conventions (the ones of :mod:`warpose.camera`):
  * camera frame: x right, y down, z forward [m];
  * pixel ``(u, v)`` (``u`` = column, ``v`` = row) has its centre at the integer coordinates
    ``(u, v)``, the same as the back-projection ``x = (u - cx) z / fx, y = (v - cy) z / fy``;
    so the ray of pixel ``(u, v)`` runs along camera direction ``((u - cx)/fx, (v - cy)/fy, 1)``;
  * the depth written is the camera-frame ``z`` of the first hit (what a depth sensor
    reports), not the ray length; ``0`` means no hit and the hit-link index is then ``-1``;
  * the camera pose is a world-from-camera rotation ``cam_rot`` and the camera centre
    ``cam_pos`` (world); warpose's default camera is ``cam_rot = CAMERA_TO_WORLD``
    (rows ``(1,0,0), (0,0,1), (0,-1,0)``), ``cam_pos = 0``.

This module imports nothing from warpose's host side.
"""

import warp as wp

__all__ = ["RAY_MISS", "ray_capsule", "ray_sphere", "render_depth_kernel"]

# Ray parameter returned for a miss: larger than any scene distance, so a running minimum
# over capsules needs no special case.
RAY_MISS = wp.constant(1.0e30)

# Segments shorter than this [m] are treated as spheres; ray directions closer than this
# (squared sine of the angle) to the axis skip the cylinder body (the end spheres catch them).
_SEG_EPS = wp.constant(1.0e-7)
_PARALLEL_EPS = wp.constant(1.0e-12)


@wp.func
def _sphere_entry(o: wp.vec3, rd: wp.vec3, c: wp.vec3, r: float) -> float:
    """Signed entry parameter (may be <= 0) of the line ``o + t rd`` into the sphere (c, r), or RAY_MISS.

    The discriminant is formed from the perpendicular offset of the centre from the line
    (``r^2 - |oc - (oc.rd) rd|^2``), which stays accurate far from the sphere.
    """
    oc = o - c
    b = wp.dot(oc, rd)
    perp = oc - b * rd
    h = r * r - wp.dot(perp, perp)
    if h < 0.0:
        return RAY_MISS
    return -b - wp.sqrt(h)


@wp.func
def ray_sphere(ro: wp.vec3, rd: wp.vec3, c: wp.vec3, r: float) -> float:
    """Entry t > 0 of the ray ``ro + t rd`` (``rd`` unit) into the sphere (c, r), else RAY_MISS.

    A ray starting inside the sphere (no entry ahead) misses, as does any ray when ``r <= 0``.
    """
    if r <= 0.0:
        return RAY_MISS
    t = _sphere_entry(ro, rd, c, r)
    if t > 0.0 and t < RAY_MISS:
        return t
    return RAY_MISS


@wp.func
def ray_capsule(ro: wp.vec3, rd: wp.vec3, a: wp.vec3, b: wp.vec3, r: float) -> float:
    """Smallest t > 0 where the ray ``ro + t rd`` (``rd`` unit) enters the capsule (a, b, r).

    Analytic: the entry into the infinite cylinder of radius ``r`` around the line ``ab``,
    kept when it falls within the segment's slab, and the entries into the two end spheres;
    the capsule (a convex union of those pieces) is entered at the smallest of these. A segment
    shorter than 1e-7 m is a sphere. A ray that starts inside (or on) the capsule has no entry
    and misses, as does any ray when ``r <= 0``; since the origin is then outside a convex set,
    the whole intersection lies either ahead of it or behind it.

    For float32 accuracy the ray origin is first moved along the ray to the point nearest the
    capsule's midpoint, so the quadratic's terms are of the capsule's size rather than of the
    camera distance.

    Returns:
        The ray parameter of the entry point (the distance along ``rd``) [m], or ``RAY_MISS``.
    """
    if r <= 0.0:
        return RAY_MISS
    ba = b - a
    seg_len = wp.length(ba)

    # Origin inside (or on) the capsule: no entry.
    oa0 = ro - a
    s0 = float(0.0)
    if seg_len > _SEG_EPS:
        s0 = wp.clamp(wp.dot(oa0, ba) / (seg_len * seg_len), 0.0, 1.0)
    near0 = oa0 - s0 * ba
    if wp.dot(near0, near0) <= r * r:
        return RAY_MISS

    # Shift the origin to the ray point nearest the midpoint (t_shift may be negative);
    # entries below are signed parameters from this shifted origin.
    mid = 0.5 * (a + b)
    t_shift = wp.dot(mid - ro, rd)
    o = ro + t_shift * rd

    best = float(RAY_MISS)
    if seg_len <= _SEG_EPS:
        best = _sphere_entry(o, rd, mid, r)
    else:
        w = ba / seg_len
        oa = o - a

        # Infinite cylinder: |perp(oa + t rd)|^2 = r^2, perp = the part normal to w.
        # qa = |rd x w|^2 and h = qb^2 - qa qc = qa r^2 - ((rd x w) . oa)^2 (Lagrange identity,
        # so no cancellation between large terms).
        cw = wp.cross(rd, w)
        qa = wp.dot(cw, cw)
        if qa > _PARALLEL_EPS:
            sd = wp.dot(cw, oa)
            h = qa * r * r - sd * sd
            if h >= 0.0:
                rw = wp.dot(rd, w)
                ow = wp.dot(oa, w)
                qb = wp.dot(oa - ow * w, rd - rw * w)
                t = (-qb - wp.sqrt(h)) / qa
                y = ow + t * rw  # axial coordinate of the entry point: 0 at a, seg_len at b
                if y >= 0.0 and y <= seg_len:
                    best = t

        # End spheres (they also cover rays through the flat caps and rays along the axis).
        best = wp.min(best, _sphere_entry(o, rd, a, r))
        best = wp.min(best, _sphere_entry(o, rd, b, r))

    if best < RAY_MISS:
        t_hit = best + t_shift
        if t_hit > 0.0:
            return t_hit
    return RAY_MISS


@wp.kernel
def render_depth_kernel(
    # Model:
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    cam_rot: wp.mat33,
    cam_pos: wp.vec3,
    # Data in:
    seg_a_in: wp.array2d[wp.vec3],
    seg_b_in: wp.array2d[wp.vec3],
    radius_in: wp.array2d[float],
    # Data out:
    depth_out: wp.array3d[float],
    link_out: wp.array3d[int],
):
    """One thread per (image, row v, column u): depth z_cam [m] (0 = miss) and hit link (-1 = miss).

    Launch with ``dim = (n_images, height, width)``. ``seg_a_in``, ``seg_b_in``, ``radius_in`` are
    (n_images, n_links); ``depth_out``, ``link_out`` are (n_images, height, width).
    ``cam_rot`` (world-from-camera rotation) and ``cam_pos`` (camera centre, world) are shared
    by all images.
    """
    img, v, u = wp.tid()

    # Camera ray through the pixel centre at integer (u, v).
    d_cam = wp.vec3((float(u) - cx) / fx, (float(v) - cy) / fy, 1.0)
    inv_len = 1.0 / wp.length(d_cam)
    rd = wp.normalize(cam_rot @ (d_cam * inv_len))
    ro = cam_pos

    best = float(RAY_MISS)
    hit = int(-1)
    for k in range(seg_a_in.shape[1]):
        t = ray_capsule(ro, rd, seg_a_in[img, k], seg_b_in[img, k], radius_in[img, k])
        if t < best:
            best = t
            hit = k

    if hit >= 0:
        # z_cam of the hit = t * (unit camera direction).z = t / |d_cam|.
        depth_out[img, v, u] = best * inv_len
    else:
        depth_out[img, v, u] = 0.0
    link_out[img, v, u] = hit
