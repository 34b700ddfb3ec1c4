"""Search-setting experiments: mean fitness and joint error over synthetic scenes for
several SearchConfig variations at one budget (deterministic for a seed; no timing claims).

    python benchmarks/tune.py --skeleton humanoid --budget 3e7 --scenes 3 \
        --set hill_climb_steps=1 --set hill_climb_steps=4 --set hill_climb_steps=16
"""

import argparse
import time
from dataclasses import replace

import numpy as np

from warpose import synth
from warpose.api import infer
from warpose.search import SearchConfig
from warpose.skeleton import load_skeleton


def parse_set(s: str) -> dict:
    out = {}
    for part in s.split(","):
        k, v = part.split("=")
        out[k.strip()] = type(getattr(SearchConfig(), k.strip()))(float(v) if "." in v or "e" in v else int(v)) \
            if not isinstance(getattr(SearchConfig(), k.strip()), str) else v
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--skeleton", default="humanoid")
    ap.add_argument("--budget", type=float, default=3e7)
    ap.add_argument("--scenes", type=int, default=3)
    ap.add_argument("--device", default=None)
    ap.add_argument("--variant", default="CEV")
    ap.add_argument("--set", action="append", default=[], help="k=v[,k=v] overrides; one row per --set")
    args = ap.parse_args()
    skel = load_skeleton(args.skeleton)
    scenes = [synth.random_scene(skel, np.random.default_rng([7, i]), device=args.device) for i in range(args.scenes)]
    rows = args.set or [""]
    print(f"{args.skeleton} {args.variant} budget {args.budget:.1e}, {args.scenes} scenes")
    for r in rows:
        cfg = replace(SearchConfig(variant=args.variant), **(parse_set(r) if r else {}))
        fits, errs, t0 = [], [], time.perf_counter()
        for i, sc in enumerate(scenes):
            res = infer(sc.points, skel, budget=args.budget, device=args.device, seed=i, config=cfg)
            fits.append(res.fitness)
            errs.append(float(np.mean(np.linalg.norm(res.joint_positions - sc.pose.joints(), axis=1))))
        print(f"{r or 'defaults':<40} fit {np.mean(fits):8.4f}  joint {np.mean(errs):6.3f} m  "
              f"(per scene {' '.join(f'{e:.2f}' for e in errs)})  {time.perf_counter() - t0:6.1f} s", flush=True)


if __name__ == "__main__":
    from warpose.errors import run_script

    run_script(main)
