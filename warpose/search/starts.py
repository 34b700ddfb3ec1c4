"""Starts read from the cloud (issue 23, item 3): root positions and orientations of part of
the initial population taken from the cloud's centroid and principal axes instead of the
paper's random point and Gaussian quaternion.

The skeleton's own principal axes are those of its joints in the rest pose (every joint
angle at zero, :meth:`Skeleton.neutral_genome`). A start turns the skeleton's major axis
onto the cloud's major axis and its second axis onto the cloud's second, with each sign
(four proper rotations), jittered; the root sits where the rest pose's root sits when the
rest pose's centre is put on the cloud's centroid. Host float64, drawn from a NumPy
generator keyed on the seed and the image's stream key (batch-independent).
"""

from __future__ import annotations

import numpy as np

from ..quat import quat_from_axis_angle, quat_mul, quat_normalize, quat_rotate
from ..skeleton import Skeleton

__all__ = ["principal_axes", "cloud_starts"]


def principal_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centre (3,), axes (3, 3)) of points (N, 3): the mean and the covariance's eigenvectors
    as rows, largest variance first, right-handed."""
    p = np.asarray(points, dtype=np.float64)
    c = p.mean(axis=0)
    w, v = np.linalg.eigh(np.cov((p - c).T) + 1e-12 * np.eye(3))
    axes = v[:, ::-1].T.copy()
    axes[2] = np.cross(axes[0], axes[1])
    return c, axes


def _rotation_to_quat(r: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a proper 3 x 3 rotation matrix."""
    t = np.trace(r)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0, 0.0, 0.0, (r[k, j] - r[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
    return quat_normalize(np.array(q))


def cloud_starts(skel: Skeleton, points: np.ndarray, n: int, rng: np.random.Generator, *,
                 jitter: float = 0.25) -> np.ndarray:
    """(n, 7) root slots (position [m], quaternion (x, y, z, w)) read from ``points``.

    Start i uses sign pattern i % 4 of the axes (major +/-, second +/-), turned by a random
    rotation of about ``jitter`` rad, and the position jittered by a tenth of the cloud's
    spread."""
    rest = skel.pose(skel.neutral_genome()).joints()
    rc, raxes = principal_axes(rest)
    cc, caxes = principal_axes(points)
    spread = float(np.sqrt(np.mean(np.sum((np.asarray(points) - cc) ** 2, axis=1))))
    out = np.zeros((n, 7))
    for i in range(n):
        s1 = 1.0 if i % 2 == 0 else -1.0
        s2 = 1.0 if (i // 2) % 2 == 0 else -1.0
        target = np.stack([s1 * caxes[0], s2 * caxes[1], s1 * s2 * caxes[2]])
        r = target.T @ raxes  # maps the rest axes (rows of raxes) onto the targets
        q = _rotation_to_quat(r)
        axis = rng.normal(size=3)
        q = quat_normalize(quat_mul(quat_from_axis_angle(axis, abs(rng.normal()) * jitter), q))
        # the rest pose's root sits at its origin: its centre rc goes onto the cloud's centre
        out[i, 0:3] = cc - quat_rotate(q, rc) + rng.normal(size=3) * 0.1 * spread
        out[i, 3:7] = q
    return out
