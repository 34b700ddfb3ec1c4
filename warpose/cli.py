"""The ``warpose`` command line.

Subcommands: ``demo`` (the built-in default job), ``infer``, ``track``, ``synth``, ``eval``, ``paper``,
``skeleton``, ``export``, ``bench``, ``view``. Every failure the user can fix is one line on stderr,
``warpose: error: ...``, and a non-zero exit code (2 bad input or option, 1 some inputs of a
batch failed, 130 interrupted).
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, replace
import glob
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from . import __version__
from .errors import InputError, OptionError, WarposeError

__all__ = ["main", "build_parser"]

EXIT_OK, EXIT_FAILED_INPUTS, EXIT_ERROR, EXIT_INTERRUPTED = 0, 1, 2, 130
RUN_MANIFEST = "warpose-run.json"  # the settings of the results in an infer --out folder
_CLOUD_EXT = (".ply", ".pcd", ".xyz", ".npy")
_INPUT_EXT = (".png",) + _CLOUD_EXT


# ----------------------------------------------------------------------- output helpers


class Reporter:
    """Progress bars and messages on stderr (none with --quiet); results on stdout."""

    def __init__(self, quiet: bool = False, json_mode: bool = False):
        self.quiet = quiet
        self.json_mode = json_mode
        self._last = 0.0
        self.tty = sys.stderr.isatty()

    def info(self, msg: str) -> None:
        if not self.quiet:
            self._clear()
            print(msg, file=sys.stderr, flush=True)

    def out(self, msg: str) -> None:
        if not self.json_mode:
            print(msg, flush=True)

    def _clear(self):
        if self.tty and self._last:
            print("\r\033[K", end="", file=sys.stderr)

    def bar(self, label: str, done: float, total: float, *, force: bool = False) -> None:
        if self.quiet:
            return
        now = time.monotonic()
        if not force and now - self._last < (0.2 if self.tty else 5.0):
            return
        self._last = now
        frac = min(1.0, done / total) if total > 0 else 1.0
        width = 30
        fill = int(round(frac * width))
        line = f"{label} [{'#' * fill}{'.' * (width - fill)}] {100 * frac:5.1f}%"
        if self.tty:
            print("\r" + line, end="", file=sys.stderr, flush=True)
        else:
            print(line, file=sys.stderr, flush=True)

    def end_bar(self):
        if not self.quiet and self.tty:
            print(file=sys.stderr, flush=True)
        self._last = 0.0


def _fmt_evals(x: float) -> str:
    return f"{x:.3g}"


# ----------------------------------------------------------------------- arguments


def _budget(s: str) -> float:
    from .search.config import MAX_BUDGET

    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"budget must be a number of evaluations (e.g. 1e8), got {s!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"budget must be a positive number of evaluations, got {s!r}")
    if v > MAX_BUDGET:
        raise argparse.ArgumentTypeError(f"budget {s} is above the most warpose takes, {MAX_BUDGET:.0e} evaluations")
    return v


def _seed(s: str) -> int:
    from .search.config import MAX_SEED

    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed must be an integer in 0..2**32 - 1, got {s!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be at least 0, got {v}")
    if v > MAX_SEED:
        raise argparse.ArgumentTypeError(f"seed {s} is above the largest seed, 2**32 - 1 = {MAX_SEED}")
    return v


def _device(s: str) -> str:
    if not s.strip():
        raise argparse.ArgumentTypeError("give a device name: cpu, cuda or cuda:N (leave the option out for Warp's preferred device)")
    return s


def _positive_int(minimum: int = 1):
    def parse(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {s!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {v}")
        return v

    return parse


def _nonneg_int(s: str) -> int:
    return _positive_int(0)(s)


def _positive_float(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {s!r}")
    return v


def _human(value) -> str:
    """A default as a user would type it: ``1e8`` not ``100000000.0``, ``1000`` not ``1000.0``."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        if value.is_integer() and abs(value) >= 1e5:
            mant, exp = f"{value:e}".split("e")
            mant = mant.rstrip("0").rstrip(".")
            return f"{mant}e{int(exp)}"
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return " ".join(_human(v) for v in value)
    return str(value)


