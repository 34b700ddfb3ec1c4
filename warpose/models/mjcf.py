"""MJCF models as kinematic models, through MuJoCo's own compiler.

``mujoco.MjModel.from_xml_path`` resolves includes, defaults, ``<compiler angle>``, mesh
directories and ``fromto``; forward kinematics at the reference configuration ``qpos0``
gives every body's, joint's and geom's rest placement. Then:

* the top-level body with the largest subtree is the root (``root=`` picks another); its free
  joint (or any joint of it) is warpose's free root;
* hinge joints are rotation DOFs with their range (unlimited: a full turn), ball joints three
  DOFs about the body's axes within the ball's range (unlimited: ``ball_range``), slide joints
  length DOFs (they need a range); joint ranges are taken relative to ``qpos0`` (``ref``);
  a free joint below the root is refused; a body without joints folds into its parent;
* geoms of the visible groups (0, 1, 2 by default) that are not transparent: capsule and
  cylinder geoms are used as they are; spheres, ellipsoids, boxes and meshes are fitted
  (all of one body as one); a skin (the dog's) is split among its bones, each vertex to the
  body it is most weighted to, and fitted with them. Planes and height fields are skipped.
"""

from __future__ import annotations

import contextlib
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import SkeletonError, WarposeWarning
from ..quat import quat_conj, quat_mul, quat_rotate
from ..skel.format import MAX_LINKS
from .fit import CapsuleFit
from .tree import Body, Geometry, Joint, KinematicModel
from .urdf import UP_AXES

__all__ = ["read_mjcf"]

_FREE, _BALL, _SLIDE, _HINGE = 0, 1, 2, 3
_PLANE, _HFIELD, _SPHERE, _CAPSULE, _ELLIPSOID, _CYLINDER, _BOX, _MESH = range(8)


def _name(m, obj, i: int, fallback: str) -> str:
    import mujoco

    n = mujoco.mj_id2name(m, obj, i)
    return n if n else fallback


