"""UsdSkel characters as kinematic models (usd-core's ``pxr``).

The first ``Skeleton`` prim of the stage gives the joints (``joints``, parents first) and their
rest pose (``restTransforms``, joint-local; ``bindTransforms`` where there are none), placed in
the world by the skeleton prim's transform, in meters (``metersPerUnit``) and turned Z-up
(the stage's ``upAxis``). Every joint but the root becomes a ball joint about its rest axes,
each DOF within ``+-joint_range`` degrees (UsdSkel has no joint limits); the root joint is
warpose's free root. The meshes bound to the skeleton are skinned to the rest pose (linear
blend skinning with their joint influences) and each point goes to the joint it is most
weighted to: a joint's capsules are fitted to its points, and its triangles (those whose first
point is its) are what the mesh renderer poses with it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import SkeletonError
from ..skel.format import MAX_LINKS
from .tree import Body, Geometry, Joint, KinematicModel
from .urdf import UP_AXES

__all__ = ["read_usdskel"]


def _xf(m) -> np.ndarray:
    """A Gf.Matrix4d (row vectors: p' = p M) as a 4x4 column-vector matrix."""
    return np.array(m, dtype=np.float64).reshape(4, 4).T


def _matrices(p, where: str, attr: str, names: list, values) -> list:
    """An attribute's 4x4 matrices (column-vector form), each checked finite and invertible."""
    out = []
    for j, m in enumerate(values):
        x = _xf(m)
        if not np.all(np.isfinite(x)):
            raise SkeletonError(f"{p}: {where}: {attr} of joint {names[j]!r} is not finite (NaN or infinity)")
        if not _invertible(x):
            raise SkeletonError(f"{p}: {where}: {attr} of joint {names[j]!r} is singular (a zero scale or a "
                                "degenerate matrix: no inverse)")
        out.append(x)
    return out


def _invertible(x: np.ndarray) -> bool:
    """True for a 4x4 transform whose 3x3 part has a usable inverse (condition below 1e12)."""
    try:
        return bool(np.linalg.cond(x[:3, :3]) < 1e12)
    except np.linalg.LinAlgError:
        return False


def _orthonormal(r: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(r)
    q = u @ vt
    if np.linalg.det(q) < 0:
        u[:, -1] *= -1
        q = u @ vt
    return q


def read_usdskel(path, *, up: str | None = None, joint_range: float = 90.0) -> KinematicModel:
    """Read a UsdSkel stage as a :class:`~warpose.models.tree.KinematicModel` (see the module docstring).

    Args:
        path: a .usd, .usda, .usdc or .usdz file.
        up: override the stage's up axis ('z', 'y', 'x').
        joint_range: [deg] each of a joint's three DOFs turns within +-this.

    Raises:
        SkeletonError: the stage cannot be opened, has no Skeleton prim, more than 1000
            joints, its joints or transforms are inconsistent, not finite or singular, its
            metersPerUnit is not a positive number, or a bound mesh's points, weights or face
            indices are bad (each named).
    """
    from pxr import Usd, UsdGeom, UsdSkel

    p = Path(path)
    if not p.is_file():
        raise SkeletonError(f"{p}: USD file not found")
    try:
        stage = Usd.Stage.Open(str(p))
    except Exception as e:  # pxr raises Tf.ErrorException
        raise SkeletonError(f"{p}: cannot open the USD stage ({' '.join(str(e).split())})") from None
    if stage is None:
        raise SkeletonError(f"{p}: cannot open the USD stage")
    if not (0.0 < joint_range < 180.0):
        raise SkeletonError(f"{p}: joint_range must be in (0, 180) degrees, got {joint_range!r}")
    skel_prims = [q for q in stage.Traverse() if q.IsA(UsdSkel.Skeleton)]
    if not skel_prims:
        raise SkeletonError(f"{p}: no UsdSkel Skeleton prim in the stage")
    skel = UsdSkel.Skeleton(skel_prims[0])
    where = f"Skeleton {skel.GetPath()}"
    joints = list(skel.GetJointsAttr().Get() or [])
    if not joints:
        raise SkeletonError(f"{p}: {where} has no joints")
    if len(joints) > MAX_LINKS:  # counted before anything is skinned or fitted
        raise SkeletonError(f"{p}: {where} has {len(joints)} joints, more than the {MAX_LINKS} links warpose takes")
    topo = UsdSkel.Topology(joints)
    ok, why = topo.Validate()
    if not ok:
        raise SkeletonError(f"{p}: {where}: invalid joint hierarchy ({why})")
    parents = list(topo.GetParentIndices())
    n = len(joints)
    jnames = [str(j) for j in joints]
    rest = skel.GetRestTransformsAttr().Get()
    bind = skel.GetBindTransformsAttr().Get()
    skel_world = _xf(UsdGeom.Xformable(skel.GetPrim()).ComputeLocalToWorldTransform(Usd.TimeCode.Default()))
    if not np.all(np.isfinite(skel_world)) or not _invertible(skel_world):
        raise SkeletonError(f"{p}: {where}: its transform (xformOp) is not finite or singular")
    bind_w = _matrices(p, where, "bindTransforms", jnames, bind) if bind is not None and len(bind) == n else None
    if rest is not None and len(rest) == n:
        local = _matrices(p, where, "restTransforms", jnames, rest)
        world = [None] * n
        for j in range(n):
            world[j] = local[j] if parents[j] < 0 else world[parents[j]] @ local[j]
            if not np.all(np.isfinite(world[j])) or float(np.abs(world[j]).max()) > 1e12:
                raise SkeletonError(f"{p}: {where}: restTransforms of joint {jnames[j]!r} and its parents "
                                    "overflow (not finite numbers)")
    elif bind_w is not None:
        world = list(bind_w)
    else:
        raise SkeletonError(f"{p}: {where} needs restTransforms or bindTransforms, one per joint ({n})")
    bind_w = bind_w if bind_w is not None else world
    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))
    if not (np.isfinite(mpu) and mpu > 0):
        raise SkeletonError(f"{p}: metersPerUnit = {mpu!r}: the stage's unit must be a positive finite number of "
                            "meters (a negative one would mirror the skeleton)")
    up_axis = up or str(UsdGeom.GetStageUpAxis(stage)).lower()
    if up_axis not in UP_AXES:
        raise SkeletonError(f"{p}: up axis must be one of {', '.join(UP_AXES)}, got {up_axis!r}")
    up_r = UP_AXES[up_axis]
    S = np.eye(4)
    S[:3, :3] = up_r * mpu
    world = [S @ skel_world @ w for w in world]  # skeleton space -> world, meters, Z up

    names = [str(j).split("/")[-1] for j in joints]
    roots = [j for j in range(n) if parents[j] < 0]
    r0 = roots[0]
    rad = np.radians(joint_range)
    bodies: list[Body] = []
    index = {}
    order = [r0] + [j for j in range(n) if j != r0]  # UsdSkel lists parents first
    for j in order:
        pos = world[j][:3, 3].copy()
        rot = _orthonormal(world[j][:3, :3])
        if j == r0:
            bodies.append(Body(names[j], -1, pos, rot, [], Geometry()))
        else:
            par = index[parents[j]] if parents[j] >= 0 else 0  # a second root hangs off the first
            bodies.append(Body(names[j], par, pos, rot, [Joint(str(joints[j]), "ball", pos.copy(), rot[:, 2], (0.0, rad), rot)],
                               Geometry()))
        index[j] = len(bodies) - 1

    # skinned meshes bound to this skeleton
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Mesh):
            continue
        binding = UsdSkel.BindingAPI(prim)
        targets = binding.GetSkeletonRel().GetTargets() if binding.GetSkeletonRel() else []
        inherited = UsdSkel.BindingAPI(prim).GetInheritedSkeleton()
        if not targets and not (inherited and inherited.GetPrim() == skel.GetPrim()):
            continue
        if targets and targets[0] != skel.GetPath():
            continue
        _add_mesh(prim, binding, joints, bind_w, world, index, bodies, S @ skel_world, p)
    name = stage.GetDefaultPrim().GetName() if stage.GetDefaultPrim() else p.stem
    return KinematicModel(name=name or p.stem, bodies=bodies, source=str(p))