class _HelpFormatter(argparse.HelpFormatter):
    """Each option's default once, written as a user types it; none where the help already says
    what the default is, or where there is none (``None``, a flag that is off)."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if ("default" in text or default is None or default is False or default is argparse.SUPPRESS
                or action.option_strings == [] and action.nargs in ("+", "*")
                or isinstance(action, (argparse._HelpAction, argparse._VersionAction))):
            return text
        return f"{text} (default: {_human(default).replace('%', '%%')})"


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message):  # one line, exit 2
        msg = " ".join(str(message).split())
        print(f"warpose: error: {msg} (see '{self.prog} --help')", file=sys.stderr)
        raise SystemExit(EXIT_ERROR)

    def parse_args(self, args=None, namespace=None):
        """As argparse's, but an option no sub-command knows is reported by that sub-command's
        parser (pointing to ``warpose COMMAND --help``), with the nearest option it does know."""
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            import difflib

            sub = getattr(self, "commands", {}).get(getattr(ns, "command", None), self)
            known = [o for a in sub._actions for o in a.option_strings]
            hints = []
            for x in extras:
                if x.startswith("-"):
                    near = difflib.get_close_matches(x.split("=", 1)[0], known, n=1, cutoff=0.6)
                    if near:
                        hints.append(f"did you mean {near[0]}?")
            sub.error(f"unrecognized arguments: {' '.join(extras)}" + (f" ({' '.join(hints)})" if hints else ""))
        return ns


def _common(p: argparse.ArgumentParser, *, search: bool = True) -> None:
    g = p.add_argument_group("device and output")
    g.add_argument("--device", type=_device, default=None, help="Warp device: cpu, cuda or cuda:N (default: Warp's preferred device)")
    g.add_argument("--quiet", action="store_true", help="no progress bars or messages on stderr")
    g.add_argument("--json", action="store_true", help="print a machine-readable JSON summary on stdout")
    if search:
        s = p.add_argument_group("search")
        s.add_argument("--skeleton", default="humanoid", help="skeleton preset (humanoid, spider), a JSON/TOML skeleton file or a model (.urdf, MJCF .xml, .usd*)")
        s.add_argument("--variant", default="CEV", help="CEV, REV, CHV, CEL or Static (Table 1 of the paper)")
        s.add_argument("--budget", type=_budget, default=1e8, help="fitness evaluations per image (one pose against one point counts one)")
        s.add_argument("--time-limit", type=_positive_float, default=None, help="optional wall-clock limit per batch [s]")
        s.add_argument("--population", type=_positive_int(2), default=256, help="population size after selection")
        s.add_argument("--hill-climb-steps", type=_nonneg_int, default=None, help="hill-climbing steps per individual and generation (default: the engine's)")
        s.add_argument("--seed", type=_seed, default=0, help="random seed, 0..2**32-1 (same seed, inputs and device give the same result)")


def build_parser() -> argparse.ArgumentParser:
    fmt = _HelpFormatter
    p = _Parser(prog="warpose", description="Training-free pose inference of any kinematic skeleton from one depth image "
                "(co-evolutionary predictors, NVIDIA Warp on CPU or GPU).", formatter_class=fmt)
    p.add_argument("--version", action="version", version=f"warpose {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    d = sub.add_parser("demo", help="make a cloud of a random pose, infer it, print the joint error (needs no input)",
                       description="The built-in default job: ray-trace a random pose of a skeleton in front of a "
                       "virtual Kinect, infer its pose from the cloud alone, print the mean joint error against the truth.",
                       formatter_class=fmt)
    _common(d)
    d.set_defaults(budget=1e8)
    d.add_argument("--out", type=Path, default=None, help="folder for the result JSON, the picture and a USD file (optional)")

    i = sub.add_parser("infer", help="infer poses from depth images or point clouds", formatter_class=fmt,
                       description="Infer the pose of a skeleton for each input: 16-bit depth PNG, PLY, PCD, XYZ or NPY "
                       "point clouds, folders or glob patterns of them. Writes per input NAME_result.json, NAME.png "
                       "(picture) and NAME.usda (when usd-core is installed).")
    i.add_argument("inputs", nargs="+", help="input files, folders or glob patterns")
    _common(i)
    i.add_argument("--out", type=Path, default=Path("warpose-out"), help="output folder")
    i.add_argument("--intrinsics", default=None, help="camera intrinsics for depth PNGs: a preset (kinect, primesense, tum, "
                   "paper) or a JSON file (default: the intrinsics.json beside the images, as warpose synth writes, else kinect)")
    i.add_argument("--depth-scale", type=_positive_float, default=1000.0, help="depth PNG units per meter (1000 Kinect/RealSense, 5000 TUM)")
    i.add_argument("--color", default=None, help="optional colour image for the picture (single input)")
    i.add_argument("--clean", choices=("auto", "on", "off"), default="auto", help="background removal and clean-up; auto: on for depth images, off for point clouds")
    i.add_argument("--min-range", type=float, default=0.3, help="clean-up: nearest distance kept [m]")
    i.add_argument("--max-range", type=float, default=5.0, help="clean-up: farthest distance kept [m]")
    i.add_argument("--voxel", type=float, default=0.01, help="clean-up: voxel down-sampling size [m], 0 off")
    i.add_argument("--no-floor", action="store_true", help="clean-up: keep the floor plane")
    i.add_argument("--no-walls", action="store_true", help="clean-up: keep wall planes")
    i.add_argument("--no-outliers", action="store_true", help="clean-up: skip statistical outlier removal")
    i.add_argument("--no-cluster", action="store_true", help="clean-up: keep all clusters, not just the largest")
    i.add_argument("--batch-size", type=_positive_int(1), default=None, help="images searched at once along the kernels' batch axis (default: 16 on CUDA, 1 on CPU)")
    i.add_argument("--usd", action="store_true", help="also write one USD stage of all inputs as time samples (out/poses.usda)")
    i.add_argument("--no-usd", action="store_true", help="do not write NAME.usda per input")
    i.add_argument("--no-picture", action="store_true", help="do not draw NAME.png")
    i.add_argument("--histogram", action="store_true", help="also draw the predictor point-selection histogram (Fig. 8)")
    i.add_argument("--force", action="store_true", help="redo inputs whose result already exists, and resume a folder whose "
                   f"recorded settings ({RUN_MANIFEST}) differ")

    s = sub.add_parser("synth", help="write a synthetic data set (Section 4.3)", formatter_class=fmt,
                       description="Sample random poses, ray-trace them with a virtual Kinect (640 x 480 rays, 57 x 48 "
                       "degrees) and write NNNN_depth.png, NNNN_cloud.ply and NNNN_truth.json per image.")
    s.add_argument("--skeleton", default="humanoid", help="skeleton preset, file or model (.urdf, MJCF .xml, .usd*)")
    s.add_argument("-n", "--images", type=_positive_int(1), default=128, help="number of images")
    s.add_argument("--out", type=Path, default=Path("warpose-synth"), help="output folder")
    s.add_argument("--seed", type=_seed, default=0, help="random seed, 0..2**32-1")
    s.add_argument("--noise", action="store_true", help="add sensor noise (depth-dependent Gaussian, 1 mm quantisation)")
    s.add_argument("--model", default=None, help="a robot or character model (.urdf, MJCF .xml, .usd/.usda/.usdc/.usdz): "
                   "its skeleton, and its meshes for --render mesh")
    s.add_argument("--render", choices=("capsules", "mesh"), default="capsules",
                   help="ray-trace the skeleton's capsules, or the model's link meshes themselves (needs --model)")
    s.add_argument("--intrinsics", default=None, help="the virtual camera: a preset (paper, kinect, tum) or a JSON file "
                   "(default: paper, 640 x 480 over 57 x 48 degrees)")
    sq = s.add_argument_group("recording (--sequence): smooth random motion, one image per frame, for warpose track")
    sq.add_argument("--sequence", type=_positive_int(1), default=None, metavar="T",
                    help="write a recording of T frames instead of -n independent images")
    sq.add_argument("--cut", type=_nonneg_int, default=0, metavar="N", help="N sudden jumps to a fresh random pose, "
                    "spread evenly over the recording (to test recovery)")
    sq.add_argument("--fps", type=_positive_float, default=30.0, help="frames per second of the recording")
    sq.add_argument("--motion", type=float, default=0.35, help="largest step of a joint between motion keys, a fraction "
                    "of its range (one key a second)")
    _common(s, search=False)

    e = sub.add_parser("eval", help="the four metrics of Section 4.3 and Joint* for results against ground truth",
                       formatter_class=fmt, description="Fit, Abs, RMS and Joint (Section 4.3) and Joint*, the joint error "
                       "up to the skeleton's symmetries (left and right, or legs, swapped count as found), as mean and "
                       "standard error over the results, against the truth files of warpose synth. For a track.jsonl of warpose track: "
                       "the metrics per frame and the frames to recover after each cut of a warpose synth --sequence recording.")
    e.add_argument("results", nargs="+", help="result JSON files or folders of *_result.json, or one track.jsonl")
    e.add_argument("--data", type=Path, required=True, help="folder of the synthetic data (NNNN_truth.json, NNNN_cloud.ply)")
    _common(e, search=False)

    pa = sub.add_parser("paper", help="reproduce Table 2 and Fig. 6 (all variants, both skeletons)", formatter_class=fmt)
    pa.add_argument("--out", type=Path, default=Path("warpose-paper"), help="output folder (resumable)")
    pa.add_argument("--budget", type=_budget, default=1e9, help="fitness evaluations per image")
    pa.add_argument("--images", type=_positive_int(1), default=128, help="images per skeleton")
    pa.add_argument("--skeletons", default="spider,humanoid", help="comma-separated skeletons")
    pa.add_argument("--variants", default="CEV,REV,CHV,CEL,Static", help="comma-separated variants")
    pa.add_argument("--population", type=_positive_int(2), default=256, help="population size")
    pa.add_argument("--seed", type=_seed, default=0, help="random seed, 0..2**32-1 (image i uses random stream i)")
    pa.add_argument("--faithful", action="store_true", help="the paper's own algorithm (Algorithm 1 and Section 4.2: "
                    "iterations of about 1e5 evaluations, predictors evolved every iteration, trainers every 100, no "
                    "elite, no polish) instead of warpose's default search")
    pa.add_argument("--batch-size", type=_positive_int(1), default=None, help="images searched at once (default: 16 on "
                    "CUDA, 1 on CPU; results do not depend on it)")
    _common(pa, search=False)

    k = sub.add_parser("skeleton", help="list a skeleton's links, bounds and DOF table; validate a file; draw it; "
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
    m.add_argument("--max-ratio", type=_positive_float, default=1.5, help="split a link whose capsule exceeds its mesh's hull volume this many times")
    m.add_argument("--no-split", action="store_true", help="one capsule per link, never two")
    m.add_argument("--up", choices=("z", "y", "x"), default=None, help="the model's up axis, turned to warpose's +Z (default: the file's convention)")
    m.add_argument("--root", default=None, help="the body or link to start the skeleton from")
    m.add_argument("--ball-range", type=_positive_float, default=179.0, help="[deg] range of each DOF of an unlimited ball joint")

    t = sub.add_parser("track", help="track a depth recording: one pose per frame, an animated USD, a video",
                       formatter_class=fmt,
                       description="Track the pose of a skeleton through depth recordings: a folder or glob of depth "
                       "PNGs (name order), a TUM RGB-D folder (depth.txt), a RealSense .bag or an .npy stack (T, H, W). "
                       "The first frame is a full search; every later frame starts from the previous frame's population "
                       "at a small budget; a frame whose fitness falls well below the recent frames' gets a full search "
                       "again. Writes track.jsonl (one result per line, resumable: rerun the command after a kill), "
                       "track.usda, track.mp4 and track.png; several recordings are tracked at once, one sub-folder each.")
    t.add_argument("inputs", nargs="+", help="recordings: folders, glob patterns, .bag or .npy files")
    t.add_argument("--out", type=Path, default=Path("warpose-track"), help="output folder")
    tg = t.add_argument_group("tracking")
    tg.add_argument("--skeleton", default="humanoid", help="skeleton preset, file or model (.urdf, MJCF .xml, .usd*)")
    tg.add_argument("--budget", type=_budget, default=1e7, help="fitness evaluations per tracked frame")
    tg.add_argument("--full-budget", type=_budget, default=1e9, help="evaluations of a full search (the first frame "
                    "and a frame where the track was lost)")
    tg.add_argument("--population", type=_positive_int(2), default=256, help="population size after selection")
    tg.add_argument("--variant", default="CEV", help="CEV, REV, CHV or CEL (Table 1 of the paper)")
    tg.add_argument("--hill-climb-steps", type=_nonneg_int, default=None, help="hill-climbing steps per individual and "
                    "generation (default: the engine's)")
    tg.add_argument("--seed", type=_seed, default=0, help="random seed, 0..2**32-1")
    tg.add_argument("--fresh", type=float, default=0.1, help="share of the carried population replaced by fresh random "
                    "individuals each frame")
    tg.add_argument("--loss-factor", type=float, default=1.5, help="a frame is lost when its fitness is below this "
                    "times the reference: the better of the recent frames' median and the last full search's "
                    "(fitness <= 0); inf: never re-search")
    tg.add_argument("--loss-window", type=_positive_int(1), default=10, help="recent frames of the loss test's median")
    tg.add_argument("--temporal-weight", type=float, default=0.0, help="temporal term: choose among the frame's best "
                    "hypotheses by fitness - W x mean joint move [m] / sigma (0: off, the paper's fitness alone)")
    tg.add_argument("--frames", type=_positive_int(1), default=None, help="track only the first N frames")
    ti = t.add_argument_group("input and clean-up")
    ti.add_argument("--intrinsics", default=None, help="camera intrinsics: a preset (kinect, primesense, tum, paper) or a "
                    "JSON file (default: intrinsics.json beside the frames, tum for a TUM folder, a .bag's own, else kinect)")
    ti.add_argument("--depth-scale", type=_positive_float, default=None, help="depth units per meter (default 1000; TUM "
                    "5000; a .bag's own)")
    ti.add_argument("--fps", type=_positive_float, default=None, help="frames per second (default: the recording's, else 30)")
    ti.add_argument("--clean", choices=("on", "off"), default="on", help="background removal and clean-up of every frame "
                    "(as warpose infer)")
    ti.add_argument("--min-range", type=float, default=0.3, help="clean-up: nearest distance kept [m]")
    ti.add_argument("--max-range", type=float, default=5.0, help="clean-up: farthest distance kept [m]")
    ti.add_argument("--voxel", type=float, default=0.01, help="clean-up: voxel down-sampling size [m], 0 off")
    ti.add_argument("--no-floor", action="store_true", help="clean-up: keep the floor plane")
    ti.add_argument("--no-walls", action="store_true", help="clean-up: keep wall planes")
    ti.add_argument("--no-outliers", action="store_true", help="clean-up: skip statistical outlier removal")
    ti.add_argument("--no-cluster", action="store_true", help="clean-up: keep all clusters, not just the largest")
    to = t.add_argument_group("outputs")
    to.add_argument("--no-usd", action="store_true", help="do not write track.usda")
    to.add_argument("--no-video", action="store_true", help="do not write track.mp4 (it needs the video extra)")
    to.add_argument("--no-plot", action="store_true", help="do not draw track.png")
    to.add_argument("--usd-points", type=_nonneg_int, default=4096, help="most cloud points per frame in track.usda (0: all)")
    to.add_argument("--force", action="store_true", help="start over, discarding a track the folder holds")
    _common(t, search=False)

    x = sub.add_parser("export", help="export result JSON files to one USD stage (one frame each)", formatter_class=fmt)
    x.add_argument("results", nargs="+", help="result JSON files, in frame order")
    x.add_argument("--out", type=Path, required=True, help="FILE.usda, .usdc, .usd or .usdz")
    x.add_argument("--points", nargs="*", default=None, help="point-cloud files to include: one for all frames, or one per "
                   "result (.ply, .pcd, .xyz, .npy, or a depth .png with the kinect intrinsics); without, no cloud is written")
    x.add_argument("--fps", type=_positive_float, default=24.0, help="frames per second of the time samples")

    b = sub.add_parser("bench", help="throughput benchmark (fitness kernel, end to end, NumPy/PyTorch baselines)", formatter_class=fmt)
    b.add_argument("--size", choices=("tiny", "small", "quick", "full"), default="small", help="how much to measure (quick: the GPU essentials)")
    b.add_argument("--out", type=Path, default=None, help="write the JSON report here")
    _common(b, search=False)
    v = sub.add_parser("view", help="interactive 3D view of results in the browser (cloud, capsules, joint names, frames)",
                       formatter_class=fmt,
                       description="Serve an interactive 3D view (viser, in the browser) of a result: its cloud, the fitted "
                       "capsules coloured by side (left blue, right red), the joint names and the runner-up hypotheses where "
                       "the result holds them. A folder of *_result.json or a .jsonl file (one result per line) is a sequence, "
                       "with a frame slider. Runs until Ctrl-C.")
    v.add_argument("target", help="a result JSON, a folder of *_result.json (frames in name order) or a .jsonl track")
    v.add_argument("--cloud", nargs="+", type=Path, default=None,
                   help="cloud files to show (one for all frames, or one per frame) instead of each result's source")
    v.add_argument("--host", default="127.0.0.1", help="address to serve on (0.0.0.0 for every interface)")
    v.add_argument("--port", type=_positive_int(1), default=8080, help="port to serve on (the next free one if it is taken)")
    v.add_argument("--max-points", type=_positive_int(1), default=100000, help="most cloud points shown per frame")
    v.add_argument("--open", action="store_true", help="open the page in the default web browser")
    v.add_argument("--quiet", action="store_true", help="no messages on stderr")
    p.commands = sub.choices  # name -> sub-command parser, for errors that the top level reports
    return p


# ----------------------------------------------------------------------- shared steps


def _json(obj, indent: int | None = 1) -> str:
    """Strict JSON for stdout: a non-finite number is written as null, never as a bare NaN."""
    from .io import to_json

    return to_json(obj, indent=indent, nan_as_null=True)


def _one_line(msg) -> str:
    """An error message on one line (messages from parsers may hold newlines)."""
    return " ".join(str(msg).split())


def _load_skeleton(spec: str):
    """``load_skeleton``, with a file's name in front of a rule error that names only the link."""
    from .errors import SkeletonError
    from .skeleton import load_skeleton

    try:
        return load_skeleton(spec)
    except SkeletonError as e:
        msg = str(e)
        if not any(name in msg for name in {str(spec), str(Path(str(spec)))}):
            raise SkeletonError(f"skeleton {spec}: {msg}") from None
        raise


