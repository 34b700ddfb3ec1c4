"""Tracking depth recordings (issue 15): the tracker, its recordings in and its outputs.

The recordings are synthetic (``warpose.synth_sequence``) spiders seen by a small 160 x 120
camera, so that every search is cheap on the CPU; the spider's eight legs are alike, so
accuracy is judged by Joint* (the joint error up to the skeleton's symmetries), and Joint
where a track's own labelling is what counts (recovery after a cut).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from faultkit import start, stop, timeout_s  # waits scaled by WARPOSE_TEST_TIMEOUT_SCALE
from warpose.camera import Intrinsics
from warpose.errors import InputError, OptionError
from warpose.metrics import joint_error, joint_error_sym, recovery
from warpose.search import SearchConfig
from warpose.track_config import track_search
from warpose.sequence import open_recording
from warpose.synth_sequence import SequenceSpec, make_trajectory, render_sequence, write_sequence
from warpose.jobs.track import run_track
from warpose.track import TrackConfig, Tracker, read_track, track, track_batch

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SMALL = Intrinsics.from_fov(160, 120, 57.0, 48.0)
# one cheap setting for every test: 32 individuals, 2e5 evaluations a tracked frame, 2e6 a full search
CFG = TrackConfig(search=track_search(population=32, seed=0), budget=2e5, full_budget=2e6)
JOINT_STAR_BOUND = 0.08  # [m] mean Joint* of the 20-frame spider track (its legs reach 0.34 m)
BAG_BOUND = 0.12  # [m] mean Joint* of the 8-frame .bag track (its first frame is the recording's second)


def _seq(frames=20, cuts=(), seed=1, motion=0.2):
    spec = SequenceSpec(frames=frames, cuts=cuts, key_every=10, motion=motion, turn=0.3, wander=0.08)
    return render_sequence("spider", spec, seed=seed, intrinsics=SMALL)


def _errors(seq, results):
    truth = seq.skeleton.pose(seq.genomes).joints()
    sym = seq.skeleton.joint_symmetries()
    j = np.array([joint_error(r.result.joint_positions, truth[r.frame]) for r in results])
    js = np.array([joint_error_sym(r.result.joint_positions, truth[r.frame], sym) for r in results])
    return j, js


@pytest.fixture(scope="module")
def seq20():
    return _seq()


@pytest.fixture(scope="module")
def tracked20(seq20):
    return list(track(seq20.points, "spider", config=CFG, device="cpu"))


# --------------------------------------------------------------------------- the tracker


def test_a_20_frame_recording_tracks_with_joint_star_under_the_bound(seq20, tracked20):
    """The 20-frame recording tracks with mean Joint* under 8 cm, every frame under 15 cm, and
    better than searching every frame from scratch at the same per-frame budget."""
    assert [r.frame for r in tracked20] == list(range(20))
    assert tracked20[0].mode == "start" and all(r.mode in ("track", "reinit") for r in tracked20[1:])
    _, js = _errors(seq20, tracked20)
    assert js.mean() < JOINT_STAR_BOUND, js.round(3)
    assert js.max() < 0.15, js.round(3)
    alone = []
    for t in (5, 10, 15):  # the same per-frame budget with nothing carried over
        tr = Tracker("spider", TrackConfig(search=CFG.search, budget=CFG.budget, full_budget=CFG.budget), device="cpu")
        tr.states[0].frame = t
        alone.append(tr.step([seq20.points[t]])[0])
    _, js_alone = _errors(seq20, alone)
    assert js[[5, 10, 15]].mean() < js_alone.mean(), (js[[5, 10, 15]], js_alone)


def test_every_tracked_frame_spends_the_per_frame_budget(tracked20):
    """Tracked frames stay within the per-frame budget (plus the previous pose's scoring on the
    new cloud, and a suspect frame's probe when it had one); full searches within the full
    budget."""
    probe = CFG.for_device("cpu").probe_budget
    for r in tracked20:
        if r.mode == "track":
            extra = probe if r.probe_fitness is not None else 0
            assert r.result.evals <= CFG.budget + len(r.points) + extra, (r.frame, r.result.evals, r.probe_fitness)
        else:
            assert r.result.evals <= CFG.full_budget + CFG.budget + len(r.points)
    probed = [r for r in tracked20 if r.mode == "track" and r.probe_fitness is not None]
    spent = sum(r.result.evals for r in tracked20 if r.mode == "track") - probe * len(probed)
    assert spent < CFG.full_budget * 2, (spent, len(probed))  # the tracked searches alone: under two full ones


def test_a_cut_is_recovered_from_without_a_manual_step():
    """A sudden jump to another pose at frame 10 makes the track lose the pose there: that frame,
    and no other, gets a full search again (exactly one re-initialisation, at the cut), and Joint*
    is back within 1.5x of its level before the cut within 5 frames (issue 28's must-show)."""
    seq = _seq(cuts=(10,), seed=2)
    cfg = replace(CFG, full_budget=1e7)  # a first frame found well (at 2e6 a probe may beat a poor track: a loss)
    out = list(track(seq.points, "spider", config=cfg, device="cpu"))
    assert [r.frame for r in out if r.mode == "reinit"] == [10], [(r.frame, r.reinit_reason) for r in out
                                                                   if r.mode == "reinit"]  # once, at the cut
    assert out[10].mode == "reinit" and out[10].lost
    assert out[10].tracked_fitness < cfg.loss_factor * out[10].reference
    _, js = _errors(seq, out)
    rec = recovery(js, [10])[0]
    assert rec["frames_to_recover"] is not None and rec["frames_to_recover"] <= 5, (js.round(3), rec)
    # the re-search never makes a frame worse on its cloud than the tracked search alone
    assert out[10].fitness >= out[10].tracked_fitness


def test_a_recording_tracks_the_same_alone_or_among_others(seq20):
    """track_batch searches several recordings along the batch axis; each recording's results
    are those it gets alone (per-frame random streams)."""
    import warpose

    other = _seq(frames=4, seed=5)
    alone = list(warpose.track(seq20.points[:4], "spider", config=CFG, device="cpu"))  # the package's API
    steps = list(track_batch([seq20.points[:4], other.points], "spider", config=CFG, device="cpu"))
    assert [len(s) for s in steps] == [2, 2, 2, 2] and [fr.recording for fr in steps[0]] == [0, 1]
    for a, s in zip(alone, steps):
        np.testing.assert_array_equal(a.result.genome, s[0].result.genome)
        assert a.fitness == s[0].fitness and a.mode == s[0].mode


def test_the_carried_population_holds_the_previous_pose_and_fresh_individuals(seq20):
    """Before a tracked frame the last rows are fresh random individuals rooted on the new
    cloud (age 0), one row is the previous pose (age 0), the rest are carried with their ages;
    the carried roots move with the cloud's centroid."""
    tr = Tracker("spider", CFG, device="cpu")
    tr.step([seq20.points[0]])
    st = tr.states[0]
    pop, age = tr._seeded_population(st, seq20.points[1], 1)
    n = CFG.n_fresh()
    assert n == 4  # 10 % of 32, rounded up
    k = 32 - n - 1
    shift = seq20.points[1].mean(axis=0) - seq20.points[0].mean(axis=0)  # the carried poses follow the centroid
    np.testing.assert_allclose(pop[:k, 0:3], st.population[:k, 0:3] + shift, atol=1e-12)
    np.testing.assert_array_equal(pop[:k, 3:], st.population[:k, 3:])
    np.testing.assert_array_equal(age[:k], st.age[:k])
    np.testing.assert_allclose(pop[k, 0:3], st.best[0:3] + shift, atol=1e-12)
    np.testing.assert_array_equal(pop[k, 3:], st.best[3:])
    assert age[k] == 0 and np.all(age[-n:] == 0)
    d = np.linalg.norm(seq20.points[1][None] - pop[-n:, None, 0:3], axis=2).min(axis=1)
    assert np.all(d < 1e-9)  # every fresh root sits on a point of the new cloud
    again, _ = tr._seeded_population(st, seq20.points[1], 1)
    np.testing.assert_array_equal(pop, again)  # fixed seeds per frame


def test_the_temporal_term_chooses_the_hypothesis_nearest_the_previous_pose(seq20):
    """With a temporal weight, among the frame's best hypotheses the one nearest the previous
    frame's pose wins unless another fits much better; weight 0 keeps the search's best."""
    from warpose.track import _Run

    tr = Tracker("spider", TrackConfig(**{**CFG.__dict__, "temporal_weight": 1e3, "temporal_candidates": 4}),
                 device="cpu")
    prev = seq20.genomes[3]
    far = seq20.genomes[15]
    pop = np.stack([far, far, prev, far] + [far] * 28)
    run = _Run(genome=far, fitness=-0.01, evals=0, history=[], generations=1, population=pop,
               age=np.zeros(32, dtype=np.int64), pop_fitness=np.zeros(32), skeleton=tr.skeleton)
    g, f, extra = tr._temporal(run, seq20.points[4], prev)
    np.testing.assert_array_equal(g, prev)
    assert extra == 5 * len(seq20.points[4]) and np.isfinite(f)
    tr0 = Tracker("spider", CFG, device="cpu")
    g0, f0, extra0 = tr0._temporal(run, seq20.points[4], prev)
    np.testing.assert_array_equal(g0, far)
    assert (f0, extra0) == (-0.01, 0)


def test_bad_tracker_settings_are_one_option_error_each():
    for kw, what in ((dict(fresh_fraction=1.0), "fresh fraction"), (dict(loss_factor=0.9), "loss factor"),
                     (dict(loss_window=0), "loss window"), (dict(temporal_weight=-1.0), "temporal weight"),
                     (dict(budget=0.0), "budget"), (dict(temporal_candidates=99), "temporal candidates"),
                     (dict(track_steps=0), "track steps"), (dict(track_steps=2.5), "track steps")):
        with pytest.raises(OptionError, match=what):
            TrackConfig(**{**CFG.__dict__, **kw}).validate()


def test_track_steps_set_the_tracked_frames_hill_climb_and_leave_the_full_search_alone(seq20):
    # more steps a generation: fewer generations for the same budget in a tracked frame; the
    # first frame's full search is the same as without the option
    frames = seq20.points[:3]
    cfg = replace(CFG, budget=4e5)
    plain = list(track(frames, "spider", config=cfg, device="cpu"))
    longer = list(track(frames, "spider", config=replace(cfg, track_steps=2 * cfg.search.hill_climb_steps), device="cpu"))
    assert plain[0].result.generations == longer[0].result.generations
    np.testing.assert_array_equal(plain[0].result.genome, longer[0].result.genome)
    for a, b in zip(plain[1:], longer[1:]):
        assert a.mode == b.mode == "track"
        assert b.result.generations < a.result.generations
        assert b.result.evals <= cfg.budget + len(frames[1]) and np.isfinite(b.fitness)  # + the carried elite's scoring


# --------------------------------------------------------------------------- synthetic recordings


def test_a_synthetic_recording_moves_smoothly_within_the_bounds_and_jumps_at_its_cuts():
    skel_name = "humanoid"
    spec = SequenceSpec(frames=60, cuts=(30,), key_every=15, motion=0.3, turn=0.4)
    g = make_trajectory(skel_name, spec, np.random.default_rng(3), intrinsics="paper")
    g2 = make_trajectory(skel_name, spec, np.random.default_rng(3), intrinsics="paper")
    np.testing.assert_array_equal(g, g2)
    from warpose.skeleton import load_skeleton
    from warpose.synth import collision_pairs_hit, in_frame

    skel = load_skeleton(skel_name)
    assert g.shape == (60, skel.n_genome)
    assert g[:, 7:].min() >= 0.0 and g[:, 7:].max() <= 1.0
    np.testing.assert_allclose(np.linalg.norm(g[:, 3:7], axis=1), 1.0, atol=1e-9)
    rot = sorted(int(s) for s in skel.table.rot_slot if s >= 0)
    step = np.abs(np.diff(g[:, rot], axis=0)).max(axis=1)
    smooth = np.delete(step, 29)  # every step but the one into the cut
    # a cosine ease over a span of at least 2/3 key_every frames moves at most motion * pi / (2 span)
    assert smooth.max() <= spec.motion * np.pi / (2 * (2 / 3) * spec.key_every) + 1e-9, smooth.max()
    assert step[29] > 3 * smooth.max()
    body = sorted(int(s) for s in np.concatenate([skel.table.len_slot, skel.table.rad_slot]) if s >= 0)
    assert np.ptp(g[:, body], axis=0).max() == 0.0  # one body: lengths and radii held
    for x in g:
        pose = skel.pose(x)
        assert not collision_pairs_hit(skel, pose).any() and in_frame(skel, pose, "paper")


def test_synth_sequence_writes_a_recording_that_opens_as_one(tmp_path):
    from warpose.cli import main

    out = tmp_path / "rec"
    intr = tmp_path / "small.json"
    intr.write_text(json.dumps(SMALL.to_dict()))
    assert main(["synth", "--skeleton", "spider", "--sequence", "12", "--cut", "1", "--fps", "25", "--out", str(out),
                 "--intrinsics", str(intr), "--quiet"]) == 0
    info = json.loads((out / "dataset.json").read_text())
    assert info["complete"] is True and info["sequence"]["cuts"] == [6] and info["images"] == 12
    truths = [json.loads((out / f"{i:04d}_truth.json").read_text()) for i in range(12)]
    assert [t["frame"] for t in truths] == list(range(12)) and [t["cut"] for t in truths].count(True) == 1
    assert truths[6]["cut"] and truths[3]["time"] == pytest.approx(3 / 25)
    rec = open_recording(out)
    assert (rec.kind, rec.n_frames, rec.fps, rec.intrinsics) == ("png", 12, 25.0, SMALL)
    assert rec.intrinsics_from.endswith("intrinsics.json")
    fr = rec.frame(4)
    assert fr.depth.shape == (120, 160) and fr.time == pytest.approx(4 / 25)
    assert main(["synth", "--cut", "2", "--out", str(tmp_path / "x"), "--quiet"]) == 2  # --cut needs --sequence


# --------------------------------------------------------------------------- recordings in


def _write_pngs(folder: Path, depths, names, scale=1000.0):
    from warpose.io import write_depth_png

    folder.mkdir(parents=True, exist_ok=True)
    for d, n in zip(depths, names):
        write_depth_png(folder / n, d, depth_scale=scale)


def test_a_png_folder_or_glob_plays_in_natural_name_order(tmp_path, seq20):
    names = ["f10.png", "f2.png", "f1.png"]
    _write_pngs(tmp_path / "p", [seq20.depth[10], seq20.depth[2], seq20.depth[1]], names)
    (tmp_path / "p" / "intrinsics.json").write_text(json.dumps(SMALL.to_dict()))
    for src in (tmp_path / "p", str(tmp_path / "p" / "f*.png")):
        rec = open_recording(src, fps=10)
        assert [Path(f).name for f in rec.files] == ["f1.png", "f2.png", "f10.png"]
        assert rec.fps == 10.0 and rec.frame(2).time == pytest.approx(0.2)
        np.testing.assert_allclose(rec.frame(2).depth, seq20.depth[10], atol=6e-4)
    with pytest.raises(InputError, match="intrinsics"):
        open_recording(tmp_path / "p", intrinsics="kinect")  # 640 x 480 for 160 x 120 images


def test_a_tum_folder_reads_depth_txt_at_scale_5000_with_its_timestamps(tmp_path, seq20):
    folder = tmp_path / "tum"
    _write_pngs(folder / "depth", seq20.depth[:3], ["a.png", "b.png", "c.png"], scale=5000.0)
    (folder / "depth.txt").write_text("# depth maps\n# timestamp filename\n100.00 depth/a.png\n100.05 depth/b.png\n"
                                      "100.10 depth/c.png\n")
    rec = open_recording(folder, intrinsics=SMALL)
    assert rec.kind == "tum" and rec.depth_scale == 5000.0 and rec.fps == pytest.approx(20.0)
    np.testing.assert_allclose(rec.times, [0.0, 0.05, 0.1])
    np.testing.assert_allclose(rec.frame(1).depth, seq20.depth[1], atol=1.1e-4)
    with pytest.raises(InputError, match=r"intrinsics \(tum"):  # the tum preset by default: 640 x 480
        open_recording(folder)
    (folder / "depth.txt").write_text("100.0 depth/a.png\nnot-a-time depth/b.png\n")
    with pytest.raises(InputError, match="depth.txt:2: timestamp"):
        open_recording(folder, intrinsics=SMALL)


def test_an_npy_stack_reads_meters_or_raw_units(tmp_path, seq20):
    (tmp_path / "intrinsics.json").write_text(json.dumps(SMALL.to_dict()))
    m = np.stack(seq20.depth[:3])
    np.save(tmp_path / "m.npy", m)
    np.save(tmp_path / "raw.npy", np.rint(m * 1000).astype(np.uint16))
    a, b = open_recording(tmp_path / "m.npy"), open_recording(tmp_path / "raw.npy")
    assert (a.n_frames, a.depth_scale, b.depth_scale) == (3, 1.0, 1000.0)
    np.testing.assert_array_equal(a.frame(2).depth, m[2])
    np.testing.assert_allclose(b.frame(2).depth, m[2], atol=6e-4)
    np.save(tmp_path / "bad.npy", m[0])
    with pytest.raises(InputError, match=r"\(T, H, W\)"):
        open_recording(tmp_path / "bad.npy")
    with pytest.raises(OptionError, match="meters already"):
        open_recording(tmp_path / "m.npy", depth_scale=1000)


def test_the_bag_writer_uses_the_message_md5s_ros_publishes():
    import bagkit

    known = {"std_msgs/Header": "2176decaecbce78abc3b96ef049fabed", "sensor_msgs/Image": "060021388200f6f0f447d0fcd9c64743",
             "sensor_msgs/CameraInfo": "c9a58c1b0b154e0e6da7578cb991d214",
             "diagnostic_msgs/KeyValue": "cf57fdc6617a881a88c16e768132149c",
             "geometry_msgs/Transform": "ac9eff44abf714214112b05d54a3cf9b",
             "std_msgs/UInt32": "304a39449588c7f8ce2df6e8001c5fce", "std_msgs/Float32": "73fcbf46b49191e672908e50842a83d4",
             "std_msgs/String": "992ce8a1687cec8c8bd883ec73ca41d1"}
    for name, md5 in known.items():
        assert bagkit.md5sum(name) == md5, name


@pytest.fixture(scope="module")
def bag(tmp_path_factory, seq20):
    pytest.importorskip("open3d")
    sys.path.insert(0, str(HERE))
    import bagkit

    path = tmp_path_factory.mktemp("bag") / "spider.bag"
    return bagkit.write_realsense_bag(path, seq20.depth[:9], SMALL, fps=30, depth_units=0.001)


def test_a_realsense_bag_brings_its_intrinsics_depth_scale_and_frames(bag, seq20):
    """Open3D's RSBagReader reads the bag: the camera and depth scale come from the file, and
    the frames are the recorded ones (Open3D 0.20 leaves the first frameset out)."""
    rec = open_recording(bag)
    assert rec.kind == "bag" and rec.n_frames == 8 and rec.fps == 30.0
    assert rec.depth_scale == pytest.approx(1000.0, rel=1e-6)
    assert (rec.intrinsics.width, rec.intrinsics.height) == (160, 120)
    np.testing.assert_allclose([rec.intrinsics.fx, rec.intrinsics.fy, rec.intrinsics.cx, rec.intrinsics.cy],
                               [SMALL.fx, SMALL.fy, SMALL.cx, SMALL.cy], rtol=1e-6)
    frames = list(rec.frames())
    assert len(frames) == 8
    for fr in frames:
        want = seq20.depth[fr.index + 1]
        assert np.array_equal(fr.depth > 0, want > 0)
        np.testing.assert_allclose(fr.depth[want > 0], want[want > 0], atol=6e-4)
    with pytest.raises(OptionError, match="own intrinsics"):
        open_recording(bag, intrinsics="kinect")


def test_a_realsense_bag_tracks_end_to_end(bag, seq20, tmp_path):
    """warpose track on the .bag: every frame tracked, Joint* against the truth under 12 cm."""
    from warpose.cli import main

    out = tmp_path / "t"
    assert main(["track", str(bag), "--skeleton", "spider", "--population", "32", "--budget", "2e5",
                 "--full-budget", "2e6", "--clean", "off", "--device", "cpu", "--out", str(out), "--no-video",
                 "--quiet"]) == 0
    rows = read_track(out / "track.jsonl")
    assert [r["track"]["frame"] for r in rows] == list(range(8))
    truth = seq20.skeleton.pose(seq20.genomes[1:9]).joints()
    sym = seq20.skeleton.joint_symmetries()
    js = [joint_error_sym(np.asarray(r["joint_positions"]), truth[i], sym) for i, r in enumerate(rows)]
    assert np.mean(js) < BAG_BOUND, np.round(js, 3)
    assert (out / "track.usda").is_file()


# --------------------------------------------------------------------------- the job and its outputs


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    """A 10-frame spider recording on disk (one cut), tracked by warpose track into a folder."""
    from warpose.cli import main

    base = tmp_path_factory.mktemp("job")
    data = base / "rec"
    write_sequence("spider", SequenceSpec(frames=10, cuts=(5,), key_every=10, motion=0.2, turn=0.3, wander=0.08),
                   data, seed=4, intrinsics=SMALL)
    out = base / "out"
    args = ["track", str(data), "--skeleton", "spider", "--population", "32", "--budget", "2e5", "--full-budget",
            "2e6", "--clean", "off", "--device", "cpu", "--out", str(out), "--quiet"]
    from warpose.extras import available

    if not available("video"):
        args.insert(-1, "--no-video")
    assert main(args) == 0
    return data, out, args


def _stable(line: str) -> dict:
    """A result line without its wall-clock fields."""
    d = json.loads(line)
    d.pop("seconds")
    d["track"].pop("seconds")
    return d


def test_the_usd_has_one_time_sample_per_frame_at_the_recordings_rate(job):
    pytest.importorskip("pxr")
    from pxr import Usd, UsdGeom, UsdSkel

    data, out, _ = job
    rows = read_track(out / "track.jsonl")
    stage = Usd.Stage.Open(str(out / "track.usda"))
    assert stage.GetTimeCodesPerSecond() == 30.0 and stage.GetEndTimeCode() == 9.0
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/Warpose/Pose/Animation"))
    assert anim.GetTranslationsAttr().GetTimeSamples() == [float(i) for i in range(10)]
    assert anim.GetRotationsAttr().GetNumTimeSamples() == 10
    pts = UsdGeom.Points(stage.GetPrimAtPath("/Warpose/Points"))
    assert pts.GetPointsAttr().GetNumTimeSamples() == 10
    joints = stage.GetPrimAtPath("/Warpose").GetAttribute("warpose:jointPositions")
    for t in (0, 5, 9):
        np.testing.assert_allclose(np.array(joints.Get(t)), np.array(rows[t]["joint_positions"]), atol=1e-9)
        cloud = np.array(pts.GetPointsAttr().Get(t))
        assert 0 < len(cloud) <= 4096


def test_the_mp4_decodes_to_one_frame_per_input_frame_of_its_size(job):
    pytest.importorskip("av", reason="the video extra (PyAV) is not installed")
    from warpose.video import read_video_frames

    _, out, _ = job
    assert read_video_frames(out / "track.mp4") == (10, 160, 120)


def test_the_plot_and_the_eval_of_a_track(job, capsys):
    from warpose.cli import main

    data, out, _ = job
    assert (out / "track.png").stat().st_size > 10_000
    assert main(["eval", str(out / "track.jsonl"), "--data", str(data), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert [r["frame"] for r in ev["frames"]] == list(range(10))
    assert [c["frame"] for c in ev["cuts"]] == [5] and set(ev["summary"]) >= {"Joint", "JointSym", "Fit"}
    assert ev["frames"][5]["cut"] is True and ev["frames"][5]["mode"] == "reinit"
    assert main(["eval", str(out / "track.jsonl"), "--data", str(data)]) == 0
    text = capsys.readouterr().out
    assert "cut at frame 5" in text and "Joint*" in text


def test_recovery_counts_the_frames_until_joint_is_back():
    j = [0.10, 0.10, 0.10, 0.50, 0.40, 0.14, 0.10, 0.90, 0.80, 0.70]
    r = recovery(j, [3, 7], window=3)
    assert [x["frames_to_recover"] for x in r] == [2, None]
    assert r[0]["before"] == pytest.approx(0.10)


def test_a_rerun_of_a_finished_track_changes_nothing_and_other_settings_are_refused(job, capsys):
    from warpose.cli import main
    from warpose.view import load_frames

    _, out, args = job
    before = (out / "track.jsonl").read_text()
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert main(args) == 0
    assert (out / "track.jsonl").read_text() == before
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == stamps  # nothing rewritten
    assert len(load_frames(out / "track.jsonl")) == 10  # warpose view plays the track
    assert main(args + ["--budget", "3e5"]) == 2  # the later --budget wins: other settings
    err = capsys.readouterr().err
    assert err.startswith("warpose: error:") and "--force" in err and len(err.strip().splitlines()) == 1


def _kill_after(args, jsonl: Path, lines: int, timeout=240.0):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = start([sys.executable, "-m", "warpose", *args], env=env, stdout=subprocess.DEVNULL,
              stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < timeout_s(timeout):
            if jsonl.exists() and jsonl.read_text().count("\n") >= lines:
                os.kill(p.pid, signal.SIGKILL)
                p.wait()
                return
            if p.poll() is not None:
                pytest.fail(f"warpose track ended (exit {p.returncode}) before {lines} lines")
            time.sleep(0.02)
        pytest.fail("warpose track did not write its lines in time")
    finally:
        stop(p, signal.SIGKILL)  # its process group, however the wait ended


def test_the_jsonl_resumes_after_a_kill_and_ends_equal_to_an_uninterrupted_run(job, tmp_path):
    """A track killed (SIGKILL) part-way resumes when the command runs again and ends with the
    lines of an uninterrupted run (timing fields aside)."""
    from warpose.cli import main

    data, out, args = job
    killed = tmp_path / "k"
    kargs = [a if a != str(out) else str(killed) for a in args]
    _kill_after(kargs[:-1] + ["--no-video", "--no-usd", "--no-plot"], killed / "track.jsonl", 3)
    n = (killed / "track.jsonl").read_text().count("\n")
    assert 3 <= n < 10
    assert main(kargs) == 0
    whole = [_stable(x) for x in (out / "track.jsonl").read_text().splitlines()]
    resumed = [_stable(x) for x in (killed / "track.jsonl").read_text().splitlines()]
    assert resumed == whole


def test_a_kill_between_the_state_and_its_line_or_mid_line_resumes_too(job, tmp_path, monkeypatch):
    """The two unlucky places: after the state file of frame t but before its line (the line
    is in the state file), and with a line cut off part-way (it is dropped and redone)."""
    import warpose.jobs.track as wt

    data, out, args = job
    whole = [_stable(x) for x in (out / "track.jsonl").read_text().splitlines()]
    kw = dict(skeleton="spider", config=TrackConfig(search=track_search(population=32, seed=0), budget=2e5,
                                                    full_budget=2e6),
              device="cpu", usd=False, video=False, plot=False)
    target = tmp_path / "s"
    real = wt._Output.append
    calls = {"n": 0}

    def dying_append(self, line):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt  # the state of frame 3 is written, its line is not
        real(self, line)

    monkeypatch.setattr(wt._Output, "append", dying_append)
    with pytest.raises(KeyboardInterrupt):
        run_track([data], target, **kw)
    monkeypatch.setattr(wt._Output, "append", real)
    assert (target / "track.jsonl").read_text().count("\n") == 3
    with open(target / "track.jsonl", "a") as f:
        f.write('{"format": "warpose-result/1", "cut off')  # and a line cut off after it
    run_track([data], target, **kw)
    assert [_stable(x) for x in (target / "track.jsonl").read_text().splitlines()] == whole


def test_track_bad_inputs_are_one_line_errors(tmp_path, capsys):
    from warpose.cli import main

    for argv, what in ((["track", str(tmp_path / "nothing")], "not found"),
                       (["track", str(tmp_path), "--fresh", "1"], "fresh fraction"),
                       (["track", str(tmp_path / "*.png")], "matches no file")):
        assert main(argv + ["--out", str(tmp_path / "o"), "--quiet", "--no-video"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("warpose: error:") and what in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o" / "track.jsonl").exists()


def test_a_search_started_from_an_initial_elite_returns_nothing_worse(seq20):
    """run_search(initial_elite=...) scores the given poses on their clouds first: the result is
    never worse than them, the evaluations counted on the device are those planned (the
    scoring included), and a search without one still starts from its given population."""
    from warpose.search import run_search
    from warpose.skeleton import load_skeleton

    skel = load_skeleton("spider")
    cfg = SearchConfig(budget=2e5, population=16, seed=1)
    clouds = [seq20.points[3], seq20.points[7]]
    good = np.stack([seq20.genomes[3], seq20.genomes[7]])  # the true poses: fitness about 0
    out = run_search(skel, clouds, cfg, "cpu", initial_elite=good)
    plain = run_search(skel, clouds, cfg, "cpu")
    assert np.all(out.fitness >= -2e-3) and np.all(out.fitness > plain.fitness)
    np.testing.assert_array_equal(out.evals, out.planned_evals)
    np.testing.assert_array_equal(out.evals, plain.evals + np.array([len(c) for c in clouds]))
    with pytest.raises(OptionError, match="initial elite"):
        run_search(skel, clouds, cfg, "cpu", initial_elite=good[:1])
    pop = np.repeat(good[:, None], 16, axis=1)  # a given population is searched from, elite or not
    kept = run_search(skel, clouds, cfg, "cpu", initial=pop)
    assert np.all(kept.fitness >= -2e-3)
