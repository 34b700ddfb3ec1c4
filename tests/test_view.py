"""``warpose view`` in a real headless browser: Debian's Chromium driven by Playwright.

The results come from real ``warpose synth`` and ``warpose infer`` runs at a tiny budget; the
viewer runs as the command a user starts (``python -m warpose view ...``), and the checks read
the three.js scene the page built (viser exposes it to end-to-end tests as
``window.__viserMutable``): one capsule mesh per link, the cloud's point count, the joint
names, the runner-up hypotheses, and a frame slider that moves the capsules. A screenshot of
the scene must show the left (blue) and right (red) limbs.
"""

from __future__ import annotations

import io
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faultkit import first_line, interrupt, run, start, stop, timeout_s  # noqa: E402

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
L_HUMANOID = 17


def warpose(*args, timeout=300):
    return run([sys.executable, "-m", "warpose", *map(str, args)], capture_output=True, text=True, env=ENV,
               timeout=timeout)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """Two synthetic humanoid images, their clouds fitted (tiny budget) into a folder, and a
    .jsonl track of the depth-PNG fit and the first cloud fit with two runner-up hypotheses."""
    base = tmp_path_factory.mktemp("view")
    data, fits = base / "data", base / "fits"
    p = warpose("synth", "-n", 2, "--out", data, "--seed", 3, "--quiet")
    assert p.returncode == 0, p.stderr
    p = warpose("infer", data / "0000_cloud.ply", data / "0001_cloud.ply", "--out", fits, "--budget", 1e6,
                "--population", 32, "--hypotheses", 0, "--no-usd", "--no-picture", "--quiet")
    assert p.returncode == 0, p.stderr
    p = warpose("infer", data / "0000_depth.png", "--out", base / "png", "--budget", 1e6, "--population", 32,
                "--hypotheses", 0, "--no-usd", "--no-picture", "--quiet")
    assert p.returncode == 0, p.stderr
    first = json.loads((fits / "0000_cloud_result.json").read_text())
    truth = json.loads((data / "0000_truth.json").read_text())
    withhyp = dict(first, hypotheses=[
        {k: truth[k] for k in ("link_origin", "link_rotation", "link_length", "link_radius")} | {"fitness": -0.5},
        {"genome": truth["genome"]},  # a runner-up given by its genome alone
    ])
    track = base / "track.jsonl"
    png_fit = json.loads((base / "png" / "0000_depth_result.json").read_text())
    track.write_text(json.dumps(png_fit) + "\n\n" + json.dumps(withhyp) + "\n")  # a blank line is skipped
    from warpose.io import read_point_cloud

    n_points = [len(read_point_cloud(data / f"{i:04d}_cloud.ply")) for i in range(2)]
    return {"fits": fits, "track": track, "data": data, "n_points": n_points}


