"""Time of the gradient local search's kernel (kernels/gauss_newton.py) per call, for one image
of 64 humanoid rows near a synthetic pose, at several (steps, extra points) settings: the fixed
cost of a step (posing, the normal equations' factorization, the trial) against the cost per
sample point. Prints a table; nothing is asserted.

    python benchmarks/local_step_bench.py --device cpu [--rows 64] [--repeat 5] [--threads 1]

``--threads``: the CPU's launch threads (default: the search's, one a core; on CUDA 1).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import warp as wp

from warpose import synth
from warpose.device import resolve_device
from warpose.search import SearchConfig
from warpose.search import step as sstep
from warpose.search.launch import LaunchPolicy
from warpose.search.model import make_model
from warpose.search.state import make_state
from warpose.skeleton import load_skeleton

SETTINGS = ((1, 0), (1, 64), (1, 192), (2, 64), (4, 0))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--skeleton", default="humanoid")
    ap.add_argument("--rows", type=int, default=64)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--threads", type=int, default=None, help="CPU launch threads (default: one a core)")
    a = ap.parse_args(argv)
    wp.config.quiet = True
    a.device = str(resolve_device(a.device))  # an unknown device: one line (DeviceError), exit 2
    skel = load_skeleton(a.skeleton)
    rng = np.random.default_rng(0)
    truth = skel.rest_genome()
    truth[0:3] = (0.0, 3.0, 0.0)
    cloud = synth.surface_points(skel.pose(truth), 3000, rng)
    g = np.repeat(truth[None], a.rows, axis=0)
    g[:, 7:] = np.clip(g[:, 7:] + rng.normal(0, 0.08, g[:, 7:].shape), 0, 1)
    sub = rng.choice(len(cloud), 64, replace=False)
    print(f"local search kernel, {a.skeleton} ({skel.n_genome - 1} dofs), {a.rows} rows, {len(cloud)} points, "
          f"device {wp.get_device(a.device)}, {LaunchPolicy(a.device).threads if a.threads is None else a.threads} "
          f"launch thread(s)")
    print(f"{'steps':<6}{'extra':>5} {'ms/call':>9} {'us/row-step':>12}")
    for steps, extra in SETTINGS:
        cfg = SearchConfig(population=a.rows, local_steps=steps, local_points=extra, predictor_size=64, variant="CHV")
        model = make_model(skel, [cloud], cfg, a.device)
        policy = LaunchPolicy(a.device)
        if a.threads is not None:
            policy.threads = max(1, int(a.threads))
        state = make_state(model, threads=policy.threads)  # a counter for each launch thread
        s = np.zeros((1, model.Q, model.K), dtype=np.int32)
        s[0, :] = sub
        state.subsets.assign(s)
        times = []
        for r in range(a.repeat + 1):
            state.genome.assign(g[None].astype(np.float32))
            state.clock.limit.fill_(1)
            wp.synchronize_device(a.device)
            t = time.perf_counter()
            sstep.local_search(model, state, policy, cfg)
            wp.synchronize_device(a.device)
            if r:  # the first call loads the module
                times.append(time.perf_counter() - t)
        ms = 1e3 * float(np.median(times))
        print(f"{steps:<6d}{extra:5d} {ms:9.2f} {1e3 * ms / (a.rows * steps):12.1f}")


if __name__ == "__main__":
    from warpose.errors import run_script

    run_script(main)
