"""Several images searched at once along the kernels' batch axis; prints images per second.

    python examples/batch_inference.py --images 64 --budget 1e8 --device cuda:0
"""

import argparse
import time

import numpy as np

import warpose
from warpose import synth


def main(argv=None):
    ap = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter, description=__doc__)
    ap.add_argument("--images", type=int, default=8)
    ap.add_argument("--skeleton", default="humanoid")
    ap.add_argument("--budget", type=float, default=1e7, help="fitness evaluations per image")
    ap.add_argument("--population", type=int, default=256)
    ap.add_argument("--device", default=None)
    args = ap.parse_args(argv)
    skel = warpose.load_skeleton(args.skeleton)
    rng = np.random.default_rng(0)
    scenes = [synth.random_scene(skel, rng, device=args.device) for _ in range(args.images)]
    t0 = time.perf_counter()
    results = warpose.infer_batch([s.points for s in scenes], skel, budget=args.budget, population=args.population,
                                  device=args.device)
    dt = time.perf_counter() - t0
    errs = [np.mean(np.linalg.norm(r.joint_positions - s.pose.joints(), axis=1)) for r, s in zip(results, scenes)]
    print(f"{args.images} images in {dt:.2f} s ({args.images / dt:.2f} images/s), mean joint error {np.mean(errs):.3f} m")
    return results


if __name__ == "__main__":
    main()
