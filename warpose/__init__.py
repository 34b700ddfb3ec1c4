"""warpose: training-free pose inference of any kinematic skeleton from one depth image.

The method is "Co-evolutionary Predictors for Kinematic Pose Inference from RGBD Images":
capsule skeletons, the heavy-tailed fitness of Eq. 1, a genetic algorithm with age-fitness
Pareto selection and hill-climbing, and co-evolved point-subset predictors. Device code
lives in :mod:`warpose.kernels`: the repository's top-level ``kernels/`` folder, which
``warpose/kernels`` links to (a symbolic link in the source tree, so a checkout imports it as
any package; the wheel holds the files themselves). docs/architecture.md draws the layers.
"""

from __future__ import annotations

__version__ = "0.1.0"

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


def __getattr__(name):
    """The package's face, lazily (PEP 562): ``import warpose.io`` (or ``warpose.metrics``) must
    not start Warp, so ``warpose.infer`` and friends load their modules on first use. The one
    place warpose imports its own modules inside a function."""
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
