"""The skeleton file format (JSON and TOML), its validation rules, presets, round trips, the
linear variant and the depth-first link order."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from warpose.errors import SkeletonError
from warpose.skeleton import PRESETS, load_skeleton, skeleton_from_dict


def _arm() -> dict:
    return {
        "name": "arm",
        "root": "base",
        "epsilon": 0.25,
        "links": [
            {"name": "upper", "parent": "base", "length": [0.25, 0.35], "radius": [0.2, 0.4],
             "direction": [0, 0, 1],
             "rotation": [{"axis": [1, 0, 0], "range": [-90, 90]},
                          {"lower": [0, 0, 0, 1], "upper": [0, 0, 0.7071068, 0.7071068]}]},
            {"name": "fore", "parent": "upper", "length": [0.2, 0.3], "radius": [0.1, 0.3], "attach": 0.9,
             "rotation": [{"axis": [0, 1, 0], "range": [0, 150]}]},
            {"name": "hand", "parent": "fore", "length": 0.1, "radius": [0.5, 0.5]},
        ],
    }


ARM_TOML = """
name = "arm"
root = "base"
epsilon = 0.25

[[links]]
name = "upper"
parent = "base"
length = [0.25, 0.35]
radius = [0.2, 0.4]
direction = [0, 0, 1]
rotation = [
  { axis = [1, 0, 0], range = [-90, 90] },
  { lower = [0, 0, 0, 1], upper = [0, 0, 0.7071068, 0.7071068] },
]

[[links]]
name = "fore"
parent = "upper"
length = [0.2, 0.3]
radius = [0.1, 0.3]
attach = 0.9
rotation = [{ axis = [0, 1, 0], range = [0, 150] }]