def _add_mesh(prim, binding, joints, bind_w, world, index, bodies, to_world, path) -> None:
    from pxr import UsdGeom

    mesh = UsdGeom.Mesh(prim)
    pts = np.asarray(mesh.GetPointsAttr().Get() or [], dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return
    where = f"mesh {prim.GetPath()}"
    if not np.all(np.isfinite(pts)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(pts), axis=1)))
        raise SkeletonError(f"{path}: {where}: {bad} of its {len(pts)} points are not finite (NaN or infinity)")
    ji = binding.GetJointIndicesPrimvar()
    jw = binding.GetJointWeightsPrimvar()
    if not ji or not jw or ji.Get() is None or jw.Get() is None:
        raise SkeletonError(f"{path}: {where} is bound to the skeleton but has no skel:jointIndices/jointWeights")
    idx = np.asarray(ji.Get(), dtype=np.int64)
    wts = np.asarray(jw.Get(), dtype=np.float64)
    k = int(ji.GetElementSize())
    if ji.GetInterpolation() == "constant":
        idx = np.tile(idx.reshape(1, -1), (len(pts), 1))
        wts = np.tile(wts.reshape(1, -1), (len(pts), 1))
    else:
        if len(idx) != len(pts) * k or len(wts) != len(idx):
            raise SkeletonError(f"{path}: {where}: {len(idx)} joint indices for {len(pts)} points x {k} influences")
        idx, wts = idx.reshape(len(pts), k), wts.reshape(len(pts), k)
    if not np.all(np.isfinite(wts)) or (wts < 0).any():
        raise SkeletonError(f"{path}: {where}: skel:jointWeights are not finite numbers >= 0")
    # the mesh's own joint order (skel:joints), if any, maps into the skeleton's
    order_attr = binding.GetJointsAttr()
    mesh_joints = order_attr.Get() if order_attr and order_attr.HasAuthoredValue() else None
    if mesh_joints:
        lookup = {str(j): i for i, j in enumerate(joints)}
        try:
            remap = np.array([lookup[str(j)] for j in mesh_joints], dtype=np.int64)
        except KeyError as e:
            raise SkeletonError(f"{path}: {where}: skel:joints names {e.args[0]!r}, not a joint of the skeleton") from None
        idx = remap[idx]
    if idx.max() >= len(joints) or idx.min() < 0:
        raise SkeletonError(f"{path}: {where}: a joint index is outside the skeleton's {len(joints)} joints")
    gb = binding.GetGeomBindTransformAttr().Get() if binding.GetGeomBindTransformAttr() else None
    G = _xf(gb) if gb is not None else np.eye(4)
    if not np.all(np.isfinite(G)):
        raise SkeletonError(f"{path}: {where}: skel:geomBindTransform is not finite (NaN or infinity)")
    ph = np.hstack([pts, np.ones((len(pts), 1))]) @ G.T  # bind pose, skeleton space
    # linear blend skinning to the rest pose: sum_j w_j rest_j bind_j^-1 p
    skin = np.zeros((len(pts), 4))
    inv_bind = [np.linalg.inv(b) for b in bind_w]
    rest_sk = [np.linalg.inv(to_world) @ w for w in world]  # rest transforms back in skeleton space
    for c in range(idx.shape[1]):
        for j in np.unique(idx[:, c]):
            sel = idx[:, c] == j
            M = rest_sk[j] @ inv_bind[j]
            skin[sel] += wts[sel, c:c + 1] * (ph[sel] @ M.T)
    wsum = wts.sum(axis=1, keepdims=True)
    skin = skin[:, :3] / np.where(wsum > 0, wsum, 1.0)
    skin = np.hstack([skin, np.ones((len(pts), 1))]) @ to_world.T
    skin = skin[:, :3]
    owner = idx[np.arange(len(pts)), np.argmax(wts, axis=1)]
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get() or [], dtype=np.int64)
    fidx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get() or [], dtype=np.int64)
    if (counts < 0).any() or int(counts.sum()) != len(fidx):
        raise SkeletonError(f"{path}: {where}: faceVertexCounts add up to {int(counts.sum())}, but there are "
                            f"{len(fidx)} faceVertexIndices")
    if len(fidx) and (int(fidx.min()) < 0 or int(fidx.max()) >= len(pts)):
        bad = int(fidx.max()) if int(fidx.max()) >= len(pts) else int(fidx.min())
        raise SkeletonError(f"{path}: {where}: faceVertexIndices names point {bad}, outside its {len(pts)} points")
    tris, s = [], 0
    for c in counts:  # fan triangulation
        for i in range(1, c - 1):
            tris.append((fidx[s], fidx[s + i], fidx[s + i + 1]))
        s += c
    tris = np.array(tris, dtype=np.int64).reshape(-1, 3)
    for j in np.unique(owner):
        mine = owner == j
        f = tris[mine[tris[:, 0]]] if len(tris) else tris
        used = np.unique(np.concatenate([np.flatnonzero(mine), f.ravel()]))
        remap = np.full(len(pts), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        geo = bodies[index[int(j)]].geometry
        geo.meshes.append((skin[used], remap[f] if len(f) else np.zeros((0, 3), np.int64)))
        geo.names.append(where)
