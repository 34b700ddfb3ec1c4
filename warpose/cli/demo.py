"""``warpose demo``: ray-trace a random pose, infer it from the cloud alone, print the joint error.

Every option is checked before any heavy work, and each phase says what it does on stderr:

1. **check**: the skeleton, the device, the search settings, the output folder, and the budget
   against the least any search takes (:func:`warpose.jobs.check_budget`);
2. **compile** the ray tracer's kernels (first run only; Warp caches them);
3. **render** the random pose's depth image, then check the budget against its cloud: a budget
   too small for it is refused here, before the wait for the search's kernels;
4. **compile** the search's kernels (first run only);
5. **search**, with a progress bar;
6. **write** the outputs (``--out``), then print the joint error on stdout.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import InputError
from ..device import kernel_cache_dir
from ..io import check_output_folder
from ..jobs import Input, Outputs, check_budget, run_inputs
from ..kernel_cache import RAY_TRACER
from ..synth import random_scene
from .common import (EXIT_OK, Reporter, add_common, compile_kernels_arg, device_defaults_arg, fmt_evals, json_text,
                     load_skeleton_arg, resolve_device_arg, search_config)

NAME = "demo"
OUTPUTS = Outputs(picture=True, usd=True, cloud=True, depth=True)


def add_parser(sub, fmt) -> argparse.ArgumentParser:
    d = sub.add_parser(NAME, help="make a cloud of a random pose, infer it, print the joint error (needs no input)",
                       description="The built-in default job: ray-trace a random pose of a skeleton in front of a "
                       "virtual Kinect, infer its pose from the cloud alone, print the mean joint error against the truth. "
                       "Every option, the budget included, is checked before anything is compiled or ray-traced; each "
                       "phase (compile, render, search, write) says what it does on stderr. The first run compiles "
                       "the kernels once (Warp caches them).",
                       formatter_class=fmt)
    add_common(d)
    d.add_argument("--out", type=Path, default=None, help="folder for the result JSON, the picture and a USD file (optional)")
    return d


def run(args, rep: Reporter) -> int:
    # 1. check everything that needs no kernel
    skel = load_skeleton_arg(args.skeleton)
    dev = resolve_device_arg(args.device, rep, compile=False)
    note = device_defaults_arg(args, dev)
    cfg = search_config(args)
    if args.out is not None:
        check_output_folder(args.out)
    check_budget(skel, cfg)  # below what any cloud takes: refused now
    rep.info(f"warpose {__version__}: demo of a random {skel.name} pose ({skel.dof_count} degrees of freedom) on "
             f"{dev}: {args.variant}, budget {fmt_evals(cfg.budget)} evaluations, seed {cfg.seed}")
    if note is not None:
        rep.info(note)
    # 2.-3. the ray tracer alone, then the scene: the budget against its cloud
    compiled = compile_kernels_arg(dev, rep, only=RAY_TRACER)
    rep.info("rendering: ray-tracing a random pose in front of a virtual Kinect")
    scene = random_scene(skel, np.random.default_rng(args.seed), device=str(dev))
    check_budget(skel, cfg, len(scene.points))
    # 4. the search's kernels
    if compile_kernels_arg(dev, rep, skeleton=skel) is None and compiled is None:
        rep.info(f"kernels: cached in {kernel_cache_dir()} (compiled once, by the first run)")
    rep.info(f"searching: {len(scene.points)} points, {fmt_evals(cfg.budget)} evaluations")
    demo = Input.cloud("demo", scene.points, depth=scene.depth, intrinsics=scene.intrinsics, truth=scene.pose.joints())

    def writing(job):
        rep.end_bar()
        rep.info(f"writing: {', '.join(str(p) for p in job.output_names(args.out, OUTPUTS).values())}")

    jobs = run_inputs([demo], skel, cfg, args.out, force=True, device=dev, log=rep.info, outputs=OUTPUTS,
                      progress=lambda label, done, total: rep.bar("search", done, total), writing=writing)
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