def _primitive_mesh(gtype: int, size: np.ndarray):
    import trimesh

    if gtype == _SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=float(size[0]))
    elif gtype == _ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
        mesh.vertices = mesh.vertices * size[:3]
    elif gtype == _BOX:
        mesh = trimesh.creation.box(extents=2.0 * size[:3])
    else:
        return None
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def read_mjcf(path, *, groups=(0, 1, 2), up: str = "z", root: str | None = None) -> KinematicModel:
    """Read an MJCF file as a :class:`~warpose.models.tree.KinematicModel` (see the module docstring).

    Args:
        path: the .xml file.
        groups: geom (and skin) groups whose geometry is used.
        up: the model's up axis (``"z"``, MuJoCo's convention; ``"y"``, ``"x"``).
        root: the body to start from (default: the top-level body with most descendants).

    Raises:
        SkeletonError: MuJoCo's compiler refused the file (its message, on one line), a free
            joint below the root, a slide joint without a range, an unknown root body.
    """
    import mujoco

    p = Path(path)
    if not p.is_file():
        raise SkeletonError(f"{p}: MJCF file not found")
    heard: list[str] = []  # MuJoCo's warnings: never printed by MuJoCo itself, nor MUJOCO_LOG.TXT written
    with _mujoco_warnings(heard):
        try:
            m = mujoco.MjModel.from_xml_path(str(p))
        except ValueError as e:
            msg = " ".join(str(e).split())
            raise SkeletonError(f"{p}: MuJoCo cannot compile it: {msg}") from None
        if up not in UP_AXES:
            raise SkeletonError(f"{p}: up axis must be one of {', '.join(UP_AXES)}, got {up!r}")
        _check_ranges(p, m)
        d = mujoco.MjData(m)
        d.qpos[:] = m.qpos0
        mujoco.mj_kinematics(m, d)
    up_r = UP_AXES[up]

    nb = m.nbody
    parent = np.asarray(m.body_parentid)
    size = np.ones(nb, dtype=np.int64)
    for b in range(nb - 1, 0, -1):
        if parent[b] > 0:
            size[parent[b]] += size[b]
    top = [b for b in range(1, nb) if parent[b] == 0]
    if not top:
        raise SkeletonError(f"{p}: the model has no bodies (only the world body)")
    if root is None:
        r0 = max(top, key=lambda b: (size[b], -b))
    else:
        ids = [b for b in range(1, nb) if _name(m, mujoco.mjtObj.mjOBJ_BODY, b, "") == root]
        if not ids:
            raise SkeletonError(f"{p}: root body {root!r} is not defined")
        r0 = ids[0]

    def W(v):  # world (file) -> rest frame, turned up
        return np.asarray(v, dtype=np.float64) @ up_r.T

    def body_rot(b):
        return up_r @ np.asarray(d.xmat[b], dtype=np.float64).reshape(3, 3)

    # bodies of the subtree, parents first (MuJoCo numbers bodies depth first)
    members = [b for b in range(1, nb) if b == r0 or _is_below(parent, b, r0)]
    moving = sum(1 for b in members if b != r0 and int(m.body_jntnum[b]) > 0)
    if moving > MAX_LINKS:  # counted before any geometry is fitted
        raise SkeletonError(f"{p}: {moving} bodies with joints, more than the {MAX_LINKS} links warpose takes")
    nan = " (MuJoCo: the XML contains a NaN)" if any("NaN" in h for h in heard) else ""
    for b in members:
        if not (np.all(np.isfinite(d.xpos[b])) and np.all(np.isfinite(d.xmat[b]))):
            bname = _name(m, mujoco.mjtObj.mjOBJ_BODY, b, f"body{b}")
            raise SkeletonError(f"{p}: body {bname!r}: its position or orientation (pos, quat, euler, axisangle "
                                f"of it or a parent) is not finite{nan}")
        for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b]) + int(m.body_jntnum[b])):
            if not (np.all(np.isfinite(d.xanchor[j])) and np.all(np.isfinite(d.xaxis[j]))):
                jname = _name(m, mujoco.mjtObj.mjOBJ_JOINT, j, f"joint {j}")
                raise SkeletonError(f"{p}: joint {jname!r}: its pos or axis is not finite{nan}")
    index: dict[int, int] = {}  # MuJoCo body -> our body (folded bodies map to their parent's)
    bodies: list[Body] = []
    for b in members:
        bname = _name(m, mujoco.mjtObj.mjOBJ_BODY, b, f"body{b}")
        jadr, jnum = int(m.body_jntadr[b]), int(m.body_jntnum[b])
        joints = []
        for j in range(jadr, jadr + jnum):
            jname = _name(m, mujoco.mjtObj.mjOBJ_JOINT, j, f"{bname}_joint{j - jadr}")
            t = int(m.jnt_type[j])
            if b == r0:
                continue  # the root's joints are part of warpose's free root
            if t == _FREE:
                raise SkeletonError(f"{p}: joint {jname!r} of body {bname!r}: a free joint below the root "
                                    "(a second free body; pick one with root=)")
            anchor = W(d.xanchor[j])
            axis = W(d.xaxis[j])
            limited = bool(m.jnt_limited[j]) if hasattr(m, "jnt_limited") else bool(m.jnt_range[j][0] < m.jnt_range[j][1])
            q0 = float(m.qpos0[m.jnt_qposadr[j]]) if t in (_HINGE, _SLIDE) else 0.0
            rng = (float(m.jnt_range[j][0]) - q0, float(m.jnt_range[j][1]) - q0) if limited else None
            if t == _HINGE:
                joints.append(Joint(jname, "hinge", anchor, axis, rng))
            elif t == _SLIDE:
                if rng is None:
                    raise SkeletonError(f"{p}: joint {jname!r} of body {bname!r}: a slide joint needs a range")
                joints.append(Joint(jname, "slide", anchor, axis, rng))
            elif t == _BALL:
                joints.append(Joint(jname, "ball", anchor, axis, (0.0, float(m.jnt_range[j][1])) if limited else None,
                                    body_rot(b)))
        if b != r0 and not joints:
            index[b] = index[int(parent[b])]  # welded: folds into the parent
            continue
        pb = -1 if b == r0 else index[int(parent[b])]
        bodies.append(Body(bname, pb, W(d.xpos[b]), body_rot(b), joints, Geometry()))
        index[b] = len(bodies) - 1

    groups = set(int(g) for g in groups)
    for g in range(m.ngeom):
        b = int(m.geom_bodyid[g])
        if b not in index or int(m.geom_group[g]) not in groups:
            continue
        mat = int(m.geom_matid[g])
        alpha = float(m.mat_rgba[mat][3]) if mat >= 0 else float(m.geom_rgba[g][3])
        if alpha <= 0.0:
            continue
        gtype = int(m.geom_type[g])
        gname = _name(m, mujoco.mjtObj.mjOBJ_GEOM, g, f"geom{g}")
        R = up_r @ np.asarray(d.geom_xmat[g], dtype=np.float64).reshape(3, 3)
        T = W(d.geom_xpos[g])
        size_g = np.asarray(m.geom_size[g], dtype=np.float64)
        geo = bodies[index[b]].geometry
        if gtype in (_CAPSULE, _CYLINDER):
            h = size_g[1]
            geo.capsules.append(CapsuleFit(T - R[:, 2] * h, T + R[:, 2] * h, float(size_g[0])))
            geo.names.append(gname)
            continue
        if gtype == _MESH:
            mid = int(m.geom_dataid[g])
            va, vn = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
            fa, fn = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
            v = np.asarray(m.mesh_vert[va:va + vn], dtype=np.float64)
            f = np.asarray(m.mesh_face[fa:fa + fn], dtype=np.int64)
        else:
            prim = _primitive_mesh(gtype, size_g)
            if prim is None:  # plane, height field, SDF: not a body part
                continue
            v, f = prim
        geo.meshes.append((v @ R.T + T, f))
        geo.names.append(gname)

    for s in range(m.nskin):
        if hasattr(m, "skin_group") and int(m.skin_group[s]) not in groups:
            continue
        _add_skin(m, d, s, index, bodies, up_r)
    for h in dict.fromkeys(heard):  # each once, in order
        warnings.warn(WarposeWarning(f"{p}: MuJoCo: {' '.join(h.split())}"), stacklevel=2)
    name = _model_name(p)
    return KinematicModel(name=name, bodies=bodies, source=str(p))