[[links]]
name = "hand"
parent = "fore"
length = 0.1
radius = [0.5, 0.5]
"""


def _same_skeleton(a, b):
    assert a.link_names == b.link_names
    assert a.n_genome == b.n_genome and a.root == b.root and a.epsilon == b.epsilon
    ta, tb = a.table, b.table
    for f in ("parent", "len_slot", "rad_slot", "rot_start", "rot_slot", "node_start", "subtree_end", "slot_node", "pairs"):
        np.testing.assert_array_equal(getattr(ta, f), getattr(tb, f), err_msg=f)
    for f in ("attach", "len_lo", "len_hi", "rad_lo", "rad_hi", "rot_q_lo", "rot_axis", "rot_angle"):
        np.testing.assert_allclose(getattr(ta, f), getattr(tb, f), atol=1e-7, err_msg=f)
    g = a.random_genomes(np.random.default_rng(0), 5, np.zeros((1, 3)))
    np.testing.assert_allclose(a.pose(g).joints(), b.pose(g).joints(), atol=1e-9)


# ---------------------------------------------------------------------------------------------
# loading


def test_json_file_loads(tmp_path):
    """A skeleton written as a JSON file loads with its links, bounds and genome size."""
    p = tmp_path / "arm.json"
    p.write_text(json.dumps(_arm()))
    s = load_skeleton(p)
    assert s.name == "arm" and s.root == "base" and s.epsilon == 0.25
    assert s.link_names == ["upper", "fore", "hand"]
    # upper: length, radius, 2 rotations; fore: length, radius, 1 rotation; hand: none
    assert s.n_params == 7 and s.dof_count == 13
    assert s.links[2].length == (0.1, 0.1)  # a single number is a fixed bound
    assert s.links[1].attach == 0.9
    assert load_skeleton(str(p)).link_names == s.link_names


def test_toml_file_loads_like_the_json(tmp_path):
    """The same skeleton as a TOML file loads to the same skeleton as the JSON file."""
    pj = tmp_path / "arm.json"
    pj.write_text(json.dumps(_arm()))
    pt = tmp_path / "arm.toml"
    pt.write_text(ARM_TOML)
    _same_skeleton(load_skeleton(pt), load_skeleton(pj))


@pytest.mark.parametrize("name", PRESETS)
def test_presets_load(name):
    """Each preset loads by name."""
    s = load_skeleton(name)
    assert s.name == name and s.n_links > 0


def test_unknown_preset_raises():
    """An unknown preset name raises SkeletonError naming it and the presets."""
    with pytest.raises(SkeletonError, match="unknown skeleton 'octopus'") as e:
        load_skeleton("octopus")
    assert "spider" in str(e.value) and "humanoid" in str(e.value)


def test_missing_file_raises(tmp_path):
    """A .json path that does not exist raises SkeletonError (not FileNotFoundError)."""
    with pytest.raises(SkeletonError, match="not found"):
        load_skeleton(tmp_path / "nope.json")


def test_invalid_json_file_raises(tmp_path):
    """A .json file that is not valid JSON raises SkeletonError saying so."""
    p = tmp_path / "bad.json"
    p.write_text('{"name": "x", "links": [')
    with pytest.raises(SkeletonError, match="not valid JSON"):
        load_skeleton(p)


def test_invalid_toml_file_raises(tmp_path):
    """A .toml file that is not valid TOML raises SkeletonError saying so."""
    p = tmp_path / "bad.toml"
    p.write_text('name = "x"\n[[links]\nname = ')
    with pytest.raises(SkeletonError, match="not valid TOML"):
        load_skeleton(p)


def test_binary_file_raises(tmp_path):
    """A file that is not UTF-8 text raises SkeletonError."""
    p = tmp_path / "bin.json"
    p.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(SkeletonError, match="UTF-8"):
        load_skeleton(p)


def test_folder_raises(tmp_path):
    """A folder given as the skeleton raises SkeletonError."""
    d = tmp_path / "dir.json"
    d.mkdir()
    with pytest.raises(SkeletonError, match="folder"):
        load_skeleton(d)


# ---------------------------------------------------------------------------------------------
# validation: each rule raises SkeletonError naming the link and the rule


def _broken(edit) -> dict:
    d = copy.deepcopy(_arm())
    edit(d)
    return d


def _raises(d, link, *words):
    with pytest.raises(SkeletonError) as e:
        skeleton_from_dict(d)
    msg = str(e.value)
    assert f"'{link}'" in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


def test_unknown_parent():
    """A parent that is neither a link nor the root is refused, naming the link and the parent."""
    d = _broken(lambda d: d["links"][1].update(parent="elbow"))
    _raises(d, "fore", "unknown parent", "'elbow'")


def test_cycle():
    """Links whose parents form a cycle (never reaching the root) are refused."""
    def edit(d):
        d["links"][0]["parent"] = "hand"  # upper -> hand -> fore -> upper
    _raises(_broken(edit), "upper", "cycle")


def test_own_parent_is_a_cycle():
    """A link that is its own parent is refused as a cycle."""
    _raises(_broken(lambda d: d["links"][2].update(parent="hand")), "hand", "cycle")


def test_more_than_one_root():
    """A link without a parent would be a second root: refused, naming the link."""
    d = _broken(lambda d: d["links"][1].pop("parent"))
    _raises(d, "fore", "no parent", "more than one root")


def test_lower_bound_above_upper():
    """A length, radius or rotation range whose lower bound is above its upper is refused."""
    _raises(_broken(lambda d: d["links"][0].update(length=[0.4, 0.3])), "upper", "'length'", "above upper")
    _raises(_broken(lambda d: d["links"][1].update(radius=[0.3, 0.1])), "fore", "'radius'", "above upper")
    d = _broken(lambda d: d["links"][1].update(rotation=[{"axis": [0, 1, 0], "range": [40, 10]}]))
    _raises(d, "fore", "rotation 0", "above upper")


def test_negative_length():
    """A negative length is refused."""
    _raises(_broken(lambda d: d["links"][2].update(length=[-0.1, 0.2])), "hand", "negative length")


@pytest.mark.parametrize("radius", [[-0.1, 0.5], [0.2, 1.5], [1.1, 1.2]])
def test_radius_fraction_outside_unit_interval(radius):
    """A radius fraction outside [0, 1] is refused."""
    _raises(_broken(lambda d: d["links"][0].update(radius=radius)), "upper", "radius fraction", "outside [0, 1]")


def test_non_unit_quaternion():
    """A rotation bound given as a quaternion that is not unit is refused."""
    def edit(d):
        d["links"][0]["rotation"][1]["upper"] = [0, 0, 1, 1]
    _raises(_broken(edit), "upper", "rotation 1 upper quaternion", "not a unit quaternion")


def test_zero_quaternion():
    """A zero quaternion is refused."""
    def edit(d):
        d["links"][0]["rotation"][1]["lower"] = [0, 0, 0, 0]
    _raises(_broken(edit), "upper", "rotation 1 lower quaternion", "zero quaternion")


def test_other_rules():
    """Duplicate names, a link named like the root, a zero direction, attach outside [0, 1],
    more than three rotations and a range of a full turn are each refused, naming the link."""
    _raises(_broken(lambda d: d["links"][2].update(name="fore")), "fore", "twice")
    _raises(_broken(lambda d: d["links"][2].update(name="base")), "base", "root")
    _raises(_broken(lambda d: d["links"][1].update(direction=[0, 0, 0])), "fore", "direction", "zero")
    _raises(_broken(lambda d: d["links"][1].update(attach=1.5)), "fore", "attach")
    rot4 = [{"axis": [1, 0, 0], "range": [0, 10]}] * 4
    _raises(_broken(lambda d: d["links"][1].update(rotation=rot4)), "fore", "at most 3")
    full = [{"axis": [1, 0, 0], "range": [-180, 180]}]
    _raises(_broken(lambda d: d["links"][1].update(rotation=full)), "fore", "360")
    _raises(_broken(lambda d: d["links"][1].pop("length")), "fore", "missing 'length'")


def test_structural_errors_raise_skeleton_error():
    """Not an object, no links, an empty link list, a bad epsilon: SkeletonError each."""
    for bad in ([], {"links": []}, {"name": "x"}, {"links": [{"name": "a", "parent": "root", "length": 1, "radius": 0}],
                                                    "epsilon": -1}, {"links": ["a"]}):
        with pytest.raises(SkeletonError):
            skeleton_from_dict(bad)


# ---------------------------------------------------------------------------------------------
# round trip, linear variant, link order


@pytest.mark.parametrize("name", ["arm", *PRESETS])
def test_to_dict_round_trip(name):
    """skeleton_from_dict(s.to_dict()) rebuilds the same skeleton (links, table, poses), and its
    to_dict is a fixed point."""
    s = skeleton_from_dict(_arm()) if name == "arm" else load_skeleton(name)
    d = s.to_dict()
    json.dumps(d)  # serialisable
    s2 = skeleton_from_dict(d)
    _same_skeleton(s, s2)
    d2 = s2.to_dict()
    assert [l["name"] for l in d2["links"]] == [l["name"] for l in d["links"]]
    for l1, l2 in zip(d["links"], d2["links"]):
        assert l1["parent"] == l2["parent"] and l1["length"] == l2["length"] and l1["radius"] == l2["radius"]
        for r1, r2 in zip(l1["rotation"], l2["rotation"]):
            np.testing.assert_allclose(r1["lower"], r2["lower"], atol=1e-12)
            np.testing.assert_allclose(r1["upper"], r2["upper"], atol=1e-12)


@pytest.mark.parametrize("name", PRESETS)
def test_linear_has_zero_radii(name):
    """linear() holds every radius at zero whatever the genome, and keeps the links, lengths,
    joints and genome layout (a volumetric population is a linear one too)."""
    s = load_skeleton(name)
    lin = s.linear()
    assert all(l.radius == (0.0, 0.0) for l in lin.links)
    assert np.all(lin.table.rad_lo == 0) and np.all(lin.table.rad_hi == 0)
    assert lin.link_names == s.link_names and lin.n_genome == s.n_genome
    g = s.random_genomes(np.random.default_rng(0), 10, np.zeros((1, 3)))
    p, pl = s.pose(g), lin.pose(g)
    assert np.all(pl.radius == 0.0)
    np.testing.assert_allclose(pl.length, p.length, atol=1e-12)
    np.testing.assert_allclose(pl.joints(), p.joints(), atol=1e-12)


def test_dfs_order_makes_every_subtree_contiguous():
    """Links listed in any order are stored depth first, parents first and children in file
    order, so every subtree (by parent links) is the contiguous range k:subtree_end[k]."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        n = int(rng.integers(1, 15))
        names = [f"n{i}" for i in range(n)]
        parents = ["root" if i == 0 or rng.random() < 0.3 else names[int(rng.integers(0, i))] for i in range(n)]
        links = [{"name": names[i], "parent": parents[i], "length": [0.1, 0.2], "radius": [0, 0.5]} for i in range(n)]
        order = rng.permutation(n)
        s = skeleton_from_dict({"links": [links[i] for i in order]})
        t = s.table
        stored = s.link_names
        for k in range(n):
            assert t.parent[k] < k  # parents first
            desc = {k}
            for j in range(n):  # transitive closure over parent links
                p = j
                while p >= 0:
                    if p == k:
                        desc.add(j)
                        break
                    p = t.parent[p]
            assert desc == set(range(k, t.subtree_end[k])), "subtree not contiguous"
            # the slots of the subtree are contiguous too
            lo, hi = t.node_start[k + 1], t.node_start[t.subtree_end[k] + 1]
            assert set(np.nonzero(np.isin(t.slot_node, [j + 1 for j in desc]))[0]) == set(range(lo, hi))
        # children in file order
        file_order = [links[i]["name"] for i in order]
        for k in range(-1, n):
            kids = [stored[j] for j in range(n) if t.parent[j] == k]
            assert kids == [x for x in file_order if x in kids]


