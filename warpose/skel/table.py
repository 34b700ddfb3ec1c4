"""The degree-of-freedom table compiler: a skeleton's links to the flat arrays the kernels read.

* :class:`DofTable`: the genome layout (slots 0-2 the root position [m], 3-6 the root
  quaternion (x, y, z, w), then the free link parameters in [0, 1], link by link: length,
  radius, rotations), each link's rotation entries in its parent's frame, the subtree ranges
  and the self-collision pairs;
* :func:`compile_table` builds it from validated links in depth-first order;
* :func:`collision_pairs` decides which link pairs Eq. 1's collision count tests;
* :func:`sibling_groups` finds the identical sibling subtrees (the symmetry moves of the
  search) and :func:`joint_symmetries` their relabellings (the symmetry-aware joint error, Joint*).

Nothing here reads files or validates: :mod:`warpose.skel.format` does, and
:class:`warpose.skel.model.Skeleton` holds the table it gets from here.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from ..quat import quat_conj, quat_mul, quat_rotate, rotation_between

__all__ = ["ROOT_SLOTS", "DofTable", "compile_table", "collision_pairs", "sibling_groups", "joint_symmetries"]

ROOT_SLOTS = 7  # root position (3) + quaternion (4)


@dataclass(frozen=True)
class DofTable:
    """Flat arrays describing a skeleton to the kernels (all NumPy; L links, R rotation entries).

    Rotation entries are stored per link in the parent link's frame: the local rotation of
    link k is ``R_1(t_1) ... R_n(t_n) * rest_k``, where entry i is
    ``q_lo * axis_angle(axis, t * angle)`` (a SLERP from lower to upper bound) and the last
    entry of every link is its fixed rest rotation relative to the parent's.

    Attributes:
        parent: (L,) int32, parent link index, -1 under the root.
        attach: (L,) float32, joint position along the parent [fraction of its length].
        len_lo, len_hi: (L,) float32 length bounds [m]; len_slot (L,) int32 genome slot, -1 fixed.
        rad_lo, rad_hi: (L,) float32 radius-fraction bounds; rad_slot (L,) int32.
        rot_start: (L + 1,) int32, link k's entries are rot_start[k]:rot_start[k + 1].
        rot_q_lo: (R, 4) float32 (x, y, z, w); rot_axis (R, 3); rot_angle (R,) [rad];
        rot_slot: (R,) int32 genome slot, -1 for fixed entries.
        node_start: (L + 2,) int32 genome slots of node n are node_start[n]:node_start[n + 1];
            node 0 is the root (slots 0-6), node k + 1 is link k.
        subtree_end: (L,) int32, the subtree of link k is links k:subtree_end[k].
        slot_node: (G,) int32 node of each genome slot.
        pairs: (C, 2) int32 link pairs tested for self-collision.
        geometric: (L,) bool, links whose length can be non-zero.
        solid: (L,) bool, links that take part in collision pairs.
    """

    parent: np.ndarray
    attach: np.ndarray
    len_lo: np.ndarray
    len_hi: np.ndarray
    len_slot: np.ndarray
    rad_lo: np.ndarray
    rad_hi: np.ndarray
    rad_slot: np.ndarray
    rot_start: np.ndarray
    rot_q_lo: np.ndarray
    rot_axis: np.ndarray
    rot_angle: np.ndarray
    rot_slot: np.ndarray
    node_start: np.ndarray
    subtree_end: np.ndarray
    slot_node: np.ndarray
    pairs: np.ndarray
    geometric: np.ndarray
    solid: np.ndarray | None = None

    @property
    def n_links(self) -> int:
        return int(self.parent.shape[0])

    @property
    def n_genome(self) -> int:
        return int(self.slot_node.shape[0])



def compile_table(links, *, radius_slots=None, solid=None, exclude=()) -> DofTable:
    """The :class:`DofTable` of already validated links in depth-first order.

    Args:
        links: the :class:`~warpose.skel.model.Link` objects, parents first.
        radius_slots: per link, keep a genome slot for the radius even when it is fixed (the
            linear model of the CEL variant keeps the volumetric skeleton's genome layout).
        solid: per link, whether it is a member of collision pairs; default: it can have a
            length and a radius. A link of radius 0, a line, is never one, though it still
            separates its parent from its children as any link with a length does.
        exclude: (name, name) pairs never tested for collision.
    """
    L = len(links)
    index = {l.name: k for k, l in enumerate(links)}
    parent = np.array([index.get(l.parent, -1) for l in links], dtype=np.int32)
    # rest rotation of every link in the root frame: smallest rotation from +Z to its direction
    z = np.array([0.0, 0.0, 1.0])
    rest = [rotation_between(z, np.array(l.direction)) for l in links]
    slot = ROOT_SLOTS
    slot_node = [0] * ROOT_SLOTS
    node_start = [0, ROOT_SLOTS]
    len_slot, rad_slot = [], []
    rot_start, q_lo, axes, angles, rslots = [0], [], [], [], []
    for k, l in enumerate(links):
        node = k + 1

        def take():
            nonlocal slot
            slot_node.append(node)
            slot += 1
            return slot - 1

        len_slot.append(take() if l.length[1] > l.length[0] else -1)
        rad_slot.append(take() if l.radius[1] > l.radius[0] or (radius_slots is not None and radius_slots[k]) else -1)
        qp = rest[parent[k]] if parent[k] >= 0 else np.array([0.0, 0.0, 0.0, 1.0])
        qp_inv = quat_conj(qp)
        for dof in l.rotation:
            lo = np.array(dof.lower)
            hi = np.array(dof.upper)
            delta = quat_mul(quat_conj(lo), hi)  # lo^-1 hi = axis-angle of the SLERP arc
            vec = delta[:3]
            s = np.linalg.norm(vec)
            ang = 2.0 * math.atan2(s, delta[3])
            ax = vec / s if s > 1e-12 else np.array([1.0, 0.0, 0.0])
            # express in the parent link's frame: qp^-1 R qp
            q_lo.append(quat_mul(quat_mul(qp_inv, lo), qp))
            axes.append(quat_rotate(qp_inv, ax))
            if s > 1e-12 and not dof.fixed:
                angles.append(ang)
                rslots.append(take())
            else:
                angles.append(0.0)
                rslots.append(-1)
        # fixed rest rotation relative to the parent's rest frame
        q_lo.append(quat_mul(qp_inv, rest[k]))
        axes.append(np.array([1.0, 0.0, 0.0]))
        angles.append(0.0)
        rslots.append(-1)
        rot_start.append(len(q_lo))
        node_start.append(slot)

    # links are in depth-first order: the subtree of k is k and the next size[k] - 1 links
    size = np.ones(L, dtype=np.int64)
    for k in range(L - 1, -1, -1):
        if parent[k] >= 0:
            size[parent[k]] += size[k]
    subtree_end = (np.arange(L) + size).astype(np.int32)

    geometric = np.array([l.length[1] > 0.0 for l in links], dtype=bool)
    if solid is None:
        solid = [l.length[1] > 0.0 and l.radius[1] > 0.0 for l in links]
    pairs = collision_pairs(parent, geometric, np.asarray(solid, dtype=bool))
    skip = {frozenset((index[a], index[b])) for a, b in exclude}
    if skip and len(pairs):
        pairs = np.array([p for p in pairs.tolist() if frozenset(p) not in skip], dtype=np.int32).reshape(-1, 2)

    table = DofTable(
        parent=parent,
        attach=np.array([l.attach if parent[k] >= 0 else 0.0 for k, l in enumerate(links)], dtype=np.float32),
        len_lo=np.array([l.length[0] for l in links], dtype=np.float32),
        len_hi=np.array([l.length[1] for l in links], dtype=np.float32),
        len_slot=np.array(len_slot, dtype=np.int32),
        rad_lo=np.array([l.radius[0] for l in links], dtype=np.float32),
        rad_hi=np.array([l.radius[1] for l in links], dtype=np.float32),
        rad_slot=np.array(rad_slot, dtype=np.int32),
        rot_start=np.array(rot_start, dtype=np.int32),
        rot_q_lo=np.array(q_lo, dtype=np.float64).reshape(-1, 4),
        rot_axis=np.array(axes, dtype=np.float64).reshape(-1, 3),
        rot_angle=np.array(angles, dtype=np.float64),
        rot_slot=np.array(rslots, dtype=np.int32),
        node_start=np.array(node_start, dtype=np.int32),
        subtree_end=subtree_end,
        slot_node=np.array(slot_node, dtype=np.int32),
        pairs=np.array(pairs, dtype=np.int32).reshape(-1, 2),
        geometric=geometric,
        solid=np.asarray(solid, dtype=bool),
    )
    return table


def collision_pairs(parent: np.ndarray, geometric: np.ndarray, has_radius: np.ndarray) -> np.ndarray:
    """(C, 2) int32 link pairs (i < j) tested for self-collision.

    Only links with volume take part: a non-zero maximum length (``geometric``) and a non-zero
    maximum radius (``has_radius``). A link of zero radius is a frame offset (for example a hip
    beside the trunk), not geometry: it gets no pairs, and a link under it meets its nearest
    ancestor with volume at a joint (a leg under a hip offset is not tested against the trunk;
    the legs under two offsets are tested against each other). A pair is left out when one link
    is the other's nearest ancestor with volume or of non-zero length (they meet at a joint), or
    both have the same nearest ancestor of non-zero length (children of one link).

    Args:
        parent: (L,) parent link indices in depth-first order, -1 under the root.
        geometric, has_radius: (L,) bool.
    """
    L = len(parent)
    geometric = np.asarray(geometric, dtype=bool)
    solid = geometric & np.asarray(has_radius, dtype=bool)
    up = np.full(L, -1, dtype=np.int64)  # nearest ancestor with volume, -1 for the root
    gp = np.full(L, -1, dtype=np.int64)  # nearest ancestor of non-zero length, -1 for the root
    for k in range(L):  # parents come first
        p = int(parent[k])
        if p >= 0:
            up[k] = p if solid[p] else up[p]
            gp[k] = p if geometric[p] else gp[p]
    idx = np.flatnonzero(solid)
    if len(idx) < 2:
        return np.zeros((0, 2), dtype=np.int32)
    a, b = np.triu_indices(len(idx), 1)
    i, j = idx[a], idx[b]
    joined = (up[j] == i) | (up[i] == j) | (gp[j] == i) | (gp[i] == j)  # meet at a joint (through offsets)
    siblings = gp[i] == gp[j]  # children of the same link
    keep = ~joined & ~siblings
    return np.stack([i[keep], j[keep]], axis=1).astype(np.int32)


def sibling_groups(links, table: DofTable) -> list[list[int]]:
    """Groups of identical sibling subtrees (same structure and bounds, up to a mirror of
    their rotation axes), as lists of nodes (0 the root, k + 1 link k): the spider's four
    legs, the humanoid's left and right arm and leg."""
    t = table
    L = len(links)
    children = [[] for _ in range(L + 1)]  # node 0 = root, node k + 1 = link k
    for k in range(L):
        children[int(t.parent[k]) + 1].append(k + 1)

    def spec(k):  # link k's own bounds, up to a mirror of its rotation axes
        l = links[k]
        free = sum(not d.fixed for d in l.rotation)
        ranges = sorted(round(float(2 * np.degrees(np.arccos(np.clip(abs(np.dot(d.lower, d.upper)), 0, 1)))), 3)
                        for d in l.rotation)
        return (round(l.length[0], 6), round(l.length[1], 6), round(l.radius[0], 6), round(l.radius[1], 6),
                round(l.attach, 6), free, tuple(ranges))

    # structural signature of every node's subtree, bottom-up (children come after their
    # parents in depth-first order), as small integer ids so deep trees need no recursion
    ids: dict = {}
    sig = [0] * (L + 1)
    for n in range(L, -1, -1):
        own = spec(n - 1) if n > 0 else ()
        key = (own, tuple(sorted(sig[c] for c in children[n])))
        sig[n] = ids.setdefault(key, len(ids))
    out = []
    for n in range(L + 1):
        groups: dict = {}
        for c in children[n]:
            groups.setdefault(sig[c], []).append(c)
        out.extend(m for m in groups.values() if len(m) >= 2)
    return out


def joint_symmetries(links, table: DofTable, limit: int = 5040) -> np.ndarray:
    """Relabellings of the joints under the skeleton's symmetries: permutations of sibling
    subtrees that are identical in structure and bounds (a spider's four legs, a human's
    arms and legs, whose bounds mirror each other). Shape (n_sym, L + 1), identity first,
    at most ``limit`` of them. Used by the symmetry-aware joint error."""
    t = table
    L = len(links)

    def subtree(n):  # node n and its descendants: a contiguous range in depth-first order
        return list(range(0, L + 1)) if n == 0 else list(range(n, int(t.subtree_end[n - 1]) + 1))

    perms = [np.arange(L + 1)]
    for members in sibling_groups(links, table):
        new = []
        for base in perms:
            for order in itertools.permutations(members):
                q = base.copy()
                for src, dst in zip(members, order):
                    a, b = subtree(src), subtree(dst)
                    q[a] = base[b]
                new.append(q)
                if len(new) >= limit:
                    break
            if len(new) >= limit:
                break
        perms = new
    return _identity_first(perms)


def _identity_first(perms: list) -> np.ndarray:
    p = np.unique(np.stack(perms), axis=0)
    ident = np.all(p == np.arange(p.shape[1]), axis=1)
    return np.concatenate([p[ident], p[~ident]])
