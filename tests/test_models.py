"""URDF and MJCF import, capsule fitting, bad model files, the mesh-rendered data set.

Hand-written models with known answers: DOF counts and limits, rest joint positions and body
placements against an independent URDF forward kinematics and against MuJoCo's own."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")
mujoco = pytest.importorskip("mujoco")

from warpose.errors import SkeletonError  # noqa: E402
from warpose.models import import_model  # noqa: E402
from warpose.models.fit import fit_capsule, fit_link  # noqa: E402
from warpose.models.tree import matrix_from_quat, quat_from_matrix  # noqa: E402
from warpose.models.urdf import rpy_matrix  # noqa: E402
from warpose.skeleton import load_skeleton, quat_from_axis_angle, quat_mul  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent

URDF = """<?xml version="1.0"?>
<robot name="arm">
  <link name="base"><visual><geometry><box size="0.2 0.2 0.1"/></geometry></visual></link>
  <link name="upper">
    <visual><origin xyz="0 0 0.15"/><geometry><cylinder radius="0.04" length="0.3"/></geometry></visual>
  </link>
  <link name="fore"><visual><origin xyz="0.05 0 0.1" rpy="0 0.3 0"/><geometry><box size="0.06 0.05 0.22"/></geometry></visual></link>
  <link name="slider"><visual><geometry><sphere radius="0.03"/></geometry></visual></link>
  <link name="tool"><visual><origin xyz="0 0 0.02"/><geometry><mesh filename="tool.stl" scale="1 1 2"/></geometry></visual></link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="upper"/><origin xyz="0 0 0.05" rpy="0 0 0.5"/>
    <axis xyz="0 0 1"/><limit lower="-1.0" upper="2.0" effort="1" velocity="1"/>
  </joint>
  <joint name="elbow" type="continuous">
    <parent link="upper"/><child link="fore"/><origin xyz="0 0 0.3" rpy="0.2 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <joint name="extend" type="prismatic">
    <parent link="fore"/><child link="slider"/><origin xyz="0.1 0 0.2"/><axis xyz="1 0 1"/>
    <limit lower="-0.05" upper="0.1" effort="1" velocity="1"/>
  </joint>
  <joint name="mount" type="fixed">
    <parent link="slider"/><child link="tool"/><origin xyz="0 0 0.05"/>
  </joint>
</robot>
"""

MJCF = """<mujoco model="toy">
  <compiler angle="degree"/>
  <default>
    <joint limited="true" range="-45 45"/>
    <default class="wide"><joint range="-90 120"/></default>
  </default>
  <worldbody>
    <geom type="plane" size="1 1 0.1"/>
    <body name="torso" pos="0 0 1" euler="0 0 20">
      <freejoint/>
      <geom type="capsule" fromto="0 0 -0.2 0 0 0.2" size="0.1"/>
      <body name="arm" pos="0.15 0 0.15" euler="0 0 30">
        <joint name="shoulder" type="ball" range="0 60"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.04"/>
        <body name="forearm" pos="0.3 0 0">
          <joint name="elbow" type="hinge" axis="0 1 0" class="wide"/>
          <joint name="twist" type="hinge" axis="1 0 0" pos="0.02 0 0"/>
          <geom type="box" size="0.12 0.03 0.03" pos="0.12 0 0"/>
          <body name="hand" pos="0.25 0 0">
            <joint name="slide" type="slide" axis="1 0 0" range="-0.02 0.05"/>
            <geom type="sphere" size="0.04"/>
          </body>
        </body>
      </body>
      <body name="leg" pos="0 0.1 -0.25">
        <joint name="hip" type="hinge" axis="1 0 0" ref="10"/>
        <geom type="ellipsoid" size="0.05 0.05 0.2" pos="0 0 -0.2"/>
        <body name="foot" pos="0 0 -0.4"><geom type="box" size="0.05 0.1 0.02"/></body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture
def urdf_file(tmp_path):
    tool = trimesh.creation.box(extents=[0.04, 0.04, 0.03])
    tool.export(tmp_path / "tool.stl")
    p = tmp_path / "arm.urdf"
    p.write_text(URDF)
    return p


@pytest.fixture
def mjcf_file(tmp_path):
    p = tmp_path / "toy.xml"
    p.write_text(MJCF)
    return p


