"""Errors raised by warpose: one base type so callers can catch everything warpose refuses."""

__all__ = ["WarposeError", "SkeletonError", "InputError", "DeviceError", "OptionError", "WarposeWarning"]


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
