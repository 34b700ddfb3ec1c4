"""The UsdSkel joints of a result's skeleton and the frames of one frame's joints (NumPy only).

See :mod:`warpose.usd` for the joint layout: the root joint, one joint per link at its start,
a tip joint at the far end of a link whose end is no child's start; joint frames are link
frames turned by :data:`~warpose.usd.base.JOINT_FROM_LINK`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geometry64 import link_ends
from ..quat import quat_conj, quat_mul, quat_normalize, quat_rotate
from ..skeleton import PRESETS, load_skeleton
from .base import JOINT_FROM_LINK, usd_quat

__all__ = ["Layout", "joint_layout", "topology", "joint_paths_for", "result_joint_indices", "joint_frames", "local_frames",
           "matrix"]


@dataclass(frozen=True)
class Layout:
    """The UsdSkel joints of a skeleton (J joints) and how they relate to its links (L).

    Attributes:
        root: the root's name.
        link_names: (L,) in the results' order.
        link_parent: (L,) parent link index, -1 under the root.
        paths: (J,) joint paths, parents first.
        parent: (J,) parent joint index, -1 for the root joint.
        kind: (J,) ``"root"``, ``"link"`` or ``"tip"``.
        link: (J,) the link a joint belongs to (-1 for the root joint).
        link_joint: (L,) UsdSkel index of each link's joint.
        result_to_usd: (L + 1,) UsdSkel index of each result joint.
    """

    root: str
    link_names: tuple
    link_parent: np.ndarray
    paths: tuple
    parent: np.ndarray
    kind: tuple
    link: np.ndarray
    link_joint: np.ndarray
    result_to_usd: np.ndarray


def topology(result, skeleton=None) -> tuple[str, list[str], np.ndarray, np.ndarray]:
    """Root name, link names, parent link indices (-1: root) and attach fractions, in the
    order of ``result.link_names``."""
    names = [str(n) for n in result.link_names]
    if skeleton is not None:
        sk = load_skeleton(skeleton)
        root = sk.root
        info = {l.name: (l.parent, float(l.attach)) for l in sk.links}
        src = f"skeleton {sk.name!r}"
    else:
        d = getattr(result, "skeleton_def", None) or {}
        if isinstance(d, dict) and isinstance(d.get("links"), list):
            root = d.get("root", "root")
            if isinstance(root, dict):
                root = root.get("name", "root")
            info = {}
            for l in d["links"]:
                if not isinstance(l, dict) or "name" not in l or "parent" not in l:
                    raise InputError("result skeleton_def: every link needs a 'name' and a 'parent'")
                a = l.get("attach", 1.0)
                info[str(l["name"])] = (str(l["parent"]), float(a if a is not None else 1.0))
            src = "the result's skeleton_def"
        else:
            if getattr(result, "skeleton", None) not in PRESETS:
                raise InputError(
                    f"result of skeleton {getattr(result, 'skeleton', None)!r} has no skeleton_def; "
                    "pass skeleton= (a Skeleton, preset name or skeleton file) to export it"
                )
            return topology(result, load_skeleton(result.skeleton))
    missing = [n for n in names if n not in info]
    if missing:
        raise InputError(f"links {missing} of the result are not in {src}")
    index = {n: k for k, n in enumerate(names)}
    parent = np.full(len(names), -1, dtype=np.int64)
    attach = np.ones(len(names))
    for k, n in enumerate(names):
        p, a = info[n]
        if p != root:
            if p not in index:
                raise InputError(f"link {n!r}: parent {p!r} is neither the root {root!r} nor a link of the result")
            if index[p] >= k:
                raise InputError(f"link {n!r} comes before its parent {p!r}; links must be parents first")
            parent[k] = index[p]
        attach[k] = a
    return str(root), names, parent, attach


def joint_layout(result, skeleton=None) -> Layout:
    try:
        from pxr import Tf

        ident = Tf.MakeValidIdentifier
    except ImportError:  # only names need it; fall back to a plain rule

        def ident(s):
            s = re.sub(r"[^A-Za-z0-9_]", "_", s) or "_"
            return "_" + s if s[0].isdigit() else s

    root, names, lparent, attach = topology(result, skeleton)
    L = len(names)
    # the first child of each link that starts at its far end
    end_child = np.full(L, -1, dtype=np.int64)
    for k in range(L):
        p = lparent[k]
        if p >= 0 and attach[k] >= 1.0 and end_child[p] < 0:
            end_child[p] = k

    used: set[str] = set()

    def unique(name: str) -> str:
        base = ident(name)
        s, i = base, 1
        while s in used:
            s, i = f"{base}_{i}", i + 1
        used.add(s)
        return s

    paths, parent, kind, link = [unique(root)], [-1], ["root"], [-1]
    link_joint = np.zeros(L, dtype=np.int64)
    tip_joint = np.full(L, -1, dtype=np.int64)
    for k in range(L):
        pj = 0 if lparent[k] < 0 else int(link_joint[lparent[k]])
        link_joint[k] = len(paths)
        paths.append(f"{paths[pj]}/{unique(names[k])}")
        parent.append(pj)
        kind.append("link")
        link.append(k)
        if end_child[k] < 0:
            tip_joint[k] = len(paths)
            paths.append(f"{paths[link_joint[k]]}/{unique(names[k] + '_tip')}")
            parent.append(int(link_joint[k]))
            kind.append("tip")
            link.append(k)
    result_to_usd = np.zeros(L + 1, dtype=np.int64)
    for k in range(L):
        result_to_usd[k + 1] = link_joint[end_child[k]] if end_child[k] >= 0 else tip_joint[k]
    return Layout(
        root=root,
        link_names=tuple(names),
        link_parent=lparent,
        paths=tuple(paths),
        parent=np.array(parent, dtype=np.int64),
        kind=tuple(kind),
        link=np.array(link, dtype=np.int64),
        link_joint=link_joint,
        result_to_usd=result_to_usd,
    )


def joint_paths_for(result, *, skeleton=None) -> list[str]:
    """The UsdSkel joint paths :func:`export_usd` writes for ``result``, parents first.

    The root joint (the root's name), then for each link in the result's order its joint
    (``root/pelvis/torso``), followed by a ``<link>_tip`` joint for links whose far end is no
    child's start. Names are made valid USD identifiers and unique.

    Args:
        result: an :class:`~warpose.api.InferResult`.
        skeleton: optional skeleton (object, preset name or file) for results without a
            ``skeleton_def``.

    Returns:
        (J,) joint paths.
    """
    return list(joint_layout(result, skeleton).paths)


def result_joint_indices(result, *, skeleton=None) -> np.ndarray:
    """For each joint of ``result`` (``joint_positions``: root, then link far ends), the index
    of the UsdSkel joint (in :func:`joint_paths_for` order) that sits at its position.

    Returns:
        (L + 1,) int64.
    """
    return joint_layout(result, skeleton).result_to_usd.copy()


# --------------------------------------------------------------------------- per-frame math


def joint_frames(res, lay: Layout) -> tuple[np.ndarray, np.ndarray]:
    """World joint positions (J, 3) and rotations (J, 4) (x, y, z, w) of one result."""
    origin = np.asarray(res.link_origin, dtype=np.float64)
    rot = quat_normalize(np.asarray(res.link_rotation, dtype=np.float64))
    length = np.asarray(res.link_length, dtype=np.float64)
    genome = np.asarray(res.genome, dtype=np.float64)
    root_pos, root_q = genome[0:3], quat_normalize(genome[3:7])
    J = len(lay.paths)
    pos = np.zeros((J, 3))
    q = np.zeros((J, 4))
    for j, kd in enumerate(lay.kind):
        k = lay.link[j]
        if kd == "root":
            pos[j], q[j] = root_pos, root_q
        elif kd == "link":
            pos[j], q[j] = origin[k], rot[k]
        else:
            pos[j] = link_ends(origin[k], rot[k], length[k])
            q[j] = rot[k]
    return pos, quat_normalize(quat_mul(q, JOINT_FROM_LINK))


def local_frames(pos: np.ndarray, q: np.ndarray, parent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint transforms relative to the parent joint (the root's: the world's)."""
    lt, lq = pos.copy(), q.copy()
    has = parent >= 0
    pp = parent[has]
    inv = quat_conj(q[pp])
    lt[has] = quat_rotate(inv, pos[has] - pos[pp])
    lq[has] = quat_mul(inv, q[has])
    return lt, quat_normalize(lq)


def matrix(Gf, t, q):
    return Gf.Matrix4d(Gf.Rotation(usd_quat(q, double=True)), Gf.Vec3d(*map(float, t)))
