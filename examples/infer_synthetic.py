"""Ray-trace a random pose in front of a virtual Kinect, infer it from the cloud alone and
print the joint error against the truth (what ``warpose demo`` does, through the API).

    python examples/infer_synthetic.py --skeleton humanoid --budget 1e8 --device cuda:0
"""

import argparse

import numpy as np

import warpose
from warpose import synth


def main(argv=None):
    ap = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter, description=__doc__)
    ap.add_argument("--skeleton", default="humanoid")
    ap.add_argument("--budget", type=float, default=1e8, help="fitness evaluations")
    ap.add_argument("--population", type=int, default=256)
    ap.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: Warp's preferred)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    skel = warpose.load_skeleton(args.skeleton)
    scene = synth.random_scene(skel, np.random.default_rng(args.seed), device=args.device)
    res = warpose.infer(scene.points, skel, budget=args.budget, population=args.population, device=args.device,
                        seed=args.seed)
    err = np.mean(np.linalg.norm(res.joint_positions - scene.pose.joints(), axis=1))
    print(f"{skel.name}: {len(scene.points)} points, {res.evals:.3g} evaluations in {res.seconds:.1f} s, "
          f"fitness {res.fitness:.4f}, mean joint error {err:.3f} m")
    return res


if __name__ == "__main__":
    main()
