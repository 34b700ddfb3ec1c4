"""How close cloud-read starts (warpose.search.starts) come to the truth's root orientation on
the ablation's synthetic scenes: for each image the four sign patterns of the principal axes
(no jitter), the angle of each to the true root quaternion, and the count of images whose best
is within 30 degrees (issue 23 asks 80 %).

    python benchmarks/cloud_starts_check.py --images 32 --device cpu
"""

from __future__ import annotations

import argparse

import numpy as np

from warpose import synth
from warpose.quat import quat_conj, quat_mul
from warpose.search.starts import cloud_starts
from warpose.skeleton import load_skeleton


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skeleton", default="humanoid")
    ap.add_argument("--images", type=int, default=32)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)
    skel = load_skeleton(args.skeleton)
    hits = inside_all = 0
    print("image  angles of the four starts to the truth [deg]  root inside the cloud's box")
    for i in range(args.images):
        sc = synth.random_scene(skel, np.random.default_rng([7, i]), intrinsics="paper", device=args.device)
        starts = cloud_starts(skel, sc.points, 4, np.random.default_rng(i), jitter=0.0)
        d = quat_mul(starts[:, 3:7], quat_conj(sc.genome[3:7]))
        ang = np.degrees(2 * np.arccos(np.clip(np.abs(d[:, 3]), 0, 1)))
        lo, hi = sc.points.min(0), sc.points.max(0)
        inside = bool(np.all((starts[:, :3] >= lo - 0.05) & (starts[:, :3] <= hi + 0.05)))
        hits += bool(ang.min() <= 30)
        inside_all += inside
        print(f"{i:5d}  {np.round(ang).astype(int).tolist()!s:44}  {inside}")
    print(f"best start within 30 degrees: {hits} of {args.images}; every root inside: {inside_all} of {args.images}")


if __name__ == "__main__":
    from warpose.errors import run_script

    run_script(main)
