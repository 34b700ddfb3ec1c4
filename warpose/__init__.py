"""warpose: training-free pose inference of any kinematic skeleton from one depth image.

The method is "Co-evolutionary Predictors for Kinematic Pose Inference from RGBD Images":
capsule skeletons, the heavy-tailed fitness of Eq. 1, a genetic algorithm with age-fitness
Pareto selection and hill-climbing, and co-evolved point-subset predictors. Device code
lives in :mod:`warpose.kernels` (the repository's top-level ``kernels/`` folder).
"""

from __future__ import annotations

import os as _os

__version__ = "0.1.0"

# In a source checkout (tests run in-tree, PYTHONPATH=repo), ``kernels/`` sits beside this
# package rather than inside it; an installed wheel ships it as ``warpose/kernels``.
_here = _os.path.dirname(_os.path.abspath(__file__))
if not _os.path.isdir(_os.path.join(_here, "kernels")):
    _root = _os.path.dirname(_here)
    if _os.path.isfile(_os.path.join(_root, "kernels", "__init__.py")) and _root not in __path__:
        __path__.append(_root)  # makes ``warpose.kernels`` resolve to <root>/kernels

from .errors import DeviceError, InputError, OptionError, SkeletonError, WarposeError  # noqa: E402

__all__ = [
    "__version__",
    "WarposeError",
    "SkeletonError",
    "InputError",
    "DeviceError",
    "OptionError",
    "Skeleton",
    "load_skeleton",
    "infer",
    "InferResult",
    "SearchConfig",
    "track",
    "track_batch",
]


def __getattr__(name):  # lazy: importing warpose stays cheap and pulls in Warp only when needed
    if name in ("Skeleton", "load_skeleton"):
        from . import skeleton

        return getattr(skeleton, name)
    if name in ("track", "track_batch"):  # warpose.track: the module, callable as track() (see warpose.track)
        import importlib

        mod = importlib.import_module(".track", __name__)
        return mod if name == "track" else mod.track_batch
    if name in ("infer", "InferResult", "SearchConfig", "infer_batch"):
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'warpose' has no attribute {name!r}")
