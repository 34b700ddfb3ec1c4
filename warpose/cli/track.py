"""``warpose track``: a pose per frame of depth recordings (the work is :func:`warpose.jobs.track.run_track`)."""

from __future__ import annotations

import argparse
import re
import time
from dataclasses import replace
from pathlib import Path

from ..distributed import DEFAULT_RETRIES, Cluster
from ..distributed.track import track_recordings
from ..errors import InputError
from ..jobs.track import USD_POINTS, run_track
from ..track_config import (DEVICE_BUDGETS, DEVICE_FULL_SEARCHES, MAX_FULL_SEARCHES, PAPER_FULL_BUDGET, TrackConfig,
                            budget_note)
from .common import (EXIT_FAILED_INPUTS, EXIT_OK, Reporter, add_clean_options, add_common, add_ray_options,
                     budget_arg, clean_config, fmt_evals, json_text, load_skeleton_arg, nonneg_int, positive_float,
                     positive_int, ray_inputs, resolve_device_arg, search_config, seed_arg)

NAME = "track"
TRACK = TrackConfig()  # the tracker's defaults, shown by --help: none repeated here
GPU, CPU = DEVICE_BUDGETS["cuda"], DEVICE_BUDGETS["cpu"]


def add_parser(sub, fmt) -> argparse.ArgumentParser:
    t = sub.add_parser(NAME, help="track a depth recording: one pose per frame, an animated USD, a video",
                       formatter_class=fmt,
                       description="Track the pose of a skeleton through depth recordings: a folder or glob of depth "
                       "PNGs (name order), a TUM RGB-D folder (depth.txt), a RealSense .bag or an .npy stack (T, H, W). "
                       "The first frame is a full search; every later frame starts from the previous frame's population "
                       "at a small budget; a frame whose fitness falls well below the recent frames' gets a full search "
                       "again. Writes track.jsonl (one result per line, resumable: rerun the command after a kill), "
                       "track.usda, track.mp4 and track.png; several recordings are tracked at once, one sub-folder each "
                       "(named after the recording, NAME_1, NAME_2 where names repeat). The default budgets depend on "
                       f"the device: a full search (the first frame) gets {GPU['full_budget']:.0e} evaluations on a GPU "
                       f"and {CPU['full_budget']:.0e} on the CPU (sized for a CPU: about 20 s for the humanoid on two "
                       f"cores; pass --full-budget {PAPER_FULL_BUDGET:.0e} for the paper's budget); a full search shows "
                       "its progress. A frame whose fitness drops below the recent frames' level gets a short search "
                       "from scratch (--probe-budget): it re-initialises when that search does clearly better, or "
                       "after --loss-frames such frames in a row; track.jsonl says why each time.")
    t.add_argument("inputs", nargs="*", help="recordings: folders, glob patterns, .bag or .npy files")
    t.add_argument("--out", type=_local_folder, default=Path("warpose-track"),
                   help="output folder (a local path: a URI such as s3:// or memory:// is refused)")
    tg = t.add_argument_group("tracking")
    tg.add_argument("--skeleton", default="humanoid", help="skeleton preset, file or model (.urdf, MJCF .xml, .usd*)")
    tg.add_argument("--budget", type=budget_arg, default=TRACK.budget, help="fitness evaluations per tracked frame (default: "
                    + (f"{GPU['budget']:.0e}" if GPU["budget"] == CPU["budget"] else
                       f"{GPU['budget']:.0e} on a GPU, {CPU['budget']:.0e} on the CPU") + ")")
    tg.add_argument("--full-budget", type=budget_arg, default=TRACK.full_budget, help="evaluations of a full search (the first frame "
                    f"and a frame where the track was lost; default: {GPU['full_budget']:.0e} on a GPU, "
                    f"{CPU['full_budget']:.0e} on the CPU, where the paper's is {PAPER_FULL_BUDGET:.0e})")
    tg.add_argument("--full-searches", type=positive_int(1), default=TRACK.full_searches, help="independent full searches "
                    "for the first frame and a lost one, searched together, the fittest kept (default: "
                    f"{DEVICE_FULL_SEARCHES['cuda']} on a GPU, where a batch of two takes little more time than one, "
                    f"{DEVICE_FULL_SEARCHES['cpu']} on the CPU; at most {MAX_FULL_SEARCHES})")
    tg.add_argument("--population", type=positive_int(2), default=TRACK.search.population, help="population size after selection")
    tg.add_argument("--variant", default=TRACK.search.variant, help="CEV, REV, CHV or CEL (Table 1 of the paper)")
    tg.add_argument("--hill-climb-steps", type=nonneg_int, default=None, help="hill-climbing steps per individual and "
                    "generation (default: the engine's)")
    tg.add_argument("--track-steps", type=positive_int(1), default=TRACK.track_steps, help="hill-climbing steps per individual and "
                    "generation in a tracked frame (default: the search's): fewer, longer generations")
    tg.add_argument("--seed", type=seed_arg, default=TRACK.search.seed, help="random seed, 0..2**32-1")
    tg.add_argument("--fresh", type=float, default=TRACK.fresh_fraction, help="share of the carried population replaced by fresh random "
                    "individuals each frame")
    tg.add_argument("--loss-factor", type=float, default=TRACK.loss_factor, help="a frame is lost when its fitness is below this "
                    "times the recent good frames' median (fitness <= 0; the suspect test's relative margin, and the "
                    "probe's: see --probe-budget); inf: never re-search")
    tg.add_argument("--loss-window", type=positive_int(1), default=TRACK.loss_window, help="recent good frames of the "
                    "loss test's median and MAD")
    tg.add_argument("--loss-mad", type=float, default=TRACK.loss_mad, help="a frame is suspect below the median less "
                    "the larger of this many scaled MADs, (loss factor - 1) x |median| and --loss-floor")
    tg.add_argument("--loss-floor", type=float, default=TRACK.loss_floor, help="the suspect test's least margin in "
                    "Eq. 1's units: a near-perfect track is not suspect at every small dip")
    tg.add_argument("--loss-frames", type=positive_int(1), default=TRACK.loss_frames, help="consecutive suspect "
                    "frames that re-initialise without the probe's verdict")
    tg.add_argument("--probe-budget", type=float, default=TRACK.probe_budget, help="evaluations of a suspect frame's "
                    "short search from scratch (default: 5 x --budget, at most --full-budget; 0: none): clearly better than the track "
                    "(loss factor times), it re-initialises at once; no better, the frame is a hard frame and counts as good")
    tg.add_argument("--temporal-weight", type=float, default=TRACK.temporal_weight, help="temporal term: choose among the frame's best "
                    "hypotheses by fitness - W x mean joint move [m] / sigma (0: off, the paper's fitness alone)")
    tg.add_argument("--frames", type=positive_int(1), default=None, help="track only the first N frames")
    ti = t.add_argument_group("input and clean-up")
    ti.add_argument("--intrinsics", default=None, help="camera intrinsics: a preset (kinect, primesense, tum, paper) or a "
                    "JSON file (default: intrinsics.json beside the frames, tum for a TUM folder, a .bag's own, else kinect)")
    ti.add_argument("--depth-scale", type=positive_float, default=None, help="depth units per meter (default 1000; TUM "
                    "5000; a .bag's own)")
    ti.add_argument("--fps", type=positive_float, default=None, help="frames per second (default: the recording's, else 30)")
    ti.add_argument("--clean", choices=("on", "off"), default="on", help="background removal and clean-up of every frame "
                    "(as warpose infer)")
    add_clean_options(ti)
    to = t.add_argument_group("outputs")
    to.add_argument("--no-usd", action="store_true", help="do not write track.usda")
    to.add_argument("--no-video", action="store_true", help="do not write track.mp4 (it needs the video extra)")
    to.add_argument("--no-plot", action="store_true", help="do not draw track.png")
    to.add_argument("--usd-points", type=nonneg_int, default=USD_POINTS, help="most cloud points per frame in track.usda (0: all)")
    to.add_argument("--force", action="store_true", help="start over, discarding a track the folder holds")
    add_ray_options(t, item="recording", retries=DEFAULT_RETRIES,
                    what="track over Ray, one recording a worker (a GPU each, or a CPU core where there is no GPU)")
    add_common(t, search=False)
    return t


