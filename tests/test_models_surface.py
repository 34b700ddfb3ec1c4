"""Capsules fitted to the surface of a link's mesh (models/surface.py), the import's report of
each body's surface distance with its warnings, and poses drawn free of self-intersection link
by link (skel/sampling.py) for synth."""

from __future__ import annotations

import json

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")
pytest.importorskip("scipy")

from faultkit import warpose_cli  # noqa: E402

from warpose.camera import Intrinsics  # noqa: E402
from warpose.errors import OptionError  # noqa: E402
from warpose.geometry64 import collision_pairs_hit  # noqa: E402
from warpose.models import import_model, surface_warnings  # noqa: E402
from warpose.models.fit import CapsuleFit, fit_link  # noqa: E402
from warpose.models.surface import fit_surface, surface_distance, surface_samples, surface_stats  # noqa: E402
from warpose.skel.sampling import FreePoses, draw_free_genome  # noqa: E402
from warpose.skeleton import skeleton_from_dict  # noqa: E402
from warpose.synth import random_scene, write_dataset  # noqa: E402

SMALL = Intrinsics.from_fov(160, 120, 57.0, 48.0)

URDF = """<?xml version="1.0"?>
<robot name="boxes">
  <link name="base"><visual><geometry><box size="0.40 0.40 0.12"/></geometry></visual></link>
  <link name="arm"><visual><origin xyz="0 0 0.2"/><geometry><box size="0.08 0.08 0.4"/></geometry></visual></link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="arm"/><origin xyz="0 0 0.06"/>
    <axis xyz="0 1 0"/><limit lower="-1.0" upper="1.0" effort="1" velocity="1"/>
  </joint>
</robot>
"""


@pytest.fixture
def boxes(tmp_path):
    p = tmp_path / "boxes.urdf"
    p.write_text(URDF)
    return p


def _box(extents, rng=None):
    m = trimesh.creation.box(extents=extents)
    if rng is not None:
        m.apply_transform(trimesh.transformations.random_rotation_matrix(rng.random(3)))
        m.apply_translation(rng.normal(size=3))
    return m


# --------------------------------------------------------------------------- the surface fit


@pytest.mark.parametrize("extents", [[0.1, 0.1, 0.1], [0.3, 0.1, 0.1]])
def test_surface_fit_of_a_box_is_three_times_closer_than_the_covering_capsule(extents):
    """The issue's must-show: a box's surface lies on average at least 3x nearer the capsules
    fitted to it than the least-volume covering capsule (the import's fit until now)."""
    m = _box(extents, np.random.default_rng(4))
    s = surface_samples([(m.vertices, m.faces)])
    caps, means = fit_surface(s)
    cover = fit_link(m.vertices).capsules
    fitted, covering = surface_stats(s, caps)[0], surface_stats(s, cover)[0]
    assert 3.0 * fitted <= covering, (fitted, covering)
    assert 1 <= len(caps) <= 3 and len(means) >= 1
    # each further capsule kept lowered the mean by the stated gain (25 %)
    for a, b in zip(means[: len(caps) - 1], means[1: len(caps)]):
        assert b <= 0.75 * a


def test_surface_samples_weigh_area_and_do_not_depend_on_the_mesh_order(rng):
    """The samples' weights add up to the mesh's area; the same triangles in another order, and
    with their corners in another order, give the same points."""
    m = _box([0.3, 0.2, 0.1])
    s = surface_samples([(m.vertices, m.faces)])
    assert s.weights.sum() == pytest.approx(m.area, rel=1e-9)
    perm = rng.permutation(len(m.faces))
    f2 = np.roll(m.faces[perm], 1, axis=1)
    s2 = surface_samples([(m.vertices, f2)])
    key = lambda p: p[np.lexsort(np.round(p, 9).T[::-1])]  # noqa: E731
    np.testing.assert_allclose(key(s.points), key(s2.points), atol=1e-12)
    # two meshes of one link in either order: the same capsules, bit for bit (so every process
    # importing a model gets the same skeleton, and synth the same poses)
    b = _box([0.1, 0.2, 0.07])
    b.apply_translation([0.1, 0.1, 0.0])
    one = fit_surface(surface_samples([(m.vertices, m.faces), (b.vertices, b.faces)], max_points=300))[0]
    two = fit_surface(surface_samples([(b.vertices, b.faces[::-1]), (m.vertices, m.faces[perm])], max_points=300))[0]
    assert [(c.a.tolist(), c.b.tolist(), c.radius) for c in one] == [(c.a.tolist(), c.b.tolist(), c.radius) for c in two]


