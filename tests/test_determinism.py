"""Depth-PNG clean-up is deterministic (issue 10): the same depth image and seed give the same
cleaned cloud and the same result, call after call in one process and in two processes; and a
plane that does not extend well beyond the subject is never cut out of it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faultkit import warpose_cli  # noqa: E402
from faultkit import run as scaled_run  # noqa: E402  (waits scaled by WARPOSE_TEST_TIMEOUT_SCALE)

pytest.importorskip("PIL", reason="Pillow reads depth PNGs")
pytest.importorskip("open3d", reason="the clean-up's outlier and cluster steps use open3d")

from warpose import io as wio  # noqa: E402
from warpose.camera import Intrinsics  # noqa: E402
from warpose.clean import CleanConfig, clean_cloud, ransac_plane  # noqa: E402

CAM = Intrinsics.from_fov(160, 120, 57.0, 48.0)
FAST = ["--skeleton", "humanoid", "--budget", "4e5", "--population", "16", "--device", "cpu"]


def _room(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(depth with floor and wall, depth of the humanoid alone) [m]: a random humanoid pose
    ray-traced, a floor under its lowest point and a wall 0.8 m behind it."""
    from warpose.synth import random_scene

    sc = random_scene("humanoid", np.random.default_rng([21, seed]), intrinsics=CAM, device="cpu")
    floor_z = float(sc.points[:, 2].min()) - 0.005
    wall_y = float(sc.points[:, 1].max()) + 0.8
    v = np.mgrid[0:CAM.height, 0:CAM.width][0].astype(np.float64)
    dy = (v - CAM.cy) / CAM.fy  # camera ray (.., dy, 1): world z = -dy * depth
    floor = np.where(dy > 0, -floor_z / np.where(dy > 0, dy, 1.0), np.inf) if floor_z < 0 else np.full(v.shape, np.inf)
    background = np.minimum(floor, wall_y)
    body = sc.depth.astype(np.float64)
    depth = np.where((body > 0) & (body < background), body, background)
    return depth, body


@pytest.fixture(scope="module")
def pngs(tmp_path_factory):
    d = tmp_path_factory.mktemp("pngs")
    (d / "cam.json").write_text(json.dumps(CAM.to_dict()))
    out = {}
    for seed in (0, 1):
        room, body = _room(seed)
        out[f"room{seed}"] = wio.write_depth_png(d / f"room{seed}.png", room)
        out[f"body{seed}"] = wio.write_depth_png(d / f"body{seed}.png", body)
    return d, out


def _clean(png: Path, seed: int = 0):
    pts = wio.load_cloud(png, intrinsics=CAM)
    report = {}
    kept = clean_cloud(pts, CleanConfig(seed=seed), report=report)
    return kept, report


def test_clean_up_of_a_depth_png_repeats_exactly_in_one_process(pngs):
    _, files = pngs
    for name in ("room0", "room1", "body0"):
        first, rep = _clean(files[name])
        for _ in range(6):
            again, rep2 = _clean(files[name])
            np.testing.assert_array_equal(again, first)
            assert rep2 == rep
    # the room's floor and wall are found and removed
    _, rep = _clean(files["room0"])
    assert rep["walls"] > 0 and rep["floor"] > 0


_CHILD = """
import sys, numpy as np, json
from warpose import io as wio
from warpose.camera import Intrinsics
from warpose.clean import CleanConfig, clean_cloud
cam = Intrinsics.from_dict(json.load(open(sys.argv[2])))
pts = wio.load_cloud(sys.argv[1], intrinsics=cam)
rep = {}
np.save(sys.argv[3], clean_cloud(pts, CleanConfig(), report=rep))
json.dump(rep, open(sys.argv[3] + ".json", "w"))
"""