class Viewer:
    """``warpose view`` running as a subprocess, stopped with Ctrl-C (SIGINT) at the end; its
    process group is killed if it does not start or stop in time (faultkit)."""

    def __init__(self, *args):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        self.proc = start([sys.executable, "-m", "warpose", "view", *map(str, args), "--port", str(port)],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
        try:
            line = first_line(self.proc, 60)  # the URL, printed once the server listens
            assert line.startswith("warpose view: http://"), (line, self.proc.stderr.read() if self.proc.poll() else "")
        except BaseException:
            stop(self.proc, signal.SIGKILL)
            raise
        self.url = line.split()[2]
        self.first_line = line

    def stop(self):
        return interrupt(self.proc, 30)



def _open(browser, url):
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    page.set_default_timeout(timeout_s(30_000))  # every wait of the page, scaled
    page.goto(url)
    page.wait_for_function("() => window.__viserMutable && window.__viserMutable.scene "
                           "&& window.__viserMutable.nodeRefFromName['/fit/capsules/16_shin_r']", timeout=timeout_s(90_000))
    page.wait_for_timeout(1500)  # the cloud and labels arrive with the same batch; let it render
    return page


SCENE = """() => {
  const m = window.__viserMutable, names = Object.keys(window.__viserSceneTree.getState());
  const count = (obj, test) => { let n = 0; if (obj) obj.traverse(c => { if (test(c)) n += 1; }); return n; };
  const verts = obj => { let n = 0; if (obj) obj.traverse(c => { if (c.isPoints) n += c.geometry.attributes.position.count; }); return n; };
  const capsules = names.filter(n => n.startsWith('/fit/capsules/'));
  const hyps = names.filter(n => /^\\/hypotheses\\/\\d+\\/./.test(n));
  const pos = n => { const o = m.nodeRefFromName[n]; o.updateWorldMatrix(true, false); const e = o.matrixWorld.elements; return [e[12], e[13], e[14]]; };
  return {
    capsules: capsules.length,
    capsule_meshes: capsules.filter(n => count(m.nodeRefFromName[n], c => c.isMesh && c.geometry.attributes.position.count > 0) >= 1).length,
    joints: names.filter(n => n.startsWith('/fit/joints/')).length,
    hypotheses: hyps.length,
    hypothesis_meshes: hyps.filter(n => count(m.nodeRefFromName[n], c => c.isMesh) >= 1).length,
    points: verts(m.nodeRefFromName['/cloud']),
    hand_l: pos('/fit/capsules/06_hand_l'),
  };
}"""


def _left_right_pixels(png: bytes) -> tuple[int, int, int]:
    """(non-white, blue-dominant, red-dominant) pixel counts of a screenshot."""
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    nonwhite = int(np.sum(np.abs(a - 255).sum(axis=2) > 60))
    blue = int(np.sum((b > r + 60) & (b > g + 20)))
    red = int(np.sum((r > g + 80) & (r > b + 80)))
    return nonwhite, blue, red


def _scene_pixels(page, timeout: float = 30.0) -> tuple[int, int, int]:
    """_left_right_pixels of the scene (not the panels), screenshot again until both sides show
    or ``timeout`` seconds (scaled) pass: software WebGL on a loaded machine draws late."""
    end = time.monotonic() + timeout_s(timeout)
    while True:
        counts = _left_right_pixels(page.screenshot(clip={"x": 330, "y": 120, "width": 600, "height": 600}))
        if (counts[1] > 200 and counts[2] > 200) or time.monotonic() > end:
            return counts
        page.wait_for_timeout(500)


def test_view_of_a_sequence_folder_shows_capsules_cloud_names_and_the_slider_moves_the_pose(results, browser):
    v = Viewer(results["fits"])
    try:
        assert "(2 frames;" in v.first_line
        page = _open(browser, v.url)
        s0 = page.evaluate(SCENE)
        assert s0["capsules"] == L_HUMANOID and s0["capsule_meshes"] == L_HUMANOID
        assert s0["joints"] == L_HUMANOID + 1
        assert s0["points"] == results["n_points"][0]  # the whole cloud of the first frame's source
        assert s0["hypotheses"] == 0  # these results hold none
        assert page.get_by_text("frame 1 of 2").count() == 1
        assert page.get_by_text("runner-up hypotheses (none in these results)").count() == 1
        nonwhite, blue, red = _scene_pixels(page)
        assert nonwhite > 0.02 * 600 * 600, nonwhite  # something was drawn
        assert blue > 200 and red > 200, (blue, red)  # left limbs blue, right limbs red

        slider = page.get_by_role("slider").first
        assert slider.get_attribute("aria-valuenow") == "1"  # frames count from 1
        slider.focus()
        page.keyboard.press("ArrowRight")
        page.wait_for_function("() => document.body.innerText.includes('frame 2 of 2')", timeout=timeout_s(30_000))
        page.wait_for_timeout(1000)
        s1 = page.evaluate(SCENE)
        assert s1["capsules"] == L_HUMANOID and s1["points"] == results["n_points"][1]
        moved = float(np.linalg.norm(np.subtract(s1["hand_l"], s0["hand_l"])))
        assert moved > 1e-3, (s0["hand_l"], s1["hand_l"])  # the slider changed the pose
    finally:
        rc, out, err = v.stop()
    assert rc == 0 and "stopped" in err, (rc, err[-2000:])


def test_view_of_a_jsonl_track_shows_runner_up_hypotheses_and_caps_the_points(results, browser):
    v = Viewer(results["track"], "--max-points", 2000)
    try:
        page = _open(browser, v.url)
        s0 = page.evaluate(SCENE)  # line 1: the depth-PNG fit; its cloud re-read with the recorded intrinsics
        assert s0["capsules"] == L_HUMANOID and s0["hypotheses"] == 0
        assert s0["points"] == 2000  # the cleaned cloud has more; --max-points caps it
        assert page.get_by_text("runner-up hypotheses (2 at most)").count() == 1
        slider = page.get_by_role("slider").first
        slider.focus()
        page.keyboard.press("ArrowRight")
        page.wait_for_function("() => document.body.innerText.includes('2 runner-up hypotheses')", timeout=timeout_s(30_000))
        page.wait_for_timeout(1000)
        s1 = page.evaluate(SCENE)
        assert s1["hypothesis_meshes"] == 2 * L_HUMANOID and s1["capsules"] == L_HUMANOID
        assert s1["points"] == 2000
    finally:
        rc, out, err = v.stop()
    assert rc == 0, err[-2000:]


def test_view_refuses_what_is_no_result_with_one_line_and_exit_2(tmp_path, results):
    empty = tmp_path / "empty"
    empty.mkdir()
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"format": "warpose-result/1"}\n')
    for target, words in ((tmp_path / "missing.json", "no such result"), (empty, "holds no *_result.json"),
                          (bad, "bad.jsonl:1: result is missing"), (results["data"] / "intrinsics.json", "not a warpose result")):
        p = warpose("view", target, timeout=60)
        assert p.returncode == 2, (target, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("warpose: error:") and words in lines[0], (target, p.stderr)
        assert p.stdout == ""  # no server was started
    p = warpose("view", results["fits"], "--cloud", tmp_path / "a.ply", tmp_path / "b.ply", tmp_path / "c.ply", timeout=60)
    assert p.returncode == 2 and "one per frame (2), got 3" in p.stderr


def test_capsule_mesh_spans_the_link_and_has_its_radius():
    from warpose.view import _wxyz_from_z, capsule_mesh

    v, f = capsule_mesh(0.4, 0.05)
    assert v[:, 2].min() == pytest.approx(0.0, abs=1e-6) and v[:, 2].max() == pytest.approx(0.4, abs=1e-6)
    assert np.hypot(v[:, 0], v[:, 1]).max() == pytest.approx(0.05, rel=1e-5)
    assert f.max() < len(v) and f.shape[1] == 3
    # every vertex lies on the capsule surface: distance to the core segment equals the radius
    z = np.clip(v[:, 2], 0.05, 0.35)
    d = np.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2 + (v[:, 2] - z) ** 2)
    assert np.allclose(d, 0.05, atol=1e-6)
    from warpose.skeleton import quat_rotate

    for direction in ([1.0, 0, 0], [0, -1.0, 0.2], [0, 0, -1.0], [0, 0, 1.0]):
        w, x, y, zq = _wxyz_from_z(np.array(direction))
        got = quat_rotate(np.array([x, y, zq, w]), np.array([0.0, 0.0, 1.0]))
        assert np.allclose(got, np.array(direction) / np.linalg.norm(direction), atol=1e-9)


