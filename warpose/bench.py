"""Throughput benchmark: the hill-climbing kernel (where the search spends its time), one
generation of the device-resident search per batch size, end-to-end inference, the
population x predictor and full-cloud fitness kernels, and the same fitness written plainly
in NumPy (CPU) and PyTorch (GPU, where installed), measured side by side.

``warpose bench --size tiny|small|full`` (and ``benchmarks/bench.py``) prints tables and
writes a JSON report with the device name, versions and date. Nothing here asserts a speed.

Arithmetic per pose-point evaluation, counted from ``kernels/geometry.py`` and
``kernels/fitness.py``: per link, the capsule surface distance is 3 + 3 subtractions,
two dot products (5 each), a division, a clamp (2), a scale and subtract (6), a length
(dot 5 + sqrt 1), a subtraction, an absolute value and the running minimum: 34 floating-point
operations (a square root or division counted as one); per point, the log term adds 3.
So ``flops(L) = 34 L + 3``. The device's bound is its peak FP32 rate (CUDA:
SMs x 128 lanes x 2 (FMA) x clock; CPU: one core, since a Warp CPU launch runs on one
core, x 32 flops/cycle for AVX2 FMA x clock) divided by that count.
"""

from __future__ import annotations

import os
import platform
import subprocess
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import warp as wp

from . import __version__
from .api import infer_batch, launch_policy, launch_settings
from .device import resolve_device
from .errors import OptionError
from .geometry64 import log_fitness
from .io import to_json, write_atomic
from .search import Search, SearchConfig
from .search import step as st
from .search.harness import KernelHarness
from .skeleton import load_skeleton, skeleton_from_dict
from .synth import random_scene, surface_points

__all__ = ["run_bench", "flops_per_eval", "peak_flops", "numpy_fitness", "torch_fitness"]


def flops_per_eval(n_links: int) -> int:
    return 34 * n_links + 3


def _cpu_ghz() -> float:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("cpu mhz"):
                return float(line.split(":")[1]) / 1000.0
    except (OSError, ValueError):
        pass
    return 2.5


def _cuda_clock_ghz(ordinal: int = 0) -> float | None:
    try:
        out = subprocess.run(["nvidia-smi", f"--id={ordinal}", "--query-gpu=clocks.max.sm", "--format=csv,noheader,nounits"],
                             capture_output=True, text=True, timeout=20)
        return float(out.stdout.strip().splitlines()[0]) / 1000.0
    except (OSError, ValueError, IndexError, subprocess.SubprocessError):
        return None


def peak_flops(device) -> tuple[float, str]:
    """(peak FP32 flop/s, how it was derived) of a Warp device."""
    if device.is_cuda:
        ghz = _cuda_clock_ghz(device.ordinal) or 1.98
        sms = int(device.sm_count)
        return sms * 128 * 2 * ghz * 1e9, f"{sms} SMs x 128 FP32 lanes x 2 (FMA) x {ghz:.3f} GHz"
    ghz = _cpu_ghz()
    return 32 * ghz * 1e9, f"1 core x 32 flop/cycle (AVX2 FMA) x {ghz:.2f} GHz"


def _device_name(device) -> str:
    if device.is_cuda:
        return str(device.name)
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} ({os.cpu_count()} cores)"
    except OSError:
        pass
    return platform.processor() or platform.machine()


# ----------------------------------------------------------------------- baselines


def numpy_fitness(seg_a, seg_b, radius, points, sigma, chunk: int = 64) -> np.ndarray:
    """The fitness's log term in NumPy (float64, :func:`warpose.geometry64.log_fitness`), ``chunk``
    poses at a time: (M, L, 3) capsules, (K, 3) points -> (M,)."""
    M = seg_a.shape[0]
    out = np.empty(M)
    for s in range(0, M, chunk):
        out[s:s + chunk] = log_fitness(seg_a[s:s + chunk], seg_b[s:s + chunk], radius[s:s + chunk], points, sigma)
    return out