def test_a_cylinder_keeps_its_covering_capsule_and_one_capsule_is_kept_without_gain():
    """A round link (a cylinder) is fitted by one capsule within a millimetre of its surface;
    ``max_capsules=1`` gives one capsule, a gain no second capsule reaches gives one too."""
    m = trimesh.creation.cylinder(radius=0.05, height=0.4, sections=48)
    s = surface_samples([(m.vertices, m.faces)])
    caps, _ = fit_surface(s)
    assert len(caps) == 1 and surface_stats(s, caps)[0] < 2e-3
    box = _box([0.3, 0.1, 0.1])
    sb = surface_samples([(box.vertices, box.faces)])
    assert len(fit_surface(sb, max_capsules=1)[0]) == 1
    assert len(fit_surface(sb, gain=0.99)[0]) == 1
    assert len(fit_surface(sb)[0]) > 1


def test_an_l_shaped_link_gets_several_capsules_near_its_surface():
    a = _box([0.4, 0.05, 0.05])
    a.apply_translation([0.2, 0, 0])
    b = _box([0.05, 0.05, 0.4])
    b.apply_translation([0.4, 0, 0.2])
    s = surface_samples([(a.vertices, a.faces), (b.vertices, b.faces)])
    caps, _ = fit_surface(s)
    cover = fit_link(np.vstack([a.vertices, b.vertices])).capsules
    assert len(caps) >= 2
    assert surface_stats(s, caps)[0] < 0.5 * surface_stats(s, cover)[0]
    assert surface_stats(s, caps)[0] < 5e-3


# --------------------------------------------------------------------------- the import


def test_imported_links_hold_their_fitted_capsules_rigidly(boxes, rng):
    """Every fitted capsule of a body is one capsule link of the skeleton (a fixed chain of them):
    at rest the links are the fitted capsules, and posed they move with the body's frame."""
    mm = import_model(boxes)
    s = mm.skeleton
    ix = {n: k for k, n in enumerate(s.link_names)}
    pose = s.pose(mm.rest)
    a, b = pose.segments()
    for body, row in zip(mm.model.bodies, mm.report):
        if row.fit is None:
            continue
        assert row.fit.method == "surface" and len(row.links) == len(row.fit.capsules) >= 1
        got = sorted((tuple(np.round(np.sort([a[ix[n]], b[ix[n]]], axis=0).ravel(), 6)), round(float(pose.radius[ix[n]]), 6))
                     for n in row.links)
        want = sorted((tuple(np.round(np.sort([c.a, c.b], axis=0).ravel(), 6)), round(c.radius, 6)) for c in row.fit.capsules)
        assert got == want, body.name
    # posed: each mesh vertex keeps its distance to the capsules (rigid in the body's frame)
    rest_meshes = mm.posed_meshes(mm.rest)
    g = s.random_genomes(rng, 1)[0]
    pose = s.pose(g)
    a, b = pose.segments()
    meshes = mm.posed_meshes(g)
    for bi, row in enumerate(mm.report):
        if row.fit is None:
            continue
        caps = [CapsuleFit(a[ix[n]], b[ix[n]], float(pose.radius[ix[n]])) for n in row.links]
        np.testing.assert_allclose(surface_distance(meshes[bi][0], caps),
                                   surface_distance(rest_meshes[bi][0], row.fit.capsules), atol=1e-6)