def _axis_angle_matrix(axis, angle):
    return matrix_from_quat(quat_from_axis_angle(np.asarray(axis, float), angle))


def _urdf_fk(q: dict, root_pos, root_rot):
    """Body frames of URDF above for joint values q (an independent float64 chain)."""
    def T(R, t):
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = R, t
        return m

    base = T(root_rot, root_pos)
    upper = base @ T(rpy_matrix(0, 0, 0.5), [0, 0, 0.05]) @ T(_axis_angle_matrix([0, 0, 1], q["shoulder"]), [0, 0, 0])
    fore = upper @ T(rpy_matrix(0.2, 0, 0), [0, 0, 0.3]) @ T(_axis_angle_matrix([0, 1, 0], q["elbow"]), [0, 0, 0])
    ax = np.array([1.0, 0, 1]) / math.sqrt(2)
    slider = fore @ T(np.eye(3), [0.1, 0, 0.2]) @ T(np.eye(3), ax * q["extend"])
    return {"base": base, "upper": upper, "fore": fore, "slider": slider}


def _genome_for(mm, values: dict, rng):
    """A random genome and the joint values it means (angles [rad], lengths [m])."""
    g = mm.skeleton.random_genomes(rng, 1)[0]
    out = {}
    for name, slots in mm.joint_slots.items():
        vals = []
        for slot, lo, hi in slots:
            vals.append(lo + (hi - lo) * g[slot])
        out[name] = vals
    return g, out


# --------------------------------------------------------------------------- URDF


def test_urdf_dofs_limits_and_rest_joints(urdf_file):
    """Revolute and continuous joints are rotation DOFs with their limits (a full turn for the
    continuous one), the prismatic one a length DOF, the fixed one folds into its parent; the
    joints sit where the file puts them at rest."""
    mm = import_model(urdf_file)
    s = mm.skeleton
    assert s.dof_count == 6 + 3
    assert [b.name for b in mm.model.bodies] == ["base", "upper", "fore", "slider"]  # tool folded
    assert s.root == "base"
    by = {l.name: l for l in s.links}
    sh = by["shoulder"]
    assert len(sh.rotation) == 1 and sh.length == (0.0, 0.0)
    ang = 2 * math.atan2(np.linalg.norm(quat_mul(np.array(sh.rotation[0].lower) * [-1, -1, -1, 1], sh.rotation[0].upper)[:3]),
                         quat_mul(np.array(sh.rotation[0].lower) * [-1, -1, -1, 1], sh.rotation[0].upper)[3])
    assert ang == pytest.approx(3.0, abs=1e-9)  # [-1, 2] rad
    assert mm.joint_slots["shoulder"][0][1:] == (-1.0, 2.0)
    lo, hi = mm.joint_slots["elbow"][0][1:]
    assert math.degrees(hi - lo) == pytest.approx(2 * 179.999)
    assert by["extend"].length == (0.0, pytest.approx(0.15))
    assert mm.joint_slots["extend"][0][1:] == (-0.05, 0.1)
    # rest joint positions: shoulder, elbow, slider anchor
    rest = s.pose(mm.rest)
    ix = {n: k for k, n in enumerate(s.link_names)}
    np.testing.assert_allclose(rest.origin[ix["shoulder"]], [0, 0, 0.05], atol=1e-6)
    np.testing.assert_allclose(rest.origin[ix["elbow"]], [0, 0, 0.35], atol=1e-6)
    ref = _urdf_fk({"shoulder": 0, "elbow": 0, "extend": 0}, np.zeros(3), np.eye(3))
    np.testing.assert_allclose(rest.end[ix["extend"]], ref["slider"][:3, 3], atol=1e-6)


def test_urdf_body_frames_follow_any_genome(urdf_file, rng):
    """For random genomes every body's frame equals an independent URDF chain's at the joint
    values the genome means."""
    mm = import_model(urdf_file)
    names = [b.name for b in mm.model.bodies]
    for _ in range(5):
        g, q = _genome_for(mm, {}, rng)
        pos, rot = mm.body_poses(g)
        ref = _urdf_fk({k: v[0] for k, v in q.items()}, g[0:3], matrix_from_quat(g[3:7] / np.linalg.norm(g[3:7])))
        for b, n in enumerate(names):
            np.testing.assert_allclose(pos[b], ref[n][:3, 3], atol=1e-6)
            np.testing.assert_allclose(rot[b], ref[n][:3, :3], atol=1e-6)