def _resolve_device(name, rep: "Reporter | None" = None):
    """The Warp device of ``--device`` (:func:`warpose.device.resolve_device`: Warp started quiet,
    without its "no CUDA driver" note), with warpose's kernels compiled for it where the kernel
    cache lacks them: the first run says so on stderr before the wait and how long it took after."""
    from .device import compile_kernels, resolve_device

    dev = resolve_device(name)
    compile_kernels(dev, log=(lambda msg: rep.info(f"warpose: {msg}")) if rep is not None else None)
    return dev


# ----------------------------------------------------------------------- commands


def cmd_demo(args, rep: Reporter) -> int:
    from . import synth
    from .api import infer

    skel = _load_skeleton(args.skeleton)
    dev = _resolve_device(args.device, rep)
    if args.out is not None:
        from .io import check_output_folder

        check_output_folder(args.out)
    rng = np.random.default_rng(args.seed)
    rep.info(f"warpose {__version__}: ray-tracing a random {skel.name} pose ({skel.dof_count} degrees of freedom) on {dev}")
    scene = synth.random_scene(skel, rng, device=str(dev))
    rep.info(f"cloud of {len(scene.points)} points; searching with {args.variant}, budget {_fmt_evals(args.budget)} evaluations")
    t0 = time.perf_counter()
    res = infer(scene.points, skel, variant=args.variant, budget=args.budget, time_limit=args.time_limit,
                population=args.population, seed=args.seed, device=str(dev), config=_search_config(args),
                progress=lambda e, total: rep.bar("search", float(e.min()), total))
    rep.end_bar()
    truth = scene.pose.joints()
    err = float(np.mean(np.linalg.norm(res.joint_positions - truth, axis=1)))
    summary = {"skeleton": skel.name, "variant": res.variant, "device": res.device, "points": res.n_points,
               "evals": res.evals, "generations": res.generations, "seconds": round(time.perf_counter() - t0, 3),
               "fitness": res.fitness, "joint_error_m": err}
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        from .io import write_depth_png, write_point_cloud

        write_depth_png(args.out / "demo_depth.png", scene.depth)
        write_point_cloud(args.out / "demo_cloud.ply", scene.points)
        res.source = str(args.out / "demo_cloud.ply")  # the cloud the pose was inferred from (warpose view)
        res.save(args.out / "demo_result.json")
        summary["outputs"] = [str(args.out / "demo_result.json")]
        try:
            from .plot import result_picture

            result_picture(args.out / "demo.png", res, scene.points, depth=scene.depth, intrinsics=scene.intrinsics,
                           title=f"demo: joint error {err:.3f} m")
            summary["outputs"].append(str(args.out / "demo.png"))
        except ImportError as e:
            rep.info(f"no picture ({e})")
        try:
            from .usd import export_usd

            export_usd([res], args.out / "demo.usda", points=scene.points)
            summary["outputs"].append(str(args.out / "demo.usda"))
        except ImportError as e:
            rep.info(f"no USD file ({e})")
    if args.json:
        print(_json(summary))
    else:
        rep.out(f"{skel.name}: {res.evals:.3g} evaluations in {summary['seconds']:.1f} s on {res.device}, "
                f"fitness {res.fitness:.4f}, mean joint error {err:.3f} m over {len(truth)} joints")
    return EXIT_OK


