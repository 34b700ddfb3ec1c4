"""The built-in demo over seeds: ``warpose demo --seed S --json`` for each seed, as a user runs
it, with its joint error and time (issue 26: Joint <= 0.15 m on at least 9 of seeds 0-9).

    python benchmarks/demo_seeds.py --device cpu --seeds 0-9 [--budget 1e8] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path


def seeds_of(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def run_demo(seed: int, device: str, budget: str | None) -> dict:
    cmd = [sys.executable, "-m", "warpose", "demo", "--seed", str(seed), "--json", "--device", device]
    if budget:
        cmd += ["--budget", budget]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"seed {seed}: exit {p.returncode}: {p.stderr.strip()[-400:]}")
    summary = json.loads(p.stdout)
    summary["wall_s"] = wall
    summary["seed"] = seed
    return summary


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--budget", default=None)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    try:
        seeds = seeds_of(args.seeds)
    except ValueError:
        ap.error(f"--seeds must be like 0-9 or 1,4,7, got {args.seeds!r}")
    rows = []
    print(f"{'seed':>4} {'joint [m]':>10} {'fitness':>9} {'search s':>9} {'wall s':>7}")
    for s in seeds:
        r = run_demo(s, args.device, args.budget)
        rows.append(r)
        print(f"{s:>4} {r['joint_error_m']:10.3f} {r['fitness']:9.4f} {r['seconds']:9.1f} {r['wall_s']:7.1f}", flush=True)
    good = sum(r["joint_error_m"] <= 0.15 for r in rows)
    print(f"{good} of {len(rows)} seeds within 0.15 m; load average {os.getloadavg()[0]:.1f} at the end")
    if args.json:
        p = Path(args.json)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(json.dumps({"seeds": rows, "good": good, "device": args.device}, indent=1))
        os.replace(tmp, p)


if __name__ == "__main__":
    main()