def test_urdf_capsules_cover_their_meshes(urdf_file):
    """The cylinder is used as it is (a capsule of its radius through its axis); with
    ``fit="cover"`` the fitted capsules cover every vertex of their link's geometry."""
    mm = import_model(urdf_file, fit="cover")
    s = mm.skeleton
    pose = s.pose(mm.rest)
    a, b = pose.segments()
    ix = {n: k for k, n in enumerate(s.link_names)}
    k = ix["upper"]
    assert pose.radius[k] == pytest.approx(0.04)
    np.testing.assert_allclose(sorted([a[k][2], b[k][2]]), [0.05, 0.35], atol=1e-6)
    for body, row in zip(mm.model.bodies, mm.fit_table()):
        v = body.geometry.vertices()
        if not len(v):
            continue
        caps = [ix[n] for n in row["links"]][-row["fitted_capsules"]:]
        d = np.min([_seg_dist(v, a[c], b[c]) - pose.radius[c] for c in caps], axis=0)
        assert d.max() < 1e-7, body.name


def _seg_dist(p, a, b):
    d = b - a
    n2 = d @ d
    t = np.zeros(len(p)) if n2 < 1e-30 else np.clip((p - a) @ d / n2, 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * d), axis=1)


# --------------------------------------------------------------------------- MJCF


def _mj_qpos(m, mm, g, q):
    """MuJoCo qpos of a genome: the root's free joint, hinge and slide values, ball quaternions."""
    qpos = m.qpos0.copy()
    qpos[0:3] = g[0:3]
    rq = g[3:7] / np.linalg.norm(g[3:7])
    torso_rest = quat_from_matrix(mm.model.bodies[0].rot)
    w = quat_mul(rq, torso_rest)
    qpos[3:7] = [w[3], w[0], w[1], w[2]]
    for j in range(1, m.njnt):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        adr = m.jnt_qposadr[j]
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
            a = q[name]
            lq = quat_mul(quat_mul(quat_from_axis_angle([1, 0, 0], a[0]), quat_from_axis_angle([0, 1, 0], a[1])),
                          quat_from_axis_angle([0, 0, 1], a[2]))
            qpos[adr:adr + 4] = [lq[3], lq[0], lq[1], lq[2]]
        else:
            qpos[adr] = m.qpos0[adr] + q[name][0]
    return qpos


def test_mjcf_dofs_limits_and_rest_joints_match_mujoco(mjcf_file):
    """MuJoCo's compiler reads the file (degrees, defaults, classes, ref): hinge, ball, slide and
    free joints give 6 + 3 + 2 + 1 + 1 DOFs with the compiled ranges (relative to ref); the
    joints sit at MuJoCo's own anchors at rest, to 1e-6 m."""
    mm = import_model(mjcf_file)
    s = mm.skeleton
    assert s.dof_count == 6 + 3 + 2 + 1 + 1
    assert [b.name for b in mm.model.bodies] == ["torso", "arm", "forearm", "hand", "leg"]  # foot welded
    el = mm.joint_slots["elbow"][0]
    assert (math.degrees(el[1]), math.degrees(el[2])) == (pytest.approx(-90), pytest.approx(120))
    hip = mm.joint_slots["hip"][0]
    assert (math.degrees(hip[1]), math.degrees(hip[2])) == (pytest.approx(-55), pytest.approx(35))  # ref 10
    ball = mm.joint_slots["shoulder"]
    assert [round(math.degrees(x[2]), 6) for x in ball] == [60, 60, 60]
    assert mm.joint_slots["slide"][0][1:] == (pytest.approx(-0.02), pytest.approx(0.05))

    m = mujoco.MjModel.from_xml_path(str(mjcf_file))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    torso = d.xpos[1].copy()
    rest = s.pose(mm.rest)
    ix = {n: k for k, n in enumerate(s.link_names)}
    for name in ("shoulder", "elbow", "twist", "hip"):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        np.testing.assert_allclose(rest.origin[ix[name]], d.xanchor[j] - torso, atol=1e-6)