def torch_fitness(seg_a, seg_b, radius, points, sigma):
    """The same in PyTorch on the tensors' device: what a user would write without Warp."""
    import torch

    a = seg_a[:, None]
    ab = seg_b[:, None] - a
    d = points[None, :, None, :] - a
    l2 = torch.clamp((ab * ab).sum(-1), min=1e-30)
    t = torch.clamp((d * ab).sum(-1) / l2, 0.0, 1.0)
    e = d - t[..., None] * ab
    dist = torch.abs(torch.linalg.norm(e, dim=-1) - radius[:, None])
    return -torch.log1p(dist.min(dim=-1).values / sigma).mean(dim=1)


# ----------------------------------------------------------------------- helpers


def _chain_skeleton(n_links: int):
    """A synthetic skeleton of n_links links (a branching tree of 2-DOF links) for the link sweep."""
    links = []
    for k in range(n_links):
        parent = "root" if k < 4 else f"l{(k - 4) // 2}"
        links.append({"name": f"l{k}", "parent": parent, "length": [0.08, 0.15], "radius": [0.2, 0.6],
                      "direction": [float(np.cos(k)), float(np.sin(k)), 0.3],
                      "rotation": [{"axis": [1, 0, 0], "range": [-60, 60]}, {"axis": [0, 1, 0], "range": [-60, 60]}]})
    return skeleton_from_dict({"name": f"tree{n_links}", "links": links})


def _skeleton(n_links: int):
    if n_links == 8:
        return load_skeleton("spider")
    if n_links == 17:
        return load_skeleton("humanoid")
    return _chain_skeleton(n_links)


def _scene_cloud(skel, n_points: int, rng):
    """A cloud of n_points on the capsules of a random pose of skel (surface samples)."""
    g = skel.random_genomes(rng, 1)[0]
    g[0:3] = [0.0, 3.0, 0.0]

    return surface_points(skel.pose(g), n_points, rng), g


def _time(fn, device, *, min_time: float = 0.2, max_reps: int = 200) -> float:
    """Median seconds of fn() after a warm-up, synchronising the device around each call."""
    fn()
    wp.synchronize_device(device)
    times = []
    t_start = time.perf_counter()
    while len(times) < 3 or (time.perf_counter() - t_start < min_time and len(times) < max_reps):
        t0 = time.perf_counter()
        fn()
        wp.synchronize_device(device)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


# ----------------------------------------------------------------------- sections


def _harness(skel, clouds, device, M, rng):
    sc = KernelHarness(skel, clouds, device, M, block_dim=SearchConfig().block_dim)
    sc.upload(np.stack([skel.random_genomes(rng, M, c) for c in clouds]))
    return sc


def bench_hill_climb(device, configs, rng, log) -> list[dict]:
    """The hill-climbing kernel alone: configs (n_links, images B, rows M, predictor size K,
    steps S); one launch scores B x M individuals and takes S steps each, B M (S + 1) K
    evaluations, with the forward kinematics of every trial included in its time."""
    rows = []
    peak, _ = peak_flops(device)
    for n_links, B, M, K, S in configs:
        skel = _skeleton(n_links)
        clouds = [_scene_cloud(skel, 4096, rng)[0] for _ in range(B)]
        sc = _harness(skel, clouds, device, M, rng)
        m, s = sc.model, sc.state
        subsets = wp.array(np.stack([rng.integers(0, 4096, size=(1, K)) for _ in range(B)]).astype(np.int32),
                           dtype=wp.int32, device=m.device)
        current = wp.zeros(B, dtype=wp.int32, device=m.device)
        steps = wp.array(np.full(B, S, dtype=np.int32), dtype=wp.int32, device=m.device)
        fit = wp.zeros((B, M), dtype=float, device=m.device)
        fn = lambda: st.hill_climb(m, s, sc.policy, rows=M, genome=sc.genome, fitness=fit, clock=s.forever,  # noqa: E731
                                   subsets=subsets, current=current, steps=steps)
        t = _time(fn, device, min_time=0.3, max_reps=50)
        evals = B * M * (S + 1) * K / t
        fpe = flops_per_eval(skel.n_links)
        rows.append({"kernel": "hill_climb", "links": skel.n_links, "images": B, "rows": M, "size": K, "steps": S,
                     "block_dim": sc.policy.block_dim, "seconds": t, "evals_per_s": evals, "flops_per_eval": fpe,
                     "fraction_of_bound": evals * fpe / peak})
        log(f"  hill-climb L={skel.n_links:<3} B={B:<4} M={M:<5} rows {B * M:<7} K={K:<4} S={S:<3} {t * 1e3:9.3f} ms "
            f"{evals:10.3e} evals/s ({100 * evals * fpe / peak:5.1f}% of bound)")
    return rows


