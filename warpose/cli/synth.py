"""``warpose synth``: a synthetic data set (Section 4.3): depth PNGs, clouds and true poses."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import OptionError
from ..models import FITS, import_model, model_kind
from ..skel.sampling import SAMPLERS
from ..synth import write_dataset
from ..synth_sequence import SequenceSpec, cut_frames, write_sequence
from .common import (EXIT_OK, Reporter, add_common, json_text, load_skeleton_arg, nonneg_int, positive_float, positive_int,
                     resolve_device_arg, seed_arg)

NAME = "synth"


def add_parser(sub, fmt) -> argparse.ArgumentParser:
    s = sub.add_parser(NAME, help="write a synthetic data set (Section 4.3)", formatter_class=fmt,
                       description="Sample random poses, ray-trace them with a virtual Kinect (640 x 480 rays, 57 x 48 "
                       "degrees) and write NNNN_depth.png, NNNN_cloud.ply and NNNN_truth.json per image.")
    s.add_argument("--skeleton", default="humanoid", help="skeleton preset, file or model (.urdf, MJCF .xml, .usd*)")
    s.add_argument("-n", "--images", type=positive_int(1), default=128, help="number of images")
    s.add_argument("--out", type=Path, default=Path("warpose-synth"), help="output folder")
    s.add_argument("--seed", type=seed_arg, default=0, help="random seed, 0..2**32-1")
    s.add_argument("--noise", action="store_true", help="add sensor noise (depth-dependent Gaussian, 1 mm quantisation)")
    s.add_argument("--model", default=None, help="a robot or character model (.urdf, MJCF .xml, .usd/.usda/.usdc/.usdz): "
                   "its skeleton, and its meshes for --render mesh")
    s.add_argument("--fit", choices=FITS, default="surface", help="with --model: its capsules fitted to the link "
                   "meshes' surface, or covering them (see 'warpose skeleton import --fit')")
    s.add_argument("--render", choices=("capsules", "mesh"), default="capsules",
                   help="ray-trace the skeleton's capsules, or the model's link meshes themselves (needs --model)")
    s.add_argument("--sampler", choices=SAMPLERS, default="auto", help="poses free of self-intersection: whole poses "
                   "drawn (pose), drawn link by link (links), or whole poses until 64 intersected, then link by link (auto)")
    s.add_argument("--intrinsics", default=None, help="the virtual camera: a preset (paper, kinect, tum) or a JSON file "
                   "(default: paper, 640 x 480 over 57 x 48 degrees)")
    sq = s.add_argument_group("recording (--sequence): smooth random motion, one image per frame, for warpose track")
    sq.add_argument("--sequence", type=positive_int(1), default=None, metavar="T",
                    help="write a recording of T frames instead of -n independent images")
    sq.add_argument("--cut", type=nonneg_int, default=0, metavar="N", help="N sudden jumps to a fresh random pose, "
                    "spread evenly over the recording (to test recovery)")
    sq.add_argument("--fps", type=positive_float, default=30.0, help="frames per second of the recording")
    sq.add_argument("--motion", type=float, default=0.35, help="largest step of a joint between motion keys, a fraction "
                    "of its range (one key a second)")
    s.add_argument("--force", action="store_true", help="write into a folder that holds another data set, recording or "
                   "other files: the old data set's own files (NNNN_depth.png, NNNN_cloud.ply, NNNN_truth.json, "
                   "dataset.json, intrinsics.json) are removed first; other files are kept")
    add_common(s, search=False)
    return s


def run(args, rep: Reporter) -> int:
    model = None
    if args.render == "mesh" and args.model is None:
        raise OptionError("--render mesh needs --model FILE (a .urdf, MJCF .xml or .usd* model with meshes)")
    if args.model is not None:
        if model_kind(args.model) is None:
            raise OptionError(f"--model: {args.model} is not a model file (.urdf, MJCF .xml, .usd/.usda/.usdc/.usdz)")
        model = import_model(args.model, fit=args.fit)
        skel = model.skeleton
    else:
        skel = load_skeleton_arg(args.skeleton)
    dev = resolve_device_arg(args.device, rep)
    intr = args.intrinsics or "paper"
    if args.sequence is not None:
        return _sequence(args, rep, skel, dev, intr, model)
    if args.cut:
        raise OptionError("--cut needs --sequence T (cuts are jumps inside a recording)")
    stats: dict = {}
    paths = write_dataset(skel, args.images, args.out, seed=args.seed, noise=args.noise, device=str(dev),
                                progress=lambda i, n: rep.bar("synth", i, n), render=args.render, model=model,
                                intrinsics=intr, force=args.force, sampler=args.sampler, stats=stats)
    rep.end_bar()
    if stats.get("images"):
        rep.info(f"synth: {stats['poses']} poses drawn for {stats['images']} images; rejected {stats['collision']} "
                 f"intersecting themselves" + (f" ({stats['link_draws']} draws of one link while drawing link by link)"
                                               if stats["link_draws"] else "")
                 + f", {stats['frame']} leaving the image, {stats['points']} too small")
    if args.json:
        print(json_text({"images": len(paths), "out": str(args.out), "drawn": stats}, indent=None))
    else:
        rep.out(f"wrote {len(paths)} synthetic {skel.name} images to {args.out}")
    return EXIT_OK


def _sequence(args, rep: Reporter, skel, dev, intr, model) -> int:
    """``warpose synth --sequence T [--cut N]``: a synthetic recording (:mod:`warpose.synth_sequence`)."""

    if args.render != "capsules" or model is not None:
        raise OptionError("--sequence draws the skeleton's capsules; leave --model and --render mesh out")
    spec = SequenceSpec(frames=args.sequence, fps=args.fps, motion=args.motion,
                        cuts=cut_frames(args.sequence, args.cut)).validate()
    paths = write_sequence(skel, spec, args.out, seed=args.seed, intrinsics=intr, noise=args.noise, device=str(dev),
                           progress=lambda i, n: rep.bar("synth", i, n), force=args.force)
    rep.end_bar()
    if args.json:
        print(json_text({"frames": len(paths), "cuts": list(spec.cuts), "out": str(args.out)}, indent=None))
    else:
        cuts = f", cuts at frames {', '.join(map(str, spec.cuts))}" if spec.cuts else ""
        rep.out(f"wrote a synthetic {skel.name} recording of {len(paths)} frames at {spec.fps:g} fps to {args.out}{cuts}")
    return EXIT_OK
