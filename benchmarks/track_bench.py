"""Speed and accuracy of ``warpose track`` on synthetic recordings (issues 15 and 28).

One synthetic humanoid recording (``warpose synth --sequence``: smooth random motion, with
``--cuts`` sudden jumps) is tracked at ``--budget`` evaluations per frame (the first frame and
lost frames: ``--full-budget``); the same frames (every ``--single-every``-th) are searched
one by one from scratch at ``--single-budget``, the single-image baseline. With ``--seeds S``
the same is done for S recordings (seeds seed..seed+S-1), one table row each and a line over
all. Then ``--recordings`` recordings (seeds seed..seed+R-1) are tracked at once along the
batch axis (on the first seed's settings). The table gives frames per second (tracked frames
alone, and all frames with the full searches), mean Joint and Joint* of the track and of the
baseline on the same frames and their ratio, and issue 28's three figures:

* **spurious re-initialisations**: frames re-initialised with no cut within ``--near`` (3)
  frames before them (the cut's own frame included);
* **frames to recover** after each cut (Joint back within 1.5x of its level before the cut,
  and on the body, as ``warpose eval`` counts it: :func:`warpose.metrics.recovery`);
* **Joint between cuts**: the mean Joint of the baseline's frames that lie outside the
  ``--settle`` (5) frames from each cut on (the frames where the track should hold), against
  the single-image baseline on the same frames (target ratio <= 1.0).

    python benchmarks/track_bench.py --device cuda                     # the targets: 300 frames, 1e7 / 1e9
                                                                       # (baseline on every 10th frame)
    python benchmarks/track_bench.py --device cuda --recordings 0 --seeds 3   # issue 28: three recordings
    python benchmarks/track_bench.py --device cpu --frames 30 --full-budget 1e8 --single-budget 1e8 \\
        --single-every 5 --recordings 2

Prints a Markdown table; ``--out FILE.json`` writes everything measured.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def _device_name(dev) -> str:
    import warp as wp

    d = wp.get_device(dev)
    if d.is_cuda:
        return f"{d.name} ({d.arch})" if hasattr(d, "arch") else str(d.name)
    return f"CPU ({platform.processor() or platform.machine()}, {len(__import__('os').sched_getaffinity(0))} cores)"


def _joints(skel, genomes):
    return skel.pose(np.asarray(genomes)).joints()


def spurious_reinits(reinits, cuts, near: int = 3) -> list[int]:
    """Re-initialised frames with no cut c in ``f - near .. f`` (issue 28's spurious ones)."""
    return [int(f) for f in reinits if not any(f - near <= c <= f for c in cuts)]


def between_cuts(frames, cuts, n_frames: int, settle: int = 5) -> list[int]:
    """The frames of ``frames`` outside ``c .. c + settle - 1`` of every cut c (and frame 0's
    own full search left in: it is the track's start, not a recovery)."""
    return [int(f) for f in frames if 0 <= f < n_frames and not any(c <= f < c + settle for c in cuts)]


def search_of(args, seed: int):
    """The tracker's search settings: :func:`warpose.track_config.track_search` (its population
    ``--population``, default 256), or with ``--search ROW`` that row of benchmarks/ablation.py
    (``default``: a single image's default search, ``faithful``, ``field=value,...`` overrides of
    the default), its population unless ``--population`` says; ``seed`` either way."""
    from dataclasses import replace

    from warpose.track_config import track_search

    if args.search is None:
        return track_search(population=256 if args.population is None else args.population, seed=seed)
    from ablation import config_of

    cfg = config_of(args.search)
    if args.population is not None:
        cfg = replace(cfg, population=args.population)
    return replace(cfg, seed=seed).validate()


def _one(args, dev, seed: int, reuse: dict | None) -> tuple[dict, object]:
    """Track one recording (seed) and its single-image baseline: the measurements and the recording."""
    from warpose.api import infer_batch
    from warpose.metrics import body_size, joint_error, joint_error_sym, recovery
    from warpose.synth_sequence import SequenceSpec, cut_frames, render_sequence
    from warpose.track import TrackConfig, track

    spec = SequenceSpec(frames=args.frames, cuts=cut_frames(args.frames, args.cuts))
    cfg = TrackConfig(search=search_of(args, seed),
                      budget=args.budget, full_budget=args.full_budget, track_steps=args.track_steps, probe_budget=args.probe_budget,
                      full_searches=args.full_searches)
    t0 = time.perf_counter()
    seq = render_sequence(args.skeleton, spec, seed=seed, device=str(dev))
    skel = seq.skeleton
    sym = skel.joint_symmetries()
    truth = _joints(skel, seq.genomes)
    print(f"# warpose track benchmark: {args.skeleton}, seed {seed}, {args.frames} frames (cuts at {list(spec.cuts)}), "
          f"{np.mean([len(p) for p in seq.points]):.0f} points per frame, device {_device_name(dev)}", flush=True)
    print(f"recording made in {time.perf_counter() - t0:.1f} s", flush=True)

    # -- one recording --------------------------------------------------------------------
    rows = []
    t1 = time.perf_counter()
    for fr in track(seq.points, skel, config=cfg, device=str(dev), fps=spec.fps):
        j = fr.result.joint_positions
        rows.append({"frame": fr.frame, "mode": fr.mode, "seconds": fr.seconds, "fitness": fr.fitness,
                     "tracked_fitness": fr.tracked_fitness, "threshold": fr.threshold, "suspect": fr.suspect,
                     "probe_fitness": fr.probe_fitness, "reinit_reason": fr.reinit_reason,
                     "Joint": joint_error(j, truth[fr.frame]), "JointSym": joint_error_sym(j, truth[fr.frame], sym)})
        print(f"  frame {fr.frame:4d} {fr.mode:<6} {fr.seconds:7.2f} s  fitness {fr.fitness:.4f}  "
              f"Joint {rows[-1]['Joint']:.3f} m  Joint* {rows[-1]['JointSym']:.3f} m"
              + ("  suspect" if fr.suspect else "") + (f"  ({fr.reinit_reason})" if fr.mode == "reinit" else ""),
              flush=True)
    wall = time.perf_counter() - t1
    tracked = [r for r in rows if r["mode"] == "track"]
    fps_tracked = len(tracked) / sum(r["seconds"] for r in tracked) if tracked else float("nan")
    fps_all = len(rows) / wall
    joint = np.array([r["Joint"] for r in rows])
    size = body_size(truth)  # [m]
    rec = recovery(joint, spec.cuts, size=size, body_joint=[r["JointSym"] for r in rows])  # as warpose eval

    # -- the single-image baseline on the same frames ----------------------------------------
    frames = list(range(0, args.frames, max(1, args.single_every)))
    batch = 16 if dev.is_cuda else 1
    pop = 256 if args.population is None else args.population  # the baseline's, whatever --search says
    single = {}
    t2 = time.perf_counter()
    if reuse is not None:
        same = {k: reuse.get(k) for k in ("skeleton", "frames", "cuts", "single_budget", "population", "single_frames")}
        want = {"skeleton": args.skeleton, "frames": args.frames, "cuts": list(spec.cuts),
                "single_budget": args.single_budget, "population": pop, "single_frames": frames}
        if same != want or reuse.get("seed", seed) != seed:
            raise SystemExit(f"--reuse-single: of other settings ({same}, seed {reuse.get('seed')}, against {want}, "
                             f"seed {seed})")
        single = {int(f): tuple(v) for f, v in (reuse.get("single_rows") or {}).items()}
        single_wall = reuse.get("single_seconds")
    else:
        for a in range(0, len(frames), batch):
            part = frames[a:a + batch]
            res = infer_batch([seq.points[f] for f in part], skel, budget=args.single_budget,
                              population=pop, seed=seed, device=str(dev), streams=part)
            for f, r in zip(part, res):
                single[f] = (joint_error(r.joint_positions, truth[f]), joint_error_sym(r.joint_positions, truth[f], sym))
            print(f"  single-image {part[0]}-{part[-1]}: Joint {np.mean([single[f][0] for f in part]):.3f} m "
                  f"({time.perf_counter() - t2:.0f} s)", flush=True)
        single_wall = time.perf_counter() - t2
    tj = float(np.mean([rows[f]["Joint"] for f in frames]))
    tjs = float(np.mean([rows[f]["JointSym"] for f in frames]))
    sj = float(np.mean([single[f][0] for f in frames]))
    sjs = float(np.mean([single[f][1] for f in frames]))
    held = between_cuts(frames, spec.cuts, args.frames, args.settle)
    bj = float(np.mean([rows[f]["Joint"] for f in held])) if held else float("nan")
    bsj = float(np.mean([single[f][0] for f in held])) if held else float("nan")
    reinits = [r["frame"] for r in rows if r["mode"] == "reinit"]
    out = {"device": _device_name(dev), "skeleton": args.skeleton, "frames": args.frames, "cuts": list(spec.cuts),
           "budget": args.budget, "track_steps": args.track_steps, "full_budget": args.full_budget,
           "probe_budget": cfg.for_device(dev).probe_budget, "full_searches": cfg.for_device(dev).full_searches,
           "single_budget": args.single_budget,
           "population": pop, "search": args.search, "search_config": asdict(cfg.search),
           "seed": seed, "single_frames": frames, "rows": rows,
           "single_rows": {str(f): list(v) for f, v in single.items()},
           "fps_tracked": fps_tracked, "fps_all": fps_all, "track_seconds": wall, "single_seconds": single_wall,
           "track_joint": tj, "track_joint_sym": tjs, "single_joint": sj, "single_joint_sym": sjs,
           "joint_ratio": tj / sj, "joint_sym_ratio": tjs / sjs, "recovery": rec, "body_size": size,
           "reinits": reinits, "spurious_reinits": spurious_reinits(reinits, spec.cuts, args.near),
           "reinit_reasons": {str(r["frame"]): r["reinit_reason"] for r in rows if r["mode"] == "reinit"},
           "between_cuts_frames": held, "between_cuts_joint": bj, "between_cuts_single_joint": bsj,
           "between_cuts_ratio": bj / bsj if held else None}
    return out, seq


def _recovered(c: dict) -> str:
    """A cut's cell: the frames to recover, or "never within 1.5x" (warpose.metrics.recovery)."""
    got = c["frames_to_recover"]
    s = f"frame {c['frame']}: " + (str(got) if got is not None else f"never within {c['factor']:g}x")
    return s + ("" if c.get("on_before", True) else " (off before the cut)")


def _table(args, runs: list, multi) -> None:
    dev = runs[0]["device"]
    print()
    head = [f"seed {r['seed']}" for r in runs]
    print(f"| {dev} | " + " | ".join(head) + " |")
    print("|---|" + "---|" * len(runs))

    def row(label, cells):
        print(f"| {label} | " + " | ".join(cells) + " |")

    row("one recording, tracked frames only [frames/s]", [f"{r['fps_tracked']:.3g}" for r in runs])
    row("one recording, all frames (full searches included) [frames/s]", [f"{r['fps_all']:.3g}" for r in runs])
    if multi:
        row(f"{multi['recordings']} recordings at once, all frames [frames/s, summed]",
            [f"{multi['frames_per_second']:.3g}"] + [""] * (len(runs) - 1))
        if multi["tracked_frames_per_second"]:
            row(f"{multi['recordings']} recordings at once, tracked steps only [frames/s, summed]",
                [f"{multi['tracked_frames_per_second']:.3g}"] + [""] * (len(runs) - 1))
    n = len(runs[0]["single_frames"])
    row(f"mean Joint, track at {args.budget:.0e} per frame ({n} frames) [m]", [f"{r['track_joint']:.3f}" for r in runs])
    row(f"mean Joint, single image at {args.single_budget:.0e} (same frames) [m]", [f"{r['single_joint']:.3f}" for r in runs])
    row("Joint ratio track / single image", [f"{r['joint_ratio']:.2f}" for r in runs])
    row("mean Joint* track / single image [m]",
        [f"{r['track_joint_sym']:.3f} / {r['single_joint_sym']:.3f} ({r['joint_sym_ratio']:.2f})" for r in runs])
    row(f"Joint between cuts (not within {args.settle} frames of a cut), track / single image [m] (target ratio <= 1.0)",
        [f"{r['between_cuts_joint']:.3f} / {r['between_cuts_single_joint']:.3f} ({r['between_cuts_ratio']:.2f}, "
         f"{len(r['between_cuts_frames'])} frames)" if r["between_cuts_ratio"] is not None else "no frames"
         for r in runs])
    for k in range(max(len(r["recovery"]) for r in runs)):
        row(f"cut {k + 1}: frames to recover (target <= 5)",
            [_recovered(r["recovery"][k]) if k < len(r["recovery"]) else "" for r in runs])
    row("frames re-initialised after a track loss", [str(r["reinits"]) for r in runs])
    row(f"spurious re-initialisations (no cut within {args.near} frames before; target 0)",
        [f"{len(r['spurious_reinits'])} {r['spurious_reinits']}" for r in runs])
    if len(runs) > 1:
        worst = max(max((c["frames_to_recover"] if c["frames_to_recover"] is not None else 10 ** 9)
                        for c in r["recovery"]) if r["recovery"] else 0 for r in runs)
        print(f"\nover {len(runs)} recordings: {sum(len(r['spurious_reinits']) for r in runs)} spurious "
              f"re-initialisation(s); slowest recovery {worst if worst < 10 ** 9 else 'never'} frame(s); "
              f"Joint between cuts track / single {np.mean([r['between_cuts_joint'] for r in runs]):.3f} / "
              f"{np.mean([r['between_cuts_single_joint'] for r in runs]):.3f} m")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--device", default=None, help="Warp device (cpu, cuda, cuda:N)")
    ap.add_argument("--skeleton", default="humanoid")
    ap.add_argument("--frames", type=int, default=300, help="frames per recording")
    ap.add_argument("--cuts", type=int, default=3, help="sudden jumps in the recording")
    ap.add_argument("--budget", type=float, default=1e7, help="evaluations per tracked frame")
    ap.add_argument("--full-budget", type=float, default=1e9, help="evaluations of a full search (first and lost frames)")
    ap.add_argument("--probe-budget", type=float, default=None, help="evaluations of a suspect frame's short search "
                    "from scratch (TrackConfig.probe_budget; default: 5 x --budget, at most --full-budget; 0: none)")
    ap.add_argument("--single-budget", type=float, default=1e9, help="evaluations of the single-image baseline")
    ap.add_argument("--single-every", type=int, default=10, help="baseline on every k-th frame (1: all; 10 keeps a "
                    "300-frame run within a few minutes of GPU time)")
    ap.add_argument("--recordings", type=int, default=16, help="recordings tracked at once (0: skip)")
    ap.add_argument("--seeds", type=int, default=1, help="recordings tracked one by one, seeds seed..seed+S-1, "
                    "each with its baseline (issue 28: the result is not one recording's luck)")
    ap.add_argument("--near", type=int, default=3, help="a re-initialisation with no cut within this many frames "
                    "before it is spurious")
    ap.add_argument("--settle", type=int, default=5, help="frames from a cut on left out of the Joint between cuts")
    ap.add_argument("--full-searches", type=int, default=None, help="independent full searches of a start and a "
                    "re-initialisation (TrackConfig.full_searches; default: the device's, 2 on a GPU, 1 on the CPU)")
    ap.add_argument("--population", type=int, default=None, help="the searches' population (default: 256, or the "
                    "--search row's)")
    ap.add_argument("--search", default=None, metavar="ROW", help="the tracker's searches take this row of "
                    "benchmarks/ablation.py (default: a single image's default search, faithful, field=value,... "
                    "overrides of it) instead of the tracker's own settings (warpose.track_config.TRACK_SEARCH)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--track-steps", type=int, default=None, help="hill-climb steps a generation in tracked frames "
                    "(TrackConfig.track_steps; default: the search's)")
    ap.add_argument("--out", type=Path, default=None, help="write the measurements as JSON here")
    ap.add_argument("--reuse-single", type=Path, default=None, help="take the single-image baseline from an earlier "
                    "--out JSON of the same recordings, frames and budgets (it does not depend on the tracker)")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        raise SystemExit("--seeds: at least 1")
    search_of(args, args.seed)  # a bad --search or --population is refused before any recording is made
    from warpose.io.files import atomic_write, check_output_file

    if args.out is not None:
        check_output_file(args.out, what="--out")  # before the recordings, not after them

    from warpose.device import resolve_device
    from warpose.synth_sequence import SequenceSpec, cut_frames, render_sequence
    from warpose.track import TrackConfig, track_batch

    dev = resolve_device(args.device)
    old = None
    if args.reuse_single is not None:
        old = json.loads(args.reuse_single.read_text())
        old = {int(r["seed"]): r for r in (old.get("runs") or [old])}
    runs, seq0 = [], None
    for k in range(args.seeds):
        seed = args.seed + k
        if old is not None and seed not in old:
            raise SystemExit(f"--reuse-single: {args.reuse_single} has no run of seed {seed}")
        r, seq = _one(args, dev, seed, None if old is None else old[seed])
        r["single_reused_from"] = str(args.reuse_single) if args.reuse_single else None
        runs.append(r)
        seq0 = seq0 or seq

    # -- several recordings at once ------------------------------------------------------
    multi = None
    if args.recordings > 0:
        spec = SequenceSpec(frames=args.frames, cuts=cut_frames(args.frames, args.cuts))
        cfg = TrackConfig(search=search_of(args, args.seed),
                          budget=args.budget, full_budget=args.full_budget, track_steps=args.track_steps, probe_budget=args.probe_budget,
                      full_searches=args.full_searches)
        seqs = [seq0] + [render_sequence(args.skeleton, spec, seed=args.seed + r, device=str(dev))
                         for r in range(1, args.recordings)]
        t3 = time.perf_counter()
        n, secs_tracked, n_tracked = 0, 0.0, 0
        for step in track_batch([s.points for s in seqs], seq0.skeleton, config=cfg, device=str(dev), fps=spec.fps):
            n += len(step)
            if all(fr.mode == "track" for fr in step):
                secs_tracked += step[0].seconds
                n_tracked += len(step)
        mwall = time.perf_counter() - t3
        multi = {"recordings": args.recordings, "frames": n, "seconds": mwall, "frames_per_second": n / mwall,
                 "tracked_frames_per_second": n_tracked / secs_tracked if secs_tracked else None}

    command = " ".join([Path(sys.argv[0]).name] + (argv if argv is not None else sys.argv[1:]))
    out = dict(runs[0]) if len(runs) == 1 else {"runs": runs}
    out.update(multi=multi, command=command, seeds=[r["seed"] for r in runs])
    _table(args, runs, multi)
    if args.out:
        atomic_write(args.out, lambda tmp: Path(tmp).write_text(json.dumps(out, indent=1)), "--out")
    return 0


if __name__ == "__main__":
    from warpose.errors import run_script

    run_script(main)
