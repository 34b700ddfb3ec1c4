"""From a 16-bit depth PNG to a pose: read, back-project with the camera's intrinsics, remove
the background, infer, save the result JSON and a picture.

    python examples/infer_depth_png.py frame.png --intrinsics kinect --depth-scale 1000 --out fit
Without an input a synthetic frame is made first.
"""

import argparse
from pathlib import Path

import numpy as np

import warpose
from warpose import io
from warpose.camera import load_intrinsics
from warpose.clean import CleanConfig, clean_cloud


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
    args.out.mkdir(parents=True, exist_ok=True)
    if args.depth is None:
        from warpose import synth

        scene = synth.random_scene(args.skeleton, np.random.default_rng(0), intrinsics=args.intrinsics, device=args.device)
        args.depth = args.out / "synthetic_depth.png"
        io.write_depth_png(args.depth, scene.depth, depth_scale=args.depth_scale)
    intr = load_intrinsics(args.intrinsics)
    depth = io.read_depth_png(args.depth, depth_scale=args.depth_scale)
    points = clean_cloud(io.depth_to_points(depth, intr), CleanConfig())
    res = warpose.infer(points, args.skeleton, budget=args.budget, population=args.population, device=args.device)
    res.save(args.out / "result.json")
    from warpose.plot import result_picture

    result_picture(args.out / "picture.png", res, points, depth=depth, intrinsics=intr)
    print(f"{args.depth}: {len(points)} points after clean-up, fitness {res.fitness:.4f} -> {args.out}")
    return res


if __name__ == "__main__":
    main()
