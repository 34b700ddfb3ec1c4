"""``warpose infer``: poses of depth images and point clouds, written to an output folder.

Parsing and printing only: the pipeline (resume, batching, failures, outputs) is
:func:`warpose.jobs.run_inputs`'s.
"""

from __future__ import annotations

import argparse

from ..distributed import DEFAULT_RETRIES, Cluster, Progress, infer_dataset, is_uri, local_path
from ..errors import InputError, OptionError
from ..io import loads_json
from ..jobs import (
    RUN_MANIFEST,
    Input,
    LoadOptions,
    Outputs,
    check_budget,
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
    add_clean_options,
    add_common,
    add_ray_options,
    clean_config,
    compile_kernels_arg,
    device_defaults_arg,
    json_text,
    load_skeleton_arg,
    positive_float,
    positive_int,
    ray_inputs,
    resolve_device_arg,
    search_config,
)

NAME = "infer"


def add_parser(sub, fmt) -> argparse.ArgumentParser:
    i = sub.add_parser(NAME, help="infer poses from depth images or point clouds", formatter_class=fmt,
                       description="Infer the pose of a skeleton for each input: 16-bit depth PNG, PLY, PCD, XYZ or NPY "
                       "point clouds, folders or glob patterns of them. Writes per input NAME_result.json, NAME.png "
                       "(picture) and NAME.usda (when usd-core is installed).")
    i.add_argument("inputs", nargs="*", help="input files, folders or glob patterns (with --ray also URIs: s3://bucket/frames/)")
    add_common(i)
    i.add_argument("--out", default="warpose-out", help="output folder (with --ray also a file:// URI or an object store's: s3://bucket/run1, gs://, abfs://, hdfs://...; not memory://)")
    i.add_argument("--intrinsics", default=None, help="camera intrinsics for depth PNGs: a preset (kinect, primesense, tum, "
                   "paper) or a JSON file (default: the intrinsics.json beside the images, as warpose synth writes, else kinect)")
    i.add_argument("--depth-scale", type=positive_float, default=LoadOptions().depth_scale, help="depth PNG units per meter (1000 Kinect/RealSense, 5000 TUM)")
    i.add_argument("--color", default=None, help="optional colour image for the picture (single input)")
    i.add_argument("--clean", choices=("auto", "on", "off"), default="auto", help="background removal and clean-up; auto: on for depth images, off for point clouds")
    add_clean_options(i)
    i.add_argument("--batch-size", type=positive_int(1), default=None, help="images searched at once along the kernels' batch axis (default: 16 on CUDA, 1 on CPU)")
    i.add_argument("--usd", action="store_true", help="also write one USD stage of all inputs as time samples (out/poses.usda)")
    i.add_argument("--no-usd", action="store_true", help="do not write NAME.usda per input")
    i.add_argument("--no-picture", action="store_true", help="do not draw NAME.png")
    i.add_argument("--histogram", action="store_true", help="also draw the predictor point-selection histogram (Fig. 8)")
    add_ray_options(i, item="batch", retries=DEFAULT_RETRIES, storage=True,
                    what="run over Ray: one worker a GPU, or a CPU core where there is no GPU")
    i.add_argument("--force", action="store_true", help="redo inputs whose result already exists, and resume a folder whose "
                   f"recorded settings ({RUN_MANIFEST}) differ")
    return i


def _ray_option(args) -> None:
    """``--ray [ADDRESS]`` (:func:`~warpose.cli.common.ray_inputs`), and what only --ray takes."""
    ray_inputs(args, NAME)
    if args.ray is None:
        if args.storage_options is not None:
            raise OptionError("--storage-options is an option of --ray: add --ray (a local Ray instance) or leave it out")
        if is_uri(args.out) and local_path(args.out) is None:
            raise OptionError(f"--out {args.out}: a URI output folder needs --ray (or give a local folder)")
        for x in args.inputs:
            if is_uri(x) and local_path(x) is None:
                raise OptionError(f"{x}: a URI input needs --ray (or give a local file)")


