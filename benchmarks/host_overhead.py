"""Host-side cost of a search outside its kernels (issue 24, item 4): the float64 kinematics
a result and its hypotheses need (``Skeleton.pose`` of (B,) and (B, 12) genomes) and the
preparation of a ``Search`` (model, state, schedule: the per-frame set-up of a tracker), on the
humanoid, median of repeated calls. Prints a table; no timing is asserted anywhere.

    python benchmarks/host_overhead.py --device cpu
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _median(fn, reps: int) -> float:
    fn()
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return float(np.median(out))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--reps", type=int, default=20)
    args = ap.parse_args(argv)
    from warpose.device import resolve_device
    from warpose.search import Search, SearchConfig
    from warpose.skeleton import load_skeleton
    from warpose.synth import random_scene

    args.device = str(resolve_device(args.device))  # an unknown device: one line (DeviceError), exit 2
    if args.reps < 1:
        from warpose.errors import OptionError

        raise OptionError(f"--reps must be at least 1, got {args.reps}")
    skel = load_skeleton("humanoid")
    rng = np.random.default_rng(0)
    scene = random_scene(skel, np.random.default_rng([7, 0]), device=args.device)
    print(f"host overhead, humanoid, device {args.device}, median of {args.reps}")
    print(f"{'what':44s} {'ms':>9s}")
    for shape in [(1,), (1, 12), (64,), (64, 12)]:
        g = skel.random_genomes(rng, int(np.prod(shape)), scene.points).reshape(shape + (skel.n_genome,))
        t = _median(lambda: skel.pose(g), args.reps)
        print(f"{'Skeleton.pose of ' + str(shape) + ' genomes':44s} {t * 1e3:9.3f}")
    cfg = SearchConfig(budget=1e7)
    for B in (1, 16):
        clouds = [scene.points] * B
        t = _median(lambda: Search(skel, clouds, cfg, args.device), max(3, args.reps // 4))
        print(f"{'Search() of ' + str(B) + ' image(s), 1e7':44s} {t * 1e3:9.3f}")


if __name__ == "__main__":
    from warpose.errors import run_script

    run_script(main)
