"""How close cloud-read starts (warpose.search.starts) come to the truth's root orientation on
the ablation's synthetic scenes (issue 23 asks 80 % of 32 humanoid images within 30 degrees):
for each image the angle of every start to the true root quaternion, and how many images have a
start within 30 degrees among their first 4, 8, 16 and 32 starts; and whether every start's root
lies within the cloud's box (5 cm of slack).

    python benchmarks/cloud_starts_check.py --images 32 --fit trunk
    python benchmarks/cloud_starts_check.py --images 32 --fit axes

``--fit axes``: the principal axes' four sign patterns, no jitter (only four distinct starts).
``--fit trunk``: the trunk fit (:func:`warpose.search.starts.trunk_starts`), its evaluations
per image printed too. The stream of each image is keyed as the search keys it (seed 0).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from warpose import synth
from warpose.cli.common import positive_int
from warpose.quat import quat_angle
from warpose.search.starts import cloud_starts, trunk_start_cost, trunk_starts
from warpose.skeleton import load_skeleton

COUNTS = (4, 8, 16, 32)


def start_angles(starts: np.ndarray, truth_quat: np.ndarray) -> np.ndarray:
    """Angles [deg] of each start's root quaternion to the truth's."""
    return np.degrees(quat_angle(starts[:, 3:7], truth_quat))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skeleton", default="humanoid")
    ap.add_argument("--images", type=positive_int(1), default=32)
    ap.add_argument("--fit", choices=("axes", "trunk"), default="trunk")
    ap.add_argument("--device", default="cpu", help="the ray tracer's device")
    args = ap.parse_args(argv)
    skel = load_skeleton(args.skeleton)
    hits = {c: 0 for c in COUNTS}
    inside_all, seconds, evals = 0, 0.0, 0
    n = max(COUNTS)
    print(f"{skel.name}, {args.fit} starts, {args.images} images")
    print("image  angles of the best 8 starts to the truth [deg]     root inside the cloud's box")
    for i in range(args.images):
        sc = synth.random_scene(skel, np.random.default_rng([7, i]), intrinsics="paper", device=args.device)
        rng = np.random.default_rng(i)
        t0 = time.perf_counter()
        if args.fit == "trunk":
            starts = trunk_starts(skel, sc.points, n, rng)
            evals += trunk_start_cost(len(sc.points))
        else:
            starts = cloud_starts(skel, sc.points, 4, rng, jitter=0.0)
        seconds += time.perf_counter() - t0
        ang = start_angles(starts, sc.genome[3:7])
        lo, hi = sc.points.min(0), sc.points.max(0)
        inside = bool(np.all((starts[:, :3] >= lo - 0.05) & (starts[:, :3] <= hi + 0.05)))
        for c in COUNTS:
            hits[c] += bool(ang[:c].min() <= 30)
        inside_all += inside
        print(f"{i:5d}  {np.round(ang[:8]).astype(int).tolist()!s:50}  {inside}", flush=True)
    print(f"{seconds / args.images:.2f} s of fit an image" + (f", {evals / args.images:.3g} evaluations" if evals else ""))
    for c in COUNTS:
        if args.fit == "trunk" or c <= 4:
            print(f"a start within 30 degrees among the first {c:2d}: {hits[c]} of {args.images} images "
                  f"({100 * hits[c] / args.images:.0f} %)")
    print(f"every root inside the cloud's box: {inside_all} of {args.images}")


if __name__ == "__main__":
    from warpose.errors import run_script

    run_script(main)
