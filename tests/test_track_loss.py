"""The tracker's loss test and its re-initialisation (issue 28, :mod:`warpose.track_loss`).

The recordings are the synthetic spiders of ``test_track`` (a 160 x 120 camera, 32
individuals, 2e5 evaluations a tracked frame, 2e6 a full search, the probe's default 1e6), so
every track here is a few seconds on the CPU. A **hard frame** is a frame whose cloud got 2.5 cm
of Gaussian noise on every point: the tracked pose is still right there, but its fitness drops
about as far as at a cut. Accuracy is Joint* (the spider's eight legs are alike).
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from test_track import CFG, _errors, _seq, job  # noqa: F401  (job: the on-disk track fixture)
from warpose.errors import OptionError
from warpose.metrics import recovery
from warpose.search.model import arbitration_images, symmetric_images
from warpose.skeleton import load_skeleton
from warpose.track import TrackConfig, read_track, track
from warpose.track_loss import MAD_SCALE, fresh_population, loss_threshold, probe_beats, probe_loses, reinit_population

CUT = 10
HARD = (4, 15)  # noise bursts: one frame each, before and after the cut
NOISE = 0.025  # [m]
RECOVER_FRAMES = 5  # the bound: Joint* back within 1.5x of its level before the cut within 5 frames
#: the old rule alone: a frame below 1.5 x the window's median re-initialises, no probe, no persistence
RATIO_ONLY = dict(loss_mad=0.0, probe_budget=0, loss_frames=1)


def _hard_recording(seed):
    seq = _seq(cuts=(CUT,), seed=seed)
    rng = np.random.default_rng([seed, 28])
    pts = [p + rng.normal(size=p.shape) * NOISE if t in HARD else p for t, p in enumerate(seq.points)]
    return seq, pts


@pytest.mark.parametrize("seed", [3, 2])
def test_one_cut_among_hard_frames_re_initialises_once_at_the_cut_and_recovers_within_5_frames(seed):
    """A 20-frame recording with a cut at frame 10 and two hard frames (4, 15): one
    re-initialisation at the cut or the frame right after, with its reason recorded, none at
    a hard frame, and Joint* back within 1.5x of its level before the cut within 5 frames.
    A hard frame's search on its noisy cloud may leave the carried population off the body,
    and the next frame's probe from scratch then finds a pose 1.5 times fitter than the
    track (recording 3 at frame 16 with today's streams): such a
    re-initialisation is allowed, as one whose probe beat the track and whose pose is fitter,
    never one of persistence. (The recording without hard frames, ``test_track``'s cut test,
    re-initialises at its cut only.) The plain ratio rule on the same frames re-initialises at
    a hard frame too (so they are hard)."""
    seq, pts = _hard_recording(seed)
    out = list(track(pts, "spider", config=CFG, device="cpu"))
    at_cut = [r.frame for r in out if r.mode == "reinit" and r.frame in (CUT, CUT + 1)]
    others = [r for r in out if r.mode == "reinit" and r.frame not in (CUT, CUT + 1)]
    assert len(at_cut) == 1, [(r.frame, r.mode, r.reinit_reason) for r in out]
    for r in others:
        assert r.frame not in HARD and "beats the track" in r.reinit_reason, (r.frame, r.reinit_reason)
        assert r.fitness > r.tracked_fitness, (r.frame, r.fitness, r.tracked_fitness)
    r = out[at_cut[0]]
    assert r.lost and r.suspect and r.reinit_reason and "below" in r.reinit_reason
    assert r.fitness >= r.tracked_fitness  # the full search never makes the frame worse than the track
    for t in HARD:  # suspect, probed, and kept: the probe from scratch did not beat the track
        assert out[t].mode == "track" and out[t].suspect and out[t].probe_fitness is not None, out[t]
        assert out[t].reinit_reason is None
    _, js = _errors(seq, out)
    rec = recovery(js, [CUT])[0]
    assert rec["frames_to_recover"] is not None and rec["frames_to_recover"] <= RECOVER_FRAMES, (js.round(3), rec)
    ratio = list(track(pts, "spider", config=replace(CFG, **RATIO_ONLY), device="cpu"))
    assert {r.frame for r in ratio if r.mode == "reinit"} & set(HARD), [(r.frame, r.mode) for r in ratio]


def test_without_a_probe_a_loss_re_initialises_after_loss_frames_consecutive_suspect_frames():
    """probe_budget 0: the cut's frame and the next are suspect, the second re-initialises
    (loss_frames 2), and its reason says so; a single hard frame never does."""
    seq, pts = _hard_recording(2)
    out = list(track(pts, "spider", config=replace(CFG, probe_budget=0, loss_frames=2), device="cpu"))
    assert out[CUT].suspect and out[CUT].mode == "track" and out[CUT].evidence == 1
    assert out[CUT + 1].mode == "reinit" and out[CUT + 1].evidence == 2, [(r.frame, r.mode) for r in out]
    assert "suspect 2 consecutive" in out[CUT + 1].reinit_reason and "short search" not in out[CUT + 1].reinit_reason
    assert all(out[t].mode == "track" and out[t].probe_fitness is None for t in HARD)


def test_the_loss_threshold_is_the_median_less_the_larger_of_the_mad_and_the_relative_margin():
    w = [-0.10, -0.11, -0.09, -0.10, -0.30]  # one outlier: the median and MAD barely move
    c = loss_threshold(w, -0.2, factor=1.5, mad_k=2.0)
    assert c.median == pytest.approx(-0.10) and c.mad == pytest.approx(0.01)
    assert c.threshold == pytest.approx(-0.10 - 0.05) and c.suspect  # 0.5 x |median| > 2 x 1.4826 x 0.01
    wide = loss_threshold(w, -0.2, factor=1.5, mad_k=8.0)  # 8 MADs = 0.119: the spread wins
    assert wide.threshold == pytest.approx(-0.10 - 8 * MAD_SCALE * 0.01) and not wide.suspect
    assert not loss_threshold([], -1.0, factor=1.5, mad_k=4.0).suspect
    assert not loss_threshold(w, -9.0, factor=float("inf"), mad_k=4.0).suspect
    assert loss_threshold(w, float("nan"), factor=1.5, mad_k=4.0).suspect
    assert probe_beats(-0.06, -0.1, 1.5) and not probe_beats(-0.07, -0.1, 1.5)  # 1.5x better: -0.0667
    assert probe_loses(-0.11, -0.1) and probe_loses(-0.1, -0.1) and not probe_loses(-0.09, -0.1)
    assert probe_loses(float("nan"), -0.1) and not probe_loses(-0.1, float("nan"))


def test_a_near_perfect_track_is_not_suspect_at_every_small_dip():
    """The H200 track of 2026-12-20 (benchmarks/results/h200-2026-12-20/track.txt): fitness
    about -4e-5 with a MAD of 0, and frames at -8e-5 were suspect, probed (the probe from scratch
    far worse) and re-initialised after three in a row. The floor keeps such a dip below the
    test; a real loss (a hundredfold drop) is still suspect."""
    w = [-3.9e-5, -3.87e-5, -3.87e-5, -3.9e-5, -3.87e-5]
    assert loss_threshold(w, -7.9e-5, factor=1.5, mad_k=4.0, floor=0.0).suspect  # without the floor: suspect
    c = loss_threshold(w, -7.9e-5, factor=1.5, mad_k=4.0, floor=1e-3)
    assert not c.suspect and c.threshold == pytest.approx(-3.87e-5 - 1e-3)
    assert loss_threshold(w, -4e-3, factor=1.5, mad_k=4.0, floor=1e-3).suspect
    assert probe_loses(-2.15e-4, -7.9e-5)  # and its probe would have cleared it


def test_a_suspect_frame_whose_probe_does_no_better_than_the_track_is_a_good_frame():
    """A suspect frame whose probe does no better than the track is a hard frame: its count of
    suspect frames is 0 and it is never re-initialised, on both recordings (at least one such
    frame each, so the rule is exercised); a re-initialisation away from the cut is one whose
    probe beat the track by loss_factor, never a persistence of cleared frames."""
    for seed in (2, 3):
        seq, pts = _hard_recording(seed)
        out = list(track(pts, "spider", config=CFG, device="cpu"))
        cleared = [r for r in out if r.mode == "track" and r.probe_fitness is not None
                   and probe_loses(r.probe_fitness, r.tracked_fitness)]
        assert cleared, [(r.frame, r.mode, r.tracked_fitness, r.probe_fitness) for r in out]
        assert all(r.evidence == 0 and r.reinit_reason is None for r in cleared), cleared
        for r in out:
            if r.mode == "reinit" and r.frame not in (CUT, CUT + 1):
                assert "beats the track" in r.reinit_reason, (r.frame, r.reinit_reason)


def test_a_re_initialisation_starts_from_the_last_good_pose_its_images_and_cloud_starts():
    skel = load_skeleton("spider")
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(500, 3)) * 0.1 + [0.3, 0.0, 2.0]
    good = skel.random_genomes(np.random.default_rng(1), 1, pts)[0]
    was = np.mean(pts, axis=0) - [0.05, 0.0, 0.0]  # the cloud moved 5 cm along x since the good frame
    seeds = [skel.random_genomes(np.random.default_rng(k), 1, pts)[0] for k in (2, 3)]
    pop, n = reinit_population(skel, pts, 64, np.random.default_rng(4), good=good, good_centroid=was, seeds=seeds,
                               cloud_share=0.5)
    maps, turns = arbitration_images(skel)
    moved = good.copy()
    moved[0:3] += [0.05, 0.0, 0.0]
    T = len(maps)
    assert pop.shape == (64, skel.n_genome) and n == T + 2 and T >= 4
    np.testing.assert_allclose(pop[:T], symmetric_images(skel, moved, maps, turns))  # row 0 the pose itself
    np.testing.assert_allclose(pop[0], moved)
    np.testing.assert_allclose(pop[T:T + 2], np.stack(seeds))
    rest = pop[n:]
    k = int(round(0.5 * len(rest)))
    np.testing.assert_allclose(rest, fresh_population(skel, pts, len(rest), np.random.default_rng(4), 0.5))
    # cloud-read starts: roots placed from the cloud's centre and axes, the rest on cloud points
    assert np.all(np.abs(np.linalg.norm(rest[:k, 3:7], axis=1) - 1) < 1e-9)
    assert np.all(np.isin(rest[k:, 0], pts[:, 0]))
    tiny, m = reinit_population(skel, pts, 4, np.random.default_rng(4), good=good, good_centroid=was, seeds=seeds,
                                cloud_share=0.5)
    assert tiny.shape[0] == 4 and m == 3  # the track fills all rows but one start from scratch


def test_bad_loss_settings_are_one_option_error_each():
    for kw, what in ((dict(loss_mad=-1.0), "loss MAD"), (dict(loss_frames=0), "loss frames"),
                     (dict(loss_frames=1.5), "loss frames"), (dict(reinit_cloud_starts=1.5), "cloud starts"),
                     (dict(probe_budget=-5.0), "probe budget: budget must be")):
        with pytest.raises(OptionError, match=what):
            TrackConfig(**{**CFG.__dict__, **kw}).validate()
    assert TrackConfig(probe_budget=0).validate().probe_budget == 0
    assert TrackConfig(budget=2e5).for_device("cpu").probe_budget == 1e6  # 5 tracked frames' budgets
    assert TrackConfig(budget=2e5, full_budget=3e5).for_device("cpu").probe_budget == 3e5  # never above a full search
    assert TrackConfig().for_device("cuda").probe_budget == 5e7


def test_the_track_jsonl_says_why_each_frame_was_re_initialised(job):  # noqa: F811
    _, out, _ = job
    rows = read_track(out / "track.jsonl")
    recs = [d["track"] for d in rows]
    assert recs[0]["reinit_reason"] == "start"
    for r in recs[1:]:
        assert set(r) >= {"threshold", "suspect", "probe_fitness", "evidence", "reinit_reason"}
        assert (r["reinit_reason"] is not None) == (r["mode"] == "reinit"), r
        if r["mode"] == "reinit":
            assert r["suspect"] and "below" in r["reinit_reason"] and r["threshold"] is not None
    assert any(r["mode"] == "reinit" for r in recs), recs
    json.dumps(rows)  # plain JSON all through


# --------------------------------------------------------------------------- the eval of a track (issue 26)


def test_a_track_that_never_held_never_reads_as_a_recovery():
    """Issue 26: 30 frames at 1.1 m, a cut, and no better after it: "never within", not "back
    within 1.5x after 0 frame(s)"; a track off before its cut that then holds is measured
    against its best level, with the frames truly within counted."""
    from warpose.metrics import recovery, recovery_line

    never = recovery([1.1] * 30 + [1.1] * 30, [30], size=1.9)[0]
    assert never["frames_to_recover"] is None and never["within"] == 0 and not never["on_before"]
    text = recovery_line(never)
    assert "never within 1.5x" in text and "back within" not in text and "off before the cut" in text
    later = recovery([1.1] * 30 + [1.1, 0.5, 0.12] + [0.1] * 27, [30], size=1.9)[0]
    assert later["reference"] == pytest.approx(0.1) and later["frames_to_recover"] == 2 and later["within"] == 28
    assert "back within 1.5x of 0.100 m and on the body (<= 0.38 m) after 2 frame(s) (28 of 30" in recovery_line(later)
    held = recovery([0.1] * 10 + [0.6, 0.12, 0.1], [10], size=1.9)[0]  # on before the cut: its own level
    assert held["on_before"] and held["reference"] == pytest.approx(0.1) and held["frames_to_recover"] == 1
    # the absolute test reads body_joint (Joint*): swapped like limbs are still on the body
    swapped = recovery([0.1] * 10 + [0.5] * 3, [10], size=1.0, body_joint=[0.05] * 13)[0]
    assert swapped["on_before"] and swapped["within"] == 0  # 0.5 > 1.5 x 0.1 on Joint itself


def test_a_millimetre_track_recovers_within_the_floor_not_within_one_and_a_half_millimetres():
    """A track at 1-3 mm whose cut frame lands at 12 mm, then 4 mm: with the body's size the
    tolerance is at least RECOVERY_FLOOR x size (1.9 cm on 1.9 m), so the cut's own frame is
    within; without the floor (or the size) 1.5x the level before the cut (3.3 mm) is asked, and the
    frames at 4 mm never are. 3 cm stays outside the floor."""
    from warpose.metrics import RECOVERY_FLOOR, recovery, recovery_line

    j = [0.001, 0.003] * 10 + [0.012, 0.004, 0.004, 0.004]
    got = recovery(j, [20], size=1.9)[0]
    assert got["tolerance"] == pytest.approx(RECOVERY_FLOOR * 1.9) and got["on_before"]
    assert got["frames_to_recover"] == 0 and got["within"] == 4
    assert "(at least 0.019 m)" in recovery_line(got)
    strict = recovery(j, [20], size=1.9, floor=0.0)[0]
    assert strict["frames_to_recover"] is None and strict["tolerance"] == pytest.approx(1.5 * 0.0022)  # its level
    assert recovery(j, [20])[0]["frames_to_recover"] is None  # no size: no floor
    late = recovery([0.002] * 20 + [0.03, 0.03, 0.01], [20], size=1.9)[0]
    assert late["frames_to_recover"] == 2



def test_the_body_size_is_the_largest_diagonal_of_the_joints_box_over_the_frames():
    from warpose.metrics import body_size

    one = np.array([[0.0, 0.0, 0.0], [0.3, 0.4, 0.0]])
    assert body_size(one) == pytest.approx(0.5)
    assert body_size(np.stack([one, 2 * one])) == pytest.approx(1.0)


def test_warpose_eval_of_a_track_off_its_body_says_never_within(job, tmp_path, capsys):  # noqa: F811
    """The eval of a track whose every pose sits 2 m off the body prints "never within" for its cut."""
    from warpose.cli import main

    data, out, _ = job
    rows = read_track(out / "track.jsonl")
    for d in rows:
        d["joint_positions"] = (np.asarray(d["joint_positions"]) + [2.0, 0.0, 0.0]).tolist()
    bad = tmp_path / "track.jsonl"
    bad.write_text("".join(json.dumps(d) + "\n" for d in rows))
    assert main(["eval", str(bad), "--data", str(data)]) == 0
    text = capsys.readouterr().out
    line = [x for x in text.splitlines() if "cut at frame 5" in x]
    assert line and "never within 1.5x" in line[0] and "back within" not in line[0], text


# --------------------------------------------------------------------------- CPU-sized defaults (issue 26)


def test_a_cpu_track_says_its_full_searches_are_cpu_sized_and_a_gpu_one_does_not():
    from warpose.track import DEVICE_BUDGETS, budget_note

    assert budget_note(TrackConfig(), "cpu") == "CPU: full searches at 1e8; pass --full-budget 1e9 for the paper's budget"
    assert budget_note(TrackConfig(), "cuda:0") is None
    assert budget_note(TrackConfig(full_budget=1e8), "cpu") is None  # a budget given: nothing to say
    assert TrackConfig().for_device("cpu").full_budget == 1e8 == DEVICE_BUDGETS["cpu"]["full_budget"]
    assert TrackConfig().for_device("cuda").full_budget == 1e9


def test_warpose_track_prints_the_cpu_note_on_stderr_and_help_names_the_papers_budget(tmp_path, capsys, monkeypatch):
    """The CLI takes the note and the defaults from warpose.track (the CPU's default full
    budget made small here, so that the run stays cheap: the note follows it)."""
    from warpose.cli import main
    from warpose.synth_sequence import write_sequence
    from warpose.track import DEVICE_BUDGETS
    from test_track import SMALL
    from warpose.synth_sequence import SequenceSpec

    data = tmp_path / "rec"
    write_sequence("spider", SequenceSpec(frames=2, key_every=10, motion=0.2, turn=0.3, wander=0.08), data, seed=4,
                   intrinsics=SMALL)
    monkeypatch.setitem(DEVICE_BUDGETS["cpu"], "full_budget", 2e6)
    args = ["track", str(data), "--skeleton", "spider", "--population", "32", "--budget", "2e5", "--clean", "off",
            "--device", "cpu", "--no-video", "--no-usd", "--no-plot"]
    assert main(args + ["--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "CPU: full searches at 2e6; pass --full-budget 1e9 for the paper's budget" in err, err
    assert main(args + ["--out", str(tmp_path / "out2"), "--full-budget", "2e6"]) == 0
    assert "CPU: full searches" not in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["track", "--help"])
    helptext = " ".join(capsys.readouterr().out.split())
    assert "for the paper's budget" in helptext and "--probe-budget" in helptext


# --------------------------------------------------------------------------- the benchmark's figures


def test_the_benchmark_counts_spurious_re_initialisations_and_the_frames_between_cuts():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "track_bench.py"
    spec = importlib.util.spec_from_file_location("track_bench", path)
    tb = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tb)
    assert tb.spurious_reinits([19, 75, 76, 78, 79, 150, 242], [75, 150, 225]) == [19, 79, 242]
    assert tb.between_cuts(range(0, 300, 10), [75, 150, 225], 300) == [f for f in range(0, 300, 10) if f != 150]
    assert tb.between_cuts([74, 75, 79, 80, 151], [75, 150], 300) == [74, 80]


def _spied(tr, monkeypatch):
    calls = []
    real = tr._search

    def spy(clouds, budget, streams, initial=None, **kw):
        out = real(clouds, budget, streams, initial=initial, **kw)
        calls.append(dict(budget=budget, clouds=len(clouds), streams=list(streams),
                          initial=None if initial is None else np.array(initial), elite=kw.get("initial_elite"),
                          out=out, evals=[r.evals for r in out]))  # as returned (the tracker adds to the kept one's)
        return out

    monkeypatch.setattr(tr, "_search", spy)
    return calls

def test_the_re_initialisations_full_search_is_seeded_from_the_track(monkeypatch):
    """The cut's full search gets an initial population whose first row is the last good pose
    moved with the cloud, then its images, then the tracked (and probe's) best; its elite starts
    from the better of those two; a first frame's full search is drawn on the device as before."""
    from warpose.track import Tracker

    seq, pts = _hard_recording(2)
    tr = Tracker("spider", CFG, device="cpu")
    calls = _spied(tr, monkeypatch)
    for t in range(CUT):
        tr.step([pts[t]])
    assert calls[0]["budget"] == CFG.full_budget and calls[0]["initial"] is None  # the start: no initial population
    good, centroid = tr.states[0].good.copy(), tr.states[0].good_centroid.copy()
    calls.clear()
    r = tr.step([pts[CUT]])[0]
    assert r.mode == "reinit", r.reinit_reason
    full = [c for c in calls if c["budget"] == CFG.full_budget]
    assert len(full) == 1
    init, elite = full[0]["initial"], full[0]["elite"]
    moved = good.copy()
    moved[0:3] += np.mean(pts[CUT], axis=0) - centroid
    np.testing.assert_allclose(init[0, 0], moved, atol=1e-6)  # the images' quaternion renormalised (float32 genomes)
    T = len(arbitration_images(tr.skeleton)[0])
    tracked = calls[0]["out"][0]  # the tracked search's run
    np.testing.assert_allclose(init[0, T], tracked.genome)
    probe = [c for c in calls if c["budget"] == tr.config.probe_budget][0]["out"][0]
    np.testing.assert_allclose(init[0, T + 1], probe.genome)
    np.testing.assert_allclose(elite[0], probe.genome if probe.fitness > tracked.fitness else tracked.genome)


def test_the_state_file_keeps_the_loss_tests_count_and_the_last_good_pose(tmp_path):
    from warpose.jobs.track import load_state, save_state
    from warpose.track import TrackState

    st = TrackState(frame=7, population=np.zeros((4, 3)), age=np.arange(4), best=np.ones(3), window=[-0.1, -0.2],
                    centroid=np.array([0.0, 0.1, 2.0]), anchor=-0.1, evidence=2, good=np.full(3, 0.5),
                    good_centroid=np.array([0.0, 0.0, 2.0]))
    save_state(tmp_path / "s.npz", st, "{}", "h")
    back, line, h = load_state(tmp_path / "s.npz")
    assert (back.evidence, line, h) == (2, "{}", "h")
    np.testing.assert_array_equal(back.good, st.good)
    np.testing.assert_array_equal(back.good_centroid, st.good_centroid)


@pytest.mark.parametrize("searches", [1, 2])
def test_probes_and_re_initialisations_are_the_same_alone_or_among_others(searches):
    """Frames 4-11 of the hard recording (frame 10's cut: a probe and a re-initialisation)
    tracked with another recording along the batch axis give what they give alone, with one
    full search a start and a re-initialisation or two (the GPU's default)."""
    from warpose.track import track_batch

    cfg = replace(CFG, full_searches=searches)
    seq, pts = _hard_recording(2)
    part = pts[CUT - 6:CUT + 2]
    other = _seq(frames=len(part), seed=5).points
    alone = list(track(part, "spider", config=cfg, device="cpu"))
    steps = list(track_batch([other, part], "spider", config=cfg, device="cpu"))
    assert any(a.mode == "reinit" for a in alone), [(a.frame, a.mode) for a in alone]
    for a, s in zip(alone, steps):
        b = s[1]
        assert b.recording == 1 and (a.mode, a.suspect, a.probe_fitness, a.reinit_reason) == (
            b.mode, b.suspect, b.probe_fitness, b.reinit_reason)
        np.testing.assert_array_equal(a.result.genome, b.result.genome)



def test_two_full_searches_keep_the_fitter_and_the_first_is_the_single_search(monkeypatch):
    """full_searches 2: the first frame's and the cut's full searches are two searches of the
    frame's cloud in one batch, the first on the single search's stream and starts (a start's
    result is the full_searches 1 track's own), the second on a stream of its own from fresh
    starts; the frame takes the fitter and counts both searches' evaluations."""
    from warpose.track import FULL_STREAM, MAX_FULL_SEARCHES, Tracker

    seq, pts = _hard_recording(2)
    one = Tracker("spider", CFG, device="cpu")
    two = Tracker("spider", replace(CFG, full_searches=2), device="cpu")
    assert one.config.full_searches == 1  # the CPU's default
    calls1, calls2 = _spied(one, monkeypatch), _spied(two, monkeypatch)
    r1 = one.step([pts[0]])[0]
    for t in list(range(CUT - 2)) + [CUT]:  # frames 0..7 tracked, then the cut (a jump in the recording)
        if t == CUT:
            good, centroid = two.states[0].good.copy(), two.states[0].good_centroid.copy()
        f = two.states[0].frame  # the tracker's frame number (the steps so far)
        r2 = two.step([pts[t]])[0]
        if t == 0 or r2.mode == "reinit":
            full = [c for c in calls2 if c["budget"] == CFG.full_budget][-1]
            assert full["clouds"] == 2 and full["streams"] == [2 * f + 1, FULL_STREAM + MAX_FULL_SEARCHES * f + 1]
            a, b = full["out"]
            assert r2.fitness == max(a.fitness, b.fitness) or r2.fitness >= r2.tracked_fitness
            assert r2.result.evals >= sum(full["evals"])
        if t == 0:
            assert full["initial"] is None  # a start: both searches draw their own populations on the device
            np.testing.assert_array_equal(a.genome, calls1[0]["out"][0].genome)
            assert r2.fitness >= r1.fitness and r2.result.evals == sum(full["evals"]) == 2 * r1.result.evals
    assert r2.mode == "reinit", r2.reinit_reason
    init = full["initial"]
    assert init.shape[0] == 2 and not np.array_equal(init[0], init[1])
    moved = good.copy()
    moved[0:3] += np.mean(pts[CUT], axis=0) - centroid
    np.testing.assert_allclose(init[0, 0], moved, atol=1e-6)  # the first: seeded from the track, as alone


def test_full_searches_is_checked_and_defaults_by_device():
    from warpose.track_config import DEVICE_FULL_SEARCHES, MAX_FULL_SEARCHES

    assert TrackConfig().for_device("cpu").full_searches == DEVICE_FULL_SEARCHES["cpu"] == 1
    assert TrackConfig().for_device("cuda:0").full_searches == DEVICE_FULL_SEARCHES["cuda"] == 2
    assert TrackConfig(full_searches=3).for_device("cuda:0").full_searches == 3
    for bad in (0, MAX_FULL_SEARCHES + 1, 1.5, True):
        with pytest.raises(OptionError, match="full searches"):
            TrackConfig(full_searches=bad).validate()


def test_track_rescore_measures_a_benchmarks_json_again_and_refuses_another_file(tmp_path, capsys):
    """benchmarks/track_rescore.py: a track_bench JSON's per-frame Joint measured again with
    today's recovery (the JSON's body size), one row a cut; a file that is not one is one line."""
    import importlib.util
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("track_rescore", root / "benchmarks" / "track_rescore.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    joint = [0.002] * 10 + [0.2, 0.2, 0.01] + [0.002] * 7 + [0.003] * 10
    rows = [{"frame": i, "Joint": j, "JointSym": j} for i, j in enumerate(joint)]
    f = tmp_path / "t.json"
    f.write_text(json.dumps({"rows": rows, "cuts": [10, 20], "seed": 4, "body_size": 1.9, "skeleton": "humanoid",
                             "frames": 30}))
    assert mod.main([str(f)]) == 0
    out = capsys.readouterr().out
    assert "| seed 4 | 10 | 2 | 0.200 | 0.200 |" in out and "| seed 4 | 20 | 0 | 0.003 | 0.003 |" in out
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    p = subprocess.run([sys.executable, str(root / "benchmarks" / "track_rescore.py"), str(bad)], capture_output=True,
                       text=True, cwd=str(root), env={**__import__("os").environ, "PYTHONPATH": str(root)})
    assert p.returncode == 2 and "bad.json: not a track_bench --out JSON" in p.stderr and "Traceback" not in p.stderr