@contextlib.contextmanager
def _mujoco_warnings(into: list):
    """MuJoCo's warnings collected into ``into`` while compiling (its default handler prints
    them and writes MUJOCO_LOG.TXT into the working folder)."""
    import mujoco

    if not hasattr(mujoco, "set_mju_user_warning"):
        yield
        return
    old = mujoco.get_mju_user_warning() if hasattr(mujoco, "get_mju_user_warning") else None
    mujoco.set_mju_user_warning(into.append)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(old)


def _check_ranges(p: Path, m) -> None:
    """Refuse a joint whose ``range`` MuJoCo ignores: with ``limited="auto"`` (autolimits) a
    range that is not two finite numbers, lower below upper (``"1 -1"``, ``"nan 1"``, ``"1 1"``)
    leaves the joint unlimited, a full turn, without a word. Read from the parsed MjSpec (the
    file's values, defaults applied; ``limited="false"`` with a range is the file's choice);
    MuJoCo before 3.2 has no MjSpec: the compiled model's NaN ranges are refused."""
    import mujoco

    kinds = {_BALL: "ball", _SLIDE: "slide", _HINGE: "hinge"}
    if not hasattr(mujoco, "MjSpec"):
        for j in range(m.njnt):
            r = np.asarray(m.jnt_range[j], dtype=np.float64)
            if int(m.jnt_type[j]) in kinds and not np.all(np.isfinite(r)):
                n = _name(m, mujoco.mjtObj.mjOBJ_JOINT, j, f"joint {j}")
                raise SkeletonError(f"{p}: joint {n!r}: range=\"{r[0]:g} {r[1]:g}\" is not two finite numbers")
        return
    try:
        spec = mujoco.MjSpec.from_file(str(p))
    except Exception:  # compiled already; a spec that does not parse again leaves the compiled checks
        return
    auto = mujoco.mjtLimited.mjLIMITED_AUTO
    for i, js in enumerate(spec.joints):
        t = int(js.type)
        if t not in kinds or js.limited != auto:
            continue
        lo, hi = (float(x) for x in js.range)
        if lo == 0.0 and hi == 0.0:  # no range given: unlimited
            continue
        if np.isfinite(lo) and np.isfinite(hi) and lo < hi:
            continue
        body = js.parent.name if getattr(js, "parent", None) is not None else ""
        n = js.name or (f"{body}_joint" if body else f"joint {i}")
        why = ("is not two finite numbers" if not (np.isfinite(lo) and np.isfinite(hi)) else
               "has its lower end not below its upper; MuJoCo would leave the joint unlimited (a full turn)")
        raise SkeletonError(f"{p}: joint {n!r}{f' of body {body!r}' if body and js.name else ''}: "
                            f"range=\"{lo:g} {hi:g}\" {why}")