def _off_axis(points, position, look_at) -> np.ndarray:
    """Each point's angle [rad] off the line of sight of a camera at ``position`` looking at ``look_at``."""
    axis = np.subtract(look_at, position)
    axis = axis / np.linalg.norm(axis)
    rel = np.asarray(points, dtype=np.float64) - np.asarray(position)
    cos = rel @ axis / np.linalg.norm(rel, axis=1)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def test_the_view_opens_framed_with_the_names_anchored_by_side_and_says_where_the_controls_are(results, browser):
    """The camera the browser starts with (as the page reports it to the server) looks at the
    middle of the cloud and skeleton, holds every joint in view and is near enough that the
    cloud fills most of it (the camera at the depth camera's place left it in the middle third);
    each joint name is anchored by its side, so names of different sides never cover each
    other; the panel tells the controls."""
    from warpose.io import read_point_cloud
    from warpose.plot import link_sides
    from warpose.view import CONTROLS_HELP, LABEL_ANCHORS, serve

    result = results["fits"] / "0000_cloud_result.json"
    v = serve(result, port=0)
    try:
        page = _open(browser, v.url)
        page.wait_for_function("() => document.body.innerText.includes('right-drag to pan')", timeout=30_000)
        fov = float(list(v.server.get_clients().values())[0].camera.fov)
        # the browser's own camera and its orbit target (three.js, Y up: world (x, y, z) is at (-y, z, -x) there)
        view = ("() => { const m = window.__viserMutable, c = m.camera; "
                "return [c.position.toArray(), m.cameraControl.getTarget(c.position.clone()).toArray()]; }")
        d = json.loads(result.read_text())
        centre = 0.5 * (np.min(d["joint_positions"], axis=0) + np.max(d["joint_positions"], axis=0))
        for _ in range(60):  # the page moves its camera when the server's framing arrives
            p3, t3 = page.evaluate(view)
            position, look_at = (np.array([-a[2], -a[0], a[1]]) for a in (p3, t3))
            if np.linalg.norm(look_at - centre) < 0.5:
                break
            page.wait_for_timeout(500)
        state = page.evaluate("() => { const s = window.__viserSceneTree.getState(); return Object.fromEntries("
                              "Object.keys(s).filter(n => n.startsWith('/fit/joints/')).map(n => [s[n].message.props.text, "
                              "s[n].message.props.anchor])); }")
        panel = page.evaluate("() => document.body.innerText")
    finally:
        v.stop()
    d = json.loads(result.read_text())
    joints = np.array(d["joint_positions"])
    cloud = read_point_cloud(results["data"] / "0000_cloud.ply")
    pts = np.vstack([cloud, joints])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert np.linalg.norm(look_at - 0.5 * (lo + hi)) < 0.1 * np.linalg.norm(hi - lo), (look_at, lo, hi)
    assert _off_axis(joints, position, look_at).max() < 0.5 * fov  # every joint in view
    spread = _off_axis(cloud, position, look_at)
    assert np.percentile(spread, 99) > 0.6 * 0.5 * fov, spread.max()  # the cloud fills the view, not its middle
    assert np.percentile(spread, 99) < 0.5 * fov
    # names by side: each side its own anchor, and two anchors differ in at least one direction
    names = d["joint_names"]
    assert set(state) == set(names)
    sides = dict(zip(names, link_sides(names)))
    assert {sides[n] for n in names} == {"left", "right", "centre"}
    for n in names:
        assert state[n] == LABEL_ANCHORS[sides[n]], n
    anchors = set(LABEL_ANCHORS.values())
    assert len(anchors) == 3
    for a in anchors:
        for b in anchors - {a}:
            assert any(x != y for x, y in zip(a.split("-"), b.split("-")))
    assert "right-drag to pan" in panel and "scroll to zoom" in panel and "Reset View" in panel
    assert "Reset View" in CONTROLS_HELP


