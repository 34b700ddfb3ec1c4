"""``warpose infer``: poses of depth images and point clouds, written to an output folder.

Parsing and printing only: the pipeline (resume, batching, failures, outputs) is
:func:`warpose.jobs.run_inputs`'s.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..clean import CleanConfig
from ..errors import InputError
from ..jobs import (
    RUN_MANIFEST,
    Input,
    LoadOptions,
    Outputs,
    expand_inputs,
    load_color,
    output_names,
    run_inputs,
    run_settings,
    truth_skeleton_warnings,
)
from .common import (
    EXIT_FAILED_INPUTS,
    EXIT_OK,
    Reporter,
    add_common,
    clean_config,
    json_text,
    load_skeleton_arg,
    positive_float,
    positive_int,
    resolve_device_arg,
    search_config,
)

NAME = "infer"
CLEAN = CleanConfig()  # the clean-up's defaults, shown by --help


def add_parser(sub, fmt) -> argparse.ArgumentParser:
    i = sub.add_parser(NAME, help="infer poses from depth images or point clouds", formatter_class=fmt,
                       description="Infer the pose of a skeleton for each input: 16-bit depth PNG, PLY, PCD, XYZ or NPY "
                       "point clouds, folders or glob patterns of them. Writes per input NAME_result.json, NAME.png "
                       "(picture) and NAME.usda (when usd-core is installed).")
    i.add_argument("inputs", nargs="+", help="input files, folders or glob patterns")
    add_common(i)
    i.add_argument("--out", type=Path, default=Path("warpose-out"), help="output folder")
    i.add_argument("--intrinsics", default=None, help="camera intrinsics for depth PNGs: a preset (kinect, primesense, tum, "
                   "paper) or a JSON file (default: the intrinsics.json beside the images, as warpose synth writes, else kinect)")
    i.add_argument("--depth-scale", type=positive_float, default=LoadOptions().depth_scale, help="depth PNG units per meter (1000 Kinect/RealSense, 5000 TUM)")
    i.add_argument("--color", default=None, help="optional colour image for the picture (single input)")
    i.add_argument("--clean", choices=("auto", "on", "off"), default="auto", help="background removal and clean-up; auto: on for depth images, off for point clouds")
    i.add_argument("--min-range", type=float, default=CLEAN.min_range, help="clean-up: nearest distance kept [m]")
    i.add_argument("--max-range", type=float, default=CLEAN.max_range, help="clean-up: farthest distance kept [m]")
    i.add_argument("--voxel", type=float, default=CLEAN.voxel_size, help="clean-up: voxel down-sampling size [m], 0 off")
    i.add_argument("--no-floor", action="store_true", help="clean-up: keep the floor plane")
    i.add_argument("--no-walls", action="store_true", help="clean-up: keep wall planes")
    i.add_argument("--no-outliers", action="store_true", help="clean-up: skip statistical outlier removal")
    i.add_argument("--no-cluster", action="store_true", help="clean-up: keep all clusters, not just the largest")
    i.add_argument("--batch-size", type=positive_int(1), default=None, help="images searched at once along the kernels' batch axis (default: 16 on CUDA, 1 on CPU)")
    i.add_argument("--usd", action="store_true", help="also write one USD stage of all inputs as time samples (out/poses.usda)")
    i.add_argument("--no-usd", action="store_true", help="do not write NAME.usda per input")
    i.add_argument("--no-picture", action="store_true", help="do not draw NAME.png")
    i.add_argument("--histogram", action="store_true", help="also draw the predictor point-selection histogram (Fig. 8)")
    i.add_argument("--force", action="store_true", help="redo inputs whose result already exists, and resume a folder whose "
                   f"recorded settings ({RUN_MANIFEST}) differ")
    return i


def run(args, rep: Reporter) -> int:
    skel = load_skeleton_arg(args.skeleton)
    dev = resolve_device_arg(args.device, rep)
    cfg = search_config(args)  # options of the whole run are checked once, before any input
    load = LoadOptions(intrinsics=args.intrinsics, depth_scale=args.depth_scale, clean=args.clean,
                       clean_config=clean_config(args))
    files, missing = expand_inputs(args.inputs)
    for warning in truth_skeleton_warnings(files, skel.name):
        rep.info(warning)
    color = load_color(args.color, files) if args.color else None
    names = output_names(files)
    inputs = [Input(name=pattern, error=why) for pattern, why in missing]
    inputs += [Input.file(f, name=names[f], color=color) for f in files]
    outputs = Outputs(picture=not args.no_picture, histogram=args.histogram, usd=not args.no_usd,
                      stage="poses.usda" if args.usd else None)
    jobs = run_inputs(inputs, skel, cfg, args.out, force=args.force, batch_size=args.batch_size, device=dev, load=load,
                      outputs=outputs, settings=run_settings(skel, cfg, dev, load), log=rep.info,
                      progress=lambda label, done, total: rep.bar(label, done, total))
    done, failures, batch = [], [], None
    for job in jobs:
        if job.batch is not None and job.batch != batch:  # a search has ended
            rep.end_bar()
            batch = job.batch
        if job.status == "failed":
            failures.append({"input": job.input.label, "error": job.error})
            if len(inputs) == 1:  # a single input: its error is the one line main prints
                raise InputError(job.error)
            rep.info(f"warpose: error: {job.error}")
        elif job.status == "skipped":
            done.append({"input": job.input.label, "result": str(job.result_path), "skipped": True})
        else:
            r, ld = job.result, job.loaded
            for note in job.notes:
                rep.info(f"{job.input.label}: {note}")
            meta = {"input": job.input.label, "result": str(job.result_path),
                    "outputs": [str(p) for p in job.outputs.values()], "fitness": r.fitness, "evals": r.evals,
                    "points": r.n_points, "seconds": r.seconds}
            if ld.clean_report is not None:
                meta["clean"] = ld.clean_report
            if ld.intrinsics_from is not None:
                meta["intrinsics"] = ld.intrinsics_from
            done.append(meta)
            rep.out(f"{job.input.label}: fitness {r.fitness:.4f}, {r.evals:.3g} evaluations, {r.n_points} points "
                    f"-> {job.result_path}")
    if args.json:
        print(json_text({"results": done, "failed": failures}))
    if failures:
        rep.info(f"warpose: {len(failures)} input(s) failed, {len(done)} done")
        return EXIT_FAILED_INPUTS
    return EXIT_OK