def bench_step(device, batches, rng, log, *, population: int = 256) -> list[dict]:
    """One generation of the device-resident search (offspring, hill-climb, selection,
    predictor rounds, the elite; replayed as a CUDA graph on a GPU) per batch size."""
    skel = load_skeleton("humanoid")
    rows = []
    peak, _ = peak_flops(device)
    for B in batches:
        clouds = [_scene_cloud(skel, 10000, rng)[0] for _ in range(B)]
        cfg = SearchConfig(budget=1e9, population=population)
        srch = Search(skel, clouds, cfg, device, policy=launch_policy(device, cfg))
        srch.start()
        sch = srch.schedule
        plain = [g for g in range(sch.generations) if sch.plan(g).refresh is False and sch.plan(g).record is False]
        warm, timed = plain[:4], plain[4:24]
        for g in warm:
            srch.generation(g)
        wp.synchronize_device(srch.model.device)
        t0 = time.perf_counter()
        for g in timed:
            srch.generation(g)
        wp.synchronize_device(srch.model.device)
        t = (time.perf_counter() - t0) / len(timed)
        evals = B * (sch.generation_cost + float(np.mean(sch.elite_cost)))
        fpe = flops_per_eval(skel.n_links)
        rows.append({"images": B, "population": population, "seconds_per_generation": t,
                     "evals_per_generation_per_image": evals / B, "evals_per_s": evals / t,
                     "fraction_of_bound": evals / t * fpe / peak, "graphs": srch.policy.use_graphs})
        log(f"  one generation {B:4d} images (P={population}): {t * 1e3:9.3f} ms  {evals / t:10.3e} evals/s "
            f"({100 * evals / t * fpe / peak:5.1f}% of bound)")
    return rows


def bench_fitness(device, configs, rng, log) -> list[dict]:
    """Population x predictor fitness throughput (the trainer refresh's kernel) for each config
    (n_links, population M, predictors Q, predictor size K, cloud N)."""
    rows = []
    peak, _ = peak_flops(device)
    for n_links, M, Q, K, N in configs:
        skel = _skeleton(n_links)
        pts, _ = _scene_cloud(skel, N, rng)
        sc = _harness(skel, [pts], device, M, rng)
        caps = sc.pose(M)
        subsets = wp.array(rng.integers(0, N, size=(1, Q, K)).astype(np.int32), dtype=wp.int32, device=sc.model.device)
        out = wp.empty((1, M, Q), dtype=float, device=sc.model.device)
        fn = lambda: st.score_predictors(sc.model, sc.state, sc.policy, caps, M, subsets, out,  # noqa: E731
                                         clock=sc.state.forever)
        t = _time(fn, device)
        evals = M * Q * K / t
        fpe = flops_per_eval(skel.n_links)
        rows.append({"kernel": "subset", "links": skel.n_links, "population": M, "predictors": Q, "size": K,
                     "cloud": N, "seconds": t, "evals_per_s": evals, "flops_per_eval": fpe,
                     "fraction_of_bound": evals * fpe / peak})
        log(f"  pop x predictor L={skel.n_links:<3} M={M:<5} Q={Q} K={K:<4} {evals:10.3e} evals/s "
            f"({100 * evals * fpe / peak:5.1f}% of bound)")
    return rows


