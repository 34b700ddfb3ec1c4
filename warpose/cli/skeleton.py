"""``warpose skeleton``: a skeleton's links, bounds and DOF table; ``skeleton import`` converts a model."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ..errors import OptionError
from ..io import write_atomic
from ..models import import_model, model_kind
from ..plot import skeleton_picture
from .common import EXIT_OK, Reporter, json_text, load_skeleton_arg, positive_float

NAME = "skeleton"


def add_parser(sub, fmt) -> argparse.ArgumentParser:
    k = sub.add_parser(NAME, help="list a skeleton's links, bounds and DOF table; validate a file; draw it; "
                       "'skeleton import FILE --out skel.json' converts a robot or character model", formatter_class=fmt)
    k.add_argument("skeleton", help="preset name, JSON/TOML file or model (.urdf, MJCF .xml, .usd*); or 'import'")
    k.add_argument("file", nargs="?", default=None, help="with 'import': the model file to convert")
    k.add_argument("--draw", type=Path, default=None, help="draw the rest pose to this PNG")
    k.add_argument("--json", action="store_true", help="print the skeleton in the file format")
    m = k.add_argument_group("import (skeleton import FILE)")
    m.add_argument("--out", type=Path, default=None, help="write the skeleton file (JSON) here")
    m.add_argument("--report", type=Path, default=None, help="write the capsule-fitting report (JSON) here")
    m.add_argument("--widen-length", type=float, default=0.0, help="widen every link length's bounds by this fraction")
    m.add_argument("--widen-radius", type=float, default=0.0, help="widen every capsule radius's bounds by this fraction")
    m.add_argument("--max-ratio", type=positive_float, default=1.5, help="split a link whose capsule exceeds its mesh's hull volume this many times")
    m.add_argument("--no-split", action="store_true", help="one capsule per link, never two")
    m.add_argument("--up", choices=("z", "y", "x"), default=None, help="the model's up axis, turned to warpose's +Z (default: the file's convention)")
    m.add_argument("--root", default=None, help="the body or link to start the skeleton from")
    m.add_argument("--ball-range", type=positive_float, default=179.0, help="[deg] range of each DOF of an unlimited ball joint")
    return k


def run_import(args, rep: Reporter) -> int:
    """``warpose skeleton import FILE --out skel.json``: a model file to a skeleton file."""
    if args.file is None:
        raise OptionError("skeleton import: give the model file (.urdf, MJCF .xml, .usd/.usda/.usdc/.usdz)")
    if model_kind(args.file) is None:
        raise OptionError(f"skeleton import: {args.file} is not a model file (.urdf, MJCF .xml, .usd/.usda/.usdc/.usdz)")
    for flag, v in (("--widen-length", args.widen_length), ("--widen-radius", args.widen_radius)):
        if not (np.isfinite(v) and 0.0 <= v < 1.0):
            raise OptionError(f"{flag} must be a fraction in [0, 1), got {v}")
    mm = import_model(args.file, widen_length=args.widen_length, widen_radius=args.widen_radius,
                      max_ratio=args.max_ratio, split=not args.no_split, up=args.up, root=args.root,
                      ball_range=args.ball_range)
    skel = mm.skeleton
    table = mm.fit_table()
    if args.out is not None:
        write_atomic(args.out, json.dumps(skel.to_dict(), indent=1))
    if args.report is not None:
        write_atomic(args.report, json.dumps({"model": str(args.file), "links": skel.n_links, "dof": skel.dof_count,
                                              "bodies": table}, indent=1))
    if args.json:
        print(json.dumps(skel.to_dict(), indent=1))
    else:
        print(skel.describe())
        print("  capsule fit per body (capsule volume / mesh convex hull volume; split: two capsules):")
        for r in table:
            fit = "no geometry" if r["fitted_capsules"] == 0 and r["exact_capsules"] == 0 else (
                f"{r['exact_capsules']} capsule(s) as given" if r["fitted_capsules"] == 0 else
                f"ratio {r['ratio']:.2f}" + (f" (split; one capsule {r['single_ratio']:.2f})" if r["split"] else "")
                if r["ratio"] is not None else "flat geometry")
            print(f"    {r['body']:<24} {fit}")
    if args.draw is not None:
        skeleton_picture(args.draw, skel)
        rep.info(f"drew {args.draw}")
    if args.out is not None:
        rep.info(f"wrote {args.out} ({skel.n_links} links, {skel.dof_count} degrees of freedom)")
    return EXIT_OK


def run(args, rep: Reporter) -> int:
    if args.skeleton == "import":
        return run_import(args, rep)
    if args.file is not None:
        raise OptionError(f"skeleton: unexpected argument {args.file!r} (did you mean 'skeleton import {args.file}'?)")
    skel = load_skeleton_arg(args.skeleton)
    if args.json:
        print(json_text(skel.to_dict()))
    else:
        print(skel.describe())
        if len(skel.table.pairs):
            print(f"  self-collision pairs tested: {len(skel.table.pairs)}")
            hits = skel.colliding_pairs()
            listed = ", ".join(f"{a}-{b}" for a, b in hits[:20]) + (f" and {len(hits) - 20} more" if len(hits) > 20 else "")
            print(f"  colliding at the rest pose: {listed if hits else 'none'}")
            if hits:
                rep.info(f"warpose: warning: {len(hits)} collision pair(s) intersect at the rest pose ({listed}): Eq. 1 "
                         "penalises them in every pose near rest; check the radii (a link of radius 0 is a frame "
                         "offset and has no collision pairs)")
    if args.draw is not None:
        skeleton_picture(args.draw, skel)
        rep.info(f"drew {args.draw}")
    return EXIT_OK
