"""Blender reads the exported USD as warpose meant it: an armature whose posed bone heads are
the result's joints at every frame, bones that run along the links, and the capsule meshes.

Blender runs in a separate process (``tests/blender_check.py``) so that importing ``bpy`` cannot
disturb this one. The interpreter is ``$WARPOSE_BPY_PYTHON`` when set (for example a virtual
environment holding ``pip install bpy``, whose wheel pins numpy < 2), else this Python. The
test is skipped (blender_check.py exits with 77) when that interpreter cannot import ``bpy``.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from faultkit import run as scaled_run  # noqa: E402  (waits scaled by WARPOSE_TEST_TIMEOUT_SCALE)

pytest.importorskip("pxr", reason="usd-core (pxr) is not installed: pip install 'warpose[usd]'")

from warpose import usd  # noqa: E402
from warpose.skeleton import quat_rotate  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from test_usd import humanoid_sequence  # noqa: E402

ATOL = 1e-4  # [m]
FRAMES = 3


NO_BPY = 77  # blender_check.py's exit status when bpy cannot be imported


def run_blender(usd_path: Path, frames: list[int], tmp_path: Path, *, addon: Path | None = None) -> dict:
    """Run blender_check.py on ``usd_path`` (with the add-on file ``addon`` registered) and
    return its report; skip when bpy is missing."""
    py = os.environ.get("WARPOSE_BPY_PYTHON") or sys.executable
    report = tmp_path / "blender_report.json"
    extra = ["--addon", str(addon)] if addon is not None else []
    cmd = [py, str(HERE / "blender_check.py"), *extra, str(usd_path), str(report), *map(str, frames)]
    try:
        p = scaled_run(cmd, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    except OSError as e:
        pytest.fail(f"cannot run {py} (WARPOSE_BPY_PYTHON?): {e}")
    if p.returncode == NO_BPY:
        tail = (p.stderr.strip().splitlines() or ["?"])[-1]
        pytest.skip(f"{tail}; pip install bpy (Blender as a Python module), or set WARPOSE_BPY_PYTHON "
                    "to a Python that has it")
    assert p.returncode == 0, f"blender_check.py failed ({p.returncode}):\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return json.loads(report.read_text())


def test_blender_imports_the_skeleton_animation_and_capsules(tmp_path, rng):
    rs = humanoid_sequence(FRAMES, seed=3)
    clouds = [rng.normal(size=(100 + 20 * i, 3)) * 0.3 + rs[i].genome[0:3] for i in range(FRAMES)]
    out = usd.export_usd(rs, tmp_path / "seq.usda", points=clouds)
    rep = run_blender(out, list(range(FRAMES)), tmp_path)
    assert rep["result"] == ["FINISHED"]

    paths = usd.joint_paths_for(rs[0])
    names = [p.rsplit("/", 1)[-1] for p in paths]
    assert len(rep["armatures"]) == 1, rep["objects"]
    (arm_name, arm), = rep["armatures"].items()
    assert arm["bones"] == names  # one bone per skeleton joint, in joint order
    assert arm["action"], "the animation was not imported as an action"
    assert (rep["scene"]["frame_start"], rep["scene"]["frame_end"]) == (0, FRAMES - 1)
    assert rep["scene"]["fps"] == 24

    idx = usd.result_joint_indices(rs[0])
    lay = usd.joint_layout(rs[0])
    for f, r in enumerate(rs):
        heads = rep["heads"][str(f)][arm_name]
        got = np.array([heads[n] for n in names])
        np.testing.assert_allclose(got[idx], r.joint_positions, atol=ATOL, err_msg=f"posed heads, frame {f}")
        np.testing.assert_allclose(got[lay.link_joint], r.link_origin, atol=ATOL, err_msg=f"link starts, frame {f}")

    # bones run along the links: at rest (frame 0) from each link's start to its far end
    r0 = rs[0]
    ends = r0.link_origin + quat_rotate(r0.link_rotation, [0.0, 0.0, 1.0]) * r0.link_length[:, None]
    tails = np.array(arm["rest_tails"])[lay.link_joint]
    np.testing.assert_allclose(tails, ends, atol=ATOL)

    for k, name in enumerate(r0.link_names):
        assert f"{name}_capsule" in rep["meshes"], (name, rep["meshes"])


@pytest.mark.parametrize("fps,want", [(30.0, (30, 1.0)), (30000 / 1001, (30, 1.001)), (60.0, (60, 1.0))])
def test_blender_plays_the_stage_at_its_authored_frame_rate_with_the_addon(tmp_path, fps, want):
    """Blender's USD importer sets the frame range but not the rate (a 30 fps stage opens at
    Blender's 24); with warpose's add-on (warpose/blender_addon.py, a USD import hook) the
    scene takes the stage's timeCodesPerSecond: fps / fps_base is the authored rate."""
    from pxr import Usd

    import warpose.blender_addon as addon

    rs = humanoid_sequence(FRAMES, seed=4)
    out = usd.export_usd(rs, tmp_path / "rate.usda", fps=fps)
    stage = Usd.Stage.Open(str(out))
    assert stage.GetTimeCodesPerSecond() == pytest.approx(fps) and stage.GetFramesPerSecond() == pytest.approx(fps)
    rep = run_blender(out, [0], tmp_path, addon=Path(addon.__file__))
    assert rep["result"] == ["FINISHED"] and rep["addon_registered"] is True
    assert (rep["scene"]["fps"], round(rep["scene"]["fps_base"], 6)) == (want[0], round(want[1], 6))
    assert rep["scene"]["fps"] / rep["scene"]["fps_base"] == pytest.approx(fps, rel=1e-6)
    assert (rep["scene"]["frame_start"], rep["scene"]["frame_end"]) == (0, FRAMES - 1)
    assert addon.scene_rate(fps) == (want[0], pytest.approx(want[1]))