def bench_full(device, configs, rng, log) -> list[dict]:
    """Exact full-cloud fitness (trainers' and the elite's path) across cloud sizes: configs (n_links, T, N)."""
    rows = []
    peak, _ = peak_flops(device)
    for n_links, T, N in configs:
        skel = _skeleton(n_links)
        pts, _ = _scene_cloud(skel, N, rng)
        sc = _harness(skel, [pts], device, T, rng)
        members = np.arange(T, dtype=np.int32)[None]
        t = _time(lambda: sc.score_full(members), device, min_time=0.1, max_reps=20)
        evals = T * N / t
        fpe = flops_per_eval(skel.n_links)
        rows.append({"kernel": "full", "links": skel.n_links, "population": T, "cloud": N, "seconds": t,
                     "evals_per_s": evals, "flops_per_eval": fpe, "fraction_of_bound": evals * fpe / peak})
        log(f"  full cloud      L={skel.n_links:<3} T={T:<5} N={N:<7} {evals:10.3e} evals/s ({100 * evals * fpe / peak:5.1f}% of bound)")
    return rows


def bench_baselines(device, configs, rng, log) -> list[dict]:
    """Warp's subset fitness against NumPy (CPU) and PyTorch (the device's GPU), side by side:
    configs (n_links, M, K)."""
    rows = []
    for n_links, M, K in configs:
        skel = _skeleton(n_links)
        pts, _ = _scene_cloud(skel, max(K, 1024), rng)
        sc = _harness(skel, [pts], device, M, rng)
        caps = sc.pose(M)
        idx = rng.integers(0, len(pts), size=(1, 1, K)).astype(np.int32)
        subsets = wp.array(idx, dtype=wp.int32, device=sc.model.device)
        out = wp.empty((1, M, 1), dtype=float, device=sc.model.device)
        t_warp = _time(lambda: st.score_predictors(sc.model, sc.state, sc.policy, caps, M, subsets, out,
                                                   clock=sc.state.forever), device)
        row = {"links": skel.n_links, "population": M, "size": K, "warp_evals_per_s": M * K / t_warp}
        a = caps.seg_a.numpy()[0, :M].astype(np.float64)
        b = caps.seg_b.numpy()[0, :M].astype(np.float64)
        r = caps.radius.numpy()[0, :M].astype(np.float64)
        p = pts[idx[0, 0]]
        sigma = float(sc.model.sigma[0])
        t0 = time.perf_counter()
        ref = numpy_fitness(a, b, r, p, sigma)
        t_np = time.perf_counter() - t0
        row["numpy_evals_per_s"] = M * K / t_np
        row["warp_over_numpy"] = row["warp_evals_per_s"] / row["numpy_evals_per_s"]
        # the two agree (no collisions counted in the baselines)
        got = out.numpy()[0, :, 0] / (1.0 + skel.epsilon * caps.collisions.numpy()[0, :M])
        row["max_abs_diff_numpy"] = float(np.max(np.abs(got - ref)))
        msg = (f"  baseline L={skel.n_links:<3} M={M:<5} K={K:<4} warp {row['warp_evals_per_s']:9.3e}/s  "
               f"numpy {row['numpy_evals_per_s']:9.3e}/s  ratio {row['warp_over_numpy']:6.1f}x")
        try:
            import torch
        except ImportError:
            torch = None
        if torch is not None and device.is_cuda and torch.cuda.is_available():
            dev = f"cuda:{device.ordinal}"
            ta, tb, tr, tp = (torch.tensor(x, dtype=torch.float32, device=dev) for x in (a, b, r, p))
            torch_fitness(ta, tb, tr, tp, sigma)
            torch.cuda.synchronize()
            times = []
            for _ in range(20):
                t0 = time.perf_counter()
                torch_fitness(ta, tb, tr, tp, sigma)
                torch.cuda.synchronize()
                times.append(time.perf_counter() - t0)
            t_torch = float(np.median(times))
            row["torch_evals_per_s"] = M * K / t_torch
            row["warp_over_torch"] = row["warp_evals_per_s"] / row["torch_evals_per_s"]
            msg += f"  torch {row['torch_evals_per_s']:9.3e}/s  ratio {row['warp_over_torch']:6.1f}x"
        rows.append(row)
        log(msg)
    return rows


