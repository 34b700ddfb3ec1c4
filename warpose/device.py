"""Warp's runtime as warpose uses it: configuration, start-up and device names.

Everything that touches Warp's global settings lives here, so that importing a warpose module
never changes them as a side effect:

* :func:`configure_warp` sets Warp quiet (log level WARNING: no banner, no per-module load
  messages) and pins the kernel cache to the user's cache folder, once, before Warp starts.
* :func:`init_warp` starts Warp without its native "Could not find or load the NVIDIA CUDA
  driver" note on stderr (warpose reports the device it runs on itself, and asking for CUDA
  where there is none is a one-line :class:`~warpose.errors.DeviceError`).
* :func:`resolve_device` turns ``cpu``, ``cuda``, ``cuda:N`` or ``None`` into a Warp device;
  every entry point that starts Warp goes through it or :func:`init_warp`, so Warp's
  configuration is set explicitly, once, at device resolution.

The kernel cache: ``$WARP_CACHE_PATH`` when set (Warp's own variable), else the folder a caller
set in ``warp.config.kernel_cache_dir`` before Warp started, else the user's cache folder
(``~/.cache/warp`` on Linux, ``$XDG_CACHE_HOME/warp`` where that is set); Warp adds a
sub-folder per Warp version (:func:`kernel_cache_dir`). Which of warpose's modules a run would
compile, and compiling them up front, is :mod:`warpose.kernel_cache`'s.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from pathlib import Path

import warp as wp

from .errors import DeviceError

__all__ = ["configure_warp", "init_warp", "resolve_device", "device_kind", "kernel_cache_dir"]

_CUDA_DRIVER_NOTE = "Could not find or load the NVIDIA CUDA driver"

_lock = threading.Lock()
_configured = False
_started = False


def _warp_started() -> bool:
    """Whether Warp's runtime exists already (someone called ``wp.init`` or launched)."""
    try:
        from warp._src import context

        return getattr(context, "runtime", None) is not None
    except ImportError:  # an older layout: assume started, so nothing is changed under it
        return True


def _default_cache_base() -> str:
    """The user's cache folder for Warp, without the version sub-folder Warp adds."""
    try:
        from warp._src.thirdparty import appdirs

        return appdirs.user_cache_dir(appname="warp", appauthor="NVIDIA")
    except ImportError:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        return os.path.join(base, "warp")


def configure_warp() -> None:
    """Set Warp's global options the way warpose runs it (once; before Warp starts where possible).

    * log level WARNING (``warp.config.quiet`` too, for Warp releases that still have it): no
      start-up banner, no "Module ... load ... (compiled)" lines; Warp's warnings still show.
    * the kernel cache folder: left to ``$WARP_CACHE_PATH`` when that is set, or to a folder
      the caller put in ``warp.config.kernel_cache_dir``; otherwise set explicitly to the user's
      cache folder (:func:`kernel_cache_dir`), so every warpose process, whatever started
      Warp first, compiles into and reads from the same place.
    """
    global _configured
    with _lock:
        if _configured:
            return
        if hasattr(wp.config, "quiet"):
            wp.config.quiet = True
        log_warning = getattr(wp, "LOG_WARNING", None)
        if log_warning is not None and getattr(wp.config, "log_level", 0) < log_warning:
            wp.config.log_level = log_warning
        if not _warp_started() and not os.environ.get("WARP_CACHE_PATH") and not wp.config.kernel_cache_dir:
            wp.config.kernel_cache_dir = _default_cache_base()
        _configured = True


def init_warp() -> None:
    """:func:`configure_warp`, then start Warp with its "no CUDA driver" note filtered out of
    stderr (the note is printed by Warp's native library, on file descriptor 2); anything
    else Warp prints while it starts is passed on. Safe to call any number of times."""
    global _started
    configure_warp()
    if _started:
        return
    if _warp_started():
        _started = True
        return
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no real stderr (embedded): let Warp print what it prints
        wp.init()
        _started = True
        return

    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            for line in tmp.read().decode("utf-8", "replace").splitlines():
                if line.strip() and _CUDA_DRIVER_NOTE not in line:
                    print(line, file=sys.stderr)
    _started = True


def kernel_cache_dir() -> Path:
    """The folder Warp compiles kernels into and loads them from (with its version sub-folder)."""
    init_warp()
    return Path(wp.config.kernel_cache_dir)


def resolve_device(device: str | None = None):
    """The Warp device for a name (``cpu``, ``cuda``, ``cuda:N``) or Warp's preferred device.

    Starts Warp (configured by :func:`configure_warp`) on the first call.

    Raises:
        DeviceError: unknown device, or CUDA asked for where none exists.
    """
    init_warp()
    if device is None:
        return wp.get_preferred_device()  # an empty name is no device: refused below
    name = str(device)
    if name.startswith("cuda"):
        if not wp.is_cuda_available():
            raise DeviceError(f"device {name!r}: no CUDA device is available here; use --device cpu (or device='cpu')")
        if name != "cuda":
            try:
                ordinal = int(name.split(":", 1)[1])
            except (IndexError, ValueError):
                raise DeviceError(f"unknown device {name!r}: use 'cpu', 'cuda' or 'cuda:N'") from None
            if ordinal >= wp.get_cuda_device_count():
                raise DeviceError(
                    f"device {name!r}: only {wp.get_cuda_device_count()} CUDA device(s) here "
                    f"(cuda:0 to cuda:{wp.get_cuda_device_count() - 1}); or use --device cpu"
                )
    elif name != "cpu":
        raise DeviceError(f"unknown device {name!r}: use 'cpu', 'cuda' or 'cuda:N'")
    return wp.get_device(name)


def device_kind(device) -> str:
    """``cuda`` or ``cpu`` for a Warp device or a device name (None or an empty name: Warp's
    preferred device): the kind that the device-sized defaults (budgets, populations, the
    tracker's full searches) are looked up by."""
    if device is None or isinstance(device, str) and device == "":
        device = resolve_device(None)
    cuda = getattr(device, "is_cuda", None)
    return "cuda" if (cuda if cuda is not None else str(device).startswith("cuda")) else "cpu"