def _search_config(args):
    from .search import SearchConfig

    kw = {}
    if getattr(args, "hill_climb_steps", None) is not None:
        kw["hill_climb_steps"] = args.hill_climb_steps
    return SearchConfig(**kw)


def expand_inputs(patterns: list[str]) -> tuple[list[Path], list[tuple[str, str]]]:
    """Files from file names, folders and glob patterns; and (pattern, reason) for those that match nothing."""
    files, missing = [], []
    for pat in patterns:
        p = Path(pat)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in _INPUT_EXT and q.is_file())
            if not found:
                missing.append((pat, "folder holds no depth PNG or point cloud"))
            files.extend(found)
        elif any(ch in pat for ch in "*?["):
            found = sorted(Path(q) for q in glob.glob(pat) if Path(q).is_file())
            if not found:
                missing.append((pat, "pattern matches no file"))
            files.extend(found)
        else:
            files.append(p)
    seen, out = set(), []
    for f in files:
        if f.resolve() not in seen:
            seen.add(f.resolve())
            out.append(f)
    return out, missing


def _clean_config(args):
    """The CleanConfig of ``warpose infer``'s clean-up options (OptionError if one is out of range)."""
    from .clean import CleanConfig

    try:
        cfg = CleanConfig(min_range=args.min_range, max_range=args.max_range, voxel_size=args.voxel,
                          remove_floor=not args.no_floor, remove_walls=not args.no_walls,
                          keep_largest_cluster=not args.no_cluster)
    except OptionError as e:  # name the options, not the fields
        msg = str(e)
        for field_name, flag in (("voxel_size", "--voxel"), ("min_range", "--min-range"), ("max_range", "--max-range")):
            msg = msg.replace(f"CleanConfig.{field_name}", flag).replace(field_name, flag)
        raise OptionError(msg.replace("CleanConfig: ", "clean-up: ")) from None
    if args.no_outliers:
        cfg = replace(cfg, outlier_neighbors=0)
    return cfg