def run(args, rep: Reporter) -> int:
    _ray_option(args)
    skel = load_skeleton_arg(args.skeleton)
    dev = None
    if args.ray is None:
        dev = resolve_device_arg(args.device, rep, compile=False)
        note = device_defaults_arg(args, dev)  # the device's defaults where --budget or --population is left out
    else:  # the workers' devices: a GPU's default unless --device cpu
        note = device_defaults_arg(args, args.device or "cuda")
    cfg = search_config(args)  # options of the whole run are checked once, before any input
    load = LoadOptions(intrinsics=args.intrinsics, depth_scale=args.depth_scale, clean=args.clean,
                       clean_config=clean_config(args))
    outputs = Outputs(picture=not args.no_picture, histogram=args.histogram, usd=not args.no_usd,
                      stage="poses.usda" if args.usd else None)
    if args.ray is not None:
        if note is not None:
            rep.info(note)
        return _run_ray(args, rep, skel, cfg, load, outputs)
    args.out = local_path(args.out)
    check_budget(skel, cfg)  # a budget no cloud could be searched with: before the compile
    if note is not None:
        rep.info(note)
    compile_kernels_arg(dev, rep, skeleton=skel)
    files, missing = expand_inputs(args.inputs)
    for warning in truth_skeleton_warnings(files, skel.name):
        rep.info(warning)
    color = load_color(args.color, files) if args.color else None
    names = output_names(files)
    inputs = [Input(name=pattern, error=why) for pattern, why in missing]
    inputs += [Input.file(f, name=names[f], color=color) for f in files]
    jobs = run_inputs(inputs, skel, cfg, args.out, force=args.force, batch_size=args.batch_size, device=dev, load=load,
                      outputs=outputs, settings=run_settings(skel, cfg, dev, load, outputs), log=rep.info,
                      progress=lambda label, done, total: rep.bar(label, done, total))
    done, failures = report_results(jobs, rep, single=len(inputs) == 1)
    if args.json:
        print(json_text({"results": done, "failed": failures}))
    if failures:
        rep.info(f"warpose: {len(failures)} input(s) failed, {len(done)} done")
        return EXIT_FAILED_INPUTS
    return EXIT_OK


def report_results(jobs, rep: Reporter, *, single: bool) -> tuple[list, list]:
    """Say what became of each input (:class:`~warpose.jobs.JobResult` records, of
    :func:`~warpose.jobs.run_inputs` or of a Ray job): a line a result on stdout, each failure on
    stderr (a single input's raised: its one line is the error), a progress bar ended where a
    search has; and return (done, failures) for ``--json``. A distributed job's record also
    says which ``worker`` searched it."""
    done, failures, batch = [], [], None
    for job in jobs:
        if job.batch is not None and job.batch != batch:  # a search has ended
            rep.end_bar()
            batch = job.batch
        label = job.input.label
        if job.status == "failed":
            failures.append({"input": label, "error": job.error})
            if single:  # a single input: its error is the one line main prints
                raise InputError(job.error)
            rep.info(f"warpose: error: {job.error}")
        elif job.status == "skipped" or job.result is None:
            done.append({"input": label, "result": str(job.result_path), "skipped": True})
        else:
            r, ld = job.result, job.loaded
            for note in job.notes:
                rep.info(f"{label}: {note}")
            meta = {"input": label, "result": str(job.result_path),
                    "outputs": [str(p) for p in job.outputs.values()], "fitness": r.fitness, "evals": r.evals,
                    "points": r.n_points, "seconds": r.seconds}
            if job.worker is not None:
                meta["worker"] = job.worker
            if ld is not None and ld.clean_report is not None:
                meta["clean"] = ld.clean_report
            if ld is not None and ld.intrinsics_from is not None:
                meta["intrinsics"] = ld.intrinsics_from
            done.append(meta)
            rep.out(f"{label}: fitness {r.fitness:.4f}, {r.evals:.3g} evaluations, {r.n_points} points "
                    f"-> {job.result_path}")
    return done, failures


def _storage_options(text: str | None) -> dict:
    if text is None:
        return {}
    opts = loads_json(text, source="--storage-options", error=OptionError)
    if not isinstance(opts, dict):
        raise OptionError("--storage-options: give a JSON object of the file system's options")
    return opts


def _run_ray(args, rep: Reporter, skel, cfg, load, outputs) -> int:
    """``warpose infer --ray``: :func:`warpose.distributed.infer_dataset`, one progress bar for
    the whole job, a line per result, the per-worker throughput table at the end."""
    if args.color:
        raise OptionError("--color is for a single input: leave out --ray")
    local = [x for x in args.inputs if not is_uri(x) or local_path(x) is not None]
    files, _ = expand_inputs([str(local_path(x)) for x in local])
    for warning in truth_skeleton_warnings(files, skel.name):
        rep.info(warning)
    single = len(args.inputs) == 1 and len(files) <= 1 and not any(c in args.inputs[0] for c in "*?[")

    def progress(p: Progress):
        rep.bar(p.line(width=0), p.finished, p.total or p.finished,
                force=p.total is not None and p.finished == p.total)

    cluster = Cluster(address=args.ray, device=args.device, workers=args.workers, retries=args.retries)
    summary = infer_dataset(args.inputs, skel, config=cfg, out=args.out, cluster=cluster, batch_size=args.batch_size,
                            load=load, outputs=outputs, force=args.force,
                            storage_options=_storage_options(args.storage_options), progress=progress, log=rep.info)
    rep.end_bar()
    done, failures = report_results(summary.items, rep, single=single)
    rep.info(summary.table())
    rep.info(summary.text().splitlines()[0])
    if args.json:
        d = summary.to_dict()
        print(json_text({"results": done, "failed": failures, "workers": d["workers"], "seconds": d["seconds"],
                         "passes": d["passes"]}))
    if failures:
        rep.info(f"warpose: {len(failures)} input(s) failed, {len(done)} done")
        return EXIT_FAILED_INPUTS
    return EXIT_OK
