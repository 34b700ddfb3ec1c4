"""Infer a short sequence of frames and export it as one USD stage (UsdSkel skeleton and
animation, capsules, the clouds), one time sample per frame, for Blender, Maya or Omniverse.

    python examples/export_usd.py --frames 3 --out sequence.usda
"""

import argparse
from pathlib import Path

import numpy as np

import warpose
from warpose import synth
from warpose.usd import export_usd


def main(argv=None):
    ap = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter, description=__doc__)
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--skeleton", default="humanoid")
    ap.add_argument("--budget", type=float, default=3e7)
    ap.add_argument("--population", type=int, default=256)
    ap.add_argument("--device", default=None)
    ap.add_argument("--out", type=Path, default=Path("sequence.usda"))
    args = ap.parse_args(argv)
    skel = warpose.load_skeleton(args.skeleton)
    rng = np.random.default_rng(1)
    scenes = [synth.random_scene(skel, rng, device=args.device) for _ in range(args.frames)]
    results = warpose.infer_batch([s.points for s in scenes], skel, budget=args.budget, population=args.population,
                                  device=args.device)
    path = export_usd(results, args.out, points=[s.points for s in scenes], fps=24.0)
    print(f"wrote {path}: {args.frames} frames")
    return path


if __name__ == "__main__":
    main()