def _load_color(path: str, files: list) -> np.ndarray:
    """The --color image (H, W, 3) uint8 for the picture of a single depth-image input."""
    if len(files) != 1 or files[0].suffix.lower() != ".png":
        raise OptionError("--color: give exactly one depth PNG input with its registered colour image")
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: colour image not found")
    try:
        from PIL import Image

        with Image.open(p) as im:
            return np.asarray(im.convert("RGB"))
    except ImportError:
        raise InputError("--color needs Pillow (a dependency of warpose): pip install pillow") from None
    except Exception as e:  # PIL raises many types for corrupt files
        raise InputError(f"{p}: cannot read colour image ({e})") from None


def output_names(files: list[Path]) -> dict:
    """Output name of each input: its stem, or stem_extension where two inputs share a stem
    (x.ply and x.png write x_ply_result.json and x_png_result.json)."""
    stems: dict[str, int] = {}
    for f in files:
        stems[f.stem] = stems.get(f.stem, 0) + 1
    return {f: (f.stem if stems[f.stem] == 1 else f"{f.stem}_{f.suffix.lstrip('.').lower()}") for f in files}


def _load_input(path: Path, args, intr=None, clean_cfg=None):
    """(points, depth or None, intrinsics or None, pixels or None, clean report or None) of one
    input, cleaned as asked; ``intr`` and ``clean_cfg`` are the input's intrinsics and the run's
    CleanConfig."""
    from .camera import load_intrinsics
    from .io import depth_to_points, read_depth_png, read_point_cloud

    if not path.exists():
        raise InputError(f"{path}: file not found")
    suffix = path.suffix.lower()
    depth = pixels = report = None
    if suffix == ".png":
        intr = load_intrinsics(args.intrinsics or "kinect") if intr is None else intr
        depth = read_depth_png(path, depth_scale=args.depth_scale)
        points, pixels = depth_to_points(depth, intr, return_pixels=True, source=str(path))
    elif suffix in _CLOUD_EXT:
        intr = None
        points = read_point_cloud(path)
    else:
        raise InputError(f"{path}: unknown input type {suffix!r} (expected .png, {', '.join(_CLOUD_EXT)})")
    clean = args.clean == "on" or (args.clean == "auto" and suffix == ".png")
    if clean:
        from .clean import clean_cloud

        report = {}
        try:
            points = clean_cloud(points, clean_cfg if clean_cfg is not None else _clean_config(args), report=report)
        except InputError as e:
            raise InputError(f"{path}: {e}") from None
        pixels = None
    return points, depth, intr, pixels, report


class _IntrinsicsFinder:
    """The intrinsics of each depth PNG: ``--intrinsics`` when given, else the ``intrinsics.json``
    beside the image (``warpose synth`` writes one), else the ``kinect`` preset with a note on
    stderr. :meth:`of` gives ``(Intrinsics, where they came from)``, for the result JSON."""

    SIDECAR = "intrinsics.json"

    def __init__(self, option, rep: Reporter):
        from .camera import load_intrinsics

        self._load = load_intrinsics
        self.option = option
        self.rep = rep
        self.given = load_intrinsics(option) if option is not None else None  # a bad one fails before any input
        self._folders: dict = {}
        self._noted = False

    def of(self, path: Path):
        if self.given is not None:
            return self.given, f"--intrinsics {self.option}"
        folder = path.parent.resolve()
        if folder not in self._folders:
            side = path.parent / self.SIDECAR
            if side.is_file():
                self._folders[folder] = (self._load(side), str(side))
            else:
                self._folders[folder] = (self._load("kinect"), "kinect (default: no --intrinsics and no intrinsics.json beside the image)")
                if not self._noted:
                    self._noted = True
                    self.rep.info(f"warpose: note: {path}: no {self.SIDECAR} beside the image and no --intrinsics; "
                                  "using the kinect preset (give --intrinsics PRESET-OR-FILE if that is wrong)")
        return self._folders[folder]


def _truth_skeletons(files: list[Path]) -> dict:
    """``{folder: (truth file, skeleton name)}`` for each input folder holding synthetic truth
    (``NNNN_truth.json`` of an input ``NNNN_*``), read cheaply (only the name)."""
    import re

    out = {}
    for f in files:
        folder = f.parent
        if folder in out:
            continue
        m = re.match(r"^(\d+)_", f.name)
        t = folder / f"{m.group(1)}_truth.json" if m else None
        if t is None or not t.is_file():
            continue
        try:
            name = json.loads(t.read_text()).get("skeleton")
        except (OSError, UnicodeDecodeError, ValueError, AttributeError):
            continue
        if isinstance(name, str):
            out[folder] = (t, name)
    return out


def _save_result(r, path, extra: dict) -> Path:
    """The result JSON with ``extra`` keys beside the result's own (what ``infer`` knows of its
    input: intrinsics, depth scale, clean-up settings); written atomically."""
    from .api import write_atomic

    d = r.to_dict()
    d.update(extra)
    return write_atomic(path, json.dumps(d, indent=1))


def _clean_summary(report: dict) -> str:
    steps = ", ".join(f"{k} {report[k]}" for k in ("range", "voxel", "floor", "walls", "outliers", "cluster")
                      if report.get(k))
    return f"clean-up kept {report.get('kept')} of {report.get('input')} points" + (f" (removed: {steps})" if steps else "")


def _run_settings(args, skel, dev, cfg, clean_cfg, intr) -> dict:
    """What decides the results of ``warpose infer`` in an output folder (see :data:`RUN_MANIFEST`)."""
    import hashlib
    from dataclasses import asdict

    from .search.config import canonical_variant as _canonical_variant

    sdef = json.dumps(skel.to_dict(), sort_keys=True)
    return {
        "skeleton": skel.name,
        "skeleton_sha256": hashlib.sha256(sdef.encode()).hexdigest(),
        "variant": _canonical_variant(args.variant),
        "seed": int(args.seed),
        "budget": float(args.budget),
        "time_limit": args.time_limit,
        "population": int(args.population),
        "hill_climb_steps": int(cfg.hill_climb_steps),
        "device": "cuda" if dev.is_cuda else "cpu",
        "clean": args.clean,
        "clean_config": asdict(clean_cfg),
        "intrinsics": intr.to_dict() if intr is not None else None,
        "depth_scale": float(args.depth_scale),
    }


