"""USD export (warpose.usd): what a reader of the file gets back, checked through pxr itself."""

from __future__ import annotations

import json
import os
import zipfile

import numpy as np
import pytest

pxr = pytest.importorskip("pxr", reason="usd-core (pxr) is not installed: pip install 'warpose[usd]'")
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, UsdValidation  # noqa: E402

from warpose import usd  # noqa: E402
from warpose.api import InferResult  # noqa: E402
from warpose.errors import InputError, OptionError  # noqa: E402
from warpose.skeleton import load_skeleton, quat_conj, quat_mul, quat_rotate  # noqa: E402

ATOL = 1e-5  # [m]
Z = np.array([0.0, 0.0, 1.0])


# --------------------------------------------------------------------------- helpers


def make_result(skel, genome, **kw) -> InferResult:
    """An InferResult for ``genome`` posed by the skeleton's float64 forward kinematics."""
    p = skel.pose(genome)
    d = dict(
        skeleton=skel.name, variant="CEV", seed=0, device="cpu", genome=np.asarray(genome, dtype=np.float64),
        link_names=skel.link_names, link_origin=p.origin, link_rotation=p.rotation, link_length=p.length,
        link_radius=p.radius, joint_names=skel.joint_names, joint_positions=p.joints(), fitness=-1.5, evals=1000,
        history=[(1000, -1.5)], generations=3, seconds=0.1, n_points=0, sigma=0.5, budget=1e3,
        skeleton_def=skel.to_dict(),
    )
    d.update(kw)
    return InferResult(**d)


def humanoid_sequence(n: int = 3, seed: int = 0) -> list[InferResult]:
    """n random humanoid poses walking along +Y (root away from the origin)."""
    skel = load_skeleton("humanoid")
    g = skel.random_genomes(np.random.default_rng(seed), n)
    g[:, 0:3] = [[0.2 * i, 2.0 + 0.1 * i, 1.0] for i in range(n)]
    return [make_result(skel, x, fitness=-1.0 - i, evals=1000 + i, seed=i) for i, x in enumerate(g)]


