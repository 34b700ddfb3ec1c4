"""The demo's scenes searched in-process with a configuration row: for each seed the scene
``warpose demo --seed S`` draws, searched at ``--budget`` with ``SearchConfig`` changed as the
row says (as in benchmarks/ablation.py: ``default``, ``faithful``, ``field=value,...``), and
its Joint, Joint* (up to the skeleton's symmetries), fitness and seconds. Equal to the demo's
own search for the default row (the same scene, seed and budget). Prints a table.

    python benchmarks/demo_scenes.py --row arbitrate_retarget=16 --seeds 8,1,2 [--budget 1e8] [--device cpu]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ablation import config_of  # noqa: E402
from demo_seeds import seeds_of  # noqa: E402

import warpose  # noqa: E402
from warpose import synth  # noqa: E402
from warpose.device import resolve_device  # noqa: E402
from warpose.errors import OptionError  # noqa: E402
from warpose.skeleton import load_skeleton  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--row", default="default")
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--budget", type=float, default=1e8)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--per-joint", action="store_true", help="also each joint's error [m], in the skeleton's order")
    a = ap.parse_args(argv)
    a.device = str(resolve_device(a.device))  # an unknown device: one line (DeviceError), exit 2
    try:
        seeds = seeds_of(a.seeds)
    except ValueError:
        raise OptionError(f"--seeds: give seeds as 0-9 or 1,2,8, got {a.seeds!r}") from None
    skel = load_skeleton("humanoid")
    sym = skel.joint_symmetries()
    base = config_of(a.row)
    good = []
    print(f"demo scenes, row {a.row}, budget {a.budget:.0e}, device {a.device}")
    print(f"{'seed':>4} {'Joint [m]':>9} {'Joint*':>7} {'fitness':>9} {'s':>6}")
    for sd in seeds:
        scene = synth.random_scene(skel, np.random.default_rng(sd), device=a.device)
        cfg = replace(base, seed=sd, budget=a.budget)
        t0 = time.perf_counter()
        r = warpose.infer(scene.points, skel, budget=a.budget, device=a.device, seed=sd, config=cfg)
        dt = time.perf_counter() - t0
        truth = scene.pose.joints()
        j = float(np.mean(np.linalg.norm(r.joint_positions - truth, axis=1)))
        js = float(min(np.mean(np.linalg.norm(r.joint_positions[p] - truth, axis=1)) for p in sym))
        good.append(j <= 0.15)
        print(f"{sd:4d} {j:9.3f} {js:7.3f} {r.fitness:9.4f} {dt:6.1f}", flush=True)
        if a.per_joint:
            e = np.linalg.norm(r.joint_positions - truth, axis=1)
            print("     " + ", ".join(f"{n} {x:.2f}" for n, x in zip(skel.joint_names, e)), flush=True)
    print(f"{sum(good)} of {len(good)} seeds within 0.15 m")


if __name__ == "__main__":
    from warpose.errors import run_script

    run_script(main)
