"""Starts read from the cloud (issue 23, item 3): root positions and orientations of part of
the initial population taken from the cloud instead of the paper's random point and Gaussian
quaternion, in one of two ways (``SearchConfig.cloud_start_fit``):

``"axes"``: the cloud's centroid and principal axes (:func:`cloud_starts`).
``"trunk"``: the skeleton's trunk at rest fitted to the cloud from many orientations
(:func:`trunk_starts`), each kept orientation also turned half a turn about the body's y, x and
z axes, since a trunk of capsules looks alike from the front and the back and upside down.

The skeleton's own principal axes are those of its joints in the rest pose (every joint
angle at zero, :meth:`Skeleton.neutral_genome`). A start turns the skeleton's major axis
onto the cloud's major axis and its second axis onto the cloud's second, with each sign
(four proper rotations), jittered; the root sits where the rest pose's root sits when the
rest pose's centre is put on the cloud's centroid. Host float64, drawn from a NumPy
generator keyed on the seed and the image's stream key (batch-independent).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..quat import quat_angle, quat_from_axis_angle, quat_mul, quat_normalize, quat_rotate
from ..skeleton import Skeleton

__all__ = ["principal_axes", "cloud_starts", "trunk_links", "trunk_starts", "trunk_start_cost", "TRUNK_FIT"]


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
    rest = skel.pose(skel.neutral_genome()[None]).joints()[0]  # posed as a batch of one, as results are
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


@dataclass(frozen=True)
class TrunkFit:
    """The trunk fit's sizes (``benchmarks/orient_probe.py`` measured them).

    Attributes:
        candidates: random orientations tried.
        points: cloud points each candidate is scored on (a sample).
        cover_points: cloud points the coverage term looks for near the trunk's cores.
        icp: robust ICP steps of the translation per candidate.
        keep: orientations kept (more than 30 degrees apart, the best first), each refined.
        refine: rounds of (turn [rad], tries) of random turns of each kept orientation.
        refine_icp: ICP steps of each try.
        cores: samples along each trunk core for the coverage term.
        trunc: distance [m] at which a point's loss stops growing (a point of a limb).
        scale: distance scale [m] of the log loss.
    """

    candidates: int = 400
    points: int = 128
    cover_points: int = 256
    icp: int = 6
    keep: int = 8
    refine: tuple = ((0.25, 24), (0.12, 24), (0.06, 24))
    refine_icp: int = 3
    cores: int = 4
    trunc: float = 0.05
    scale: float = 0.01


TRUNK_FIT = TrunkFit()
# the half turns each kept orientation is also tried with, in this order (identity first)
TURNS = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


def trunk_links(skel: Skeleton) -> np.ndarray:
    """Indices of the skeleton's trunk: every link that branches (has two children or more) or
    leads to one, and the first link of each chain that ends in a leaf (a limb's first link:
    the humanoid's head, clavicles and hips; its pelvis and torso branch). A chain from the
    root (a robot arm) keeps its first link."""
    names = skel.link_names
    children = {n: [] for n in names}
    for link in skel.links:
        if link.parent in children:
            children[link.parent].append(link.name)

    def chain(n: str) -> bool:  # n's subtree is a chain ending in a leaf
        while True:
            c = children[n]
            if len(c) > 1:
                return False
            if not c:
                return True
            n = c[0]

    keep = []
    for i, link in enumerate(skel.links):
        if not chain(link.name):
            keep.append(i)
        elif link.parent not in children or not chain(link.parent):  # a chain's first link
            keep.append(i)
    return np.array(keep, dtype=np.int64)


def trunk_start_cost(n_points: int, fit: TrunkFit = TRUNK_FIT) -> int:
    """Evaluations of one image's trunk fit (one candidate pose against one cloud point counts
    one, as the search counts them) for a cloud of ``n_points``."""
    s, c = min(fit.points, n_points), min(fit.cover_points, n_points)
    tries = fit.keep * sum(k for _, k in fit.refine)
    return int(fit.candidates * ((fit.icp + 1) * s + c) + tries * ((fit.refine_icp + 1) * s + c))


def _trunk_loss(q, t, a0, b0, r0, pts, cover, fit: TrunkFit, icp: int):
    """(loss (M,), translation (M, 3)) of the rest trunk (cores a0-b0 (L, 3), radii r0 (L,))
    turned by q (M, 4) and moved from t (M, 3) by ``icp`` robust ICP steps onto pts (S, 3):
    the mean truncated log distance of the points to the trunk's surface plus that of the
    trunk's cores to the cover points beyond the radius and 2 cm."""
    a = quat_rotate(q[:, None], a0[None])  # (M, L, 3)
    b = quat_rotate(q[:, None], b0[None])
    ab = b - a
    l2 = np.maximum(np.sum(ab * ab, -1), 1e-18)
    for it in range(icp + 1):
        at = a + t[:, None]
        rel = pts[None, :, None, :] - at[:, None]  # (M, S, L, 3)
        u = np.clip(np.einsum("msld,mld->msl", rel, ab) / l2[:, None], 0.0, 1.0)
        foot = at[:, None] + u[..., None] * ab[:, None]
        v = pts[None, :, None, :] - foot
        d = np.linalg.norm(v, axis=-1)
        surf = d - r0
        k = np.argmin(np.abs(surf), -1)  # (M, S) the nearest surface
        ds = np.take_along_axis(surf, k[..., None], -1)[..., 0]
        if it == icp:
            break
        f = np.take_along_axis(foot, k[..., None, None], 2)[:, :, 0]
        dk = np.take_along_axis(d, k[..., None], -1)[..., 0]
        on_surface = f + (pts[None] - f) / np.maximum(dk, 1e-9)[..., None] * r0[k][..., None]
        w = (np.abs(ds) < 2.0 * fit.trunc).astype(np.float64)
        t = t + np.sum(w[..., None] * (pts[None] - on_surface), 1) / np.maximum(w.sum(1), 1.0)[:, None]
    loss = np.log1p(np.minimum(np.abs(ds), fit.trunc) / fit.scale).mean(1)
    s = np.linspace(0.0, 1.0, fit.cores)
    at = a + t[:, None]
    cores = at[:, :, None] * (1 - s)[:, None] + (at + ab)[:, :, None] * s[:, None]  # (M, L, C, 3)
    dc = np.full(cores.shape[:-1], np.inf)
    for lo in range(0, len(cover), 64):
        dc = np.minimum(dc, np.linalg.norm(cores[..., None, :] - cover[lo:lo + 64], axis=-1).min(-1))
    gap = np.clip(dc - r0[None, :, None] - 0.02, 0.0, fit.trunc)
    return loss + np.log1p(gap / fit.scale).mean((1, 2)), t


