"""What every command of the command line shares: messages and progress bars, argument types,
the help formatter and the parser, the device and search options, turning options into
settings. Printing is :class:`Reporter`'s; nothing here runs a search or writes a file.
"""

from __future__ import annotations

import argparse
import difflib
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..clean import CleanConfig
from ..device import resolve_device
from ..distributed.cluster import looks_like_address, parse_address
from ..errors import OptionError, SkeletonError
from ..io import to_json
from ..jobs import (DEVICE_BUDGETS, DEVICE_HILL_CLIMB_STEPS, DEVICE_POPULATIONS, INPUT_EXTENSIONS, budget_note, default_budget,
                    default_hill_climb_steps, default_population, with_config)
from ..kernel_cache import compile_kernels
from ..search.config import MAX_BUDGET, MAX_SEED, VARIANTS, SearchConfig
from ..skeleton import load_skeleton

__all__ = ["Reporter", "Parser", "HelpFormatter", "add_common", "search_config", "clean_config", "load_skeleton_arg",
           "resolve_device_arg", "compile_kernels_arg", "device_defaults_arg", "BUDGET_HELP", "ray_inputs", "json_text",
           "one_line", "fmt_evals", "budget_arg", "seed_arg", "device_arg", "positive_int", "nonneg_int", "positive_float",
           "DEFAULTS", "EXIT_OK", "EXIT_FAILED_INPUTS", "EXIT_ERROR", "EXIT_INTERRUPTED"]

EXIT_OK, EXIT_FAILED_INPUTS, EXIT_ERROR, EXIT_INTERRUPTED = 0, 1, 2, 130
#: The search's own defaults, shown by ``--help``: the command line repeats none of them.
DEFAULTS = SearchConfig()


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


def fmt_evals(x: float) -> str:
    return f"{x:.3g}"