def _check_manifest(out: Path, settings: dict, *, force: bool, rep: Reporter) -> bool:
    """Compare the run's settings with those recorded in ``out`` (:data:`RUN_MANIFEST`).

    Returns True when the folder's record is there and equal (nothing to write), False when it
    must be written (a new folder, or ``force``). Settings one side does not record (None:
    intrinsics of a run without depth images) are not compared.

    Raises:
        OptionError: the recorded settings differ (and not ``force``), naming each difference.
    """
    path = out / RUN_MANIFEST
    if not path.is_file():
        return False
    try:
        old = json.loads(path.read_text())
        recorded = old["settings"]
        if old.get("format") != "warpose-run/1" or not isinstance(recorded, dict):
            raise ValueError("not a warpose run record")
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as e:
        if force:
            return False
        raise InputError(f"{path}: cannot read the folder's run record ({e}); --force to replace it") from None
    diffs = []
    for k in sorted(set(settings) | set(recorded)):
        a, b = recorded.get(k), settings.get(k)
        if a is None or b is None or a == b:
            continue
        if k == "clean_config":
            sub = [f"{f} {a.get(f)!r} there, {b.get(f)!r} now" for f in sorted(set(a) | set(b)) if a.get(f) != b.get(f)]
            diffs.append("clean-up " + ", ".join(sub))
        elif k == "skeleton_sha256":
            diffs.append("skeleton definition differs")
        else:
            diffs.append(f"{k.replace('_', '-')} {a!r} there, {b!r} now")
    if not diffs:
        return True
    if force:
        rep.info(f"{out}: settings differ from the folder's ({'; '.join(diffs)}); --force: redoing with the new ones")
        return False
    raise OptionError(f"{out} holds results of other settings ({'; '.join(diffs)}); use another --out, "
                      f"the same settings, or --force to redo the inputs with the new ones")


def _write_manifest(out: Path, settings: dict) -> None:
    from .api import write_atomic
    from .io import to_json

    record = {"format": "warpose-run/1", "settings": settings, "warpose_version": __version__}
    write_atomic(out / RUN_MANIFEST, to_json(record, source=str(out / RUN_MANIFEST)))


def cmd_infer(args, rep: Reporter) -> int:
    from dataclasses import replace

    from .api import infer_batch

    skel = _load_skeleton(args.skeleton)
    dev = _resolve_device(args.device, rep)
    cfg = _search_config(args)
    # options of the whole run are checked once, before any input: a bad one is one error, exit 2
    replace(cfg, variant=args.variant, budget=args.budget, time_limit=args.time_limit, population=args.population,
            seed=args.seed).validate()
    clean_cfg = _clean_config(args)
    from .io import check_output_folder

    check_output_folder(args.out)  # before any work: a search whose results cannot be written is lost
    files, missing = expand_inputs(args.inputs)
    intrinsics = _IntrinsicsFinder(args.intrinsics, rep)
    for folder, (tpath, tname) in _truth_skeletons(files).items():
        if tname != skel.name:
            rep.info(f"warpose: warning: {tpath} is the truth of a {tname} pose but this run fits {skel.name}; "
                     f"give --skeleton {tname} to fit the skeleton the data was made with")
    settings = _run_settings(args, skel, dev, cfg, clean_cfg, intrinsics.given)
    manifest_ok = _check_manifest(args.out, settings, force=args.force, rep=rep)
    n_inputs = len(files) + len(missing)
    failures = []

    def fail(name: str, msg: str) -> None:
        msg = _one_line(msg if name in msg else f"{name}: {msg}")
        failures.append({"input": name, "error": msg})
        if n_inputs == 1:  # a single input: its error is the one line main prints
            raise InputError(msg)
        rep.info(f"warpose: error: {msg}")

    for m, why in missing:
        fail(m, why)
    names = output_names(files)
    color = _load_color(args.color, files) if args.color else None
    todo, done = [], []
    for f in files:
        target = args.out / f"{names[f]}_result.json"
        if target.exists() and not args.force:
            done.append({"input": str(f), "result": str(target), "skipped": True})
            rep.info(f"{f}: already done ({target}); --force to redo")
        else:
            todo.append(f)
    bs = args.batch_size or (16 if dev.is_cuda else 1)
    results_meta = list(done)
    for start in range(0, len(todo), bs):
        chunk = todo[start:start + bs]
        loaded = []
        for f in chunk:
            try:
                f_intr, f_intr_from = intrinsics.of(f) if f.suffix.lower() == ".png" else (None, None)
                loaded.append((f,) + _load_input(f, args, f_intr, clean_cfg) + (f_intr_from,))
            except WarposeError as e:
                fail(str(f), str(e))
                continue
            report = loaded[-1][5]
            if report is not None:
                rep.info(f"{f}: {_clean_summary(report)}")
        if not loaded:
            continue
        label = f"images {start + 1}-{start + len(chunk)} of {len(todo)}"
        try:
            res = infer_batch([x[1] for x in loaded], skel, variant=args.variant, budget=args.budget,
                              time_limit=args.time_limit, population=args.population, seed=args.seed,
                              device=str(dev), config=cfg, sources=[str(x[0]) for x in loaded],
                              progress=lambda e, total: rep.bar(label, float(e.min()), total))
        except WarposeError as e:
            rep.end_bar()
            for x in loaded:
                fail(str(x[0]), str(e))
            continue
        rep.end_bar()
        args.out.mkdir(parents=True, exist_ok=True)  # only once there is something to write
        if not manifest_ok:
            _write_manifest(args.out, settings)
            manifest_ok = True
        for (f, points, depth, f_intr, pixels, report, f_intr_from), r in zip(loaded, res):
            # the result JSON is written last: it marks the input as done for a rerun
            outputs = [str(args.out / f"{names[f]}_result.json")]
            if not args.no_picture:
                try:
                    from .plot import result_picture

                    outputs.append(str(result_picture(args.out / f"{names[f]}.png", r, points, depth=depth,
                                                      intrinsics=f_intr, title=f.name,
                                                      color=color if depth is not None else None)))
                    if args.histogram and r.predictor_usage is not None:
                        from .plot import predictor_histogram

                        outputs.append(str(predictor_histogram(args.out / f"{names[f]}_predictors.png", points, r.predictor_usage,
                                                               depth_shape=None if depth is None else depth.shape,
                                                               pixels=pixels, intrinsics=f_intr)))
                except ImportError as e:
                    rep.info(f"{f}: no picture ({e})")
            if not args.no_usd:
                try:
                    from .usd import export_usd

                    outputs.append(str(export_usd([r], args.out / f"{names[f]}.usda", points=points)))
                except ImportError as e:
                    rep.info(f"{f}: no USD file ({e})")
            extra = {"clean_config": asdict(clean_cfg) if report is not None else None}
            if f_intr is not None:
                extra.update(intrinsics={**f_intr.to_dict(), "from": f_intr_from}, depth_scale=args.depth_scale)
            _save_result(r, outputs[0], extra)
            meta = {"input": str(f), "result": outputs[0], "outputs": outputs, "fitness": r.fitness, "evals": r.evals,
                    "points": r.n_points, "seconds": r.seconds}
            if report is not None:
                meta["clean"] = report
            if f_intr is not None:
                meta["intrinsics"] = f_intr_from
            results_meta.append(meta)
            rep.out(f"{f}: fitness {r.fitness:.4f}, {r.evals:.3g} evaluations, {r.n_points} points -> {outputs[0]}")
    if args.usd:
        _export_all(args, rep, results_meta)
    summary = {"results": results_meta, "failed": failures}
    if args.json:
        print(_json(summary))
    if failures:
        rep.info(f"warpose: {len(failures)} input(s) failed, {len(results_meta)} done")
        return EXIT_FAILED_INPUTS
    return EXIT_OK


