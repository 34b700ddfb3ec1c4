"""Re-fitting an arbitration's relabelled image to where the relabelled limbs should be.

A body found facing the wrong way (its left limbs where the truth's right ones are) is not
fixed by a rigid image: relabelling the limbs and turning the body half a turn about the
vertical puts each limb's joint angles on the other side's limb, which bends the mirrored
way (a knee forwards instead of backwards). :func:`retarget` starts from that rigid image and
moves its link slots, by damped Gauss-Newton in float64 on the host, so that its joints reach
the base pose's joints relabelled (the image's left hand to where the base's right hand is):
the pose the relabelling means, within the skeleton's bounds. Measured on the demo scene of
seed 8 (CPU, 2026-12-20, ``benchmarks/retarget_probe.py --seed 8``): the base faced backwards
(Joint 0.665 m, Joint* 0.107 m); the rigid image lay 0.621 m from the truth, its re-fitted one
0.171 m; a short search from the latter ended at 0.158 m but less fit than the base, so the
arbitration's option (``SearchConfig.arbitrate_retarget``) is off by default.
"""

from __future__ import annotations

import numpy as np

from ..skeleton import Skeleton

__all__ = ["relabelled_joints", "retarget_rows", "retarget"]


def relabelled_joints(skel: Skeleton, slot_map: np.ndarray) -> np.ndarray:
    """(L + 1,) int: the joint permutation of a genome slot map (child slot s takes slot
    map[s]): joint n of the image stands for joint perm[n] of the base (joint 0 the root,
    joint k + 1 link k's far end). A link with no slot of its own keeps its label."""
    t = skel.table
    perm = np.arange(t.n_links + 1)
    for k in range(t.n_links):
        s0, s1 = int(t.node_start[k + 1]), int(t.node_start[k + 2])
        if s1 > s0:
            perm[k + 1] = int(t.slot_node[int(slot_map[s0])])
    return perm


def retarget_rows(maps: np.ndarray, turns: np.ndarray) -> np.ndarray:
    """Indices of the arbitration images (``arbitration_images``) that both relabel and turn
    the body (the left/right relabelling with half a turn about the vertical)."""
    ident = np.arange(maps.shape[1])
    q_id = np.array([0.0, 0.0, 0.0, 1.0])
    return np.array([t for t in range(len(maps)) if not np.array_equal(maps[t], ident)
                     and not np.allclose(turns[t], q_id)], dtype=np.int64)


def retarget(skel: Skeleton, genomes: np.ndarray, targets: np.ndarray, iterations: int = 8,
             damping: float = 1e-2, step: float = 1e-4) -> np.ndarray:
    """Genomes (n_poses, G) float64 whose joints come nearest ``targets`` (n_poses, L + 1, 3) [m],
    from ``genomes`` (n_poses, G): ``iterations`` Levenberg-Marquardt steps on the link slots
    (7..G-1, clamped to [0, 1]; the root held) with a forward-difference Jacobian (one batched
    forward kinematics of n_poses (G - 6) poses a step). A step is kept only where it lowers the squared
    error, so no genome ends farther from its targets than it began."""
    g = np.array(genomes, dtype=np.float64, copy=True)
    tgt = np.asarray(targets, dtype=np.float64)
    N, G = g.shape  # (n_poses, G)
    idx = np.arange(7, G)
    n = len(idx)
    if N == 0 or n == 0 or iterations <= 0:
        return g

    r = (skel.pose(g).joints() - tgt).reshape(N, -1)
    cost = np.einsum("ij,ij->i", r, r)
    lam = np.full(N, float(damping))
    eye = np.eye(n)
    for _ in range(int(iterations)):
        probe = np.repeat(g[:, None, :], n, axis=1)  # (n_poses, n, G)
        probe[:, np.arange(n), idx] += step
        jr = (skel.pose(probe).joints() - tgt[:, None]).reshape(N, n, -1)
        jac = (jr - r[:, None, :]) / step  # (n_poses, n, 3 (L + 1)): d residual / d slot
        a = np.einsum("nik,njk->nij", jac, jac)
        diag = np.einsum("nii->ni", a)
        a = a + (lam[:, None] * diag + 1e-9)[:, :, None] * eye
        d = np.linalg.solve(a, -np.einsum("nik,nk->ni", jac, r)[..., None])[..., 0]
        trial = g.copy()
        trial[:, idx] = np.clip(g[:, idx] + d, 0.0, 1.0)
        r2 = (skel.pose(trial).joints() - tgt).reshape(N, -1)
        c2 = np.einsum("ij,ij->i", r2, r2)
        better = c2 < cost
        g[better], r[better], cost[better] = trial[better], r2[better], c2[better]
        lam = np.where(better, lam * 0.3, lam * 10.0)
    return g