def test_report_gives_each_body_its_surface_distance_and_worst_point(boxes, tmp_path):
    """The report (--report) holds each fitted body's mean surface distance, its worst distance
    and where that is (a point of the mesh at that distance from its capsules); the surface
    fit's figures are below the covering fit's."""
    rows = {}
    for fit in ("cover", "surface"):
        out = tmp_path / f"{fit}.json"
        p = warpose_cli("skeleton", "import", boxes, "--fit", fit, "--report", out)
        assert p.returncode == 0, p.stderr
        rep = json.loads(out.read_text())
        rows[fit] = {r["body"]: r for r in rep["bodies"]}
        assert "surface distance mean" in p.stdout
    mm = import_model(boxes)
    for r in mm.fit_table():
        caps = [c for c in next(x for x in mm.report if x.body == r["body"]).fit.capsules]
        d = surface_distance(np.array([r["worst_point"]]), caps)[0]
        assert d == pytest.approx(r["worst_surface_distance"], abs=1e-9)
        assert r["mean_surface_distance"] <= r["worst_surface_distance"]
    for body in ("base", "arm"):
        s, c = rows["surface"][body], rows["cover"][body]
        assert s["fit"] == "surface" and c["fit"] == "cover"
        assert s["mean_surface_distance"] < c["mean_surface_distance"]
        assert len(s["worst_point"]) == 3


def test_bodies_above_a_centimetre_are_warned_one_line_each(boxes):
    """The covering capsule of the flat 40 x 40 x 12 cm base lies centimetres off its surface:
    the import warns in one line naming the body and its figures; the surface fit brings it
    under 1 cm (no warning)."""
    p = warpose_cli("skeleton", "import", boxes, "--fit", "cover")
    assert p.returncode == 0, p.stderr
    warn = [ln for ln in p.stderr.splitlines() if ln.startswith("warpose: warning: ")]
    assert any("body 'base'" in ln and "mm from its" in ln and "above 10 mm" in ln for ln in warn), p.stderr
    assert len(warn) == len({ln.split("body ")[1].split(":")[0] for ln in warn})  # one line per body
    mm = import_model(boxes, fit="cover")
    assert len(surface_warnings(mm)) == len(warn)
    assert surface_warnings(mm, limit=1.0) == []
    p = warpose_cli("skeleton", "import", boxes)
    assert p.returncode == 0 and "warpose: warning:" not in p.stderr, p.stderr


def test_bad_fit_options_are_refused(boxes):
    for kw in ({"fit": "hull"}, {"max_capsules": 0}, {"gain": 1.0}, {"gain": -0.1}):
        with pytest.raises(OptionError):
            import_model(boxes, **kw)
    p = warpose_cli("skeleton", "import", boxes, "--gain", "2")
    assert p.returncode == 2 and p.stderr.strip().splitlines()[-1].startswith("warpose: error: gain")


# --------------------------------------------------------------------------- poses free of self-intersection


def _coil(n=14):
    """A chain of n balls (0.3 m, radius fraction 1) on two full-turn joints each: about 4 % of
    whole random poses are free of self-intersection."""
    links = [{"name": f"l{i}", "parent": "root" if i == 0 else f"l{i - 1}", "length": 0.3, "radius": 1.0,
              "direction": [0, 0, 1], "rotation": [{"axis": [1, 0, 0], "range": [-175, 175]},
                                                   {"axis": [0, 1, 0], "range": [-175, 175]}]} for i in range(n)]
    return skeleton_from_dict({"name": "coil", "links": links})