# ---------------------------------------------------------------------------------------------
# hostile numbers and files


@pytest.mark.parametrize("where", ["epsilon", "length", "radius", "direction", "range", "quaternion"])
def test_integers_too_large_for_a_float_raise_skeleton_error(where):
    """JSON integers of any size (10**400) are refused as non-finite with SkeletonError, not an
    OverflowError from the float conversion."""
    huge = 10**400
    edits = {
        "epsilon": lambda d: d.update(epsilon=huge),
        "length": lambda d: d["links"][0].update(length=[0.1, huge]),
        "radius": lambda d: d["links"][0].update(radius=[0, huge]),
        "direction": lambda d: d["links"][0].update(direction=[huge, 0, 0]),
        "range": lambda d: d["links"][1].update(rotation=[{"axis": [0, 1, 0], "range": [0, huge]}]),
        "quaternion": lambda d: d["links"][0]["rotation"][1].update(upper=[0, 0, 0, huge]),
    }
    with pytest.raises(SkeletonError):
        skeleton_from_dict(_broken(edits[where]))


def test_huge_direction_and_axis_are_normalised_without_overflow():
    """Directions and rotation axes with components near the float limit are normalised to the
    right unit vectors (not to zero or NaN by an overflowing norm)."""
    def edit(d):
        d["links"][0]["direction"] = [1e308, 1e308, 0]
        d["links"][1]["rotation"] = [{"axis": [0, 1e308, 1e308], "range": [0, 90]}]
    s = skeleton_from_dict(_broken(edit))
    r = np.sqrt(0.5)
    np.testing.assert_allclose(s.links[0].direction, [r, r, 0], atol=1e-12)
    want = skeleton_from_dict(_broken(lambda d: d["links"][1].update(rotation=[{"axis": [0, 1, 1], "range": [0, 90]}])))
    np.testing.assert_allclose(s.links[1].rotation[0].upper, want.links[1].rotation[0].upper, atol=1e-12)