def _export_all(args, rep, metas):
    try:
        from .usd import export_results
    except ImportError as e:
        rep.info(f"no USD export ({e})")
        return
    paths = [m["result"] for m in metas if "result" in m]
    if paths:
        out = export_results(paths, args.out / "poses.usda")
        rep.info(f"USD stage of {len(paths)} frame(s): {out}")


def cmd_synth(args, rep: Reporter) -> int:
    from . import synth

    model = None
    if args.render == "mesh" and args.model is None:
        raise OptionError("--render mesh needs --model FILE (a .urdf, MJCF .xml or .usd* model with meshes)")
    if args.model is not None:
        from .models import import_model, model_kind

        if model_kind(args.model) is None:
            raise OptionError(f"--model: {args.model} is not a model file (.urdf, MJCF .xml, .usd/.usda/.usdc/.usdz)")
        model = import_model(args.model)
        skel = model.skeleton
    else:
        skel = _load_skeleton(args.skeleton)
    dev = _resolve_device(args.device, rep)
    intr = args.intrinsics or "paper"
    if args.sequence is not None:
        return _synth_sequence(args, rep, skel, dev, intr, model)
    if args.cut:
        raise OptionError("--cut needs --sequence T (cuts are jumps inside a recording)")
    paths = synth.write_dataset(skel, args.images, args.out, seed=args.seed, noise=args.noise, device=str(dev),
                                progress=lambda i, n: rep.bar("synth", i, n), render=args.render, model=model,
                                intrinsics=intr)
    rep.end_bar()
    if args.json:
        print(_json({"images": len(paths), "out": str(args.out)}, indent=None))
    else:
        rep.out(f"wrote {len(paths)} synthetic {skel.name} images to {args.out}")
    return EXIT_OK


def _synth_sequence(args, rep: Reporter, skel, dev, intr, model) -> int:
    """``warpose synth --sequence T [--cut N]``: a synthetic recording (:mod:`warpose.synth_sequence`)."""
    from .synth_sequence import SequenceSpec, cut_frames, write_sequence

    if args.render != "capsules" or model is not None:
        raise OptionError("--sequence draws the skeleton's capsules; leave --model and --render mesh out")
    spec = SequenceSpec(frames=args.sequence, fps=args.fps, motion=args.motion,
                        cuts=cut_frames(args.sequence, args.cut)).validate()
    paths = write_sequence(skel, spec, args.out, seed=args.seed, intrinsics=intr, noise=args.noise, device=str(dev),
                           progress=lambda i, n: rep.bar("synth", i, n))
    rep.end_bar()
    if args.json:
        print(_json({"frames": len(paths), "cuts": list(spec.cuts), "out": str(args.out)}, indent=None))
    else:
        cuts = f", cuts at frames {', '.join(map(str, spec.cuts))}" if spec.cuts else ""
        rep.out(f"wrote a synthetic {skel.name} recording of {len(paths)} frames at {spec.fps:g} fps to {args.out}{cuts}")
    return EXIT_OK


def _eval_track(args, rep: Reporter) -> int:
    """``warpose eval track.jsonl --data RECORDING``: per-frame metrics and recovery after cuts."""
    from . import metrics

    if len(args.results) != 1:
        raise OptionError("eval of a track: give one track.jsonl (and its recording as --data)")
    ev = metrics.evaluate_track(args.results[0], args.data)
    if args.json:
        print(_json(ev))
        return EXIT_OK
    rep.out(f"{len(ev['frames'])} frame(s) of {args.results[0]}")
    rep.out(f"  {'frame':>5} {'mode':<6} {'Fit':>9} {'Joint [m]':>10} {'Joint* [m]':>10}")
    for r in ev["frames"]:
        rep.out(f"  {r['frame']:>5} {r['mode']:<6} {r['Fit']:>9.4f} {r['Joint']:>10.3f} {r['JointSym']:>10.3f}"
                + ("  cut" if r.get("cut") else ""))
    for k, (m, se) in ev["summary"].items():
        unit = metrics.UNITS.get(k, "")
        rep.out(f"  mean {metrics.LABELS[k]:<7}{metrics.format_mean_se(m, se)}{' ' + unit if unit else ''}")
    for c in ev["cuts"]:
        rec = c["frames_to_recover"]
        rep.out(f"  cut at frame {c['frame']}: Joint before {c['before']:.3f} m, "
                + (f"back within {c['factor']:g}x after {rec} frame(s)" if rec is not None else
                   f"not back within {c['factor']:g}x by the next cut or the end"))
    return EXIT_OK


def cmd_eval_or_track(args, rep: Reporter) -> int:
    """``warpose eval``: of a track.jsonl (:func:`_eval_track`), else of result files (:func:`cmd_eval`)."""
    if any(str(r).lower().endswith(".jsonl") for r in args.results):
        return _eval_track(args, rep)
    return cmd_eval(args, rep)


def cmd_eval(args, rep: Reporter) -> int:
    from . import metrics

    rows = metrics.evaluate_paths([Path(r) for r in args.results], args.data)
    summ = metrics.summarize(rows)
    if args.json:
        print(_json({"n": len(rows), "metrics": {k: {"mean": m, "se": s, "label": metrics.LABELS[k],
                                                    "unit": metrics.UNITS.get(k, "")}
                                                for k, (m, s) in summ.items()}}))
    else:
        rep.out(f"{len(rows)} result(s), mean ± standard error")
        for k, (m, s) in summ.items():
            unit = metrics.UNITS.get(k, "")
            rep.out(f"  {metrics.LABELS[k]:<7}{metrics.format_mean_se(m, s)}{' ' + unit if unit else ''}"
                    f"{'  (' + metrics.DESCRIPTIONS[k] + ')' if k in metrics.DESCRIPTIONS else ''}")
    return EXIT_OK


