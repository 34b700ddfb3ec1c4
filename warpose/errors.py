"""Errors raised by warpose: one base type so callers can catch everything warpose refuses."""

import sys
from pathlib import Path

__all__ = ["WarposeError", "SkeletonError", "InputError", "DeviceError", "OptionError", "WarposeWarning", "run_script"]


class WarposeError(Exception):
    """Base class of every error warpose raises on purpose (bad input, bad option, no device)."""


class SkeletonError(WarposeError):
    """A skeleton file or preset is invalid; the message names the link and the rule broken."""


class InputError(WarposeError):
    """An input (depth image, point cloud, intrinsics, result file) is missing, corrupt or unusable."""


class DeviceError(WarposeError):
    """The requested compute device does not exist or cannot be used."""


class OptionError(WarposeError):
    """An option or argument is out of its allowed range."""


class WarposeWarning(UserWarning):
    """Something warpose went on with but the user should know (the command line prints it as
    one line, ``warpose: warning: ...``); e.g. a model's mesh file outside the model's folder."""


def run_script(main, argv=None) -> None:
    """Run a script's ``main(argv)`` (the benchmarks'): what warpose refuses (a
    :class:`WarposeError`: an unknown skeleton, a bad option) becomes one line on stderr,
    ``NAME: error: message``, and exit status 2, as argparse does for a bad argument, instead of
    a traceback; Ctrl-C one line and status 130; ``main``'s own return value is the exit status."""
    try:
        rc = main() if argv is None else main(argv)
    except WarposeError as e:
        print(f"{Path(sys.argv[0]).name}: error: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print(f"{Path(sys.argv[0]).name}: interrupted", file=sys.stderr)
        sys.exit(130)
    sys.exit(rc if isinstance(rc, int) else 0)