@pytest.mark.parametrize("suffix, text", [
    (".json", "1" * 5000),  # an integer beyond Python's 4300-digit conversion limit
    (".toml", "a = " + "1" * 5000),
], ids=["json-digits", "toml-digits"])
def test_pathological_files_raise_skeleton_error(tmp_path, suffix, text):
    """Files that make the JSON or TOML parser itself fail (integers beyond the digit limit)
    raise SkeletonError, not ValueError."""
    p = tmp_path / f"x{suffix}"
    p.write_text(text)
    with pytest.raises(SkeletonError, match="not valid"):
        load_skeleton(p)


@pytest.mark.in_subprocess  # the TOML parser recurses until Python's limit: not in the pytest process
def test_files_nested_beyond_the_recursion_limit_raise_skeleton_error(tmp_path):
    """Nesting beyond the recursion limit (JSON, refused by its depth scan before parsing; TOML,
    whose parser recurses) raises SkeletonError, not RecursionError."""
    for suffix, text in ((".json", "[" * 100000), (".toml", "a = " + "[" * 100000)):
        p = tmp_path / f"x{suffix}"
        p.write_text(text)
        with pytest.raises(SkeletonError, match="not valid"):
            load_skeleton(p)


def test_negligible_rotation_range_is_fixed_both_ways():
    """A rotation range too small to matter (1e-5 degrees) is a fixed bound, whether given as
    an axis and range or as the quaternions to_dict writes, so the genome layout survives the
    round trip."""
    d = {"links": [{"name": "a", "parent": "root", "length": [0.1, 0.3], "radius": [0, 0],
                    "rotation": [{"axis": [0, 0, 1], "range": [-1e-5, 0.0]}]}]}
    s = skeleton_from_dict(d)
    s2 = skeleton_from_dict(s.to_dict())
    assert s.n_genome == s2.n_genome == 8  # root 7 + length
    assert s.links[0].rotation[0].fixed and s2.links[0].rotation[0].fixed