def budget_arg(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"budget must be a number of evaluations (e.g. 1e8), got {s!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"budget must be a positive number of evaluations, got {s!r}")
    if v > MAX_BUDGET:
        raise argparse.ArgumentTypeError(f"budget {s} is above the most warpose takes, {MAX_BUDGET:.0e} evaluations")
    return v


def seed_arg(s: str) -> int:
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed must be an integer in 0..2**32 - 1, got {s!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be at least 0, got {v}")
    if v > MAX_SEED:
        raise argparse.ArgumentTypeError(f"seed {s} is above the largest seed, 2**32 - 1 = {MAX_SEED}")
    return v


def device_arg(s: str) -> str:
    if not s.strip():
        raise argparse.ArgumentTypeError("give a device name: cpu, cuda or cuda:N (leave the option out for Warp's preferred device)")
    return s


def positive_int(minimum: int = 1):
    def parse(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {s!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {v}")
        return v

    return parse


def nonneg_int(s: str) -> int:
    return positive_int(0)(s)


def positive_float(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {s!r}")
    return v


def human(value) -> str:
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
        return " ".join(human(v) for v in value)
    return str(value)


class HelpFormatter(argparse.HelpFormatter):
    """Each option's default once, written as a user types it; none where the help already says
    what the default is, or where there is none (``None``, a flag that is off)."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if ("default" in text or default is None or default is False or default is argparse.SUPPRESS
                or action.option_strings == [] and action.nargs in ("+", "*")
                or isinstance(action, (argparse._HelpAction, argparse._VersionAction))):
            return text
        return f"{text} (default: {human(default).replace('%', '%%')})"


class Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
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


#: ``--budget`` of infer and demo: its default depends on the device (:data:`warpose.jobs.DEVICE_BUDGETS`).
BUDGET_HELP = ("fitness evaluations per image (one pose against one point counts one; default: "
               + (f"{human(DEVICE_BUDGETS['cuda'])} on a GPU and on the CPU" if DEVICE_BUDGETS["cuda"] == DEVICE_BUDGETS["cpu"]
                  else f"{human(DEVICE_BUDGETS['cuda'])} on a GPU, {human(DEVICE_BUDGETS['cpu'])} on the CPU")
               + ", where it is sized for a CPU: about 20-30 s a humanoid depth image on two cores; the paper's is 1e9)")


def device_defaults_arg(args, device, rep: "Reporter | None" = None) -> str | None:
    """``args.budget`` and ``args.population`` left out: the device's defaults
    (:func:`warpose.jobs.default_budget`, :func:`warpose.jobs.default_population`), and with the
    population ``args.hill_climb_steps`` too where it is left out
    (:func:`warpose.jobs.default_hill_climb_steps`: the steps that population was measured with).
    Returns the line that says so where they are the CPU's (:func:`warpose.jobs.budget_note`),
    printed on stderr when ``rep`` is given; None where both were given or on a GPU."""
    took_budget = getattr(args, "budget", None) is None
    took_population = hasattr(args, "population") and args.population is None
    # the CPU's steps go with the CPU's population they were measured with: a job that names its
    # population gets the search's own steps, as the Python API's search does
    took_steps = took_population and hasattr(args, "hill_climb_steps") and args.hill_climb_steps is None
    if took_budget:
        args.budget = default_budget(device)
    if took_population:
        args.population = default_population(device)
    if took_steps:
        args.hill_climb_steps = default_hill_climb_steps(device)
    note = budget_note(device, budget=took_budget, population=took_population, steps=took_steps)
    if note is not None:
        note = f"warpose: note: {note}"
        if rep is not None:
            rep.info(note)
    return note


def add_common(p: argparse.ArgumentParser, *, search: bool = True) -> None:
    g = p.add_argument_group("device and output")
    g.add_argument("--device", type=device_arg, default=None, help="Warp device: cpu, cuda or cuda:N (default: Warp's preferred device)")
    g.add_argument("--quiet", action="store_true", help="no progress bars or messages on stderr")
    g.add_argument("--json", action="store_true", help="print a machine-readable JSON summary on stdout")
    if search:
        s = p.add_argument_group("search")
        s.add_argument("--skeleton", default="humanoid", help="skeleton preset (humanoid, spider), a JSON/TOML skeleton file or a model (.urdf, MJCF .xml, .usd*)")
        s.add_argument("--variant", default=DEFAULTS.variant, help=f"{', '.join(VARIANTS[:-1])} or {VARIANTS[-1]} (Table 1 of the paper)")
        s.add_argument("--budget", type=budget_arg, default=None, help=BUDGET_HELP)
        s.add_argument("--time-limit", type=positive_float, default=None, help="optional wall-clock limit per batch [s]")
        s.add_argument("--population", type=positive_int(2), default=None, help="population size after selection "
                       + (f"(default: {DEVICE_POPULATIONS['cuda']})" if DEVICE_POPULATIONS["cuda"] == DEVICE_POPULATIONS["cpu"]
                          else f"(default: {DEVICE_POPULATIONS['cuda']} on a GPU, {DEVICE_POPULATIONS['cpu']} on the CPU)"))
        s.add_argument("--hill-climb-steps", type=nonneg_int, default=None, help="hill-climbing steps per individual and generation "
                       + (f"(default: {DEVICE_HILL_CLIMB_STEPS['cuda']})"
                          if DEVICE_HILL_CLIMB_STEPS["cuda"] == DEVICE_HILL_CLIMB_STEPS["cpu"]
                          else f"(default: {DEVICE_HILL_CLIMB_STEPS['cuda']}; on the CPU without --population "
                               f"{DEVICE_HILL_CLIMB_STEPS['cpu']}, the steps its default population was measured with)"))
        s.add_argument("--hypotheses", type=nonneg_int, default=None, help="runner-up poses kept in the result, each "
                       f"differing from the result and the others (default: the engine's, {DEFAULTS.hypotheses}; 0: none)")
        s.add_argument("--seed", type=seed_arg, default=DEFAULTS.seed, help="random seed, 0..2**32-1 (same seed, inputs and device give the same result)")
        s.add_argument("--block-dim", type=positive_int(1), default=None, help="threads per block of the hill-climb and the "
                       f"predictor scoring on CUDA (default {DEFAULTS.block_dim}: one warp; another size changes a CUDA "
                       "search's results in the last bits; no effect on the CPU)")


def _names_input(word: str) -> bool:
    """Whether a word is meant as an input (a file, folder, pattern or URI), not as an address."""
    return (Path(word).exists() or any(c in word for c in "*?[/\\") or Path(word).suffix.lower() in RAY_INPUT_SUFFIXES
            or (word.count("://") == 1 and not word.startswith("ray://")))


#: What makes a word after ``--ray`` an input even where no such file exists (it is then missing).
RAY_INPUT_SUFFIXES = (*INPUT_EXTENSIONS, ".bag")


def ray_inputs(args, command: str) -> None:
    """``--ray [ADDRESS]`` of ``infer`` and ``track``: a word after ``--ray`` that is no Ray
    address but names an input (an existing path, a pattern, a URI, a path with a folder or an
    input's extension) is the first input (``warpose infer --ray a.png``); any other word is a
    mistyped address, refused naming it. The inputs are required.

    Raises:
        OptionError: a word that is neither, a port out of range, no inputs.
    """
    from_ray = getattr(args, "ray", None)
    if from_ray is not None and not looks_like_address(from_ray):
        if not _names_input(from_ray):
            raise OptionError(f"--ray {from_ray!r}: not a Ray address (give no address for a local instance, auto, "
                              "HOST:PORT or ray://HOST:PORT) and no input of that name exists")
        args.inputs.insert(0, from_ray)
        args.ray = "local"
    if from_ray is not None:
        parse_address(args.ray)  # a port out of range, before any work
    if not args.inputs:
        raise OptionError(f"the following arguments are required: inputs (see 'warpose {command} --help')")
    if getattr(args, "ray", None) is None and getattr(args, "workers", None) is not None:
        raise OptionError("--workers is an option of --ray: add --ray (a local Ray instance) or leave it out")


def json_text(obj, indent: int | None = 1) -> str:
    """Strict JSON for stdout: a non-finite number is written as null, never as a bare NaN."""
    return to_json(obj, indent=indent, nan_as_null=True)


def one_line(msg) -> str:
    """An error message on one line (messages from parsers may hold newlines)."""
    return " ".join(str(msg).split())


def load_skeleton_arg(spec: str):
    """``load_skeleton``, with a file's name in front of a rule error that names only the link."""
    try:
        return load_skeleton(spec)
    except SkeletonError as e:
        msg = str(e)
        if not any(name in msg for name in {str(spec), str(Path(str(spec)))}):
            raise SkeletonError(f"skeleton {spec}: {msg}") from None
        raise


def resolve_device_arg(name, rep: "Reporter | None" = None, *, compile: bool = True, skeleton=None, only=None):
    """The Warp device of ``--device`` (:func:`warpose.device.resolve_device`: Warp started quiet,
    without its "no CUDA driver" note), with warpose's kernels compiled for it where the kernel
    cache lacks them: the first run says so on stderr before the wait and how long it took after.
    ``compile=False`` only resolves it (a command that checks more before the wait compiles
    later, with :func:`compile_kernels_arg`); ``skeleton`` and ``only`` as
    :func:`warpose.kernel_cache.compile_kernels` takes them."""
    dev = resolve_device(name)
    if compile:
        compile_kernels_arg(dev, rep, skeleton=skeleton, only=only)
    return dev


def compile_kernels_arg(dev, rep: "Reporter | None" = None, *, skeleton=None, only=None):
    """:func:`warpose.kernel_cache.compile_kernels` with its messages on the reporter."""
    return compile_kernels(dev, log=(lambda msg: rep.info(f"warpose: {msg}")) if rep is not None else None,
                           skeleton=skeleton, only=only)


def add_clean_options(group) -> None:
    """The clean-up options of ``infer`` and ``track`` (their ``--clean`` switch is each command's own)."""
    d = CleanConfig()
    group.add_argument("--min-range", type=float, default=d.min_range, help="clean-up: nearest distance kept [m]")
    group.add_argument("--max-range", type=float, default=d.max_range, help="clean-up: farthest distance kept [m]")
    group.add_argument("--voxel", type=float, default=d.voxel_size, help="clean-up: voxel down-sampling size [m], 0 off")
    group.add_argument("--no-floor", action="store_true", help="clean-up: keep the floor plane")
    group.add_argument("--no-walls", action="store_true", help="clean-up: keep wall planes")
    group.add_argument("--no-outliers", action="store_true", help="clean-up: skip statistical outlier removal")
    group.add_argument("--no-cluster", action="store_true", help="clean-up: keep all clusters, not just the largest")


def add_ray_options(parser, *, item: str, what: str, retries: int, storage: bool = False) -> None:
    """The ``--ray`` options of ``infer`` and ``track``: ``item`` is what one worker's try is
    (a batch, a recording), ``what`` the help's opening words."""
    r = parser.add_argument_group("scale out (Ray; pip install 'warpose[ray]')")
    r.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help=f"{what}; no ADDRESS starts a local Ray instance (listening on 127.0.0.1 only), auto joins the cluster running here, "
                   "HOST:PORT or ray://HOST:PORT that one")
    r.add_argument("--workers", type=positive_int(1), default=None, help="with --ray: workers (default: every GPU, else every CPU core)")
    r.add_argument("--retries", type=nonneg_int, default=retries, help=f"with --ray: tries of a {item} whose worker raised or died, beyond the first")
    if storage:
        r.add_argument("--storage-options", default=None, metavar="JSON", help="with --ray: options of the URIs' file system as JSON "
                       '(fsspec\'s, e.g. {"client_kwargs": {"endpoint_url": "http://host:9000"}}; default: its own, AWS_* variables)')


def clean_config(args):
    """The CleanConfig of ``warpose infer``'s clean-up options (OptionError if one is out of range)."""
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


def search_config(args, config: SearchConfig | None = None) -> SearchConfig:
    """The validated :class:`~warpose.search.SearchConfig` of a command's search options
    (those it has; an option left out keeps ``config``'s value, default :data:`DEFAULTS`).

    Raises:
        OptionError: naming the first bad setting.
    """
    names = ("variant", "budget", "time_limit", "population", "hill_climb_steps", "hypotheses", "seed", "block_dim")
    return with_config(config, **{n: getattr(args, n, None) for n in names})