def test_mjcf_bodies_follow_mujoco_forward_kinematics(mjcf_file, rng):
    """For random genomes every body's position and orientation equal MuJoCo's forward
    kinematics at the qpos the genome means, to 1e-6 m (the root, a ball, two hinges about
    different anchors, a slide, a hinge with a ref)."""
    mm = import_model(mjcf_file)
    m = mujoco.MjModel.from_xml_path(str(mjcf_file))
    d = mujoco.MjData(m)
    names = [b.name for b in mm.model.bodies]
    for _ in range(6):
        g, q = _genome_for(mm, {}, rng)
        g[0:3] = rng.normal(size=3)
        d.qpos[:] = _mj_qpos(m, mm, g, q)
        mujoco.mj_kinematics(m, d)
        pos, rot = mm.body_poses(g)
        for b, n in enumerate(names):
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)
            np.testing.assert_allclose(pos[b], d.xpos[i], atol=1e-6)
            np.testing.assert_allclose(rot[b], d.xmat[i].reshape(3, 3), atol=1e-6)


def test_mjcf_capsule_geoms_are_used_as_they_are(mjcf_file):
    """The torso's capsule geom is a link of exactly its radius and segment."""
    mm = import_model(mjcf_file)
    s = mm.skeleton
    pose = s.pose(mm.rest)
    ix = {n: k for k, n in enumerate(s.link_names)}
    k = ix["torso.capsule"]
    a, b = pose.segments()
    assert pose.radius[k] == pytest.approx(0.1)
    np.testing.assert_allclose(sorted([a[k][2], b[k][2]]), [-0.2, 0.2], atol=1e-6)
    row = {r["body"]: r for r in mm.fit_table()}
    assert row["torso"]["exact_capsules"] == 1 and row["torso"]["fitted_capsules"] == 0
    assert row["leg"]["fitted_capsules"] >= 1  # the ellipsoid and the welded foot's box, fitted


def test_load_skeleton_dispatches_on_model_extensions(urdf_file, mjcf_file):
    """--skeleton (load_skeleton) takes .urdf and MJCF .xml files directly, and the skeleton
    round-trips through its file format (exclusions included)."""
    from warpose.skeleton import skeleton_from_dict

    for f in (urdf_file, mjcf_file):
        s = load_skeleton(str(f))
        assert s.dof_count == import_model(f).skeleton.dof_count
        again = skeleton_from_dict(json.loads(json.dumps(s.to_dict())))
        assert again.link_names == s.link_names and again.dof_count == s.dof_count
        assert again.exclude_pairs == s.exclude_pairs
        np.testing.assert_array_equal(again.table.pairs, s.table.pairs)
        g = s.random_genomes(np.random.default_rng(0), 3)
        np.testing.assert_allclose(again.pose(g).joints(), s.pose(g).joints(), atol=1e-9)


def test_widening_bounds(urdf_file):
    """widen_length and widen_radius turn fixed lengths and radii into ranges by that fraction."""
    mm = import_model(urdf_file, widen_length=0.1, widen_radius=0.2)
    by = {l.name: l for l in mm.skeleton.links}
    lo, hi = by["upper"].length
    assert hi / lo == pytest.approx(1.1 / 0.9)
    r = by["upper"].radius
    assert r[1] / r[0] == pytest.approx(1.2 / 0.8)
    assert mm.skeleton.dof_count > import_model(urdf_file).skeleton.dof_count


# --------------------------------------------------------------------------- fitting


def test_fit_cylinder_gives_back_axis_and_radius(rng):
    """A cylinder mesh (radius 4 cm, 0.5 m long, turned and moved at random) gives back its axis
    and radius to 1 % and a capsule covering it."""
    for _ in range(3):
        m = trimesh.creation.cylinder(radius=0.04, height=0.5, sections=64)
        R = trimesh.transformations.random_rotation_matrix(rng.random(3))
        m.apply_transform(R)
        m.apply_translation(rng.normal(size=3))
        c = fit_capsule(m.vertices)
        assert abs(abs(c.axis @ R[:3, 2]) - 1.0) < 1e-4  # within 1 % of a radian: far better
        assert c.radius == pytest.approx(0.04, rel=0.01)
        assert c.covers(m.vertices)


def test_fit_sphere_and_volume_ratio():
    """A sphere mesh gives a sphere capsule; the volume ratio is capsule over hull."""
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    f = fit_link(m.vertices)
    c = f.capsules[0]
    assert np.linalg.norm(c.b - c.a) < 1e-3 and c.radius == pytest.approx(0.1, rel=1e-3)
    assert f.ratio == pytest.approx(c.volume / m.convex_hull.volume)
    assert 1.0 <= f.ratio < 1.05 and not f.split