def bench_end_to_end(device, budgets, batches, batch_budget, rng, log, *, population: int = 256) -> list[dict]:
    """Wall-clock per image: one humanoid image at each budget, then batches of images."""
    skel = load_skeleton("humanoid")
    rows = []
    scenes = []
    peak, _ = peak_flops(device)

    def clouds(n):
        while len(scenes) < n:
            scenes.append(random_scene(skel, rng, device=str(device)))
        return [s.points for s in scenes[:n]], [s.pose.joints() for s in scenes[:n]]

    # warm-up: compile every kernel the search launches
    c, _ = clouds(1)
    infer_batch(c, skel, budget=2e6, population=population, device=str(device), seed=0)
    for budget in budgets:
        c, truth = clouds(1)
        t0 = time.perf_counter()
        r = infer_batch(c, skel, budget=budget, population=population, device=str(device), seed=0)[0]
        t = time.perf_counter() - t0
        err = float(np.mean(np.linalg.norm(r.joint_positions - truth[0], axis=1)))
        frac = r.evals / t * flops_per_eval(skel.n_links) / peak
        rows.append({"images": 1, "budget": budget, "seconds": t, "images_per_s": 1.0 / t, "evals": r.evals,
                     "evals_per_s": r.evals / t, "fraction_of_bound": frac, "joint_error_m": err, "points": r.n_points})
        log(f"  end to end  1 image  budget {budget:8.1e}: {t:8.3f} s  {r.evals / t:9.3e} evals/s "
            f"({100 * frac:5.1f}% of bound)  joint error {err:.3f} m")
    for B in batches:
        c, truth = clouds(B)
        t0 = time.perf_counter()
        res = infer_batch(c, skel, budget=batch_budget, population=population, device=str(device), seed=0)
        t = time.perf_counter() - t0
        err = float(np.mean([np.mean(np.linalg.norm(r.joint_positions - tr, axis=1)) for r, tr in zip(res, truth)]))
        ev = sum(r.evals for r in res)
        frac = ev / t * flops_per_eval(skel.n_links) / peak
        rows.append({"images": B, "budget": batch_budget, "seconds": t, "images_per_s": B / t, "evals": ev,
                     "evals_per_s": ev / t, "fraction_of_bound": frac, "joint_error_m": err})
        log(f"  end to end {B:3d} images budget {batch_budget:8.1e}: {t:8.3f} s  {B / t:8.2f} images/s  "
            f"{ev / t:9.3e} evals/s ({100 * frac:5.1f}% of bound)  joint error {err:.3f} m")
    return rows