def trunk_starts(skel: Skeleton, points: np.ndarray, n: int, rng: np.random.Generator,
                 fit: TrunkFit = TRUNK_FIT) -> np.ndarray:
    """(n, 7) root slots (position [m], quaternion (x, y, z, w)) from a fit of the skeleton's
    trunk (:func:`trunk_links`) at rest to ``points``.

    ``fit.candidates`` random orientations are each moved onto the cloud by robust ICP and
    scored (:func:`_trunk_loss`); the best ``fit.keep`` more than 30 degrees apart are refined
    by random turns; start i is kept orientation i // 4 turned by ``TURNS[i % 4]`` (itself,
    then half a turn about the body's y, x and z), the kept orientations reused in turn when
    n is larger. Host float64; :func:`trunk_start_cost` evaluations."""
    pts_all = np.asarray(points, dtype=np.float64)
    trunk = trunk_links(skel)
    rest = skel.pose(skel.neutral_genome()[None]).at(0)  # posed as a batch of one, as results are
    a_all, b_all = rest.segments()
    a0, b0, r0 = a_all[trunk], b_all[trunk], rest.radius[trunk]
    pts = pts_all[rng.choice(len(pts_all), min(fit.points, len(pts_all)), replace=False)]
    cover = pts_all[rng.choice(len(pts_all), min(fit.cover_points, len(pts_all)), replace=False)]
    q = quat_normalize(rng.normal(size=(fit.candidates, 4)))
    centre = 0.5 * (a0 + b0).mean(0)
    t0 = pts_all.mean(0) - quat_rotate(q, centre)
    loss, t = _trunk_loss(q, t0, a0, b0, r0, pts, cover, fit, fit.icp)
    kept = []
    for i in np.argsort(loss, kind="stable"):
        if all(quat_angle(q[i], q[j]) > np.radians(30.0) for j in kept):
            kept.append(int(i))
        if len(kept) == fit.keep:
            break
    kq, kt, kl = q[kept].copy(), t[kept].copy(), loss[kept].copy()
    for turn, tries in fit.refine:
        for j in range(len(kept)):
            axis = rng.normal(size=(tries, 3))
            ang = np.abs(rng.normal(size=tries)) * turn
            qq = quat_normalize(quat_mul(quat_from_axis_angle(axis, ang), np.broadcast_to(kq[j], (tries, 4))))
            ll, tt = _trunk_loss(qq, np.repeat(kt[j][None], tries, 0), a0, b0, r0, pts, cover, fit, fit.refine_icp)
            best = int(np.argmin(ll))
            if ll[best] < kl[j]:
                kq[j], kt[j], kl[j] = qq[best], tt[best], ll[best]
    out = np.zeros((n, 7))
    for i in range(n):
        j = (i // len(TURNS)) % len(kept)
        out[i, 3:7] = quat_normalize(quat_mul(kq[j], TURNS[i % len(TURNS)]))
        out[i, 0:3] = kt[j] + quat_rotate(kq[j], centre) - quat_rotate(out[i, 3:7], centre)  # turned about its centre
    return out
