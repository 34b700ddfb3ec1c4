"""Quaternion math in float64 NumPy, (x, y, z, w) as Warp stores them.

Every function broadcasts over leading axes of its (..., 4) quaternions and (..., 3) vectors;
one quaternion or one vector (1-D arrays) takes a plain-float path, which the skeleton builder
calls once per link. USD takes the real part first: :func:`warpose.usd.usd_quat` converts, once,
at that boundary.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["quat_mul", "quat_conj", "quat_rotate", "quat_angle", "quat_from_axis_angle", "quat_normalize", "rotation_between", "Z_AXIS"]

#: A link's own axis: local +Z.
Z_AXIS = np.array([0.0, 0.0, 1.0])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (..., 4) quaternions (x, y, z, w)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim == 1 and b.ndim == 1:  # one pair: plain floats (the skeleton builder calls this per link)
        ax, ay, az, aw = a.tolist()
        bx, by, bz, bw = b.tolist()
        return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                         aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    """The conjugate (the inverse of a unit quaternion) of (..., 4) quaternions."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate (..., 3) vectors v by unit quaternions q (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    if q.ndim == 1 and v.ndim == 1:  # one vector: plain floats
        x, y, z, w = q.tolist()
        vx, vy, vz = v.tolist()
        tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
        return np.array([vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx)])
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle [rad] of the rotation between unit quaternions a and b (..., 4), in [0, pi]."""
    d = quat_mul(a, quat_conj(b))
    return 2.0 * np.arccos(np.clip(np.abs(d[..., 3]), 0.0, 1.0))


def quat_from_axis_angle(axis, angle) -> np.ndarray:
    """The rotation by ``angle`` [rad] about ``axis`` (..., 3), normalised first."""
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    if axis.ndim == 1 and angle.ndim == 0:  # one rotation: plain floats
        x, y, z = axis.tolist()
        n = math.sqrt(x * x + y * y + z * z) or 1.0
        h = 0.5 * float(angle)
        s = math.sin(h) / n
        return np.array([x * s, y * s, z * s, math.cos(h)])
    n = np.linalg.norm(axis, axis=-1, keepdims=True)
    axis = axis / np.where(n > 0, n, 1.0)
    h = 0.5 * angle[..., None]
    return np.concatenate([axis * np.sin(h), np.cos(h)], axis=-1)


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions scaled to unit length (a zero quaternion stays zero)."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    return q / np.where(n > 0, n, 1.0)


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector a to unit vector b (antiparallel: about X, or Y)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    c = float(np.dot(a, b))
    if c < -1.0 + 1e-9:
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        return quat_from_axis_angle(perp, math.pi)
    axis = np.cross(a, b)
    q = np.array([axis[0], axis[1], axis[2], 1.0 + c])
    return q / np.linalg.norm(q)