def capsule_cloud(skel, genome, rng, per_link: int = 60) -> np.ndarray:
    """Points on the capsule surfaces of one pose."""
    pose = skel.pose(genome)
    a, b = pose.segments()
    out = []
    for k in range(skel.n_links):
        t = rng.uniform(0.0, 1.0, (per_link, 1))
        d = rng.normal(size=(per_link, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        out.append(a[k] + (b[k] - a[k]) * t + pose.radius[k] * d)
    return np.concatenate(out)


@pytest.fixture(scope="module")
def spider_frames():
    """Three real infer() results (a spider moving along +X) and their clouds."""
    import warpose

    skel = load_skeleton("spider")
    rng = np.random.default_rng(7)
    g = skel.random_genomes(rng, 1)[0]
    g[0:3] = [0.0, 1.5, 0.3]
    results, clouds = [], []
    for i in range(3):
        gi = g.copy()
        gi[0] += 0.05 * i
        pts = capsule_cloud(skel, gi, rng, per_link=40 + 10 * i)  # sizes differ per frame
        results.append(warpose.infer(pts, "spider", budget=3e5, population=16, device="cpu", seed=i))
        clouds.append(pts)
    return results, clouds


def open_stage(path) -> Usd.Stage:
    stage = Usd.Stage.Open(str(path))
    assert stage, f"cannot open {path}"
    return stage


_ALIVE: list = []  # a SkeletonQuery reads through its Cache and stage: keep both alive


def skel_query(stage) -> UsdSkel.SkeletonQuery:
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Warpose/Pose/Skeleton"))
    assert skel, "no Skeleton at /Warpose/Pose/Skeleton"
    cache = UsdSkel.Cache()
    _ALIVE[:] = [cache, stage]
    q = cache.GetSkelQuery(skel)
    assert q, "invalid SkeletonQuery"
    return q


def world_joints(query, time: float) -> tuple[np.ndarray, list]:
    """World positions (J, 3) of the skeleton's joints at ``time`` and their matrices."""
    xf = query.ComputeJointWorldTransforms(UsdGeom.XformCache(Usd.TimeCode(time)))
    return np.array([m.ExtractTranslation() for m in xf]), list(xf)


def validate(stage) -> tuple[list, list]:
    """(errors, warnings) of every registered UsdValidation validator."""
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    assert validators, "no UsdValidation validators registered"
    found = UsdValidation.ValidationContext(validators).Validate(stage)
    err = [e for e in found if e.GetType() == UsdValidation.ValidationErrorType.Error]
    warn = [e for e in found if e.GetType() == UsdValidation.ValidationErrorType.Warn]
    return err, warn


def leftovers(folder) -> list[str]:
    return sorted(os.listdir(folder))


# --------------------------------------------------------------------------- quaternions


def test_usd_quat_puts_the_real_part_first_and_rotates_like_warpose(rng):
    """usd_quat turns (x, y, z, w) into Gf.Quatf(w, (x, y, z)); Gf rotates vectors as warpose does."""
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    one = usd.usd_quat(q[0])
    assert isinstance(one, Gf.Quatf)
    assert one.GetReal() == pytest.approx(q[0, 3], abs=1e-7)
    np.testing.assert_allclose(list(one.GetImaginary()), q[0, :3], atol=1e-7)
    d = usd.usd_quat(q[0], double=True)
    assert isinstance(d, Gf.Quatd) and d.GetReal() == pytest.approx(q[0, 3], abs=1e-15)
    arr = usd.usd_quat(q)
    assert len(arr) == 5 and isinstance(arr[0], Gf.Quatf)
    np.testing.assert_allclose(np.array(arr), q, atol=1e-7)  # Vt memory order is (x, y, z, w)
    np.testing.assert_allclose(usd.quat_from_usd(arr), q, atol=1e-7)
    np.testing.assert_allclose(usd.quat_from_usd(d), q[0], atol=1e-15)
    v = rng.normal(size=3)
    for k in range(5):
        got = Gf.Rotation(usd.usd_quat(q[k], double=True)).TransformDir(Gf.Vec3d(*v))
        np.testing.assert_allclose(list(got), quat_rotate(q[k], v), atol=1e-12)
    with pytest.raises(ValueError):
        usd.usd_quat(np.zeros(3))


def test_joint_from_link_turns_plus_y_onto_the_link_axis():
    np.testing.assert_allclose(quat_rotate(usd.JOINT_FROM_LINK, [0.0, 1.0, 0.0]), Z, atol=1e-15)


# --------------------------------------------------------------------------- joint mapping


def test_joint_paths_are_parents_first_with_root_links_and_tips():
    r = humanoid_sequence(1)[0]
    paths = usd.joint_paths_for(r)
    assert paths[0] == "root" and paths[1] == "root/pelvis" and paths[2] == "root/pelvis/torso"
    assert UsdSkel.Topology(paths).Validate()[0]
    for i, p in enumerate(paths):  # parents first
        if "/" in p:
            assert paths.index(p.rsplit("/", 1)[0]) < i
    leaves = {"head", "hand_l", "hand_r", "shin_l", "shin_r"}
    tips = [p.rsplit("/", 1)[-1] for p in paths if p.endswith("_tip")]
    assert sorted(tips) == sorted(f"{n}_tip" for n in leaves)
    assert len(paths) == 1 + len(r.link_names) + len(leaves)
    idx = usd.result_joint_indices(r)
    assert idx.shape == (len(r.joint_names),) and idx[0] == 0
    # the torso's far end is where the head starts (attach 1); clavicles attach at 0.92
    assert paths[idx[r.joint_names.index("torso")]] == "root/pelvis/torso/head"
    assert paths[idx[r.joint_names.index("head")]].endswith("head/head_tip")


def test_odd_names_zero_length_links_and_partial_attachment_round_trip(tmp_path, rng):
    """Names that are no USD identifiers, a zero-length link and a child attached mid-link."""
    sdef = {
        "name": "odd",
        "root": "base 0",
        "links": [
            {"name": "1st link", "parent": "base 0", "length": [0.3, 0.5], "radius": [0.2, 0.4]},
            {"name": "wrist", "parent": "1st link", "length": [0.0, 0.0], "radius": [0.0, 0.0],
             "rotation": [{"axis": [1, 0, 0], "range": [-60, 60]}]},
            {"name": "finger", "parent": "wrist", "length": [0.1, 0.2], "radius": [0.2, 0.5]},
            {"name": "side", "parent": "1st link", "attach": 0.5, "length": [0.1, 0.2], "radius": [0.2, 0.5],
             "direction": [1, 0, 0]},
        ],
    }
    skel = load_skeleton(sdef)
    rs = [make_result(skel, g) for g in skel.random_genomes(rng, 2)]
    paths = usd.joint_paths_for(rs[0])
    assert all(Sdf.Path.IsValidPathString(p) for p in paths)
    out = usd.export_usd(rs, tmp_path / "odd.usda")
    stage = open_stage(out)
    q = skel_query(stage)
    idx = usd.result_joint_indices(rs[0])
    for i, r in enumerate(rs):
        pos, _ = world_joints(q, i)
        np.testing.assert_allclose(pos[idx], r.joint_positions, atol=ATOL)
    assert not stage.GetPrimAtPath("/Warpose/Capsules/wrist")  # always zero length: no capsule
    assert stage.GetPrimAtPath("/Warpose/Capsules/finger/finger_capsule")
    assert validate(stage)[0] == []


# --------------------------------------------------------------------------- round trips


def test_one_real_pose_round_trips_through_usdskel(tmp_path, spider_frames):
    """ComputeJointWorldTransforms gives back every joint_positions entry of a real infer() result."""
    r = spider_frames[0][0]
    out = usd.export_usd(r, tmp_path / "one.usda", points=spider_frames[1][0])
    assert out == tmp_path / "one.usda"
    q = skel_query(open_stage(out))
    assert list(q.GetJointOrder()) == usd.joint_paths_for(r)
    pos, _ = world_joints(q, 0)
    np.testing.assert_allclose(pos[usd.result_joint_indices(r)], r.joint_positions, atol=ATOL)


@pytest.mark.parametrize("which", ["humanoid", "spider-infer"])
def test_sequence_round_trips_frame_by_frame(tmp_path, spider_frames, which):
    """Frame i of a 3-frame sequence sits at time code i."""
    rs = humanoid_sequence(3) if which == "humanoid" else spider_frames[0]
    out = usd.export_usd(rs, tmp_path / "seq.usda")
    q = skel_query(open_stage(out))
    idx = usd.result_joint_indices(rs[0])
    for i, r in enumerate(rs):
        pos, _ = world_joints(q, i)
        np.testing.assert_allclose(pos[idx], r.joint_positions, atol=ATOL, err_msg=f"frame {i}")
    assert not np.allclose(rs[0].joint_positions, rs[1].joint_positions)


def test_joint_frames_are_link_frames_turned_by_joint_from_link(tmp_path):
    """Link joints sit at link starts with rotation link * JOINT_FROM_LINK; tips at far ends."""
    rs = humanoid_sequence(2)
    out = usd.export_usd(rs, tmp_path / "seq.usdc")
    q = skel_query(open_stage(out))
    paths = usd.joint_paths_for(rs[0])
    for i, r in enumerate(rs):
        pos, mats = world_joints(q, i)
        for k, name in enumerate(r.link_names):
            j = next(n for n, p in enumerate(paths) if p.rsplit("/", 1)[-1] == name)
            np.testing.assert_allclose(pos[j], r.link_origin[k], atol=ATOL)
            got = usd.quat_from_usd(mats[j].ExtractRotationQuat())
            link_q = quat_mul(got, quat_conj(usd.JOINT_FROM_LINK))
            assert abs(np.dot(link_q, r.link_rotation[k])) == pytest.approx(1.0, abs=1e-6)
            # the joint's +Y (the Blender bone direction) is the link axis
            y = np.array(mats[j].TransformDir(Gf.Vec3d(0, 1, 0)))
            np.testing.assert_allclose(y, quat_rotate(r.link_rotation[k], Z), atol=1e-6)
            tip = paths.index(paths[j] + f"/{name}_tip") if paths[j] + f"/{name}_tip" in paths else None
            if tip is not None:
                end = r.link_origin[k] + quat_rotate(r.link_rotation[k], Z) * r.link_length[k]
                np.testing.assert_allclose(pos[tip], end, atol=ATOL)
        root = usd.quat_from_usd(mats[0].ExtractRotationQuat())
        assert abs(np.dot(quat_mul(root, quat_conj(usd.JOINT_FROM_LINK)), r.root_quaternion)) == pytest.approx(1, abs=1e-6)


def test_bind_transforms_are_the_first_frame_and_rest_its_local_transforms(tmp_path):
    rs = humanoid_sequence(3)
    stage = open_stage(usd.export_usd(rs, tmp_path / "seq.usda"))
    q = skel_query(stage)
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Warpose/Pose/Skeleton"))
    _, world0 = world_joints(q, 0)
    bind = skel.GetBindTransformsAttr().Get()
    for a, b in zip(bind, world0):
        np.testing.assert_allclose(np.array(a), np.array(b), atol=1e-6)
    rest = q.ComputeJointLocalTransforms(Usd.TimeCode.Default(), atRest=True)
    local0 = q.ComputeJointLocalTransforms(Usd.TimeCode(0))
    for a, b in zip(rest, local0):
        np.testing.assert_allclose(np.array(a), np.array(b), atol=1e-6)
    assert UsdSkel.BindingAPI(skel.GetPrim()) and skel.GetPrim().HasAPI(UsdSkel.BindingAPI)
    anim_src = UsdSkel.BindingAPI(skel.GetPrim()).GetAnimationSourceRel().GetTargets()
    assert anim_src == [Sdf.Path("/Warpose/Pose/Animation")]
    anim = UsdSkel.Animation(stage.GetPrimAtPath(anim_src[0]))
    for a in (anim.GetTranslationsAttr(), anim.GetRotationsAttr(), anim.GetScalesAttr()):
        assert a.GetTimeSamples() == [0.0, 1.0, 2.0], a.GetName()
    assert len(anim.GetRotationsAttr().Get(1)) == len(usd.joint_paths_for(rs[0]))
    lengths = UsdGeom.PrimvarsAPI(skel.GetPrim()).GetPrimvar("blender:bone_lengths").Get()
    assert len(lengths) == len(usd.joint_paths_for(rs[0])) and min(lengths) > 0.001


# --------------------------------------------------------------------------- validity


@pytest.mark.parametrize("ext", [".usda", ".usdz"])
def test_usd_validation_finds_no_errors(tmp_path, spider_frames, ext):
    """Every registered UsdValidation validator passes (warnings are printed)."""
    rs, clouds = spider_frames
    stage = open_stage(usd.export_usd(rs, tmp_path / f"seq{ext}", points=clouds))
    err, warn = validate(stage)
    for w in warn:
        print(f"UsdValidation warning: {w.GetName()}: {w.GetMessage()}")
    assert err == [], [f"{e.GetName()}: {e.GetMessage()}" for e in err]


def test_stage_metadata(tmp_path):
    stage = open_stage(usd.export_usd(humanoid_sequence(3), tmp_path / "seq.usda", fps=30.0))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.HasAuthoredMetadata("metersPerUnit") and stage.HasAuthoredMetadata("upAxis")
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Warpose")
    assert stage.GetDefaultPrim().IsA(UsdGeom.Xform)
    assert stage.GetTimeCodesPerSecond() == 30.0 and stage.GetFramesPerSecond() == 30.0
    assert stage.HasAuthoredTimeCodeRange()
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, 2.0)
    assert stage.GetPrimAtPath("/Warpose/Pose").IsA(UsdSkel.Root)
    one = open_stage(usd.export_usd(humanoid_sequence(1), tmp_path / "one.usda"))
    assert (one.GetStartTimeCode(), one.GetEndTimeCode()) == (0.0, 0.0)


def test_custom_attributes_record_the_inference(tmp_path, spider_frames):
    rs = spider_frames[0]
    stage = open_stage(usd.export_usd(rs, tmp_path / "seq.usda"))
    prim = stage.GetPrimAtPath("/Warpose")

    def at(name, t=None):
        a = prim.GetAttribute(f"warpose:{name}")
        assert a and a.IsCustom(), name
        return a.Get() if t is None else a.Get(t)

    for i, r in enumerate(rs):
        assert at("fitness", i) == pytest.approx(r.fitness)
        assert at("evals", i) == r.evals
        assert at("variant", i) == r.variant
        assert at("seed", i) == r.seed == i
        np.testing.assert_array_equal(np.array(at("genome", i)), r.genome)
        np.testing.assert_array_equal(np.array(at("jointPositions", i)), r.joint_positions)
    assert at("fitness") == pytest.approx(rs[0].fitness)  # the default value is frame 0
    assert prim.GetAttribute("warpose:fitness").GetTimeSamples() == [0.0, 1.0, 2.0]
    assert at("skeleton") == "spider"
    assert json.loads(at("skeletonDefinition")) == json.loads(json.dumps(rs[0].skeleton_def))
    assert list(at("linkNames")) == rs[0].link_names
    assert list(at("jointNames")) == rs[0].joint_names
    np.testing.assert_array_equal(np.array(at("usdJointOfResultJoint")), usd.result_joint_indices(rs[0]))
    assert at("format") == "warpose-usd/1"


def test_capsules_follow_links_with_usd_heights(tmp_path):
    """Capsule radius = link radius, height = length - 2 radius (caps excluded), centred on the link."""
    rs = humanoid_sequence(3)
    stage = open_stage(usd.export_usd(rs, tmp_path / "seq.usda"))
    for k, name in enumerate(rs[0].link_names):
        cap = UsdGeom.Capsule(stage.GetPrimAtPath(f"/Warpose/Capsules/{name}/{name}_capsule"))
        assert cap, name
        assert cap.GetAxisAttr().Get() == UsdGeom.Tokens.z
        for i, r in enumerate(rs):
            t = Usd.TimeCode(i)
            rad, h = cap.GetRadiusAttr().Get(t), cap.GetHeightAttr().Get(t)
            assert rad == pytest.approx(r.link_radius[k], abs=1e-12)
            assert h == pytest.approx(r.link_length[k] - 2 * r.link_radius[k], abs=1e-12)
            ext = np.array(cap.GetExtentAttr().Get(t))
            want = np.array(UsdGeom.Boundable.ComputeExtentFromPlugins(cap, t))
            np.testing.assert_allclose(ext, want, atol=1e-6)
            m = UsdGeom.XformCache(t).GetLocalToWorldTransform(cap.GetPrim())
            axis = quat_rotate(r.link_rotation[k], Z)
            np.testing.assert_allclose(m.ExtractTranslation(), r.link_origin[k] + axis * r.link_length[k] / 2, atol=ATOL)
            np.testing.assert_allclose(np.array(m.TransformDir(Gf.Vec3d(0, 0, 1))), axis, atol=1e-6)
        assert cap.GetRadiusAttr().GetTimeSamples() == [0.0, 1.0, 2.0]


def test_points_static_or_per_frame(tmp_path, spider_frames):
    rs, clouds = spider_frames
    stage = open_stage(usd.export_usd(rs, tmp_path / "per_frame.usda", points=clouds))
    pts = UsdGeom.Points(stage.GetPrimAtPath("/Warpose/Points"))
    assert pts and pts.GetPointsAttr().GetTimeSamples() == [0.0, 1.0, 2.0]
    for i, c in enumerate(clouds):
        got = np.array(pts.GetPointsAttr().Get(i))
        assert got.shape == c.shape  # sizes differ from frame to frame
        np.testing.assert_allclose(got, c, atol=1e-6)
        ext = np.array(pts.GetExtentAttr().Get(i))
        assert np.all(ext[0] <= c.min(0)) and np.all(ext[1] >= c.max(0))
    assert len(pts.GetWidthsAttr().Get()) == 1 and pts.GetWidthsInterpolation() == UsdGeom.Tokens.constant
    static = open_stage(usd.export_usd(rs, tmp_path / "static.usda", points=clouds[0]))
    sp = UsdGeom.Points(static.GetPrimAtPath("/Warpose/Points")).GetPointsAttr()
    assert sp.GetTimeSamples() == [] and len(sp.Get()) == len(clouds[0])
    with pytest.raises(InputError, match="2 clouds for 3 frames"):
        usd.export_usd(rs, tmp_path / "bad.usda", points=clouds[:2])


# --------------------------------------------------------------------------- files


@pytest.mark.parametrize("ext", [".usda", ".usdc", ".usd", ".usdz"])
def test_every_extension_writes_a_readable_stage(tmp_path, ext):
    rs = humanoid_sequence(2)
    out = usd.export_usd(rs, tmp_path / f"pose{ext}")
    assert out.is_file() and leftovers(tmp_path) == [f"pose{ext}"]
    head = out.read_bytes()[:8]
    if ext == ".usda":
        assert head.startswith(b"#usda")
    elif ext in (".usdc", ".usd"):
        assert head.startswith(b"PXR-USDC")
    else:
        names = zipfile.ZipFile(out).namelist()
        assert names == ["pose.usdc"]
    mode = out.stat().st_mode & 0o777
    assert mode == 0o666 & ~_umask()  # the usual mode of a new file, not mkstemp's 0600
    q = skel_query(open_stage(out))
    pos, _ = world_joints(q, 1)
    np.testing.assert_allclose(pos[usd.result_joint_indices(rs[1])], rs[1].joint_positions, atol=ATOL)


def _umask() -> int:
    m = os.umask(0o022)
    os.umask(m)
    return m


def test_unknown_extension_and_bad_options_are_refused(tmp_path):
    r = humanoid_sequence(1)[0]
    with pytest.raises(OptionError, match="extension"):
        usd.export_usd(r, tmp_path / "pose.obj")
    with pytest.raises(OptionError, match="fps"):
        usd.export_usd(r, tmp_path / "pose.usda", fps=0)
    assert leftovers(tmp_path) == []


def test_failing_export_leaves_nothing_behind(tmp_path, monkeypatch):
    """Bad input, a failing write or a failing rename: no file at the target, no temporary file."""
    rs = humanoid_sequence(2)
    target = tmp_path / "out.usda"
    with pytest.raises(InputError):
        usd.export_usd([], target)
    other = load_skeleton("spider")
    with pytest.raises(InputError, match="links differ"):
        usd.export_usd([rs[0], make_result(other, other.rest_genome())], target)
    assert leftovers(tmp_path) == []

    def boom(*a, **k):
        raise OSError("disk full")

    with monkeypatch.context() as m:
        m.setattr(usd.os, "replace", boom)
        with pytest.raises(OSError, match="disk full"):
            usd.export_usd(rs, target)
    assert leftovers(tmp_path) == []

    from pxr import UsdUtils

    with monkeypatch.context() as m:
        m.setattr(UsdUtils, "CreateNewUsdzPackage", lambda *a: False)
        with pytest.raises(OSError, match="usdz"):
            usd.export_usd(rs, tmp_path / "out.usdz")
    assert leftovers(tmp_path) == []

    target.write_text("keep me")  # an existing file survives a failed export untouched
    with monkeypatch.context() as m:
        m.setattr(usd.os, "replace", boom)
        with pytest.raises(OSError):
            usd.export_usd(rs, target)
    assert target.read_text() == "keep me" and leftovers(tmp_path) == ["out.usda"]


def test_results_without_skeleton_def_need_a_skeleton_unless_preset(tmp_path, rng):
    skel = load_skeleton("humanoid")
    r = make_result(skel, skel.random_genomes(rng, 1)[0], skeleton_def={})
    out = usd.export_usd(r, tmp_path / "preset.usda")  # a preset name is enough
    pos, _ = world_joints(skel_query(open_stage(out)), 0)
    np.testing.assert_allclose(pos[usd.result_joint_indices(r)], r.joint_positions, atol=ATOL)
    r.skeleton = "my-robot"
    with pytest.raises(InputError, match="skeleton="):
        usd.export_usd(r, tmp_path / "custom.usda")
    out = usd.export_usd(r, tmp_path / "custom.usda", skeleton=skel)
    stage = open_stage(out)
    sdef = stage.GetPrimAtPath("/Warpose").GetAttribute("warpose:skeletonDefinition").Get()
    assert json.loads(sdef)["name"] == "humanoid"  # recorded from the skeleton given


def test_export_results_loads_json_results_and_clouds(tmp_path, spider_frames):
    """The CLI helper: result JSON files (frames in order) and one cloud file per frame."""
    rs, clouds = spider_frames
    paths, cpaths = [], []
    for i, (r, c) in enumerate(zip(rs, clouds)):
        paths.append(r.save(tmp_path / f"r{i}.json"))
        np.save(tmp_path / f"c{i}.npy", c)
        cpaths.append(tmp_path / f"c{i}.npy")
    out = usd.export_results(paths, tmp_path / "out" / "seq.usdc", points_paths=cpaths, fps=12)
    stage = open_stage(out)
    assert stage.GetTimeCodesPerSecond() == 12 and stage.GetEndTimeCode() == 2
    q = skel_query(stage)
    for i, r in enumerate(rs):
        pos, _ = world_joints(q, i)
        np.testing.assert_allclose(pos[usd.result_joint_indices(r)], r.joint_positions, atol=ATOL)
    assert len(UsdGeom.Points(stage.GetPrimAtPath("/Warpose/Points")).GetPointsAttr().Get(2)) == len(clouds[2])
    with pytest.raises(InputError, match="2 cloud files for 3 results"):
        usd.export_results(paths, tmp_path / "x.usda", points_paths=cpaths[:2])
    with pytest.raises(InputError, match="not found"):
        usd.export_results([tmp_path / "missing.json"], tmp_path / "x.usda")
    assert not (tmp_path / "x.usda").exists()


def test_without_usd_core_export_says_what_to_install(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pxr", None)  # makes ``from pxr import ...`` fail
    with pytest.raises(usd.UsdUnavailableError, match="usd-core") as e:
        usd.export_usd(humanoid_sequence(1), tmp_path / "x.usda")
    assert isinstance(e.value, ImportError)
    assert leftovers(tmp_path) == []
