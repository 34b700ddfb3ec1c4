"""The cost of ``--ray`` on one machine: synthetic depth images through ``warpose infer --ray``
(a local Ray instance, one worker a CPU core) against the plain ``warpose infer``, same inputs,
budget and seed; each command timed whole, as a user runs it (Python, Warp, Ray's start, the
workers' start and the writing of the results included).

    python benchmarks/ray_overhead.py --images 32 --budget 5e6

Prints a table (seconds of each, the overhead of --ray in %, whether every result file is
identical but for its wall-clock ``seconds``) and writes it as JSON to
``benchmarks/results/ray-cpu/`` (``--json`` to choose the file). ``--repeat N`` runs each command
N times, alternating, and reports the fastest of each (the machine may be shared).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _warpose(*args, env) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "warpose", *args], env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"warpose {' '.join(args[:3])}... failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return seconds


def _results(folder: Path) -> dict:
    return {p.name: json.loads(p.read_text()) for p in sorted(folder.glob("*_result.json"))}


def _identical(a: Path, b: Path) -> tuple[bool, int]:
    ra, rb = _results(a), _results(b)
    strip = lambda d: {k: v for k, v in d.items() if k != "seconds"}
    same = sorted(ra) == sorted(rb) and all(strip(ra[k]) == strip(rb[k]) for k in ra)
    return same, len(ra)


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} ({os.cpu_count()} cores)"
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()} ({os.cpu_count()} cores)"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", type=int, default=32)
    ap.add_argument("--budget", default="5e6", help="evaluations per image")
    ap.add_argument("--seed", default="3")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--workdir", default=None, help="keep the images and results here (default: a temporary folder)")
    ap.add_argument("--json", default=None, help="default benchmarks/results/ray-cpu/overhead-<images>x<budget>.json")
    args = ap.parse_args(argv)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p])}
    with tempfile.TemporaryDirectory(prefix="warpose-ray-bench-") as tmp:
        work = Path(args.workdir or tmp)
        data = work / "data"
        if not data.is_dir():
            _warpose("synth", "-n", str(args.images), "--out", str(data), "--device", "cpu", "--quiet", env=env)
        images = sorted(str(p) for p in data.glob("*_depth.png"))[: args.images]
        common = ["--budget", args.budget, "--seed", args.seed, "--device", "cpu", "--no-picture", "--no-usd",
                  "--quiet"]
        _warpose("infer", images[0], "--out", str(work / "warm"), *common, env=env)  # the kernel cache, once
        times = {"plain": [], "ray": []}
        for k in range(args.repeat):
            for kind in ("plain", "ray"):
                out = work / f"{kind}{k}"
                extra = ["--ray"] if kind == "ray" else []
                times[kind].append(_warpose("infer", *images, "--out", str(out), *common, *extra, env=env))
                print(f"run {k + 1}/{args.repeat} {kind:5s} {times[kind][-1]:8.1f} s", flush=True)
        same, n = True, 0
        for k in range(args.repeat):
            s, n = _identical(work / f"plain{k}", work / f"ray{k}")
            same &= s and n == len(images)
    plain, ray = min(times["plain"]), min(times["ray"])
    overhead = 100.0 * (ray - plain) / plain
    row = {"date": datetime.date.today().isoformat(), "machine": _cpu(), "images": len(images),
           "budget": float(args.budget), "seed": int(args.seed), "repeat": args.repeat, "plain_seconds": plain,
           "ray_seconds": ray, "overhead_percent": overhead, "identical": same, "all_plain_seconds": times["plain"],
           "all_ray_seconds": times["ray"], "workers": os.cpu_count(),
           "command": f"python benchmarks/ray_overhead.py --images {args.images} --budget {args.budget} "
                      f"--seed {args.seed} --repeat {args.repeat}"}
    print()
    print(f"{'run':28s} {'seconds':>8s}")
    print(f"{'warpose infer':28s} {plain:8.1f}")
    print(f"{'warpose infer --ray':28s} {ray:8.1f}")
    print(f"overhead {overhead:+.1f} %, results identical: {'yes' if same else 'NO'} ({n} result files)")
    path = Path(args.json) if args.json else ROOT / "benchmarks" / "results" / "ray-cpu" / \
        f"overhead-{len(images)}x{args.budget}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(row, indent=1) + "\n")
    print(f"wrote {path}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