def cmd_paper(args, rep: Reporter) -> int:
    from .paper import run_paper

    dev = _resolve_device(args.device, rep)
    skels = tuple(s.strip() for s in args.skeletons.split(",") if s.strip())
    variants = tuple(v.strip() for v in args.variants.split(",") if v.strip())
    from .search import SearchConfig

    cfg = SearchConfig.faithful() if args.faithful else SearchConfig()
    batch = args.batch_size or (16 if dev.is_cuda else 1)
    out = run_paper(args.out, budget=args.budget, n_images=args.images, skeletons=skels, variants=variants,
                    device=str(dev), seed=args.seed, population=args.population, config=cfg, batch_size=batch,
                    progress=lambda done, total, label: rep.bar(f"paper {label}", done, total, force=True))
    rep.end_bar()
    if args.json:
        print(_json(json.loads(json.dumps(out, default=str))))
    else:
        rep.out(f"Table 2: {args.out / 'table2.md'}; Fig. 6: {args.out / 'fig6.png'}")
    return EXIT_OK


def cmd_skeleton_import(args, rep: Reporter) -> int:
    """``warpose skeleton import FILE --out skel.json``: a model file to a skeleton file."""
    from .api import write_atomic
    from .models import import_model, model_kind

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
        from .plot import skeleton_picture

        skeleton_picture(args.draw, skel)
        rep.info(f"drew {args.draw}")
    if args.out is not None:
        rep.info(f"wrote {args.out} ({skel.n_links} links, {skel.dof_count} degrees of freedom)")
    return EXIT_OK


def cmd_skeleton(args, rep: Reporter) -> int:
    if args.skeleton == "import":
        return cmd_skeleton_import(args, rep)
    if args.file is not None:
        raise OptionError(f"skeleton: unexpected argument {args.file!r} (did you mean 'skeleton import {args.file}'?)")
    skel = _load_skeleton(args.skeleton)
    if args.json:
        print(_json(skel.to_dict()))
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
        from .plot import skeleton_picture

        skeleton_picture(args.draw, skel)
        rep.info(f"drew {args.draw}")
    return EXIT_OK


def cmd_export(args, rep: Reporter) -> int:
    from .usd import export_results

    if args.points is not None and len(args.points) not in (0, 1, len(args.results)):
        raise OptionError(f"--points: give one cloud for all frames or one per result ({len(args.results)}), "
                          f"got {len(args.points)}")
    out = export_results(args.results, args.out, points_paths=args.points or None, fps=args.fps)
    rep.out(f"wrote {out} ({len(args.results)} frame(s))")
    return EXIT_OK


def cmd_bench(args, rep: Reporter) -> int:
    from .bench import run_bench

    dev = _resolve_device(args.device, rep)
    # the tables are the command's result: stdout (none with --json, which prints the report)
    report = run_bench(size=args.size, device=str(dev), out=args.out, log=rep.out)
    if args.json:
        print(_json(json.loads(json.dumps(report, default=str))))
    return EXIT_OK


def cmd_view(args, rep: Reporter) -> int:
    from .view import serve

    viewer = serve(args.target, host=args.host, port=args.port, clouds=args.cloud, max_points=args.max_points,
                   log=lambda msg: rep.info(f"warpose: note: {msg}"))
    n = len(viewer.frames)
    print(f"warpose view: {viewer.url} ({n} frame{'s' if n != 1 else ''}; Ctrl-C to stop)", flush=True)
    if args.open:
        import webbrowser

        webbrowser.open(viewer.url)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        rep.info("warpose view: stopped")
    finally:
        viewer.stop()
    return EXIT_OK


def cmd_track(args, rep: Reporter) -> int:
    """``warpose track``: parse, show progress, print; the work is :func:`warpose.track.run_track`."""
    from .search import SearchConfig
    from .track import TrackConfig, run_track

    skel = _load_skeleton(args.skeleton)
    search = replace(_search_config(args), variant=args.variant, population=args.population, seed=args.seed)
    if search.validate().variant == "Static":
        raise OptionError("--variant Static does not search; track with CEV, REV, CHV or CEL")
    cfg = TrackConfig(search=search, budget=args.budget, full_budget=args.full_budget, fresh_fraction=args.fresh,
                      loss_factor=args.loss_factor, loss_window=args.loss_window,
                      temporal_weight=args.temporal_weight).validate()
    clean_cfg = _clean_config(args) if args.clean == "on" else None
    dev = _resolve_device(args.device, rep)
    t0 = time.perf_counter()
    summaries = run_track(args.inputs, args.out, skel, cfg, device=str(dev), clean_config=clean_cfg,
                          intrinsics=args.intrinsics, depth_scale=args.depth_scale, fps=args.fps, frames=args.frames,
                          force=args.force, usd=not args.no_usd, video=not args.no_video, plot=not args.no_plot,
                          usd_points=args.usd_points,
                          progress=lambda done, total, fps: rep.bar(f"track {done}/{total} frames, {fps:.2f} frames/s",
                                                                    done, total),
                          log=lambda msg: rep.info(f"warpose: {msg}"))
    rep.end_bar()
    if args.json:
        print(_json({"recordings": summaries, "seconds": time.perf_counter() - t0}))
    else:
        for s in summaries:
            speed = f", {s['frames_per_second']:.2f} frames/s" if s.get("frames_per_second") else ""
            rep.out(f"{s['recording']}: {s['frames']} frames tracked ({s['reinits']} re-initialised after a track loss"
                    f"{speed}), mean fitness {s['mean_fitness']:.4f} -> {', '.join(s['outputs'])}")
    return EXIT_OK


COMMANDS = {"track": cmd_track, "demo": cmd_demo, "infer": cmd_infer, "synth": cmd_synth, "eval": cmd_eval_or_track, "paper": cmd_paper,
            "skeleton": cmd_skeleton, "export": cmd_export, "bench": cmd_bench, "view": cmd_view}


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_ERROR
    rep = Reporter(quiet=getattr(args, "quiet", False), json_mode=getattr(args, "json", False))
    try:
        return COMMANDS[args.command](args, rep)
    except WarposeError as e:
        rep.end_bar()
        print(f"warpose: error: {_one_line(e)}", file=sys.stderr)
        return EXIT_ERROR
    except ImportError as e:  # a broken install: a dependency is missing or cannot load (extras say so themselves)
        rep.end_bar()
        top = (e.name or "?").split(".")[0]
        if isinstance(e, ModuleNotFoundError):
            pkg = {"PIL": "pillow", "pxr": "usd-core", "warp": "warp-lang"}.get(top, top)
            msg = f"Python module {top!r} is not installed, but warpose needs it (a broken install?): pip install {pkg}"
        else:
            msg = f"cannot import {top if top != '?' else 'a dependency'} ({_one_line(e)})"
            if "open3d" in str(e) or top == "open3d" or "libusb" in str(e) or "libGL" in str(e) or "libEGL" in str(e):
                msg += "; open3d needs libusb-1.0-0, libgl1 and libegl1 (Debian/Ubuntu: apt-get install -y libusb-1.0-0 libgl1 libegl1)"
        print(f"warpose: error: {msg}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("\nwarpose: interrupted; finished outputs are complete, rerun to do the rest", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