def test_frame_camera_frames_the_points_from_the_depth_cameras_side(rng):
    from warpose.view import frame_camera

    body = rng.normal(size=(5000, 3)) * [0.25, 0.15, 0.5] + [0.3, 3.0, 0.1]
    joints = rng.normal(size=(18, 3)) * [0.2, 0.1, 0.45] + [0.3, 3.0, 0.1]
    fov = np.radians(75.0)
    position, look_at = frame_camera(body, joints, fov=fov)
    assert np.allclose(look_at, [0.3, 3.0, 0.1], atol=0.1)
    assert position[1] < look_at[1] and position[2] > look_at[2]  # from the camera's side (-Y here), from above
    off = _off_axis(body, position, look_at)
    assert np.percentile(off, 98) < 0.5 * fov and np.percentile(off, 98) > 0.5 * 0.5 * fov
    # a few stray points far away do not shrink the view
    stray = np.vstack([body, rng.normal(size=(20, 3)) * 0.1 + [5.0, 9.0, 3.0]])
    p2, l2 = frame_camera(stray, joints, fov=fov)
    assert np.linalg.norm(np.subtract(p2, l2)) < 1.2 * np.linalg.norm(np.subtract(position, look_at))
    # a scene around the depth camera itself is seen from the front (-Y); nothing to frame: None
    p3, l3 = frame_camera(body - [0.3, 3.0, 0.1], None, fov=fov)
    assert p3[1] < l3[1]
    assert frame_camera(None, None) is None and frame_camera(np.zeros((0, 3)), np.zeros((0, 3))) is None
