"""A newcomer's first hour (issue 12): the data set's own intrinsics, skeleton mismatches said
in words, Joint* named as the README names it, a mistyped option pointing to its
sub-command's help, and pictures whose colours tell left from right."""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from faultkit import run as scaled_run  # noqa: E402  (waits scaled by WARPOSE_TEST_TIMEOUT_SCALE)

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), "MPLBACKEND": "Agg"}
FAST = ("--budget", "1e6", "--population", "32", "--no-usd", "--no-picture")


def warpose(*args, cwd=None, timeout=600):
    return scaled_run([sys.executable, "-m", "warpose", *map(str, args)], capture_output=True, text=True, env=ENV,
                      cwd=cwd, timeout=timeout)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    base = tmp_path_factory.mktemp("newcomer")
    for skel in ("humanoid", "spider"):
        p = warpose("synth", "-n", 1, "--skeleton", skel, "--out", base / skel, "--quiet")
        assert p.returncode == 0, p.stderr
    return base


def test_infer_takes_the_intrinsics_json_beside_depth_pngs_and_records_it(data, tmp_path):
    png = data / "humanoid" / "0000_depth.png"
    p = warpose("infer", png, "--out", tmp_path / "a", *FAST)
    assert p.returncode == 0, p.stderr
    d = json.loads((tmp_path / "a" / "0000_depth_result.json").read_text())
    side = json.loads((data / "humanoid" / "intrinsics.json").read_text())
    assert d["intrinsics"]["from"] == str(data / "humanoid" / "intrinsics.json")
    assert all(d["intrinsics"][k] == pytest.approx(side[k]) for k in ("fx", "fy", "cx", "cy", "width", "height"))
    assert d["depth_scale"] == 1000.0 and d["clean_config"]["voxel_size"] == 0.01
    assert "kinect" not in p.stderr
    # --intrinsics wins over the file beside the image
    p = warpose("infer", png, "--out", tmp_path / "b", "--intrinsics", "kinect", *FAST)
    assert p.returncode == 0, p.stderr
    d = json.loads((tmp_path / "b" / "0000_depth_result.json").read_text())
    assert d["intrinsics"]["from"] == "--intrinsics kinect" and d["intrinsics"]["fx"] == 525.0
    # neither: kinect, said on stderr and in the result
    lone = tmp_path / "lone"
    lone.mkdir()
    shutil.copy(png, lone / "x.png")
    p = warpose("infer", lone / "x.png", "--out", tmp_path / "c", *FAST)
    assert p.returncode == 0, p.stderr
    assert "no intrinsics.json beside the image and no --intrinsics; using the kinect preset" in p.stderr
    d = json.loads((tmp_path / "c" / "x_result.json").read_text())
    assert d["intrinsics"]["from"].startswith("kinect (default") and d["intrinsics"]["fx"] == 525.0
    # a point cloud has no intrinsics to record
    p = warpose("infer", data / "humanoid" / "0000_cloud.ply", "--out", tmp_path / "d", *FAST)
    d = json.loads((tmp_path / "d" / "0000_cloud_result.json").read_text())
    assert p.returncode == 0 and "intrinsics" not in d and d["clean_config"] is None


def test_a_skeleton_mismatch_is_warned_by_infer_and_said_in_words_by_eval(data, tmp_path):
    p = warpose("infer", data / "spider" / "0000_cloud.ply", "--out", tmp_path / "fits", *FAST)
    assert p.returncode == 0, p.stderr
    assert (f"warning: {data / 'spider' / '0000_truth.json'} is the truth of a spider pose but this run fits humanoid; "
            "give --skeleton spider") in p.stderr
    p = warpose("eval", tmp_path / "fits", "--data", data / "spider")
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "results are for humanoid, the truth for spider" in lines[0], p.stderr
    assert "--skeleton spider" in lines[0]
    # the right skeleton: no warning, and eval names Joint* as the README does
    p = warpose("infer", data / "spider" / "0000_cloud.ply", "--out", tmp_path / "ok", "--skeleton", "spider", *FAST)
    assert p.returncode == 0 and "warning" not in p.stderr, p.stderr
    p = warpose("eval", tmp_path / "ok", "--data", data / "spider")
    assert p.returncode == 0, p.stderr
    rows = {line.split()[0]: line for line in p.stdout.splitlines()[1:]}
    assert set(rows) == {"Fit", "Abs", "RMS", "Joint", "Joint*"} and "JointSym" not in p.stdout
    assert rows["Joint*"].split()[2] == "±" and rows["Abs"].endswith(" m")
    js = json.loads(warpose("eval", tmp_path / "ok", "--data", data / "spider", "--json").stdout)
    assert js["metrics"]["JointSym"]["label"] == "Joint*" and js["metrics"]["Joint"]["unit"] == "m"


