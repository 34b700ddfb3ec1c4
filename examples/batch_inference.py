"""Several images searched at once along the kernels' batch axis, through the job pipeline
(warpose.jobs.run_inputs: in-memory clouds with a name, one batch); prints images per second.

    python examples/batch_inference.py --images 64 --budget 1e8 --device cuda:0
"""

import argparse
import time

import numpy as np

import warpose
from warpose import synth
from warpose.jobs import Input, run_inputs, with_config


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
    inputs = [Input.cloud(f"frame{i:03d}", s.points, truth=s.pose.joints()) for i, s in enumerate(scenes)]
    cfg = with_config(budget=args.budget, population=args.population)
    t0 = time.perf_counter()
    jobs = list(run_inputs(inputs, skel, cfg, out=None, batch_size=args.images, device=args.device))
    dt = time.perf_counter() - t0
    failed = [j.error for j in jobs if not j.ok]
    if failed:
        raise SystemExit("\n".join(failed))
    errs = [j.joint_error for j in jobs]
    print(f"{args.images} images in {dt:.2f} s ({args.images / dt:.2f} images/s), mean joint error {np.mean(errs):.3f} m")
    return [j.result for j in jobs]


if __name__ == "__main__":
    main()
