"""From a 16-bit depth PNG to a pose, through the job pipeline (warpose.jobs.run_inputs): read,
back-project with the camera's intrinsics, remove the background, infer, write the result JSON
and a picture into the output folder.

    python examples/infer_depth_png.py frame.png --intrinsics kinect --depth-scale 1000 --out fit
Without an input a synthetic frame is made first.
"""

import argparse
from pathlib import Path

import numpy as np

from warpose import io, synth
from warpose.jobs import Input, LoadOptions, Outputs, run_inputs, with_config


def main(argv=None):
    ap = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter, description=__doc__)
    ap.add_argument("depth", nargs="?", default=None, help="16-bit depth PNG (default: a synthetic one)")
    ap.add_argument("--intrinsics", default="kinect", help="preset or JSON file")
    ap.add_argument("--depth-scale", type=float, default=1000.0)
    ap.add_argument("--skeleton", default="humanoid")
    ap.add_argument("--budget", type=float, default=1e8)
    ap.add_argument("--population", type=int, default=256)
    ap.add_argument("--device", default=None)
    ap.add_argument("--out", type=Path, default=Path("fit"))
    args = ap.parse_args(argv)
    if args.depth is None:
        args.out.mkdir(parents=True, exist_ok=True)
        scene = synth.random_scene(args.skeleton, np.random.default_rng(0), intrinsics=args.intrinsics, device=args.device)
        args.depth = io.write_depth_png(args.out / "synthetic_depth.png", scene.depth, depth_scale=args.depth_scale)
    frame = Input.file(args.depth, name="pose")  # writes pose_result.json and pose.png
    load = LoadOptions(intrinsics=args.intrinsics, depth_scale=args.depth_scale, clean="on")
    cfg = with_config(budget=args.budget, population=args.population)
    (job,) = run_inputs([frame], args.skeleton, cfg, args.out, force=True, device=args.device, load=load,
                        outputs=Outputs(picture=True, usd=False))
    if not job.ok:
        raise SystemExit(job.error)
    print(f"{args.depth}: {job.result.n_points} points after clean-up, fitness {job.result.fitness:.4f} -> "
          f"{', '.join(str(p) for p in job.outputs.values())}")
    return job.result


if __name__ == "__main__":
    main()