def _model_name(p: Path) -> str:
    try:
        n = ET.parse(p).getroot().get("model")
        return n or p.stem
    except Exception:  # the name is cosmetic; MuJoCo has read the file already
        return p.stem


def _is_below(parent: np.ndarray, b: int, r: int) -> bool:
    while b > 0:
        b = int(parent[b])
        if b == r:
            return True
    return False


def _add_skin(m, d, s: int, index: dict, bodies: list, up_r: np.ndarray) -> None:
    """A skin's rest vertices (MuJoCo's skinning at qpos0), each given to its heaviest bone's
    body; faces go to the body of their first vertex."""
    va, vn = int(m.skin_vertadr[s]), int(m.skin_vertnum[s])
    fa, fn = int(m.skin_faceadr[s]), int(m.skin_facenum[s])
    vert = np.asarray(m.skin_vert[va:va + vn], dtype=np.float64)
    face = np.asarray(m.skin_face[fa:fa + fn], dtype=np.int64)
    pos = np.zeros((vn, 3))
    best_w = np.zeros(vn)
    owner = np.full(vn, -1, dtype=np.int64)
    ba, bn = int(m.skin_boneadr[s]), int(m.skin_bonenum[s])
    for k in range(ba, ba + bn):
        body = int(m.skin_bonebodyid[k])
        bp = np.asarray(m.skin_bonebindpos[k], dtype=np.float64)
        bq = np.asarray(m.skin_bonebindquat[k], dtype=np.float64)[[1, 2, 3, 0]]  # MuJoCo (w, x, y, z)
        xq = np.asarray(d.xquat[body], dtype=np.float64)[[1, 2, 3, 0]]
        rot = quat_mul(xq, quat_conj(bq))
        a, n = int(m.skin_bonevertadr[k]), int(m.skin_bonevertnum[k])
        ids = np.asarray(m.skin_bonevertid[a:a + n], dtype=np.int64)
        w = np.asarray(m.skin_bonevertweight[a:a + n], dtype=np.float64)
        moved = quat_rotate(rot, vert[ids] - bp) + np.asarray(d.xpos[body], dtype=np.float64)
        pos[ids] += w[:, None] * moved
        heavier = w > best_w[ids]
        best_w[ids[heavier]] = w[heavier]
        owner[ids[heavier]] = body
    pos = pos @ up_r.T
    for body in np.unique(owner[owner >= 0]):
        if int(body) not in index:
            continue
        mine = owner == body
        fsel = face[mine[face[:, 0]]]
        if len(fsel) == 0:
            continue
        used = np.unique(fsel)
        remap = np.full(vn, -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        geo = bodies[index[int(body)]].geometry
        geo.meshes.append((pos[used], remap[fsel]))
        geo.names.append(f"skin {s}")
