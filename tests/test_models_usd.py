"""UsdSkel import: joints and rest transforms from a Skeleton prim, capsules fitted to the points
of the skinned mesh weighted to each joint, the stage's units and up axis honoured."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("trimesh")
pxr = pytest.importorskip("pxr")
from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt  # noqa: E402

from warpose.errors import SkeletonError  # noqa: E402
from warpose.models import import_model  # noqa: E402


def _box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    v = lo + c * (hi - lo)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return v, quads


def make_stage(path, *, up="Y", mpu=0.01):
    """A character in centimetres, Y up: hips at 100 cm, a spine bone up 50 cm, a leg bone down;
    a mesh of three boxes, each skinned fully to one joint (the spine's box also 20 % to hips)."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, up)
    UsdGeom.SetStageMetersPerUnit(stage, mpu)
    root = UsdSkel.Root.Define(stage, "/Char")
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, "/Char/Skel")
    joints = ["hips", "hips/spine", "hips/leg"]
    skel.CreateJointsAttr(Vt.TokenArray(joints))
    local = [Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, 100, 0)), Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, 10, 0)),
             Gf.Matrix4d().SetTranslate(Gf.Vec3d(8, -5, 0))]
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray(local))
    world = [local[0], local[1] * local[0], local[2] * local[0]]  # row vectors: child * parent
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray(world))
    parts = [_box([-12, 90, -8], [12, 110, -8 + 16]), _box([-8, 110, -6], [8, 160, 6]), _box([4, 50, -5], [12, 95, 5])]
    pts, faces, counts, idx, wts = [], [], [], [], []
    for j, (v, quads) in enumerate(parts):
        n = len(pts)
        pts.extend(v)
        for q in quads:
            faces.extend(n + i for i in q)
            counts.append(4)
        for _ in v:
            if j == 1:
                idx += [1, 0]
                wts += [0.8, 0.2]
            else:
                idx += [j, j]
                wts += [1.0, 0.0]
    mesh = UsdGeom.Mesh.Define(stage, "/Char/Body")
    mesh.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(*p) for p in pts]))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray(counts))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(faces))
    b = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    b.CreateSkeletonRel().SetTargets([skel.GetPath()])
    b.CreateJointIndicesPrimvar(False, 2).Set(Vt.IntArray(idx))
    b.CreateJointWeightsPrimvar(False, 2).Set(Vt.FloatArray(wts))
    b.CreateGeomBindTransformAttr(Gf.Matrix4d(1))
    UsdSkel.BindingAPI.Apply(root.GetPrim()).CreateSkeletonRel().SetTargets([skel.GetPath()])
    stage.Save()
    return np.array(pts), parts


def test_usdskel_joints_rest_pose_and_fitted_capsules(tmp_path):
    """Three joints: the root is warpose's root, the other two ball joints of 3 DOFs within the
    joint range; positions in meters, Z up; with ``fit="cover"`` each joint's capsules cover its
    skinned points."""
    p = tmp_path / "char.usda"
    pts, parts = make_stage(p)
    mm = import_model(p, joint_range=60.0, fit="cover")
    s = mm.skeleton
    assert [b.name for b in mm.model.bodies] == ["hips", "spine", "leg"]
    assert s.dof_count == 6 + 3 + 3
    for name in ("/".join(["hips", "spine"]), "hips/leg"):
        slots = mm.joint_slots[name]
        assert len(slots) == 3 and all(abs(np.degrees(hi) - 60.0) < 1e-9 for _, lo, hi in slots)
    # rest positions relative to the hips: cm -> m and Y up -> Z up ((x, y, z) -> (x, -z, y))
    bodies = mm.model.bodies
    np.testing.assert_allclose(bodies[1].pos, [0.0, 0.0, 0.10], atol=1e-9)
    np.testing.assert_allclose(bodies[2].pos, [0.08, 0.0, -0.05], atol=1e-9)
    pose = s.pose(mm.rest)
    a, b = pose.segments()
    ix = {n: k for k, n in enumerate(s.link_names)}
    hips = np.array([0, 0, 1.0])  # the hips' rest position in the stage, in meters, Z up

    def z_up(v):
        v = np.asarray(v) * 0.01
        return np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1) - hips

    for j, row in enumerate(mm.fit_table()):
        v = z_up(parts[j][0])
        caps = [ix[n] for n in row["links"]]
        assert caps, row
        d = np.min([np.linalg.norm(v - (a[c] + np.clip(((v - a[c]) @ (b[c] - a[c])) / max((b[c] - a[c]) @ (b[c] - a[c]), 1e-30), 0, 1)[:, None]
                                        * (b[c] - a[c])), axis=1) - pose.radius[c] for c in caps], axis=0)
        assert d.max() < 1e-6, row["body"]
        assert row["ratio"] is not None and row["ratio"] < 2.5


def test_usdskel_meshes_pose_with_their_joints(tmp_path, rng):
    """Posed meshes move rigidly with their joint: distances within one joint's points are
    kept for any genome."""
    p = tmp_path / "char.usda"
    make_stage(p)
    mm = import_model(p)
    rest = mm.posed_meshes(mm.rest)
    g = mm.skeleton.random_genomes(rng, 1)[0]
    posed = mm.posed_meshes(g)
    for (v0, _), (v1, _) in zip(rest, posed):
        d0 = np.linalg.norm(v0[:, None] - v0[None], axis=-1)
        d1 = np.linalg.norm(v1[:, None] - v1[None], axis=-1)
        np.testing.assert_allclose(d1, d0, atol=1e-9)


def test_usd_without_skeleton_is_refused(tmp_path):
    p = tmp_path / "empty.usda"
    stage = Usd.Stage.CreateNew(str(p))
    UsdGeom.Xform.Define(stage, "/World")
    stage.Save()
    with pytest.raises(SkeletonError, match="no UsdSkel Skeleton prim"):
        import_model(p)
