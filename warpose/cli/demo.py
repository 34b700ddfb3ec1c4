"""``warpose demo``: ray-trace a random pose, infer it from the cloud alone, print the joint error."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import InputError
from ..jobs import Input, Outputs, run_inputs
from ..synth import random_scene
from .common import EXIT_OK, Reporter, add_common, fmt_evals, json_text, load_skeleton_arg, resolve_device_arg, search_config

NAME = "demo"


def add_parser(sub, fmt) -> argparse.ArgumentParser:
    d = sub.add_parser(NAME, help="make a cloud of a random pose, infer it, print the joint error (needs no input)",
                       description="The built-in default job: ray-trace a random pose of a skeleton in front of a "
                       "virtual Kinect, infer its pose from the cloud alone, print the mean joint error against the truth.",
                       formatter_class=fmt)
    add_common(d)
    d.add_argument("--out", type=Path, default=None, help="folder for the result JSON, the picture and a USD file (optional)")
    return d


def run(args, rep: Reporter) -> int:
    skel = load_skeleton_arg(args.skeleton)
    dev = resolve_device_arg(args.device, rep)
    cfg = search_config(args)
    rng = np.random.default_rng(args.seed)
    rep.info(f"warpose {__version__}: ray-tracing a random {skel.name} pose ({skel.dof_count} degrees of freedom) on {dev}")
    scene = random_scene(skel, rng, device=str(dev))
    rep.info(f"cloud of {len(scene.points)} points; searching with {args.variant}, budget {fmt_evals(args.budget)} evaluations")
    demo = Input.cloud("demo", scene.points, depth=scene.depth, intrinsics=scene.intrinsics, truth=scene.pose.joints())
    jobs = run_inputs([demo], skel, cfg, args.out, force=True, device=dev, log=rep.info,
                      outputs=Outputs(picture=True, usd=True, cloud=True, depth=True),
                      progress=lambda label, done, total: rep.bar("search", done, total))
    job = next(jobs)
    rep.end_bar()
    if not job.ok:
        raise job.exception or InputError(job.error)
    for note in job.notes:
        rep.info(note)
    res, err = job.result, job.joint_error
    summary = {"skeleton": skel.name, "variant": res.variant, "device": res.device, "points": res.n_points,
               "evals": res.evals, "generations": res.generations, "seconds": round(res.seconds, 3),
               "fitness": res.fitness, "joint_error_m": err}
    if args.out is not None:
        summary["outputs"] = [str(p) for kind, p in job.outputs.items() if kind in ("result", "picture", "usd")]
    if args.json:
        print(json_text(summary))
    else:
        rep.out(f"{skel.name}: {res.evals:.3g} evaluations in {summary['seconds']:.1f} s on {res.device}, "
                f"fitness {res.fitness:.4f}, mean joint error {err:.3f} m over {len(scene.pose.joints())} joints")
    return EXIT_OK