def test_neutral_genome_is_the_rest_pose_every_link_along_its_direction():
    """At zero joint angles (all presets' ranges contain zero) each link points along the
    direction the file gives it, in the root frame."""
    from warpose.skeleton import load_skeleton

    for name in ("humanoid", "spider"):
        skel = load_skeleton(name)
        pose = skel.pose(skel.neutral_genome())
        want = np.array([l.direction for l in skel.links])
        np.testing.assert_allclose(pose.axis, want, atol=1e-5)


@pytest.mark.parametrize("name", ["spider", "humanoid"])
def test_the_linear_model_round_trips_with_its_genome_layout_and_pairs(name):
    """CEL's linear model keeps the volumetric genome layout (radius slots, unused) and collision
    pairs; its file form says so (``radius_slot``, ``solid``), so a CEL result's skeleton_def
    reads back as the skeleton that was searched (genome length, pairs, kinematics)."""
    import numpy as np

    from warpose.skeleton import skeleton_from_dict

    vol = load_skeleton(name)
    lin = vol.linear()
    back = skeleton_from_dict(lin.to_dict())
    assert back.n_genome == lin.n_genome == vol.n_genome
    np.testing.assert_array_equal(back.table.rad_slot, lin.table.rad_slot)
    np.testing.assert_array_equal(back.table.pairs, lin.table.pairs)
    g = vol.random_genomes(np.random.default_rng(3), 4)
    np.testing.assert_allclose(back.pose(g).joints(), lin.pose(g).joints())
    assert "radius_slot" not in json.dumps(vol.to_dict()) and "solid" not in json.dumps(vol.to_dict())
    bad = lin.to_dict()
    bad["links"][0]["radius_slot"] = "yes"
    with pytest.raises(SkeletonError, match="radius_slot"):
        skeleton_from_dict(bad)
