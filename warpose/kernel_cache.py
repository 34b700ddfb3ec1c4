"""warpose's kernels in Warp's kernel cache: which a run would compile, and compiling them up front.

* :func:`compile_kernels` compiles warpose's kernel modules for a device when the kernel cache
  lacks them, saying so before it starts (the first run takes tens of seconds on a CPU) and how
  long it took after; on every later run it finds them cached and says nothing.
* :func:`modules_to_compile` names the modules a launch would have to compile.

A module's compiled file in the cache (:func:`warpose.device.kernel_cache_dir`) is named after a
hash of its source and options (``wp_<module>_<hash>/wp_<module>_<hash>.<target>.o`` for the
CPU), which is how :func:`modules_to_compile` tells whether a run would compile. The modules
are every submodule of :mod:`warpose.kernels` that holds kernels, the search's own small
kernels (:mod:`warpose.search.step`) and the hill-climbing kernel made for a skeleton's size class.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import warp as wp

from . import kernels
from .device import kernel_cache_dir, resolve_device
from .kernels.search import hill_climb_kernel, size_class
from .search.launch import cpu_threads
from .skeleton import load_skeleton

__all__ = ["modules_to_compile", "compile_kernels", "COMPILE_NOTE", "RAY_TRACER"]

#: What a run says before it compiles the kernels; ``{about}`` is the expected time.
COMPILE_NOTE = "compiling kernels (first run only{about})"
#: The kernel module of the capsule ray tracer (:mod:`warpose.render`), which a command that
#: ray-traces its own input (``warpose demo``) compiles alone first: it then knows the cloud, and
#: can refuse a budget too small for it, before it waits for the search's kernels.
RAY_TRACER = ("warpose.kernels.raycast",)
# Measured with `warpose demo` on a cold cache (README, "First run"): all of warpose's kernel
# modules compiled at once took 7.8 s on the idle 2-core CPU of the development machine and
# 16-21 s while other jobs loaded it (about 40 s was reported with Warp 1.19). Not measured
# on a GPU, so no figure is promised there.
_ABOUT = {"cpu": ", 10 to 40 s on a CPU", "cuda": ""}


def _kernel_modules(device=None, skeleton=None) -> list:
    """Warp's Module objects of every ``warpose.kernels`` submodule that holds kernels, the
    search's own small kernels, and the hill-climbing kernel made for ``skeleton``'s size class
    (default: the humanoid's), one copy per CPU launch thread on the CPU."""
    out = []
    names = [f"{kernels.__name__}.{info.name}" for info in sorted(pkgutil.iter_modules(kernels.__path__),
                                                                     key=lambda m: m.name)]
    for name in names + ["warpose.search.step"]:
        importlib.import_module(name)
        try:
            m = wp.get_module(name)
        except Exception:  # noqa: BLE001 - a module without Warp code
            continue
        if getattr(m, "kernels", None):
            out.append(m)

    if skeleton is None:
        skeleton = load_skeleton("humanoid")
    copies = cpu_threads() if device is not None and device.is_cpu else 1
    for c in range(copies):
        out.append(hill_climb_kernel(size_class(skeleton.n_links), size_class(skeleton.n_genome), c).module)
    return out


def _launch_block_dim(module, device) -> int:
    """The block_dim variant an ordinary launch on ``device`` loads (Warp's own rule)."""
    try:
        from warp._src.context import _resolve_launch_block_dim

        return int(_resolve_launch_block_dim(device, None if device.is_cpu else module.options["block_dim"]))
    except (ImportError, AttributeError, TypeError):
        if device.is_cpu:
            return 256 if getattr(wp.config, "enable_cpu_blocks", False) else 1
        return int(module.options.get("block_dim", 256))


def _is_cached(module, device) -> bool:
    """Whether ``module``'s compiled binary and metadata for ``device`` are in the kernel cache
    (the test Warp itself makes before it compiles, in ``Module._compile``)."""
    if not getattr(wp.config, "cache_kernels", True):
        return False
    dim = _launch_block_dim(module, device)
    folder = Path(wp.config.kernel_cache_dir) / module.get_module_identifier(block_dim=dim)
    try:
        binary = folder / module._get_compile_output_name(device, block_dim=dim)
        meta = folder / module._get_meta_name(block_dim=dim)
        return binary.is_file() and meta.is_file()
    except (AttributeError, TypeError):  # Warp's private naming changed: look for any binary there
        suffixes = (".o",) if device.is_cpu else (".ptx", ".cubin")
        return folder.is_dir() and any(f.suffix in suffixes for f in folder.iterdir()) \
            and any(f.suffix == ".meta" for f in folder.iterdir())


def modules_to_compile(device, skeleton=None) -> list[str]:
    """Names of warpose's kernel modules that a launch on ``device`` would have to compile
    (not in the kernel cache, or compiled from other source or options)."""
    dev = resolve_device(device) if device is None or isinstance(device, str) else device
    return [m.name for m in _kernel_modules(dev, skeleton) if not _is_cached(m, dev) and not _loaded(m, dev)]


def _loaded(module, device) -> bool:
    """Whether this process has the module loaded for the device already (nothing to compile)."""
    try:
        dim = _launch_block_dim(module, device)
        ex = module.execs.get((device.context, dim))
        return ex is not None and ex.module_hash == module.get_module_hash(dim)
    except (AttributeError, TypeError):
        return False


def compile_kernels(device, log=None, skeleton=None, only=None) -> float | None:
    """Compile warpose's kernel modules for ``device`` where the kernel cache lacks them.

    All modules are compiled at once (in parallel, up to the CPU's cores), so the first run
    pays the wait once and no later command compiles.

    Args:
        device: a Warp device or its name.
        log: callable(str) for the two messages, before (:data:`COMPILE_NOTE`) and after
            ("compiled <n> kernel modules in <seconds> s"); ``None`` prints them on stderr.
        skeleton: the skeleton whose hill-climbing kernel to compile (default the humanoid's).
        only: names of the modules to compile (:data:`RAY_TRACER`), or None for every one.

    Returns:
        The seconds compiling took, or ``None`` when everything was cached already.
    """
    dev = resolve_device(device) if device is None or isinstance(device, str) else device
    mods = _kernel_modules(dev, skeleton)
    if only is not None:
        mods = [m for m in mods if m.name in set(only)]
    todo = [m for m in mods if not _is_cached(m, dev) and not _loaded(m, dev)]
    if not todo:
        return None
    say = log if log is not None else (lambda msg: print(f"warpose: {msg}", file=sys.stderr, flush=True))
    if only is None:
        say(COMPILE_NOTE.format(about=_ABOUT["cpu" if dev.is_cpu else "cuda"]))
    else:  # a part, before the rest: no figure for the whole
        what = "the ray tracer's kernels" if tuple(only) == RAY_TRACER else ", ".join(only)
        say(COMPILE_NOTE.replace("kernels", what, 1).format(about=""))
    t0 = time.perf_counter()
    workers = max(1, min(len(todo), os.cpu_count() or 1, 4))
    # every module to compile at once in a thread pool (cached ones just load)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        list(pool.map(lambda m: m.load(dev, _launch_block_dim(m, dev)), todo))
    seconds = time.perf_counter() - t0
    say(f"compiled {len(todo)} kernel module(s) for {dev} in {seconds:.1f} s; cached in {kernel_cache_dir()}")
    return seconds
