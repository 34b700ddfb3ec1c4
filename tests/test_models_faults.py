"""Model import faults (issue 22): URDF, MJCF and UsdSkel files that crashed, hung or passed
silently are refused with one line naming the element (SkeletonError; on the command line
``warpose: error: ...``, exit 2, nothing written); a prismatic joint with lower == upper is fixed
at that value; a mesh path leaving the model's folder is a warning naming it.

Every bad file is built here, small; each case runs through ``import_model`` and through
``warpose skeleton import`` in a subprocess (a few also through ``infer --skeleton`` and
``synth --model``)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("trimesh")
pytest.importorskip("mujoco")
pytest.importorskip("scipy")

from faultkit import api_refuses, files_under, one_line_error, warpose_cli  # noqa: E402

from warpose.errors import SkeletonError, WarposeWarning  # noqa: E402
from warpose.models import import_model  # noqa: E402
from warpose.models.tree import Body, Geometry, Joint, KinematicModel, build_skeleton  # noqa: E402

BOX = '<visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual>'
LONG = '<visual><origin xyz="0 0 0.15"/><geometry><box size="0.05 0.05 0.3"/></geometry></visual>'


def urdf(links: dict, joints: list, name="r") -> str:
    """A URDF: links {name: inner xml}, joints [(name, type, parent, child, extra xml)]."""
    out = [f'<robot name="{name}">'] + [f'<link name="{n}">{x}</link>' for n, x in links.items()]
    for jn, t, par, chi, extra in joints:
        out.append(f'<joint name="{jn}" type="{t}"><parent link="{par}"/><child link="{chi}"/>{extra}</joint>')
    return "".join(out + ["</robot>"])


def chain(n: int, geometry: str = "", xyz: str = "0 0 0.05") -> str:
    """A URDF chain of n links joined by revolute joints (each link ``geometry``)."""
    links = {f"l{i}": geometry for i in range(n)}
    joints = [(f"j{i}", "revolute", f"l{i}", f"l{i + 1}",
               f'<origin xyz="{xyz}"/><axis xyz="0 1 0"/><limit lower="-1" upper="1"/>') for i in range(n - 1)]
    return urdf(links, joints, "chain")


def bad_obj(tmp_path: Path, value: str) -> str:
    (tmp_path / f"{value}.obj").write_text(f"v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv {value} 0 0.1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    return f"{value}.obj"


def mjcf(child_pos="0 0 0.2", joint_attrs="") -> str:
    return ('<mujoco model="m"><worldbody><body name="torso"><freejoint/><geom type="box" size="0.1 0.1 0.1"/>'
            f'<body name="arm" pos="{child_pos}"><joint name="elbow" type="hinge" axis="0 1 0" {joint_attrs}/>'
            '<geom type="box" size="0.05 0.05 0.1" pos="0 0 0.1"/></body></body></worldbody></mujoco>')


# --------------------------------------------------------------------------- UsdSkel stages


def usd_stage(path: Path, *, mpu=0.01, rest=None, bind=None, points=None, face_fix=None, n_joints=None):
    """A two-joint character in centimetres (hips, hips/spine) with a box skinned to each; the
    keywords replace one piece: ``rest``/``bind`` (lists of Gf.Matrix4d), ``points``,
    ``face_fix`` ({position: vertex index} in faceVertexIndices); ``n_joints`` makes a flat skeleton of that many joints (no mesh)."""
    from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, "Z")
    UsdGeom.SetStageMetersPerUnit(stage, mpu)
    root = UsdSkel.Root.Define(stage, "/Char")
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, "/Char/Skel")
    if n_joints is not None:
        names = ["r"] + [f"r/c{i}" for i in range(n_joints - 1)]
        skel.CreateJointsAttr(Vt.TokenArray(names))
        m = [Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, 0, 1))] * n_joints
        skel.CreateRestTransformsAttr(Vt.Matrix4dArray(m))
        skel.CreateBindTransformsAttr(Vt.Matrix4dArray(m))
        stage.Save()
        return
    skel.CreateJointsAttr(Vt.TokenArray(["hips", "hips/spine"]))
    local = [Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, 0, 100)), Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, 0, 10))]
    world = [local[0], local[1] * local[0]]
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray(rest if rest is not None else local))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray(bind if bind is not None else world))
    pts, faces, counts, idx = [], [], [], []
    for j, (lo, hi) in enumerate([((-10, -8, 90), (10, 8, 110)), ((-6, -5, 110), (6, 5, 160))]):
        n = len(pts)
        pts += [[lo[0] if x == 0 else hi[0], lo[1] if y == 0 else hi[1], lo[2] if z == 0 else hi[2]]
                for x in (0, 1) for y in (0, 1) for z in (0, 1)]
        for q in [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]:
            faces += [n + i for i in q]
            counts.append(4)
        idx += [j] * 8
    if points is not None:
        pts = points
    for k, v in (face_fix or {}).items():
        faces[k] = v
    mesh = UsdGeom.Mesh.Define(stage, "/Char/Body")
    mesh.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, p)) for p in pts]))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray(counts))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(faces))
    b = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    b.CreateSkeletonRel().SetTargets([skel.GetPath()])
    b.CreateJointIndicesPrimvar(False, 1).Set(Vt.IntArray(idx))
    b.CreateJointWeightsPrimvar(False, 1).Set(Vt.FloatArray([1.0] * len(idx)))
    UsdSkel.BindingAPI.Apply(root.GetPrim()).CreateSkeletonRel().SetTargets([skel.GetPath()])
    stage.Save()


def _nan_matrix():
    from pxr import Gf

    m = Gf.Matrix4d(1)
    m.SetTranslate(Gf.Vec3d(float("nan"), 0, 10))
    return m


def _singular_matrix():
    from pxr import Gf

    return Gf.Matrix4d(0.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 100, 1)


# --------------------------------------------------------------------------- the cases


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def case_files(tmp_path: Path, case: str) -> tuple[Path, list]:
    """The bad model file of a case and what its one-line refusal must name."""
    if case == "urdf nan mesh vertices":
        fn = bad_obj(tmp_path, "nan")
        return _write(tmp_path, "r.urdf", urdf({"a": f'<visual><geometry><mesh filename="{fn}"/></geometry></visual>'}, [])), \
            ["link 'a'", "nan.obj", "not finite"]
    if case == "urdf inf mesh vertices":
        fn = bad_obj(tmp_path, "inf")
        body = f'<visual><geometry><mesh filename="{fn}"/></geometry></visual>'
        return _write(tmp_path, "r.urdf", urdf({"a": BOX, "b": body}, [("j", "revolute", "a", "b", '<limit lower="-1" upper="1"/>')])), \
            ["link 'b'", "inf.obj", "not finite"]
    if case == "urdf cycle beside the tree":
        return _write(tmp_path, "r.urdf", urdf({"a": BOX, "b": BOX, "c": BOX, "d": BOX}, [
            ("j1", "revolute", "a", "b", '<limit lower="-1" upper="1"/>'), ("j2", "fixed", "c", "d", ""),
            ("j3", "fixed", "d", "c", "")])), ["cycle", "'j2'", "'j3'", "c -> d -> c"]
    if case == "urdf 1001-link chain":
        return _write(tmp_path, "r.urdf", chain(1001)), ["more than 1000", "link"]
    if case == "urdf 100000-link chain":
        return _write(tmp_path, "r.urdf", chain(100_000, BOX)), ["more than 1000", "link"]
    if case == "urdf 999-link chain with boxes":  # deeper than Python's recursion limit, more links than 1000
        return _write(tmp_path, "r.urdf", chain(999, BOX)), ["1000"]
    if case == "mjcf nan position":
        return _write(tmp_path, "m.xml", mjcf(child_pos="nan 0 0.2")), ["body 'arm'", "not finite"]
    if case == "mjcf range 1 -1":
        return _write(tmp_path, "m.xml", mjcf(joint_attrs='range="1 -1"')), ["joint 'elbow'", 'range="1 -1"']
    if case == "mjcf range nan 1":
        return _write(tmp_path, "m.xml", mjcf(joint_attrs='range="nan 1"')), ["joint 'elbow'", 'range="nan 1"']
    p = tmp_path / "c.usda"
    if case == "usd nan rest transform":
        from pxr import Gf

        usd_stage(p, rest=[Gf.Matrix4d(1), _nan_matrix()])
        return p, ["restTransforms", "hips/spine", "not finite"]
    if case == "usd singular bind transform":
        from pxr import Gf

        usd_stage(p, bind=[Gf.Matrix4d(1), _singular_matrix()])
        return p, ["bindTransforms", "hips/spine", "singular"]
    if case == "usd nan metersPerUnit":
        usd_stage(p, mpu=float("nan"))
        return p, ["metersPerUnit", "nan"]
    if case == "usd negative metersPerUnit":
        usd_stage(p, mpu=-1.0)
        return p, ["metersPerUnit", "-1", "mirror"]
    if case == "usd zero metersPerUnit":
        usd_stage(p, mpu=0.0)
        return p, ["metersPerUnit", "0"]
    if case == "usd face index out of range":
        usd_stage(p, face_fix={5: 99})
        return p, ["mesh /Char/Body", "faceVertexIndices", "99", "16 points"]
    if case == "usd nan points":
        pts = [[0, 0, 100]] * 15 + [[float("nan"), 0, 120]]
        usd_stage(p, points=pts)
        return p, ["mesh /Char/Body", "1 of its 16 points", "not finite"]
    if case == "usd 100000 joints":
        usd_stage(p, n_joints=100_000)
        return p, ["100000 joints", "1000"]
    raise KeyError(case)


CASES = ["urdf nan mesh vertices", "urdf inf mesh vertices", "urdf cycle beside the tree", "urdf 1001-link chain",
         "urdf 100000-link chain", "urdf 999-link chain with boxes", "mjcf nan position", "mjcf range 1 -1",
         "mjcf range nan 1"]
USD_CASES = ["usd nan rest transform", "usd singular bind transform", "usd nan metersPerUnit",
             "usd negative metersPerUnit", "usd zero metersPerUnit", "usd face index out of range", "usd nan points",
             "usd 100000 joints"]


def _cases():
    out = [pytest.param(c, id=c.replace(" ", "-")) for c in CASES]
    usd = pytest.mark.skipif(__import__("importlib").util.find_spec("pxr") is None, reason="needs usd-core")
    return out + [pytest.param(c, id=c.replace(" ", "-"), marks=usd) for c in USD_CASES]


@pytest.mark.parametrize("case", _cases())
def test_bad_model_is_refused_by_the_api_naming_the_element(tmp_path, case, monkeypatch):
    """import_model raises SkeletonError (a WarposeError), one line naming the file and the
    element at fault; the files of more than 1000 links are counted, not fitted (no capsule is
    fitted before the refusal: bounded work, not a time limit)."""
    import warpose.models.tree as tree

    fitted = []
    real_fit = tree.fit_link
    monkeypatch.setattr(tree, "fit_link", lambda *a, **k: fitted.append(1) or real_fit(*a, **k))
    p, names = case_files(tmp_path, case)
    msg = api_refuses(SkeletonError, import_model, p, names=[str(p), *names])
    assert "\n" not in msg
    if "1001" in case or "100000" in case:
        assert fitted == [], f"{case}: {len(fitted)} capsules fitted before the refusal"


@pytest.mark.parametrize("case", _cases())
def test_bad_model_is_refused_by_skeleton_import_with_one_line(tmp_path, case):
    """``warpose skeleton import BAD --out s.json --report r.json``: exit 2, stderr one line naming
    the element (MuJoCo's own warnings and MUJOCO_LOG.TXT kept out), no file written anywhere."""
    p, names = case_files(tmp_path, case)
    out, cwd = tmp_path / "out", tmp_path / "cwd"
    out.mkdir()
    cwd.mkdir()
    r = warpose_cli("skeleton", "import", p, "--out", out / "s.json", "--report", out / "r.json", cwd=cwd, timeout=120)
    one_line_error(r, [p.name, *names])  # refused at once, not after minutes of fitting: the API test counts the fits
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert files_under(out) == [] and files_under(cwd) == []


@pytest.mark.parametrize("case", ["urdf nan mesh vertices", "urdf cycle beside the tree", "mjcf range 1 -1",
                                  "urdf 100000-link chain"])
def test_bad_model_is_refused_by_infer_and_synth(tmp_path, case):
    """``infer --skeleton BAD`` and ``synth --model BAD`` refuse the same file with the same line
    and write nothing."""
    p, names = case_files(tmp_path, case)
    cloud = tmp_path / "x.xyz"
    cloud.write_text("0 0 1\n0.1 0 1\n0 0.1 1\n")
    r = warpose_cli("infer", cloud, "--skeleton", p, "--out", tmp_path / "res", "--device", "cpu", timeout=120)
    one_line_error(r, [p.name, *names])
    r = warpose_cli("synth", "--model", p, "--render", "mesh", "-n", "1", "--out", tmp_path / "data", "--device", "cpu",
                    timeout=120)
    one_line_error(r, [p.name, *names])
    assert files_under(tmp_path / "res") == [] and files_under(tmp_path / "data") == []


# --------------------------------------------------------------------------- choices that import


@pytest.mark.in_subprocess  # deeper than the recursion limit: should a reader recurse, not in the pytest process
def test_a_chain_deeper_than_the_recursion_limit_imports(tmp_path):
    """999 links, the joints at one point and one capsule at the end: 1000 skeleton links, read
    and built without recursion (it was a RecursionError in the URDF reader's visit)."""
    links = {f"l{i}": "" for i in range(998)}
    links["l998"] = '<visual><origin xyz="0 0 0.1"/><geometry><cylinder radius="0.02" length="0.1"/></geometry></visual>'
    joints = [(f"j{i}", "revolute", f"l{i}", f"l{i + 1}", '<axis xyz="0 1 0"/><limit lower="-1" upper="1"/>')
              for i in range(998)]
    p = _write(tmp_path, "deep.urdf", urdf(links, joints))
    mm = import_model(p)
    assert mm.skeleton.n_links == 1000 and mm.skeleton.dof_count == 6 + 998
    assert len(mm.model.bodies) == 999


def test_more_links_than_the_limit_stop_the_build_before_fitting(tmp_path, monkeypatch):
    """A model whose bodies and joints make more than 1000 links is refused before the first
    capsule is fitted (counted from the tree)."""
    import warpose.models.tree as tree

    calls = []
    monkeypatch.setattr(tree, "fit_link", lambda *a, **k: calls.append(1) / 0)
    monkeypatch.setattr(tree, "fit_surface", lambda *a, **k: calls.append(1) / 0)
    p = _write(tmp_path, "r.urdf", chain(600, BOX))
    api_refuses(SkeletonError, import_model, p, names=["600 bodies", "at least", "1000", "before fitting"])
    assert calls == []


@pytest.mark.parametrize("lo,hi", [(0.1, 0.1), (0.0, 0.0), (-0.05, -0.05), (0.1, 0.2)])
def test_prismatic_lower_equal_upper_is_a_fixed_joint(tmp_path, rng, lo, hi):
    """lower == upper (the documented choice): the joint is fixed at that value (no DOF) and the
    child body sits there for every genome; a range above 0 (lower > 0) works as any other.
    Both were AssertionErrors in models/tree.py."""
    p = _write(tmp_path, "slide.urdf", urdf({"a": BOX, "b": LONG}, [
        ("rail", "prismatic", "a", "b", f'<origin xyz="0 0 0.2"/><axis xyz="0 0 1"/><limit lower="{lo}" upper="{hi}"/>')]))
    mm = import_model(p)
    slots = mm.joint_slots["rail"]
    assert len(slots) == 1 and slots[0][1:] == (lo, hi)
    assert (slots[0][0] < 0) == (lo == hi)  # fixed: no genome slot
    assert mm.skeleton.dof_count == 6 + (0 if lo == hi else 1)
    for g in mm.skeleton.random_genomes(rng, 4):
        g[0:3], g[3:7] = 0.0, [0, 0, 0, 1]
        q = lo if lo == hi else lo + (hi - lo) * g[slots[0][0]]
        pos, rot = mm.body_poses(g)
        # 1e-8 m: the frame is reached through the fitted capsules' fixed offsets (float rounding)
        np.testing.assert_allclose(pos[1], [0, 0, 0.2 + q], atol=1e-8)
        np.testing.assert_allclose(rot[1], np.eye(3), atol=1e-9)


def test_revolute_lower_equal_upper_is_fixed_at_that_angle(tmp_path, rng):
    """The same choice for a revolute joint: no DOF, the child turned by that angle for every genome."""
    from warpose.models.urdf import rpy_matrix

    p = _write(tmp_path, "knee.urdf", urdf({"a": BOX, "b": LONG}, [
        ("knee", "revolute", "a", "b", '<origin xyz="0 0 0.2"/><axis xyz="0 1 0"/><limit lower="0.3" upper="0.3"/>')]))
    mm = import_model(p)
    assert mm.skeleton.dof_count == 6 and mm.joint_slots["knee"][0][0] < 0
    for g in mm.skeleton.random_genomes(rng, 3):
        g[0:3], g[3:7] = 0.0, [0, 0, 0, 1]
        pos, rot = mm.body_poses(g)
        np.testing.assert_allclose(pos[1], [0, 0, 0.2], atol=1e-7)
        np.testing.assert_allclose(rot[1], rpy_matrix(0, 0.3, 0), atol=1e-7)


def test_mjcf_unlimited_joint_with_range_stays_the_files_choice(tmp_path):
    """limited="false" with a range is MuJoCo's explicit unlimited joint: imported as a full turn,
    not refused (only a range MuJoCo silently ignores is)."""
    p = _write(tmp_path, "m.xml", mjcf(joint_attrs='limited="false" range="-1 1"'))
    lo, hi = import_model(p).joint_slots["elbow"][0][1:]
    assert np.degrees(hi - lo) == pytest.approx(2 * 179.999)
    p2 = _write(tmp_path, "m2.xml", mjcf(joint_attrs='range="-30 45"'))
    lo, hi = import_model(p2).joint_slots["elbow"][0][1:]
    assert (np.degrees(lo), np.degrees(hi)) == (pytest.approx(-30), pytest.approx(45))


def test_a_tree_with_nan_numbers_is_refused_before_building(tmp_path):
    """build_skeleton checks the model itself (any reader): a NaN joint anchor, a face naming a
    vertex the mesh lacks, never an AssertionError or IndexError."""
    def model(anchor=(0, 0, 0.2), faces=((0, 1, 2),)):
        v = np.array([[0, 0, 0.2], [0.1, 0, 0.2], [0, 0.1, 0.3], [0, 0, 0.4]], float)
        geo = Geometry([(v, np.array(faces))], [], ["box of b"])
        j = Joint("knee", "hinge", np.array(anchor, float), np.array([0, 1.0, 0]), (-1.0, 1.0))
        return KinematicModel("m", [Body("a", -1, np.zeros(3), np.eye(3)),
                                    Body("b", 0, np.array([0, 0, 0.2]), np.eye(3), [j], geo)], source="m.test")
    api_refuses(SkeletonError, build_skeleton, model(anchor=(np.nan, 0, 0.2)), names=["m.test", "body 'b'", "joint 'knee'",
                                                                                       "not finite"])
    api_refuses(SkeletonError, build_skeleton, model(faces=((0, 1, 7),)), names=["body 'b'", "box of b", "vertex 7", "4 vertices"])
    build_skeleton(model())  # the good one builds


# --------------------------------------------------------------------------- mesh paths (security 6)


def _escaping_urdf(tmp_path: Path) -> tuple[Path, Path]:
    import trimesh

    outside = tmp_path / "elsewhere" / "secret.stl"
    outside.parent.mkdir()
    trimesh.creation.box(extents=[0.05, 0.05, 0.05]).export(outside)
    model = tmp_path / "robot" / "urdf"
    model.mkdir(parents=True)
    p = _write(model, "r.urdf", urdf({"a": '<visual><geometry><mesh filename="../../elsewhere/secret.stl"/></geometry></visual>'}, []))
    return p, outside


def test_a_mesh_outside_the_models_folder_is_a_warning_naming_it(tmp_path):
    """``../../elsewhere/secret.stl`` is read (meshes beside a model's folder are common) but
    reported: a WarposeWarning naming the file name and the path read."""
    p, outside = _escaping_urdf(tmp_path)
    with pytest.warns(WarposeWarning) as rec:
        import_model(p, max_ratio=1.45)
    msg = " ".join(str(w.message) for w in rec)
    assert "../../elsewhere/secret.stl" in msg and str(outside.resolve()) in msg and "outside the model's folder" in msg
    # meshes inside the folder (and package:// below a parent named after the package) say nothing
    import trimesh

    pkg = tmp_path / "mybot"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    trimesh.creation.box(extents=[0.05, 0.05, 0.05]).export(pkg / "meshes" / "m.stl")
    ok = _write(pkg / "urdf", "ok.urdf", urdf({"a": '<visual><geometry><mesh filename="package://mybot/meshes/m.stl"/></geometry></visual>'}, []))
    with warnings.catch_warnings():
        warnings.simplefilter("error", WarposeWarning)
        import_model(ok)


def test_the_command_line_prints_the_mesh_warning_as_one_line(tmp_path):
    p, outside = _escaping_urdf(tmp_path)
    out = tmp_path / "s.json"
    r = warpose_cli("skeleton", "import", p, "--out", out, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "warning" in ln.lower()]
    assert len(lines) == 1 and lines[0].startswith("warpose: warning: "), r.stderr
    assert "../../elsewhere/secret.stl" in lines[0] and str(outside.resolve()) in lines[0]
    assert out.is_file()
