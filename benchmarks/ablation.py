"""Accuracy experiments: mean Fit, Joint and Joint* over the paper protocol's synthetic scenes
(ray-traced at 640 x 480 over 57 x 48 degrees) for several search configurations at one
budget, each row one configuration (deterministic for a seed; no timing claims).

    python benchmarks/ablation.py --skeleton humanoid --budget 1e8 --images 8 \\
        --row default --row faithful --row "polish_fraction=0" --row "elite=0,polish_fraction=0"

A row is ``default``, ``faithful`` (SearchConfig.faithful()) or comma-separated
``field=value`` overrides of the default (``faithful:field=value`` overrides of the faithful
one). ``--budget`` replaces every row's budget. ``--json FILE`` writes every per-image figure,
with each row's configuration as run and the budget and evaluations of each image's run.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import fields, replace

import numpy as np

import warpose
from warpose import synth
from warpose.errors import OptionError
from warpose.skeleton import load_skeleton


def config_of(row: str):
    base = warpose.SearchConfig()
    text = row
    if row.startswith("faithful"):
        base = warpose.SearchConfig.faithful()
        text = row[len("faithful"):].lstrip(":")
    if text in ("", "default"):
        return base
    kinds = {f.name: type(getattr(base, f.name)) for f in fields(base)}
    kw = {}
    for part in text.split(","):
        k, eq, v = (x.strip() for x in part.partition("="))
        if not eq or k not in kinds:
            raise OptionError(f"row {row!r}: {part.strip()!r} is not field=value of SearchConfig "
                              f"(fields: {', '.join(sorted(kinds))})")
        t = kinds[k]
        try:
            kw[k] = (v.lower() in ("1", "true", "yes")) if t is bool else t(float(v)) if t in (int, float) else v
        except ValueError:
            raise OptionError(f"row {row!r}: {k} takes a number, got {v!r}") from None
    return replace(base, **kw)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skeleton", default="humanoid")
    ap.add_argument("--budget", type=float, default=1e8)
    ap.add_argument("--images", type=int, default=8)
    ap.add_argument("--first", type=int, default=0, help="index of the first scene")
    ap.add_argument("--device", default=None)
    ap.add_argument("--batch", type=int, default=1, help="images searched together")
    ap.add_argument("--row", action="append", default=[])
    ap.add_argument("--json", default=None)
    ap.add_argument("--intrinsics", default="paper", help="camera of the scenes (paper-dense: about 40,000 points)")
    args = ap.parse_args(argv)
    skel = load_skeleton(args.skeleton)
    scenes = [synth.random_scene(skel, np.random.default_rng([7, i]), intrinsics=args.intrinsics, device=args.device)
              for i in range(args.first, args.first + args.images)]
    sym = skel.joint_symmetries()
    rows = args.row or ["default"]
    print(f"{skel.name}, budget {args.budget:.0e} per image, {len(scenes)} images ({args.intrinsics} camera, "
          f"{np.mean([len(sc.points) for sc in scenes]):.0f} points on average), device {args.device or 'default'}")
    print(f"{'configuration':<44} {'Fit':>8} {'Joint [m]':>14} {'Joint* [m]':>14} {'s':>7}")
    report = []
    for r in rows:
        cfg = replace(config_of(r), budget=float(args.budget), seed=0).validate()  # the configuration as run
        t0 = time.perf_counter()
        fits, joint, jsym, budgets, evals = [], [], [], [], []
        for s in range(0, len(scenes), args.batch):
            chunk = scenes[s:s + args.batch]
            res = warpose.infer_batch([sc.points for sc in chunk], skel, device=args.device, config=cfg,
                                      streams=list(range(args.first + s, args.first + s + len(chunk))))
            for sc, rr in zip(chunk, res):
                truth = sc.pose.joints()
                fits.append(rr.fitness)
                budgets.append(rr.budget)
                evals.append(rr.evals)
                joint.append(float(np.mean(np.linalg.norm(rr.joint_positions - truth, axis=1))))
                jsym.append(float(min(np.mean(np.linalg.norm(rr.joint_positions[p] - truth, axis=1)) for p in sym)))
        dt = time.perf_counter() - t0
        se = lambda x: np.std(x, ddof=1) / np.sqrt(len(x)) if len(x) > 1 else 0.0  # noqa: E731
        print(f"{r:<44} {np.mean(fits):8.4f} {np.mean(joint):7.3f} ±{se(joint):.3f} {np.mean(jsym):7.3f} ±{se(jsym):.3f} "
              f"{dt:7.1f}", flush=True)
        report.append({"row": r, "config": {f.name: getattr(cfg, f.name) for f in fields(cfg)}, "budget": budgets,
                       "evals": evals, "fit": fits, "joint": joint, "joint_sym": jsym, "seconds": dt})
    if args.json:
        from pathlib import Path

        Path(args.json).write_text(json.dumps({"skeleton": skel.name, "budget": args.budget, "images": len(scenes),
                                               "device": str(args.device), "rows": report}, indent=1))


if __name__ == "__main__":
    from warpose.errors import run_script

    run_script(main)
