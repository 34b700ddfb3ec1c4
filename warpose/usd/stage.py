"""Building the stage in memory: skeleton and animation, capsules, the cloud and the record."""

from __future__ import annotations

import json
import math

import numpy as np

from ..geometry64 import link_axes, link_ends
from ..quat import quat_normalize
from ..skeleton import PRESETS, load_skeleton
from .base import MIN_BONE, pxr_modules, usd_quat
from .layout import Layout, joint_frames, local_frames, matrix

__all__ = ["build_stage", "definition", "result_joints", "set_frames"]


def set_frames(attr, values, times, *, default: bool = False) -> None:
    """Author one time sample per frame (and frame 0 as the default value when asked)."""
    for t, v in zip(times, values):
        attr.Set(v, t)
    if default:
        attr.Set(values[0])


def build_stage(res: list, lay: Layout, clouds, per_frame: bool, fps: float, point_width: float, sdef: dict):
    Gf, Sdf, Usd, UsdGeom, UsdSkel, UsdUtils, Vt = pxr_modules()
    n = len(res)
    times = [Usd.TimeCode(float(i)) for i in range(n)]
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(0.0)
    stage.SetEndTimeCode(float(n - 1))
    stage.GetRootLayer().documentation = (
        f"warpose pose export: skeleton {getattr(res[0], 'skeleton', '?')!r}, {n} frame(s)"
    )

    top = UsdGeom.Xform.Define(stage, "/Warpose")
    stage.SetDefaultPrim(top.GetPrim())

    # -- skeleton and animation -----------------------------------------------------------
    frames = [joint_frames(r, lay) for r in res]
    locals_ = [local_frames(p, q, lay.parent) for p, q in frames]
    # keep each joint's quaternion on one hemisphere from frame to frame (clean interpolation)
    for i in range(1, n):
        flip = np.sum(locals_[i][1] * locals_[i - 1][1], axis=1) < 0
        locals_[i][1][flip] *= -1.0

    UsdSkel.Root.Define(stage, "/Warpose/Pose")
    skel = UsdSkel.Skeleton.Define(stage, "/Warpose/Pose/Skeleton")
    anim = UsdSkel.Animation.Define(stage, "/Warpose/Pose/Animation")
    joints = Vt.TokenArray(list(lay.paths))
    skel.CreateJointsAttr(joints)
    skel.CreateJointNamesAttr(Vt.TokenArray([p.rsplit("/", 1)[-1] for p in lay.paths]))
    wp0, wq0 = frames[0]
    lt0, lq0 = locals_[0]
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([matrix(Gf, t, q) for t, q in zip(wp0, wq0)]))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([matrix(Gf, t, q) for t, q in zip(lt0, lq0)]))
    binding = UsdSkel.BindingAPI.Apply(skel.GetPrim())
    binding.CreateAnimationSourceRel().SetTargets([anim.GetPath()])

    length0 = np.asarray(res[0].link_length, dtype=np.float64)
    radius0 = np.asarray(res[0].link_radius, dtype=np.float64)
    root_len = 0.5 * float(np.mean(length0)) if len(length0) else MIN_BONE
    bone = [
        root_len if kd == "root" else (length0[k] if kd == "link" else max(radius0[k], 0.25 * length0[k]))
        for kd, k in zip(lay.kind, lay.link)
    ]
    pv = UsdGeom.PrimvarsAPI(skel.GetPrim()).CreatePrimvar(
        "blender:bone_lengths", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.uniform
    )
    pv.Set(Vt.FloatArray([max(float(b), MIN_BONE) for b in bone]))

    anim.CreateJointsAttr(joints)
    tr, ro, sc = anim.CreateTranslationsAttr(), anim.CreateRotationsAttr(), anim.CreateScalesAttr()
    ones = Vt.Vec3hArray([Gf.Vec3h(1.0, 1.0, 1.0)] * len(lay.paths))
    for t, (lt, lq) in zip(times, locals_):
        tr.Set(Vt.Vec3fArray.FromNumpy(lt.astype(np.float32)), t)
        ro.Set(usd_quat(lq), t)
        sc.Set(ones, t)

    # -- capsules ---------------------------------------------------------------------------
    UsdGeom.Xform.Define(stage, "/Warpose/Capsules")
    lengths = np.array([np.asarray(r.link_length, dtype=np.float64) for r in res])  # (n, L)
    radii = np.array([np.asarray(r.link_radius, dtype=np.float64) for r in res])
    for k, name in enumerate(lay.link_names):
        if not np.any(lengths[:, k] > 0.0):
            continue  # a link that is only a joint (always zero length) has no capsule
        prim_name = lay.paths[lay.link_joint[k]].rsplit("/", 1)[-1]
        xf = UsdGeom.Xform.Define(stage, f"/Warpose/Capsules/{prim_name}")
        cap = UsdGeom.Capsule.Define(stage, f"/Warpose/Capsules/{prim_name}/{prim_name}_capsule")
        cap.CreateAxisAttr(UsdGeom.Tokens.z)
        cap.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.55, 0.65, 0.8)]))
        top_op = xf.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble)
        orient_op = xf.AddOrientOp(UsdGeom.XformOp.PrecisionDouble)
        r_attr, h_attr, e_attr = cap.CreateRadiusAttr(), cap.CreateHeightAttr(), cap.CreateExtentAttr()
        for i, (t, r) in enumerate(zip(times, res)):
            q = quat_normalize(np.asarray(r.link_rotation[k], dtype=np.float64))
            axis = link_axes(q)
            centre = np.asarray(r.link_origin[k], dtype=np.float64) + axis * (0.5 * lengths[i, k])
            top_op.Set(Gf.Vec3d(*map(float, centre)), t)
            orient_op.Set(usd_quat(q, double=True), t)
            rad = float(radii[i, k])
            height = max(float(lengths[i, k]) - 2.0 * rad, 0.0)  # USD's height excludes the caps
            r_attr.Set(rad, t)
            h_attr.Set(height, t)
            half = 0.5 * height + rad
            e_attr.Set(Vt.Vec3fArray([Gf.Vec3f(-rad, -rad, -half), Gf.Vec3f(rad, rad, half)]), t)

    # -- the cloud -------------------------------------------------------------------------
    if clouds is not None:
        pts = UsdGeom.Points.Define(stage, "/Warpose/Points")
        pts.CreateWidthsAttr(Vt.FloatArray([float(point_width)]))
        pts.SetWidthsInterpolation(UsdGeom.Tokens.constant)
        pts.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.95, 0.55, 0.15)]))
        p_attr, e_attr = pts.CreatePointsAttr(), pts.CreateExtentAttr()
        half = 0.5 * float(point_width)

        def extent(c):
            if len(c) == 0:
                return Vt.Vec3fArray([Gf.Vec3f(0.0), Gf.Vec3f(0.0)])
            lo, hi = c.min(0) - half, c.max(0) + half
            return Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])

        if per_frame:
            for t, c in zip(times, clouds):
                p_attr.Set(Vt.Vec3fArray.FromNumpy(c.astype(np.float32)), t)
                e_attr.Set(extent(c), t)
        else:
            p_attr.Set(Vt.Vec3fArray.FromNumpy(clouds[0].astype(np.float32)))
            e_attr.Set(extent(clouds[0]))

    # -- the record ------------------------------------------------------------------------
    prim = top.GetPrim()
    T = Sdf.ValueTypeNames

    def attr(name, type_, variability=Sdf.VariabilityVarying):
        return prim.CreateAttribute(f"warpose:{name}", type_, True, variability)

    def frames_of(name, type_, get):
        set_frames(attr(name, type_), [get(r) for r in res], times, default=True)

    frames_of("fitness", T.Double, lambda r: float(getattr(r, "fitness", math.nan)))
    frames_of("evals", T.Int64, lambda r: int(getattr(r, "evals", 0)))
    frames_of("variant", T.String, lambda r: str(getattr(r, "variant", "")))
    frames_of("seed", T.Int64, lambda r: int(getattr(r, "seed", 0)))
    frames_of("device", T.String, lambda r: str(getattr(r, "device", "")))
    frames_of("budget", T.Double, lambda r: float(getattr(r, "budget", 0.0)))
    frames_of("nPoints", T.Int64, lambda r: int(getattr(r, "n_points", 0)))
    frames_of("sigma", T.Double, lambda r: float(getattr(r, "sigma", math.nan)))
    frames_of("source", T.String, lambda r: str(getattr(r, "source", None) or ""))
    frames_of("genome", T.DoubleArray, lambda r: Vt.DoubleArray([float(x) for x in np.asarray(r.genome)]))
    frames_of(
        "jointPositions",
        T.Point3dArray,
        lambda r: Vt.Vec3dArray([Gf.Vec3d(*map(float, p)) for p in result_joints(r)]),
    )
    u = Sdf.VariabilityUniform
    attr("format", T.String, u).Set("warpose-usd/1")
    attr("skeleton", T.String, u).Set(str(getattr(res[0], "skeleton", "")))
    attr("skeletonDefinition", T.String, u).Set(json.dumps(sdef, sort_keys=True))
    attr("linkNames", T.StringArray, u).Set(Vt.StringArray(list(lay.link_names)))
    jn = list(getattr(res[0], "joint_names", None) or [lay.root] + list(lay.link_names))
    attr("jointNames", T.StringArray, u).Set(Vt.StringArray([str(x) for x in jn]))
    attr("usdJointOfResultJoint", T.IntArray, u).Set(Vt.IntArray([int(x) for x in lay.result_to_usd]))
    prim.SetCustomDataByKey(
        "warpose",
        {
            "description": "warpose:usdJointOfResultJoint[j] is the index in Pose/Skeleton.joints of "
            "result joint j (warpose:jointNames[j]); joint frames are link frames turned +90 degrees "
            "about X so a joint's +Y is its link's axis",
        },
    )
    return stage


def definition(result, skeleton) -> dict:
    """The skeleton description to record: the result's, else that of ``skeleton`` or its preset."""
    d = getattr(result, "skeleton_def", None)
    if d:
        return d

    spec = skeleton if skeleton is not None else getattr(result, "skeleton", None)
    if skeleton is None and spec not in PRESETS:
        return {}
    return load_skeleton(spec).to_dict()


def result_joints(r) -> np.ndarray:
    jp = getattr(r, "joint_positions", None)
    if jp is not None:
        return np.asarray(jp, dtype=np.float64).reshape(-1, 3)

    end = link_ends(r.link_origin, r.link_rotation, r.link_length)
    return np.concatenate([np.asarray(r.genome[0:3], dtype=np.float64)[None], end])
