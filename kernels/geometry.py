"""Capsule geometry on the device: point-to-surface distance (Eq. 2-3) and segment-segment
distance (self-collision). A capsule is its core segment A-B [m] and radius r [m]."""

import warp as wp

__all__ = ["capsule_surface_distance", "segment_segment_distance", "capsule_distance_kernel", "segment_distance_kernel"]


@wp.func
def capsule_surface_distance(p: wp.vec3, a: wp.vec3, b: wp.vec3, r: float) -> float:
    """Distance from p to the capsule's surface (Eq. 3): a point inside counts its distance to
    the surface, so this is |dist(p, segment) - r| for every region (caps and cylinder)."""
    ab = b - a
    d = p - a
    l2 = wp.dot(ab, ab)
    t = float(0.0)
    if l2 > 0.0:
        t = wp.clamp(wp.dot(d, ab) / l2, 0.0, 1.0)
    e = d - t * ab
    return wp.abs(wp.length(e) - r)


@wp.func
def segment_segment_distance(p1: wp.vec3, q1: wp.vec3, p2: wp.vec3, q2: wp.vec3) -> float:
    """Shortest distance between segments p1-q1 and p2-q2 (Ericson, Real-Time Collision
    Detection, 5.1.9), degenerate segments (points) included."""
    d1 = q1 - p1
    d2 = q2 - p2
    r = p1 - p2
    a = wp.dot(d1, d1)
    e = wp.dot(d2, d2)
    f = wp.dot(d2, r)
    s = float(0.0)
    t = float(0.0)
    eps = 1.0e-12
    if a <= eps and e <= eps:
        return wp.length(p1 - p2)
    if a <= eps:
        t = wp.clamp(f / e, 0.0, 1.0)
    else:
        c = wp.dot(d1, r)
        if e <= eps:
            s = wp.clamp(-c / a, 0.0, 1.0)
        else:
            b = wp.dot(d1, d2)
            denom = a * e - b * b
            if denom > eps * a * e:
                s = wp.clamp((b * f - c * e) / denom, 0.0, 1.0)
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = wp.clamp(-c / a, 0.0, 1.0)
            elif t > 1.0:
                t = 1.0
                s = wp.clamp((b - c) / a, 0.0, 1.0)
    c1 = p1 + d1 * s
    c2 = p2 + d2 * t
    return wp.length(c1 - c2)


@wp.kernel
def capsule_distance_kernel(
    # Data in:
    points_in: wp.array[wp.vec3],
    seg_a_in: wp.array[wp.vec3],
    seg_b_in: wp.array[wp.vec3],
    radius_in: wp.array[float],
    # Data out:
    dist_out: wp.array2d[float],
):
    """dist_out[n, j]: distance of point n to the surface of capsule j (for tests and tools)."""
    n, j = wp.tid()
    dist_out[n, j] = capsule_surface_distance(points_in[n], seg_a_in[j], seg_b_in[j], radius_in[j])


@wp.kernel
def segment_distance_kernel(
    # Data in:
    p1_in: wp.array[wp.vec3],
    q1_in: wp.array[wp.vec3],
    p2_in: wp.array[wp.vec3],
    q2_in: wp.array[wp.vec3],
    # Data out:
    dist_out: wp.array[float],
):
    i = wp.tid()
    dist_out[i] = segment_segment_distance(p1_in[i], q1_in[i], p2_in[i], q2_in[i])
