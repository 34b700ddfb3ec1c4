"""Whether re-fitting the relabel-and-half-turn image (warpose.search.retarget) would rescue a
demo scene whose search returned a body facing the wrong way. For the demo's scene of
``--seed`` (the scene ``warpose demo --seed S`` draws) it runs the default search at
``--budget``, then for the rigid image and its re-fitted one prints the mean joint error to
the truth, the full-cloud Eq. 1, and where a short search (``--short-budget``, the image put
into a random population) started from each ends. Prints a table; nothing is asserted.

    python benchmarks/retarget_probe.py --seed 8 [--budget 1e8] [--short-budget 2e7] [--device cpu]
"""

from __future__ import annotations

import argparse

import numpy as np

import warpose
from warpose import synth
from warpose.device import resolve_device
from warpose.search.model import arbitration_images, symmetric_images
from warpose.search.retarget import relabelled_joints, retarget, retarget_rows
from warpose.search.score import score_poses
from warpose.skeleton import load_skeleton


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=8)
    ap.add_argument("--budget", type=float, default=1e8)
    ap.add_argument("--short-budget", type=float, default=2e7)
    ap.add_argument("--iterations", type=int, default=16)
    ap.add_argument("--device", default="cpu")
    a = ap.parse_args(argv)
    a.device = str(resolve_device(a.device))  # an unknown device: one line (DeviceError), exit 2
    skel = load_skeleton("humanoid")
    sym = skel.joint_symmetries()
    scene = synth.random_scene(skel, np.random.default_rng(a.seed), device=a.device)
    truth = scene.pose.joints()

    def joint(g):
        return float(np.mean(np.linalg.norm(skel.pose(g).joints() - truth, axis=1)))

    found = warpose.infer(scene.points, skel, budget=a.budget, device=a.device, seed=a.seed)
    g = np.asarray(found.genome, dtype=np.float64)
    jsym = min(np.mean(np.linalg.norm(found.joint_positions[p] - truth, axis=1)) for p in sym)
    maps, turns = arbitration_images(skel)
    t = int(retarget_rows(maps, turns)[0])
    rigid = symmetric_images(skel, g[None], maps[t:t + 1], turns[t:t + 1])[0, 0]
    fitted = retarget(skel, rigid[None], skel.pose(g).joints()[relabelled_joints(skel, maps[t])][None],
                      a.iterations)[0]
    fit = score_poses(skel, [scene.points], np.stack([g, rigid, fitted, scene.genome])[None], a.device)[0][0]
    print(f"demo scene of seed {a.seed}: the search at {a.budget:.0e}: Joint {joint(g):.3f} m, Joint* {jsym:.3f} m, "
          f"fitness {found.fitness:.4f}; the truth's fitness {fit[3]:.2e}")
    print(f"{'start':<22} {'Joint [m]':>9} {'fitness':>9} {'short search: Joint':>20} {'fitness':>9}")
    print(f"{'the search':<22} {joint(g):9.3f} {fit[0]:9.4f} {'':>20} {'':>9}")
    for k, (name, start) in enumerate((("rigid image", rigid), ("re-fitted image", fitted))):
        pop = np.concatenate([start[None], skel.random_genomes(np.random.default_rng(k), 63)])[None]
        r = warpose.infer(scene.points, skel, budget=a.short_budget, device=a.device, seed=1, initial=pop)
        print(f"{name:<22} {joint(start):9.3f} {fit[k + 1]:9.4f} {joint(np.asarray(r.genome)):20.3f} {r.fitness:9.4f}",
              flush=True)


if __name__ == "__main__":
    from warpose.errors import run_script

    run_script(main)