SIZES = {
    # hill_climb (L, B, M, K, S); step batches; fitness (L, M, Q, K, N); full (L, T, N);
    # baselines (L, M, K); end-to-end budgets, batch sizes, batch budget, population
    "tiny": dict(hill_climb=[(17, 2, 16, 16, 2)], step=[1], fitness=[(17, 32, 2, 16, 256)], full=[(17, 4, 512)],
                 baselines=[(17, 16, 16)], budgets=[], batches=[], batch_budget=2e6, population=16),
    "small": dict(hill_climb=[(17, 1, 513, 64, 16), (17, 2, 513, 64, 16), (8, 1, 513, 64, 16), (64, 1, 513, 64, 16)],
                  step=[1, 2], fitness=[(17, 256, 8, 64, 20000)],
                  full=[(17, 8, 4096), (17, 8, 40000), (17, 2, 300000)],
                  baselines=[(17, 256, 64), (17, 512, 64)],
                  budgets=[1e7, 1e8], batches=[2, 4], batch_budget=1e7, population=256),
    "quick": dict(hill_climb=[(17, 1, 513, 64, 16), (17, 32, 513, 64, 16), (17, 64, 513, 64, 16)],
                  step=[1, 64], fitness=[(17, 513, 8, 64, 40000)], full=[(17, 8, 40000), (17, 256, 300000)],
                  baselines=[(17, 4096, 64)], budgets=[1e9], batches=[64, 256], batch_budget=1e8, population=256),
    "full": dict(hill_climb=[(17, 1, 513, 64, 16), (17, 4, 513, 64, 16), (17, 16, 513, 64, 16),
                             (17, 32, 513, 64, 16), (17, 64, 513, 64, 16), (17, 256, 513, 64, 16),
                             (8, 64, 513, 64, 16), (64, 64, 513, 64, 16), (17, 64, 513, 64, 2), (17, 64, 513, 256, 16)],
                 step=[1, 16, 64, 256],
                 fitness=[(17, 256, 8, 64, 40000), (17, 4096, 8, 64, 40000), (17, 16384, 8, 64, 40000)],
                 full=[(17, 8, 4096), (17, 8, 40000), (17, 8, 300000), (17, 256, 300000)],
                 baselines=[(17, 256, 64), (17, 4096, 64)],
                 budgets=[1e7, 1e8, 1e9], batches=[1, 16, 64, 256], batch_budget=1e8, population=256),
}


def run_bench(*, size: str = "small", device: str | None = None, out: str | Path | None = None, log=print,
              sections: tuple[str, ...] = ("hill_climb", "step", "fitness", "full", "baselines", "end_to_end"),
              seed: int = 0) -> dict:
    """Run the benchmark and return (and optionally write) the report."""
    if size not in SIZES:
        raise OptionError(f"unknown benchmark size {size!r}: choose one of {', '.join(SIZES)}")
    launch_settings()  # the environment's launch settings refused before anything is measured
    dev = resolve_device(device)
    cfg = SIZES[size]
    rng = np.random.default_rng(seed)
    peak, how = peak_flops(dev)
    report = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "device": str(dev),
              "device_name": _device_name(dev), "size": size, "warpose": __version__, "warp": wp.config.version,
              "numpy": np.__version__, "python": platform.python_version(), "peak_flops": peak, "peak_how": how}
    try:
        import torch

        report["torch"] = torch.__version__
    except ImportError:
        report["torch"] = None
    log(f"warpose bench ({size}) on {dev} ({report['device_name']}); bound: {how} = {peak:.3e} flop/s")
    if "hill_climb" in sections:
        report["hill_climb"] = bench_hill_climb(dev, cfg["hill_climb"], rng, log)
    if "step" in sections:
        report["step"] = bench_step(dev, cfg["step"], rng, log, population=cfg["population"])
    if "fitness" in sections:
        report["fitness"] = bench_fitness(dev, cfg["fitness"], rng, log)
    if "full" in sections:
        report["full"] = bench_full(dev, cfg["full"], rng, log)
    if "baselines" in sections:
        report["baselines"] = bench_baselines(dev, cfg["baselines"], rng, log)
    if "end_to_end" in sections:
        report["end_to_end"] = bench_end_to_end(dev, cfg["budgets"], cfg["batches"], cfg["batch_budget"], rng, log,
                                                population=cfg["population"])
    if out is not None:
        write_atomic(out, to_json(report, source=str(out), nan_as_null=True))  # strict JSON
    return report
