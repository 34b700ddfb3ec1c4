"""``warpose skeleton``: a skeleton's links, bounds and DOF table; ``skeleton import`` converts a model."""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from ..errors import OptionError, WarposeWarning
from ..io import write_atomic
from ..models import FITS, import_model, model_kind, surface_warnings
from ..models.surface import GAIN, MAX_CAPSULES
from ..plot import skeleton_picture
from .common import EXIT_OK, Reporter, json_text, load_skeleton_arg, positive_float, positive_int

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
    m.add_argument("--report", type=Path, default=None, help="write the capsule-fitting report (JSON) here: per body its "
                   "capsules, the mean distance from its mesh's surface to theirs and its worst point (a warning for "
                   "every body above 1 cm)")
    m.add_argument("--fit", choices=FITS, default="surface", help="capsules fitted to the mesh's surface (up to "
                   "--max-capsules a link), or the least-volume capsule covering it (split in two past --max-ratio)")
    m.add_argument("--max-capsules", type=positive_int(1), default=MAX_CAPSULES, help="--fit surface: capsules per link at most")
    m.add_argument("--gain", type=float, default=GAIN, help="--fit surface: a further capsule must lower the mean "
                   "surface distance by this fraction")
    m.add_argument("--widen-length", type=float, default=0.0, help="widen every link length's bounds by this fraction")
    m.add_argument("--widen-radius", type=float, default=0.0, help="widen every capsule radius's bounds by this fraction")
    m.add_argument("--max-ratio", type=positive_float, default=1.5, help="--fit cover: split a link whose capsule exceeds its mesh's hull volume this many times")
    m.add_argument("--no-split", action="store_true", help="one capsule per link, never more")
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
    if args.max_capsules > 8:
        raise OptionError(f"--max-capsules must be in 1..8, got {args.max_capsules}")
    mm = import_model(args.file, widen_length=args.widen_length, widen_radius=args.widen_radius,
                      max_ratio=args.max_ratio, split=not args.no_split, up=args.up, root=args.root,
                      ball_range=args.ball_range, fit=args.fit, max_capsules=args.max_capsules, gain=args.gain)
    skel = mm.skeleton
    table = mm.fit_table()
    for msg in surface_warnings(mm):
        warnings.warn(WarposeWarning(msg), stacklevel=2)
    if args.out is not None:
        write_atomic(args.out, json.dumps(skel.to_dict(), indent=1))
    if args.report is not None:
        write_atomic(args.report, json.dumps({"model": str(args.file), "links": skel.n_links, "dof": skel.dof_count,
                                              "bodies": table}, indent=1))
    if args.json:
        print(json.dumps(skel.to_dict(), indent=1))
    else:
        print(skel.describe())
        print(f"  capsule fit per body ({args.fit}: capsules; mean and worst distance from the mesh's surface to "
              "the capsules'; capsule volume / mesh convex hull volume):")
        for r in table:
            fit = "no geometry" if r["fitted_capsules"] == 0 and r["exact_capsules"] == 0 else (
                f"{r['exact_capsules']} capsule(s) as given" if r["fitted_capsules"] == 0 else _fit_text(r))
            print(f"    {r['body']:<24} {fit}")
    if args.draw is not None:
        skeleton_picture(args.draw, skel)
        rep.info(f"drew {args.draw}")
    if args.out is not None:
        rep.info(f"wrote {args.out} ({skel.n_links} links, {skel.dof_count} degrees of freedom)")
    return EXIT_OK


def _fit_text(r: dict) -> str:
    """One body's fit, for the import's table."""
    out = f"{r['fitted_capsules']} capsule(s)"
    if r["mean_surface_distance"] is not None:
        p = ", ".join(f"{x:.3f}" for x in r["worst_point"])
        out += (f", surface distance mean {1000 * r['mean_surface_distance']:.1f} mm, worst "
                f"{1000 * r['worst_surface_distance']:.1f} mm at ({p}) m")
    out += f", volume ratio {r['ratio']:.2f}" if r["ratio"] is not None else ", flat geometry"
    return out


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
