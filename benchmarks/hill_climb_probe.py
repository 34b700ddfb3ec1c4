"""The hill-climbing kernel alone, timed at several block sizes, step counts and batch sizes
(for finding where its time goes on a GPU; prints one line per case).

    python benchmarks/hill_climb_probe.py --device cuda:0 --images 64 --block 32 --block 64 --block 128
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import warp as wp

from warpose.bench import _scene_cloud, _skeleton, flops_per_eval, peak_flops
from warpose.search import step as st
from warpose.search.launch import LaunchPolicy
from warpose.search.harness import KernelHarness


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--images", type=int, action="append", default=[])
    ap.add_argument("--block", type=int, action="append", default=[])
    ap.add_argument("--steps", type=int, action="append", default=[])
    ap.add_argument("--links", type=int, default=17)
    ap.add_argument("--rows", type=int, default=513)
    ap.add_argument("--profile-step", type=int, default=0, metavar="B",
                    help="instead: time every kernel of 20 eager generations of a B-image search (wp.timing_begin; "
                         "on the CPU, whose launches return when done, each stage of a generation by the clock)")
    args = ap.parse_args(argv)
    from warpose.device import resolve_device
    from warpose.errors import OptionError

    args.device = str(resolve_device(args.device))  # an unknown device: one line
    if args.profile_step < 0:
        raise OptionError(f"--profile-step takes a number of images >= 1 (0: off), got {args.profile_step}")
    if args.profile_step:
        return profile_step(args.device, args.profile_step)
    dev = wp.get_device(args.device)
    peak, _ = peak_flops(dev)
    rng = np.random.default_rng(0)
    skel = _skeleton(args.links)
    for B in args.images or [64]:
        clouds = [_scene_cloud(skel, 4096, rng)[0] for _ in range(B)]
        for bd in args.block or [64]:
            sc = KernelHarness(skel, clouds, dev, args.rows, block_dim=bd)
            sc.upload(np.stack([skel.random_genomes(rng, args.rows, c) for c in clouds]))
            m, s = sc.model, sc.state
            s.subsets = wp.array(rng.integers(0, 4096, size=(B, 1, 64)).astype(np.int32), dtype=wp.int32, device=dev)
            s.current = wp.zeros(B, dtype=wp.int32, device=dev)
            fit = wp.zeros((B, args.rows), dtype=float, device=dev)
            for S in args.steps or [0, 16]:
                s.steps = wp.array(np.full(B, S, dtype=np.int32), dtype=wp.int32, device=dev)
                fn = lambda: st.hill_climb(m, s, sc.policy, rows=args.rows, genome=sc.genome, fitness=fit,  # noqa: E731
                                           clock=s.forever)
                fn()
                wp.synchronize_device(dev)
                reps = []
                for _ in range(5):
                    t0 = time.perf_counter()
                    fn()
                    wp.synchronize_device(dev)
                    reps.append(time.perf_counter() - t0)
                t = float(np.median(reps))
                ev = B * args.rows * (S + 1) * 64 / t
                print(f"B={B:<4} block={bd:<4} steps={S:<3} {t * 1e3:9.3f} ms  {t / (S + 1) * 1e6 / 1:9.2f} us/trial-wave "
                      f"{ev:10.3e} evals/s ({100 * ev * flops_per_eval(skel.n_links) / peak:5.1f}% of bound)", flush=True)


#: The stages of a generation :func:`profile_step` times on the CPU (functions of warpose.search.step).
STAGES = ("offspring", "random_predictor", "local_search", "hill_climb", "select", "track_elite", "score_best",
          "pose", "score_full", "evolve_predictors", "refresh_trainers", "roll_trainer", "record", "advance")


def profile_step(device, B: int) -> None:
    """GPU time per kernel over 20 generations of a humanoid search (eager launches), summed by
    kernel name, largest first; on the CPU (no kernel timing there) the time of each stage of
    a generation (:data:`STAGES`, each without the stages it calls), largest first."""
    from warpose.search import Search, SearchConfig
    from warpose.skeleton import load_skeleton

    skel = load_skeleton("humanoid")
    rng = np.random.default_rng(0)
    clouds = [_scene_cloud(skel, 10000, rng)[0] for _ in range(B)]
    srch = Search(skel, clouds, SearchConfig(budget=1e9), device, policy=LaunchPolicy(device, use_graphs=False))
    srch.start()
    for g in range(3):
        srch.generation(g)
    wp.synchronize_device(device)
    if wp.get_device(device).is_cpu:
        return _profile_stages(srch, B)
    wp.timing_begin()
    t0 = time.perf_counter()
    for g in range(3, 23):
        srch.generation(g)
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    results = wp.timing_end()
    total: dict = {}
    count: dict = {}
    for r in results:
        total[r.name] = total.get(r.name, 0.0) + r.elapsed
        count[r.name] = count.get(r.name, 0) + 1
    gpu = sum(total.values())
    print(f"B={B}: 20 generations, wall {wall * 1e3:.1f} ms, GPU {gpu:.1f} ms in {sum(count.values())} launches")
    for name, ms in sorted(total.items(), key=lambda kv: -kv[1])[:25]:
        print(f"  {ms / 20:9.4f} ms/generation  {count[name] / 20:5.1f} launches  {name}")


def _profile_stages(srch, B: int) -> None:
    """The CPU's profile: 20 generations with each stage of :data:`STAGES` clocked, a stage's
    own time without the stages it calls (CPU launches return when their work is done)."""
    own: dict = {}
    calls: dict = {}
    stack: list = []
    saved = {name: getattr(st, name) for name in STAGES}

    def clocked(name, fn):
        def run(*a, **k):
            t0 = time.perf_counter()
            stack.append(0.0)
            try:
                return fn(*a, **k)
            finally:
                inner = stack.pop()
                dt = time.perf_counter() - t0
                own[name] = own.get(name, 0.0) + dt - inner
                calls[name] = calls.get(name, 0) + 1
                if stack:
                    stack[-1] += dt
        return run

    try:
        for name in STAGES:
            setattr(st, name, clocked(name, saved[name]))
        t0 = time.perf_counter()
        for g in range(3, 23):
            srch.generation(g)
        wall = time.perf_counter() - t0
    finally:
        for name, fn in saved.items():
            setattr(st, name, fn)
    print(f"B={B}: 20 generations, wall {wall * 1e3:.1f} ms ({wall * 1e3 / 20:.2f} ms/generation), "
          f"stages {sum(own.values()) * 1e3:.1f} ms")
    for name, t in sorted(own.items(), key=lambda kv: -kv[1]):
        print(f"  {t * 1e3 / 20:9.4f} ms/generation  {calls[name] / 20:5.1f} calls  {name}")


if __name__ == "__main__":
    from warpose.errors import run_script

    run_script(main)