def track_config(args) -> TrackConfig:
    """The validated :class:`~warpose.track_config.TrackConfig` of the options: :data:`TRACK` (the
    tracker's defaults, those of its search too) with the options given set; a setting the
    CLI has no option for keeps TRACK's.

    Raises:
        OptionError: the first bad setting (a variant that does not search: TrackConfig's own).
    """
    search = search_config(argparse.Namespace(**{**vars(args), "budget": None}), TRACK.search)  # --budget: the tracker's
    if args.budget is not None and args.budget != TRACK.budget:  # a budget given: the search records it (unused)
        search = replace(search, budget=args.budget)
    return replace(TRACK, search=search, budget=args.budget, full_budget=args.full_budget, fresh_fraction=args.fresh,
                   loss_factor=args.loss_factor, loss_window=args.loss_window, loss_mad=args.loss_mad,
                   loss_floor=args.loss_floor, loss_frames=args.loss_frames, probe_budget=args.probe_budget,
                   full_searches=args.full_searches,
                   temporal_weight=args.temporal_weight, track_steps=args.track_steps).validate()


def _local_folder(text: str) -> Path:
    """--out of warpose track: a local folder. A URI is refused by name: argparse would make
    ``memory://x`` the local folder ``memory:/x``, and a tracked recording's folder must be one
    the tracker can lock, resume and rename files in."""
    if re.match(r"^[A-Za-z][A-Za-z0-9+.-]*://", text):
        raise argparse.ArgumentTypeError(f"{text}: warpose track writes into a local folder; URIs "
                                         "(s3://, memory://, file://) are not taken, give a path")
    return Path(text)