def test_fit_splits_a_bent_link():
    """An L-shaped link fits one capsule badly and is split in two smaller capsules that
    together cover it."""
    a = trimesh.creation.box(extents=[0.4, 0.05, 0.05])
    a.apply_translation([0.2, 0, 0])
    b = trimesh.creation.box(extents=[0.05, 0.05, 0.4])
    b.apply_translation([0.4, 0, 0.2])
    v = np.vstack([a.vertices, b.vertices])
    f = fit_link(v)
    assert f.single_ratio > 1.5 and f.split
    assert f.volume < 0.5 * fit_capsule(v).volume
    d = np.min([_seg_dist(v, c.a, c.b) - c.radius for c in f.capsules], axis=0)
    assert d.max() < 1e-9


# --------------------------------------------------------------------------- bad files


BAD_URDF = {
    "missing mesh": ("""<robot name="r"><link name="a"><visual><geometry><mesh filename="nope.stl"/></geometry></visual></link></robot>""",
                     ["link 'a'", "nope.stl", "not found"]),
    "unknown joint type": ("""<robot name="r"><link name="a"/><link name="b"/>
        <joint name="j" type="screw"><parent link="a"/><child link="b"/></joint></robot>""",
                           ["joint 'j'", "unknown joint type 'screw'"]),
    "cycle": ("""<robot name="r"><link name="a"/><link name="b"/>
        <joint name="j1" type="fixed"><parent link="a"/><child link="b"/></joint>
        <joint name="j2" type="fixed"><parent link="b"/><child link="a"/></joint></robot>""",
              ["cycle", "a -> b -> a"]),
    "second parent": ("""<robot name="r"><link name="a"/><link name="b"/><link name="c"/>
        <joint name="j1" type="fixed"><parent link="a"/><child link="c"/></joint>
        <joint name="j2" type="fixed"><parent link="b"/><child link="c"/></joint></robot>""",
                      ["joint 'j2'", "link 'c' is already the child of joint 'j1'"]),
    "no limits": ("""<robot name="r"><link name="a"/><link name="b"/>
        <joint name="knee" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/></joint></robot>""",
                  ["joint 'knee'", "needs <limit"]),
    "prismatic no limits": ("""<robot name="r"><link name="a"/><link name="b"/>
        <joint name="rail" type="prismatic"><parent link="a"/><child link="b"/></joint></robot>""",
                            ["joint 'rail'", "needs <limit"]),
}


BAD_MJCF = {
    "missing mesh": ("""<mujoco><asset><mesh name="m" file="nope.stl"/></asset><worldbody>
        <body name="b"><freejoint/><geom type="mesh" mesh="m"/></body></worldbody></mujoco>""", ["nope.stl"]),
    "unknown joint type": ("""<mujoco><worldbody><body name="b"><freejoint/><geom size="0.1"/>
        <body name="c"><joint name="j" type="screw"/><geom size="0.1"/></body></body></worldbody></mujoco>""",
                           ["screw"]),
    "slide without range": ("""<mujoco><worldbody><body name="b"><freejoint/><geom size="0.1"/>
        <body name="c"><joint name="rail" type="slide"/><geom size="0.1"/></body></body></worldbody></mujoco>""",
                            ["joint 'rail'", "needs a range"]),
    "free joint below the root": ("""<mujoco><worldbody><body name="b"><freejoint/><geom size="0.1"/>
        <body name="c"><freejoint name="loose"/><geom size="0.1"/></body></body></worldbody></mujoco>""",
                                  ["free joint", "'c'"]),
}


BAD_MODELS = [("bad.urdf", BAD_URDF, case) for case in sorted(BAD_URDF)] + \
    [("bad.xml", BAD_MJCF, case) for case in sorted(BAD_MJCF)]