def test_a_mistyped_option_points_to_the_subcommands_help_with_the_nearest_option():
    p = warpose("infer", "x.png", "--budgt", "1e6")
    assert p.returncode == 2
    assert p.stderr.strip() == ("warpose: error: unrecognized arguments: --budgt 1e6 (did you mean --budget?) "
                                "(see 'warpose infer --help')")
    p = warpose("eval", "r", "--data", "d", "--zzz")
    assert p.returncode == 2 and p.stderr.strip().endswith("(see 'warpose eval --help')")


def test_link_colours_tell_left_from_right_and_mirror_each_other():
    from warpose.plot import link_colors, link_sides
    from warpose.skeleton import load_skeleton

    h = load_skeleton("humanoid")
    sides = link_sides(h.link_names)
    c = link_colors(h.link_names)
    for k, (name, side) in enumerate(zip(h.link_names, sides)):
        r, g, b = c[k, :3]
        if name.endswith("_l"):
            assert side == "left" and b > r + 0.2, (name, c[k])
            mirror = h.link_names.index(name[:-2] + "_r")
            assert sides[mirror] == "right" and c[mirror, 0] > c[mirror, 2] + 0.2
        elif not name.endswith("_r"):
            assert side == "centre" and g > r and g > b, (name, c[k])
    assert link_sides(["LeftUpLeg", "RightHand", "l_foot", "hand.R", "spine", "upper_0"]) == \
        ["left", "right", "left", "right", "centre", "centre"]
    s = load_skeleton("spider")  # no sides: one hue per leg, the two links of a leg alike
    cs = link_colors(s.link_names)
    import colorsys

    hue = [colorsys.rgb_to_hsv(*cs[k, :3])[0] for k in range(8)]
    assert all(abs(hue[2 * i] - hue[2 * i + 1]) < 0.02 for i in range(4)), hue  # upper and lower leg alike
    legs = sorted(hue[0::2])
    assert min(np.diff(legs)) > 0.03, hue  # four legs, four hues
    assert all(cs[2 * i, :3].sum() > cs[2 * i + 1, :3].sum() for i in range(4))  # lighter near the body


def test_the_result_picture_names_the_limb_tips_and_says_which_way_the_fit_faces():
    from warpose.plot import facing, result_figure
    from warpose.skeleton import load_skeleton
    from warpose.synth import surface_points

    skel = load_skeleton("humanoid")
    g = skel.neutral_genome()
    g[0:3] = [0.0, 3.0, 0.0]  # the rest pose 3 m in front of the camera
    assert facing((skel, g)) in ("front", "back")
    turned = g.copy()
    turned[3:7] = [0.0, 0.0, 1.0, 0.0]  # 180 degrees about Z: the other way round
    assert {facing((skel, g)), facing((skel, turned))} == {"front", "back"}
    pts = surface_points(skel.pose(g), 2000, np.random.default_rng(0))
    fig = result_figure((skel, g), pts)
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    for tip in ("hand_l", "hand_r", "shin_l", "shin_r", "head"):
        assert any(t.strip() == tip for t in texts), (tip, texts)
    titles = " ".join(ax.get_title() for ax in fig.axes)
    assert "faces the camera" in titles or "back to the camera" in titles
    legend = fig.legends[0].get_title().get_text()
    assert "left: blue" in legend and "right: red" in legend and "swapped" in legend
    assert facing(("spider", load_skeleton("spider").neutral_genome())) is None


def test_export_writes_a_cloud_only_with_points_one_for_all_frames_or_one_per_result(data, tmp_path):
    from pxr import Usd, UsdGeom

    ply = data / "humanoid" / "0000_cloud.ply"
    p = warpose("infer", ply, "--out", tmp_path / "fits", *FAST)
    assert p.returncode == 0, p.stderr
    r = tmp_path / "fits" / "0000_cloud_result.json"

    def clouds(path):
        stage = Usd.Stage.Open(str(path))
        return [prim for prim in stage.Traverse() if prim.IsA(UsdGeom.Points)]

    assert warpose("export", r, r, "--out", tmp_path / "none.usda").returncode == 0
    assert clouds(tmp_path / "none.usda") == []  # without --points: no cloud
    p = warpose("export", r, r, "--out", tmp_path / "one.usda", "--points", ply)
    assert p.returncode == 0, p.stderr
    assert len(clouds(tmp_path / "one.usda")) == 1
    p = warpose("export", r, r, "--out", tmp_path / "bad.usda", "--points", ply, ply, ply)
    assert p.returncode == 2 and "one cloud for all frames or one per result (2), got 3" in p.stderr
    assert not (tmp_path / "bad.usda").exists()