def test_clean_up_of_a_depth_png_repeats_exactly_across_processes(pngs, tmp_path):
    d, files = pngs
    here, _ = _clean(files["room1"])
    for k in range(2):
        out = tmp_path / f"kept{k}.npy"
        proc = scaled_run([sys.executable, "-c", _CHILD, str(files["room1"]), str(d / "cam.json"), str(out)],
                          capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        np.testing.assert_array_equal(np.load(out), here)
    assert json.loads((tmp_path / "kept0.npy.json").read_text()) == json.loads((tmp_path / "kept1.npy.json").read_text())


def test_inference_from_a_depth_png_repeats_in_one_process_and_in_two(pngs, tmp_path):
    import warpose

    d, files = pngs
    runs = []
    for k in range(2):  # two processes
        proc = warpose_cli("infer", files["room0"], *FAST, "--intrinsics", d / "cam.json", "--seed", "7",
                           "--out", tmp_path / f"run{k}", "--no-picture", "--no-usd", "--json", "--quiet")
        assert proc.returncode == 0, proc.stderr
        meta = json.loads(proc.stdout)["results"][0]
        runs.append((json.loads((tmp_path / f"run{k}" / "room0_result.json").read_text()), meta["clean"]))
    (a, ca), (b, cb) = runs
    assert ca == cb
    for key in ("genome", "fitness", "evals", "history", "n_points", "sigma", "joint_positions"):
        assert a[key] == b[key], key
    # one process, twice, through the API: the same as the command line
    for _ in range(2):
        pts, _ = _clean(files["room0"])
        res = warpose.infer(pts, "humanoid", budget=4e5, population=16, seed=7, device="cpu")
        assert res.genome.tolist() == a["genome"] and res.fitness == a["fitness"] and res.n_points == a["n_points"]


def test_planes_through_the_person_are_never_removed(pngs):
    """A humanoid alone (no floor, no wall): even with every other plane rule switched off, no
    plane that lies within the body is removed; the room's floor and wall, which reach far past
    the person, are."""
    _, files = pngs
    lax = dict(min_plane_extent=0.0, min_plane_coverage=0.0, floor_max_below_fraction=1.0, max_planes=4)
    for name in ("body0", "body1"):
        pts = wio.load_cloud(files[name], intrinsics=CAM)
        report = {}
        clean_cloud(pts, CleanConfig(**lax, outlier_neighbors=0, keep_largest_cluster=False), report=report)
        assert report["floor"] == 0 and report["walls"] == 0, report["planes"]
        cands = [p for p in report["planes"] if "outside_subject" in p]
        assert all(p["kind"] == "kept" and p["why"] == "does not extend well beyond the subject" for p in cands)
    pts = wio.load_cloud(files["room0"], intrinsics=CAM)
    report = {}
    clean_cloud(pts, CleanConfig(**lax), report=report)
    kinds = {p["kind"] for p in report["planes"]}
    assert {"floor", "wall"} <= kinds
    assert all(p["outside_subject"] >= 0.5 for p in report["planes"] if p["kind"] in ("floor", "wall"))


def test_ransac_plane_finds_a_plane_and_repeats(rng):
    """Float64 reference: points on z = 0.3 x - 0.2 y + 1 (noise 2 mm) among 30 % outliers: the
    fitted normal is the plane's to 1e-2, the inliers are the plane's points, and the same
    generator state gives the same plane bit for bit."""
    n = 6000
    xy = rng.uniform(-2, 2, size=(n, 2))
    z = 0.3 * xy[:, 0] - 0.2 * xy[:, 1] + 1.0 + rng.normal(scale=0.002, size=n)
    plane = np.c_[xy, z]
    out = rng.uniform(-2, 2, size=(int(0.3 * n), 3))
    pts = np.concatenate([plane, out])
    normal, d, idx = ransac_plane(pts, 0.01, 300, np.random.default_rng(5))
    want = np.array([0.3, -0.2, -1.0]) / np.linalg.norm([0.3, -0.2, -1.0])
    assert abs(abs(float(normal @ want)) - 1.0) < 1e-4
    assert np.isclose(np.linalg.norm(normal), 1.0)
    dist = np.abs(pts @ normal + d)
    np.testing.assert_array_equal(idx, np.flatnonzero(dist <= 0.01))
    assert np.count_nonzero(idx < n) >= 0.99 * n
    n2, d2, idx2 = ransac_plane(pts, 0.01, 300, np.random.default_rng(5))
    assert n2.tolist() == normal.tolist() and d2 == d and idx2.tolist() == idx.tolist()
    # degenerate input: no plane, no inliers
    nz, _, none = ransac_plane(np.zeros((50, 3)), 0.01, 10, np.random.default_rng(0))
    assert not nz.any() and none.size == 0