def test_blender_alone_keeps_its_own_frame_rate(tmp_path):
    """Without the add-on Blender 5 ignores the stage's rate (what the add-on is for): a 30 fps
    stage opens at the factory 24. Should a Blender version start reading the rate, this test
    says so and the add-on can go."""
    rs = humanoid_sequence(FRAMES, seed=4)
    out = usd.export_usd(rs, tmp_path / "rate30.usda", fps=30.0)
    rep = run_blender(out, [0], tmp_path)
    assert rep["scene"]["fps"] == 24 and rep["blender"].startswith(("4.", "5."))


def test_blender_plays_a_track_with_each_frames_bone_positions(tmp_path):
    """warpose track's track.usda opens in Blender: one armature, the frame range of the
    recording, and at every frame the posed bone heads are that frame's tracked joints."""
    from warpose.api import InferResult
    from warpose.camera import Intrinsics
    from warpose.search import SearchConfig
    from warpose.synth_sequence import SequenceSpec, write_sequence
    from warpose.jobs.track import run_track
    from warpose.track import TrackConfig, read_track

    data = tmp_path / "rec"
    write_sequence("spider", SequenceSpec(frames=6, key_every=6, motion=0.2, turn=0.3, wander=0.08), data, seed=7,
                   intrinsics=Intrinsics.from_fov(160, 120, 57.0, 48.0))
    cfg = TrackConfig(search=SearchConfig(population=32, seed=0), budget=2e5, full_budget=2e6)
    run_track([data], tmp_path / "out", "spider", cfg, device="cpu", video=False, plot=False)
    rows = [InferResult.from_dict(d) for d in read_track(tmp_path / "out" / "track.jsonl")]
    rep = run_blender(tmp_path / "out" / "track.usda", list(range(6)), tmp_path)
    assert rep["result"] == ["FINISHED"]
    (arm_name, arm), = rep["armatures"].items()
    assert arm["action"] and (rep["scene"]["frame_start"], rep["scene"]["frame_end"]) == (0, 5)
    names = [p.rsplit("/", 1)[-1] for p in usd.joint_paths_for(rows[0])]
    idx = usd.result_joint_indices(rows[0])
    moved = 0.0
    for f, r in enumerate(rows):
        heads = rep["heads"][str(f)][arm_name]
        got = np.array([heads[n] for n in names])
        np.testing.assert_allclose(got[idx], r.joint_positions, atol=ATOL, err_msg=f"posed heads, frame {f}")
        moved = max(moved, float(np.abs(r.joint_positions - rows[0].joint_positions).max()))
    assert moved > 0.01  # the frames differ: Blender plays an animation, not one pose