@pytest.mark.parametrize("name,table,case", BAD_MODELS, ids=[f"{n}-{c}" for n, _, c in BAD_MODELS])
def test_a_bad_urdf_or_mjcf_is_refused_with_one_line_naming_the_element(tmp_path, name, table, case):
    text, parts = table[case]
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(SkeletonError) as e:
        import_model(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg
    for part in parts:
        assert part in msg, (part, msg)


def test_cli_refuses_a_bad_model_with_exit_2(tmp_path):
    p = tmp_path / "bad.urdf"
    p.write_text(BAD_URDF["no limits"][0])
    r = subprocess.run([sys.executable, "-m", "warpose", "skeleton", "import", str(p), "--out", str(tmp_path / "s.json")],
                       capture_output=True, text=True, cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 2
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("warpose: error:") and "joint 'knee'" in lines[0]
    assert not (tmp_path / "s.json").exists()


def test_missing_models_extra_names_the_install(monkeypatch, urdf_file):
    """Without the models extra the error is one line naming pip install 'warpose[models]'."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda n, *a: None if n == "trimesh" else real(n, *a))
    with pytest.raises(SkeletonError, match=r"pip install 'warpose\[models\]'"):
        import_model(urdf_file, max_ratio=1.4)  # not the cached import


# --------------------------------------------------------------------------- CLI and data sets


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "warpose", *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"})


def test_skeleton_import_writes_a_skeleton_file(tmp_path, mjcf_file):
    out = tmp_path / "toy.json"
    rep = tmp_path / "fit.json"
    r = _cli("skeleton", "import", mjcf_file, "--out", out, "--report", rep, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = load_skeleton(out)
    assert s.dof_count == 13
    report = json.loads(rep.read_text())
    assert {b["body"] for b in report["bodies"]} == {"torso", "arm", "forearm", "hand", "leg"}
    assert "capsule fit per body" in r.stdout


def test_mesh_rendered_dataset_infers_and_evaluates(tmp_path, urdf_file):
    """warpose synth --model --render mesh writes the data-set format: truth joints per frame,
    depth and cloud; warpose infer (skeleton from the URDF) and warpose eval run on it; the
    cloud's points lie on the posed link meshes."""
    data = tmp_path / "data"
    r = _cli("synth", "--model", urdf_file, "--render", "mesh", "-n", "2", "--out", data, "--device", "cpu",
             "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    from warpose.synth import load_truth

    mm = import_model(urdf_file)
    t = load_truth(data / "0001_truth.json")
    np.testing.assert_allclose(t.joint_positions, mm.skeleton.pose(t.genome).joints(), atol=1e-6)
    pts = t.load_points()
    meshes = mm.posed_meshes(t.genome)
    verts = np.vstack([trimesh.Trimesh(v, f).sample(4000, seed=0) for v, f in meshes if len(f)])
    from scipy.spatial import cKDTree

    d, _ = cKDTree(verts).query(pts)
    assert np.median(d) < 0.01  # on the meshes (sampled every few mm), not on capsules
    res = tmp_path / "res"
    r = _cli("infer", data / "0000_cloud.ply", data / "0001_cloud.ply", "--skeleton", urdf_file, "--budget", "2e6",
             "--device", "cpu", "--out", res, "--no-picture", "--no-usd", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = _cli("eval", res, "--data", data, "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)["metrics"]
    assert m["Joint"]["mean"] > 0 and math.isfinite(m["Joint"]["mean"])


def test_render_mesh_needs_a_model(tmp_path):
    r = _cli("synth", "--render", "mesh", "-n", "1", "--out", tmp_path / "d", cwd=tmp_path)
    assert r.returncode == 2 and "--render mesh needs --model" in r.stderr


def test_collision_pairs_of_an_imported_model(mjcf_file):
    """Radius-0 offsets are never in a collision pair; capsules of joined bodies (a body and its
    parent, two children of one body) are excluded; capsules of bodies apart are tested."""
    mm = import_model(mjcf_file)
    s = mm.skeleton
    names = s.link_names
    pairs = {frozenset((names[i], names[j])) for i, j in s.table.pairs}
    lines = {l.name for l in s.links if l.radius[1] == 0}
    assert not any(p & lines for p in pairs)
    caps = {r["body"]: r["links"] for r in mm.fit_table()}
    def tested(a, b):
        return any(frozenset((x, y)) in pairs for x in caps[a] for y in caps[b])
    assert not tested("torso", "arm") and not tested("arm", "forearm") and not tested("arm", "leg")
    assert tested("torso", "hand") and tested("forearm", "leg")
    assert all(len(p) == 2 for p in s.exclude_pairs)