def test_link_by_link_draws_are_free_of_self_intersection_and_deterministic():
    skel = _coil()
    whole = skel.random_genomes(np.random.default_rng(0), 500)
    assert collision_pairs_hit(skel, skel.pose(whole)).any(axis=1).mean() > 0.8
    total = 0
    for seed in range(4):
        g, counts = draw_free_genome(skel, np.random.default_rng(seed), root_pos=[0, 2, 0])
        assert g is not None and not collision_pairs_hit(skel, skel.pose(g)).any()
        np.testing.assert_array_equal(g[:3], [0, 2, 0])
        g2, counts2 = draw_free_genome(skel, np.random.default_rng(seed), root_pos=[0, 2, 0])
        np.testing.assert_array_equal(g, g2)
        assert counts == counts2
        total += counts.rejected_draws
    assert total > 0  # link draws were refused along the way, and counted


def test_a_skeleton_whose_fixed_links_meet_gives_no_pose():
    skel = skeleton_from_dict({"name": "stuck", "links": [
        {"name": "a", "parent": "root", "length": 1.0, "radius": 0.2, "direction": [0, 0, 1]},
        {"name": "b", "parent": "a", "length": 0.15, "radius": 0.01, "direction": [1, 0, 0]},
        {"name": "c", "parent": "b", "length": 1.0, "radius": 0.2, "direction": [0, 0, -1]},
        {"name": "d", "parent": "c", "length": 0.2, "radius": 0.5, "rotation": [{"axis": [1, 0, 0], "range": [-90, 90]}]},
    ]})
    g, counts = draw_free_genome(skel, np.random.default_rng(0))
    assert g is None


def test_random_scene_says_how_many_poses_it_rejected():
    """sampler="auto" draws whole poses as before (the same scene as "pose"); "links" draws link
    by link; both say what they refused (Scene.rejected, write_dataset's stats)."""
    skel = _coil()
    a = random_scene(skel, np.random.default_rng(3), intrinsics=SMALL, device="cpu", sampler="pose")
    b = random_scene(skel, np.random.default_rng(3), intrinsics=SMALL, device="cpu")
    np.testing.assert_array_equal(a.genome, b.genome)
    assert a.rejected["collision"] == a.tries - 1 - a.rejected["frame"] - a.rejected["points"]
    c = random_scene(skel, np.random.default_rng(3), intrinsics=SMALL, device="cpu", sampler="links")
    assert not collision_pairs_hit(skel, c.pose).any()
    assert set(c.rejected) == {"collision", "frame", "points", "link_draws"}
    poses = FreePoses(skel, "auto")
    rng = np.random.default_rng(0)
    while not poses.by_links:
        poses.draw(rng, np.zeros(3))
    assert poses.rejected["collision"] == 64
    with pytest.raises(OptionError):
        FreePoses(skel, "best")


def test_synth_cli_reports_rejected_poses(tmp_path):
    skel = tmp_path / "coil.json"
    skel.write_text(json.dumps({"name": "coil", "links": [
        {"name": f"l{i}", "parent": "root" if i == 0 else f"l{i - 1}", "length": 0.3, "radius": 1.0,
         "rotation": [{"axis": [1, 0, 0], "range": [-175, 175]}, {"axis": [0, 1, 0], "range": [-175, 175]}]}
        for i in range(14)]}))
    intr = tmp_path / "small.json"
    intr.write_text(json.dumps(SMALL.to_dict()))
    stats: dict = {}
    write_dataset(str(skel), 2, tmp_path / "api", seed=1, intrinsics=SMALL, device="cpu", sampler="links", stats=stats)
    assert stats["images"] == 2 and stats["poses"] >= 2 and stats["link_draws"] > 0
    p = warpose_cli("synth", "--skeleton", skel, "-n", 2, "--out", tmp_path / "ds", "--seed", 1, "--device", "cpu",
                    "--intrinsics", intr, "--sampler", "links", "--json")
    assert p.returncode == 0, p.stderr
    drawn = json.loads(p.stdout)["drawn"]
    assert drawn == stats
    assert f"rejected {stats['collision']} intersecting" in p.stderr
    assert f"{stats['link_draws']} draws of one link" in p.stderr
