"""The ``warpose`` command line: one module a command, each with ``NAME``, ``add_parser(sub,
fmt)`` (its options) and ``run(args, rep)`` (parse, call the library, print), and nothing else.

Subcommands: ``demo`` (the built-in default job), ``infer``, ``track``, ``synth``, ``eval``, ``paper``,
``skeleton``, ``export``, ``bench``, ``view``. Every failure the user can fix is one line on stderr,
``warpose: error: ...``, and a non-zero exit code (2 bad input or option, 1 some inputs of a
batch failed, 130 interrupted).

A new command is a module here, listed in :data:`MODULES` (the order of ``warpose --help``);
what it does belongs in the library (a job over many inputs: :func:`warpose.jobs.run_inputs`).
"""

from __future__ import annotations

import sys
import warnings

from .. import __version__
from ..errors import WarposeError, WarposeWarning
from . import bench, demo, evaluate, export, infer, paper, skeleton, synth, track, view
from .common import EXIT_ERROR, EXIT_FAILED_INPUTS, EXIT_INTERRUPTED, EXIT_OK, HelpFormatter, Parser, Reporter, one_line

__all__ = ["main", "build_parser", "COMMANDS", "MODULES", "EXIT_OK", "EXIT_FAILED_INPUTS", "EXIT_ERROR",
           "EXIT_INTERRUPTED"]

#: The commands, in the order ``warpose --help`` lists them.
MODULES = (demo, infer, track, synth, evaluate, paper, skeleton, export, bench, view)
#: Command name -> handler ``run(args, rep) -> exit code``.
COMMANDS = {m.NAME: m.run for m in MODULES}


def build_parser() -> Parser:
    fmt = HelpFormatter
    p = Parser(prog="warpose", description="Training-free pose inference of any kinematic skeleton from one depth image "
               "(co-evolutionary predictors, NVIDIA Warp on CPU or GPU).", formatter_class=fmt)
    p.add_argument("--version", action="version", version=f"warpose {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for m in MODULES:
        m.add_parser(sub, fmt)
    p.commands = sub.choices  # name -> sub-command parser, for errors that the top level reports
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_ERROR
    rep = Reporter(quiet=getattr(args, "quiet", False), json_mode=getattr(args, "json", False))
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning(warnings.showwarning, rep)
            return COMMANDS[args.command](args, rep)
    except WarposeError as e:
        rep.end_bar()
        print(f"warpose: error: {one_line(e)}", file=sys.stderr)
        return EXIT_ERROR
    except ImportError as e:  # a broken install: a dependency is missing or cannot load (extras say so themselves)
        rep.end_bar()
        top = (e.name or "?").split(".")[0]
        if isinstance(e, ModuleNotFoundError):
            pkg = {"PIL": "pillow", "pxr": "usd-core", "warp": "warp-lang"}.get(top, top)
            msg = f"Python module {top!r} is not installed, but warpose needs it (a broken install?): pip install {pkg}"
        else:
            msg = f"cannot import {top if top != '?' else 'a dependency'} ({one_line(e)})"
            if "open3d" in str(e) or top == "open3d" or "libusb" in str(e) or "libGL" in str(e) or "libEGL" in str(e):
                msg += "; open3d needs libusb-1.0-0, libgl1 and libegl1 (Debian/Ubuntu: apt-get install -y libusb-1.0-0 libgl1 libegl1)"
        print(f"warpose: error: {msg}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("\nwarpose: interrupted; finished outputs are complete, rerun to do the rest", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK


def _one_line_warning(default, rep: Reporter):
    """``warnings.showwarning`` that prints warpose's own warnings as one line
    ``warpose: warning: ...`` (even with --quiet) and leaves other warnings to ``default``."""
    def show(message, category, filename, lineno, file=None, line=None):
        if isinstance(category, type) and issubclass(category, WarposeWarning):
            rep._clear()  # a progress bar's line
            print(f"warpose: warning: {one_line(message)}", file=sys.stderr, flush=True)
        else:
            default(message, category, filename, lineno, file, line)
    return show


if __name__ == "__main__":
    sys.exit(main())