def run(args, rep: Reporter) -> int:
    ray_inputs(args, NAME)
    skel = load_skeleton_arg(args.skeleton)
    cfg = track_config(args)
    clean_cfg = clean_config(args) if args.clean == "on" else None
    if args.ray is not None:
        return _run_ray(args, rep, skel, cfg, clean_cfg)
    dev = resolve_device_arg(args.device, rep)
    note = budget_note(cfg, dev)
    if note:
        rep.info(f"warpose: {note}")
    t0 = time.perf_counter()
    summaries = run_track(args.inputs, args.out, skel, cfg, device=str(dev), clean_config=clean_cfg,
                          intrinsics=args.intrinsics, depth_scale=args.depth_scale, fps=args.fps, frames=args.frames,
                          force=args.force, usd=not args.no_usd, video=not args.no_video, plot=not args.no_plot,
                          usd_points=args.usd_points,
                          progress=lambda done, total, fps: rep.bar(f"track {done}/{total} frames, {fps:.2f} frames/s",
                                                                    done, total),
                          log=lambda msg: rep.info(f"warpose: {msg}"),
                          search_progress=lambda label, evals, budget: rep.bar(
                              f"{label}: {fmt_evals(evals)} of {fmt_evals(budget)} evaluations", evals, budget,
                              force=evals == 0))
    rep.end_bar()
    if args.json:
        print(json_text({"recordings": summaries, "seconds": time.perf_counter() - t0}))
    else:
        for s in summaries:
            _say(rep, s)
    return EXIT_OK


def _say(rep: Reporter, s: dict) -> None:
    speed = f", {s['frames_per_second']:.2f} frames/s" if s.get("frames_per_second") else ""
    rep.out(f"{s['recording']}: {s['frames']} frames tracked ({s['reinits']} re-initialised after a track loss"
            f"{speed}), mean fitness {s['mean_fitness']:.4f} -> {', '.join(s['outputs'])}")


def _run_ray(args, rep: Reporter, skel, cfg, clean_cfg) -> int:
    """``warpose track --ray``: :func:`warpose.distributed.track.track_recordings`, one recording a
    worker; a line per recording, the per-worker table, what failed and why."""
    t0 = time.perf_counter()
    cluster = Cluster(address=args.ray, device=args.device, workers=args.workers, retries=args.retries)
    summary = track_recordings(args.inputs, args.out, skel, cfg, cluster=cluster, clean_config=clean_cfg,
                               intrinsics=args.intrinsics, depth_scale=args.depth_scale, fps=args.fps,
                               frames=args.frames, force=args.force, usd=not args.no_usd, video=not args.no_video,
                               plot=not args.no_plot, usd_points=args.usd_points,
                               progress=lambda p: rep.bar(p.line(width=0, what="recordings"),
                                                          p.finished, p.total or p.finished),
                               log=rep.info)
    rep.end_bar()
    done = [r.value for r in summary.items if r.status == "done"]
    failures = [{"input": r.input.label, "error": r.error} for r in summary.failed]
    if len(args.inputs) == 1 and failures:
        raise InputError(failures[0]["error"])
    for f in failures:
        rep.info(f"warpose: error: {f['error']}")
    rep.info(summary.table())
    if args.json:
        print(json_text({"recordings": done, "failed": failures, "seconds": time.perf_counter() - t0,
                         "workers": summary.to_dict()["workers"]}))
    else:
        for s in done:
            _say(rep, s)
    if failures:
        rep.info(f"warpose: {len(failures)} recording(s) failed, {len(done)} done")
        return EXIT_FAILED_INPUTS
    return EXIT_OK
