"""``warpose export``: result files to one USD stage, one frame each."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import OptionError
from ..usd import export_results
from .common import EXIT_OK, Reporter, positive_float

NAME = "export"


def add_parser(sub, fmt) -> argparse.ArgumentParser:
    x = sub.add_parser(NAME, help="export result JSON files to one USD stage (one frame each)", formatter_class=fmt)
    x.add_argument("results", nargs="+", help="result JSON files, in frame order")
    x.add_argument("--out", type=Path, required=True, help="FILE.usda, .usdc, .usd or .usdz")
    x.add_argument("--points", nargs="*", default=None, help="point-cloud files to include: one for all frames, or one per "
                   "result (.ply, .pcd, .xyz, .npy, or a depth .png with the kinect intrinsics); without, no cloud is written")
    x.add_argument("--fps", type=positive_float, default=24.0, help="frames per second of the time samples")
    return x


def run(args, rep: Reporter) -> int:
    if args.points is not None and len(args.points) not in (0, 1, len(args.results)):
        raise OptionError(f"--points: give one cloud for all frames or one per result ({len(args.results)}), "
                          f"got {len(args.points)}")
    out = export_results(args.results, args.out, points_paths=args.points or None, fps=args.fps)
    rep.out(f"wrote {out} ({len(args.results)} frame(s))")
    return EXIT_OK
