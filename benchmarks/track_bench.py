"""Speed and accuracy of ``warpose track`` on synthetic recordings (issue 15's targets).

One synthetic humanoid recording (``warpose synth --sequence``: smooth random motion, with
``--cuts`` sudden jumps) is tracked at ``--budget`` evaluations per frame (the first frame and
lost frames: ``--full-budget``); the same frames (every ``--single-every``-th) are searched
one by one from scratch at ``--single-budget``, the single-image baseline. Then
``--recordings`` recordings (seeds seed..seed+R-1) are tracked at once along the batch axis.
The table gives frames per second (tracked frames alone, and all frames with the full
searches), mean Joint and Joint* of the track and of the baseline on the same frames and
their ratio, and the frames to recover after each cut (Joint back within 1.5x of its level
before the cut: :func:`warpose.metrics.recovery`).

    python benchmarks/track_bench.py --device cuda                     # the targets: 300 frames, 1e7 / 1e9
                                                                       # (baseline on every 10th frame)
    python benchmarks/track_bench.py --device cpu --frames 30 --full-budget 1e8 --single-budget 1e8 \\
        --single-every 5 --recordings 2

Prints a Markdown table; ``--out FILE.json`` writes everything measured.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _device_name(dev) -> str:
    import warp as wp

    d = wp.get_device(dev)
    if d.is_cuda:
        return f"{d.name} ({d.arch})" if hasattr(d, "arch") else str(d.name)
    return f"CPU ({platform.processor() or platform.machine()}, {len(__import__('os').sched_getaffinity(0))} cores)"


def _joints(skel, genomes):
    return skel.pose(np.asarray(genomes)).joints()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--device", default=None, help="Warp device (cpu, cuda, cuda:N)")
    ap.add_argument("--skeleton", default="humanoid")
    ap.add_argument("--frames", type=int, default=300, help="frames per recording")
    ap.add_argument("--cuts", type=int, default=3, help="sudden jumps in the recording")
    ap.add_argument("--budget", type=float, default=1e7, help="evaluations per tracked frame")
    ap.add_argument("--full-budget", type=float, default=1e9, help="evaluations of a full search (first and lost frames)")
    ap.add_argument("--single-budget", type=float, default=1e9, help="evaluations of the single-image baseline")
    ap.add_argument("--single-every", type=int, default=10, help="baseline on every k-th frame (1: all; 10 keeps a "
                    "300-frame run within a few minutes of GPU time)")
    ap.add_argument("--recordings", type=int, default=16, help="recordings tracked at once (0: skip)")
    ap.add_argument("--population", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="write the measurements as JSON here")
    ap.add_argument("--reuse-single", type=Path, default=None, help="take the single-image baseline from an earlier "
                    "--out JSON of the same recording, frames and budgets (it does not depend on the tracker)")
    args = ap.parse_args(argv)

    from warpose.api import infer_batch
    from warpose.device import resolve_device
    from warpose.metrics import joint_error, joint_error_sym, recovery
    from warpose.search import SearchConfig
    from warpose.synth_sequence import SequenceSpec, cut_frames, render_sequence
    from warpose.track import TrackConfig, track, track_batch

    dev = resolve_device(args.device)
    spec = SequenceSpec(frames=args.frames, cuts=cut_frames(args.frames, args.cuts))
    cfg = TrackConfig(search=SearchConfig(population=args.population, seed=args.seed), budget=args.budget,
                      full_budget=args.full_budget)
    t0 = time.perf_counter()
    seq = render_sequence(args.skeleton, spec, seed=args.seed, device=str(dev))
    skel = seq.skeleton
    sym = skel.joint_symmetries()
    truth = _joints(skel, seq.genomes)
    print(f"# warpose track benchmark: {args.skeleton}, {args.frames} frames (cuts at {list(spec.cuts)}), "
          f"{np.mean([len(p) for p in seq.points]):.0f} points per frame, device {_device_name(dev)}", flush=True)
    print(f"recording made in {time.perf_counter() - t0:.1f} s", flush=True)

    # -- one recording --------------------------------------------------------------------
    rows = []
    t1 = time.perf_counter()
    for fr in track(seq.points, skel, config=cfg, device=str(dev), fps=spec.fps):
        j = fr.result.joint_positions
        rows.append({"frame": fr.frame, "mode": fr.mode, "seconds": fr.seconds, "fitness": fr.fitness,
                     "Joint": joint_error(j, truth[fr.frame]), "JointSym": joint_error_sym(j, truth[fr.frame], sym)})
        print(f"  frame {fr.frame:4d} {fr.mode:<6} {fr.seconds:7.2f} s  fitness {fr.fitness:.4f}  "
              f"Joint {rows[-1]['Joint']:.3f} m  Joint* {rows[-1]['JointSym']:.3f} m", flush=True)
    wall = time.perf_counter() - t1
    tracked = [r for r in rows if r["mode"] == "track"]
    fps_tracked = len(tracked) / sum(r["seconds"] for r in tracked) if tracked else float("nan")
    fps_all = len(rows) / wall
    joint = np.array([r["Joint"] for r in rows])
    rec = recovery(joint, spec.cuts)

    # -- the single-image baseline on the same frames ----------------------------------------
    frames = list(range(0, args.frames, max(1, args.single_every)))
    batch = 16 if dev.is_cuda else 1
    single = {}
    t2 = time.perf_counter()
    old = None
    if args.reuse_single is not None:
        old = json.loads(args.reuse_single.read_text())
        same = {k: old.get(k) for k in ("skeleton", "frames", "cuts", "single_budget", "population", "single_frames")}
        want = {"skeleton": args.skeleton, "frames": args.frames, "cuts": list(spec.cuts),
                "single_budget": args.single_budget, "population": args.population, "single_frames": frames}
        if same != want or old.get("seed", args.seed) != args.seed:
            raise SystemExit(f"--reuse-single: {args.reuse_single} is of other settings ({same} against {want})")
        frames_todo = []
    else:
        frames_todo = frames
    for a in range(0, len(frames_todo), batch):
        part = frames[a:a + batch]
        res = infer_batch([seq.points[f] for f in part], skel, budget=args.single_budget, population=args.population,
                          seed=args.seed, device=str(dev), streams=part)
        for f, r in zip(part, res):
            single[f] = (joint_error(r.joint_positions, truth[f]), joint_error_sym(r.joint_positions, truth[f], sym))
        print(f"  single-image {part[0]}-{part[-1]}: Joint {np.mean([single[f][0] for f in part]):.3f} m "
              f"({time.perf_counter() - t2:.0f} s)", flush=True)
    single_wall = time.perf_counter() - t2
    tj = float(np.mean([rows[f]["Joint"] for f in frames]))
    tjs = float(np.mean([rows[f]["JointSym"] for f in frames]))
    if old is not None:
        sj, sjs, single_wall = float(old["single_joint"]), float(old["single_joint_sym"]), old.get("single_seconds")
        single = {int(f): tuple(v) for f, v in (old.get("single_rows") or {}).items()}
    else:
        sj = float(np.mean([single[f][0] for f in frames]))
        sjs = float(np.mean([single[f][1] for f in frames]))

    # -- several recordings at once ------------------------------------------------------
    multi = None
    if args.recordings > 0:
        seqs = [seq] + [render_sequence(args.skeleton, spec, seed=args.seed + r, device=str(dev))
                        for r in range(1, args.recordings)]
        t3 = time.perf_counter()
        n, secs_tracked, n_tracked = 0, 0.0, 0
        for step in track_batch([s.points for s in seqs], skel, config=cfg, device=str(dev), fps=spec.fps):
            n += len(step)
            if all(fr.mode == "track" for fr in step):
                secs_tracked += step[0].seconds
                n_tracked += len(step)
        mwall = time.perf_counter() - t3
        multi = {"recordings": args.recordings, "frames": n, "seconds": mwall, "frames_per_second": n / mwall,
                 "tracked_frames_per_second": n_tracked / secs_tracked if secs_tracked else None}

    out = {"device": _device_name(dev), "skeleton": args.skeleton, "frames": args.frames, "cuts": list(spec.cuts),
           "budget": args.budget, "full_budget": args.full_budget, "single_budget": args.single_budget,
           "population": args.population, "seed": args.seed, "single_frames": frames, "rows": rows,
           "single_rows": {str(f): list(v) for f, v in single.items()},
           "single_reused_from": str(args.reuse_single) if args.reuse_single else None,
           "fps_tracked": fps_tracked, "fps_all": fps_all, "track_seconds": wall, "single_seconds": single_wall,
           "track_joint": tj, "track_joint_sym": tjs, "single_joint": sj, "single_joint_sym": sjs,
           "joint_ratio": tj / sj, "joint_sym_ratio": tjs / sjs, "recovery": rec, "multi": multi,
           "reinits": [r["frame"] for r in rows if r["mode"] == "reinit"],
           "command": " ".join([Path(sys.argv[0]).name] + (argv if argv is not None else sys.argv[1:]))}
    print()
    print(f"| {_device_name(dev)} | value |")
    print("|---|---|")
    print(f"| one recording, tracked frames only [frames/s] | {fps_tracked:.3g} |")
    print(f"| one recording, all frames (full searches included) [frames/s] | {fps_all:.3g} |")
    if multi:
        print(f"| {multi['recordings']} recordings at once, all frames [frames/s, summed] | {multi['frames_per_second']:.3g} |")
        if multi["tracked_frames_per_second"]:
            print(f"| {multi['recordings']} recordings at once, tracked steps only [frames/s, summed] | "
                  f"{multi['tracked_frames_per_second']:.3g} |")
    print(f"| mean Joint, track at {args.budget:.0e} per frame ({len(frames)} frames) [m] | {tj:.3f} |")
    print(f"| mean Joint, single image at {args.single_budget:.0e} (same frames) [m] | {sj:.3f} |")
    print(f"| Joint ratio track / single image (target <= 1.2) | {tj / sj:.2f} |")
    print(f"| mean Joint* track / single image [m] | {tjs:.3f} / {sjs:.3f} ({tjs / sjs:.2f}) |")
    for c in rec:
        r = c["frames_to_recover"]
        print(f"| cut at frame {c['frame']}: frames to recover (target <= 5) | {r if r is not None else 'not recovered'} |")
    print(f"| frames re-initialised after a track loss | {out['reinits']} |")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
