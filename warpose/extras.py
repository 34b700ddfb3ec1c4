"""Optional extras: the heavy integrations a plain ``pip install warpose`` leaves out.

Everything the design card names (Warp, NumPy, Open3D, usd-core, Pillow, matplotlib, viser)
is a plain dependency, so every command of the README works after ``pip install warpose``.
The extras are the genuinely optional, heavy integrations:

========  =====================================================  ==========================
extra     what needs it                                          packages
========  =====================================================  ==========================
ray       scale-out over a Ray cluster (``--ray``)              ray[data], fsspec
models    skeletons from URDF / MJCF robot models                trimesh, mujoco
video     the track video of ``warpose track`` (track.mp4)      av (PyAV, about 36 MB)
test      the test suite (browser test of ``warpose view``)      pytest, hypothesis, wheel,
                                                                 playwright
========  =====================================================  ==========================

A feature that needs one calls :func:`require` before it does any work; a missing extra is a
:class:`MissingExtraError` (a :class:`~warpose.errors.WarposeError`, so the command line prints
it as one line and exits 2) that names the ``pip install`` to run::

    from warpose.extras import require
    require("ray", "--ray")   # warpose: error: --ray needs the ray extra: pip install 'warpose[ray]' ...
"""

from __future__ import annotations

import importlib.util

from .errors import WarposeError

__all__ = ["EXTRAS", "MissingExtraError", "require", "available", "missing"]

#: extra -> the modules it must make importable (checked in this order).
EXTRAS: dict[str, tuple[str, ...]] = {
    "ray": ("ray",),
    "models": ("trimesh", "mujoco"),
    "video": ("av",),
    "test": ("pytest", "hypothesis", "wheel", "playwright"),
}


class MissingExtraError(WarposeError, ImportError):
    """A feature needs an optional extra that is not installed; the message names the pip command."""


def _importable(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a parent package missing, or a broken module entry
        return False


def missing(extra: str, modules: tuple[str, ...] | None = None) -> list[str]:
    """The modules of ``extra`` (or just ``modules`` of it) that cannot be imported here."""
    if extra not in EXTRAS:
        raise ValueError(f"unknown extra {extra!r}: one of {', '.join(EXTRAS)}")
    return [m for m in (modules or EXTRAS[extra]) if not _importable(m)]


def available(extra: str, modules: tuple[str, ...] | None = None) -> bool:
    """Whether every module of ``extra`` (or of ``modules``) can be imported."""
    return not missing(extra, modules)


def require(extra: str, feature: str | None = None, *, modules: tuple[str, ...] | None = None) -> None:
    """Raise :class:`MissingExtraError` unless the extra's modules are importable.

    Only looks the modules up (nothing is imported), so it is cheap to call first thing.

    Args:
        extra: the extra's name (a key of :data:`EXTRAS`).
        feature: what needs it, for the message (an option, a command, a file type).
        modules: only these of the extra's modules are needed (default all).
    """
    lack = missing(extra, modules)
    if lack:
        what = feature or "this feature"
        raise MissingExtraError(
            f"{what} needs the {extra} extra ({', '.join(lack)} not installed): pip install 'warpose[{extra}]'"
        )
