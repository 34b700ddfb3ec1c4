"""``warpose bench``: the throughput benchmark (the kernels, one generation, end to end, baselines)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..bench import run_bench
from .common import EXIT_OK, Reporter, add_common, json_text, resolve_device_arg

NAME = "bench"


def add_parser(sub, fmt) -> argparse.ArgumentParser:
    b = sub.add_parser(NAME, help="throughput benchmark (fitness kernel, end to end, NumPy/PyTorch baselines)", formatter_class=fmt)
    b.add_argument("--size", choices=("tiny", "small", "quick", "full"), default="small", help="how much to measure (quick: the GPU essentials)")
    b.add_argument("--out", type=Path, default=None, help="write the JSON report here")
    add_common(b, search=False)
    return b


def run(args, rep: Reporter) -> int:
    dev = resolve_device_arg(args.device, rep)
    # the tables are the command's result: stdout (none with --json, which prints the report)
    report = run_bench(size=args.size, device=str(dev), out=args.out, log=rep.out)
    if args.json:
        print(json_text(json.loads(json.dumps(report, default=str))))
    return EXIT_OK
