"""The budget-accuracy curve (issue 23, item 6): for each skeleton, configuration and budget,
the mean joint error over the paper protocol's synthetic scenes, with the time it took.

    python benchmarks/accuracy_curve.py --device cuda:0 --images 32 \\
        --skeleton humanoid --skeleton spider --row default --row faithful \\
        --json benchmarks/results/DIR/accuracy-curve.json --plot benchmarks/results/DIR/accuracy-curve.png

Columns: Joint (mean joint error [m]) with its standard error, Joint* (the least joint error
over the skeleton's joint symmetries: left/right and the like), the median Joint, the share of
images within 0.16 m, the share "relabelled" (Joint above 0.16 m while Joint* is within it:
the right body with its sides exchanged), evaluations per second and seconds for the batch
(every image searched together, after a warm-up that compiles and loads every kernel). A row
is as in benchmarks/ablation.py (``default``, ``faithful``, ``field=value,...``). The plot is
Joint against seconds, one line per skeleton and row, on the device named in its title.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import fields
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ablation import config_of  # noqa: E402

import warpose  # noqa: E402
from warpose import synth  # noqa: E402
from warpose.device import resolve_device  # noqa: E402
from warpose.errors import InputError, OptionError  # noqa: E402
from warpose.skeleton import load_skeleton  # noqa: E402

GOOD = 0.16  # [m] the paper's humanoid figure at 1e9


def curve_row(skel, scenes, cfg, budget, device) -> dict:
    sym = skel.joint_symmetries()
    t0 = time.perf_counter()
    res = warpose.infer_batch([sc.points for sc in scenes], skel, budget=budget, device=device, seed=0, config=cfg,
                              streams=list(range(len(scenes))))
    dt = time.perf_counter() - t0
    joint, jsym = [], []
    for sc, rr in zip(scenes, res):
        truth = sc.pose.joints()
        joint.append(float(np.mean(np.linalg.norm(rr.joint_positions - truth, axis=1))))
        jsym.append(float(min(np.mean(np.linalg.norm(rr.joint_positions[p] - truth, axis=1)) for p in sym)))
    j, js = np.array(joint), np.array(jsym)
    evals = float(sum(r.evals for r in res))
    return {"budget": budget, "joint": joint, "joint_sym": jsym, "fit": [float(r.fitness) for r in res],
            "Joint": float(j.mean()), "Joint_se": float(j.std(ddof=1) / np.sqrt(len(j))) if len(j) > 1 else 0.0,
            "Joint*": float(js.mean()), "median": float(np.median(j)), "good": float(np.mean(j <= GOOD)),
            "relabelled": float(np.mean((j > GOOD) & (js <= GOOD))), "evals_per_s": evals / dt, "seconds": dt}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skeleton", action="append", default=[])
    ap.add_argument("--budget", action="append", type=float, default=[])
    ap.add_argument("--images", type=int, default=32)
    ap.add_argument("--device", default=None)
    ap.add_argument("--row", action="append", default=[])
    ap.add_argument("--json", default=None)
    ap.add_argument("--plot", default=None)
    ap.add_argument("--plot-metric", default="Joint", choices=("Joint", "Joint*"),
                    help="the plot's error: Joint, or Joint* (up to the skeleton's symmetries: the spider's legs)")
    ap.add_argument("--replot", default=None, metavar="JSON",
                    help="draw --plot from an earlier --json file (no search: the device it ran on is its own)")
    args = ap.parse_args(argv)
    for opt, where in (("--json", args.json), ("--plot", args.plot)):  # before any search: not after minutes of it
        if where:
            _folder_for(opt, Path(where))
    if args.replot:
        if not args.plot:
            raise OptionError("--replot needs --plot PNG")
        try:
            out = json.loads(Path(args.replot).read_text())
            [(c["skeleton"], c["row"], [(p["seconds"], p[args.plot_metric], p["budget"]) for p in c["points"]])
             for c in out["curves"]]
            out["images"], out["device_name"], out["date"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise InputError(f"--replot {args.replot}: not an accuracy_curve --json file ({type(e).__name__}: {e})") from None
        plot(out, Path(args.plot), args.plot_metric)
        return
    skels = args.skeleton or ["humanoid", "spider"]
    budgets = args.budget or [1e7, 3e7, 1e8, 3e8, 1e9]
    rows = args.row or ["default", "faithful"]
    dev = resolve_device(args.device)  # an unknown device: one line (DeviceError), exit 2
    device, name = str(dev), dev.name
    args.device = device
    out = {"device": device, "device_name": name, "images": args.images, "date": time.strftime("%Y-%m-%d"),
           "command": "python benchmarks/accuracy_curve.py " + " ".join(argv if argv is not None else sys.argv[1:]),
           "curves": []}
    print(f"budget-accuracy curve on {device} ({name}), {args.images} images per skeleton")
    print(f"{'skeleton':<9} {'row':<28} {'budget':>7} {'Joint [m]':>14} {'Joint*':>7} {'median':>7} {'<=0.16':>7} "
          f"{'relab.':>7} {'eval/s':>9} {'s':>7}")
    for sk in skels:
        skel = load_skeleton(sk)
        scenes = [synth.random_scene(skel, np.random.default_rng([7, i]), device=args.device) for i in range(args.images)]
        for r in rows:
            cfg = config_of(r)
            warpose.infer_batch([scenes[0].points], skel, budget=2e6, device=args.device, seed=0, config=cfg)  # warm-up
            points = []
            for b in budgets:
                row = curve_row(skel, scenes, cfg, b, args.device)
                points.append(row)
                print(f"{sk:<9} {r:<28} {b:7.0e} {row['Joint']:7.3f} ±{row['Joint_se']:.3f} {row['Joint*']:7.3f} "
                      f"{row['median']:7.3f} {row['good']:7.0%} {row['relabelled']:7.0%} {row['evals_per_s']:9.2e} "
                      f"{row['seconds']:7.1f}", flush=True)
            out["curves"].append({"skeleton": sk, "row": r, "config": {f.name: getattr(cfg, f.name) for f in fields(cfg)},
                                  "points": points})
            if args.json:
                _write(Path(args.json), json.dumps(out, indent=1))
    if args.plot:
        plot(out, Path(args.plot), args.plot_metric)


def _folder_for(opt: str, path: Path) -> None:
    """Make ``path``'s folder, or refuse in one line naming the option."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OptionError(f"{opt} {path}: cannot make its folder ({e.strerror or e})") from None
    if path.is_dir():
        raise OptionError(f"{opt} {path}: is a folder; give a file name")


def _write(path: Path, text: str) -> None:
    _folder_for("--json", path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise InputError(f"--json {path}: cannot write it ({e.strerror or e})") from None


def plot(out: dict, path: Path, metric: str = "Joint") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for c in out["curves"]:
        s = [p["seconds"] for p in c["points"]]
        j = [p[metric] for p in c["points"]]
        ax.plot(s, j, marker="o", label=f"{c['skeleton']}, {c['row']}")
        for p in c["points"]:
            ax.annotate(f"{p['budget']:.0e}", (p["seconds"], p[metric]), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")
    ax.axhline(GOOD, color="grey", lw=0.8, ls="--")
    ax.set_xscale("log")
    ax.set_xlabel(f"seconds for {out['images']} images (batch)")
    ax.set_ylabel("mean joint error [m]" if metric == "Joint" else "mean joint error up to symmetries (Joint*) [m]")
    ax.set_title(f"warpose budget-accuracy, {out['device_name']}, {out['date']}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    _folder_for("--plot", path)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    try:
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise InputError(f"--plot {path}: cannot write it ({e.strerror or e})") from None
    finally:
        plt.close(fig)


if __name__ == "__main__":
    from warpose.errors import run_script

    run_script(main)
