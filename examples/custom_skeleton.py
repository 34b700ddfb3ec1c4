"""Any skeleton: a three-link robot arm on a free base, written in the skeleton format,
validated, posed at random, ray-traced and inferred back.

    python examples/custom_skeleton.py --budget 3e7
"""

import argparse

import numpy as np

import warpose
from warpose import synth
from warpose.skeleton import skeleton_from_dict

ARM = {
    "name": "arm",
    "root": "base",
    "links": [
        {"name": "column", "parent": "base", "length": [0.30, 0.40], "radius": [0.4, 0.6], "direction": [0, 0, 1],
         "rotation": [{"axis": [0, 0, 1], "range": [-170, 170]}]},
        {"name": "upper", "parent": "column", "length": [0.35, 0.45], "radius": [0.25, 0.35],
         "direction": [1, 0, 0], "rotation": [{"axis": [0, 1, 0], "range": [-80, 80]}]},
        {"name": "fore", "parent": "upper", "length": [0.30, 0.40], "radius": [0.2, 0.3],
         "rotation": [{"axis": [0, 1, 0], "range": [-120, 120]}]},
        {"name": "wrist", "parent": "fore", "length": 0.12, "radius": [0.3, 0.5],
         "rotation": [{"axis": [0, 1, 0], "range": [-90, 90]}, {"axis": [1, 0, 0], "range": [-90, 90]}]},
    ],
}


def main(argv=None):
    ap = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter, description=__doc__)
    ap.add_argument("--budget", type=float, default=3e7)
    ap.add_argument("--population", type=int, default=256)
    ap.add_argument("--device", default=None)
    args = ap.parse_args(argv)
    skel = skeleton_from_dict(ARM)
    print(skel.describe())
    scene = synth.random_scene(skel, np.random.default_rng(2), device=args.device)
    res = warpose.infer(scene.points, skel, budget=args.budget, population=args.population, device=args.device)
    err = np.mean(np.linalg.norm(res.joint_positions - scene.pose.joints(), axis=1))
    print(f"arm: fitness {res.fitness:.4f}, mean joint error {err:.3f} m")
    return res


if __name__ == "__main__":
    main()
