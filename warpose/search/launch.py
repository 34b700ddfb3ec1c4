"""Launch policy: how the search's launches reach the device.

* CUDA: blocks of ``block_dim`` threads for the block kernels, and CUDA graphs. A sequence
  of launches (one generation of a given kind and buffer parity) runs eagerly the first
  time (which loads the modules), is captured the second time and replayed after that
  without synchronising: the host does not read the device inside the search.
* CPU: Warp runs a launch on one core and releases the GIL, so the hill-climb (nearly all
  the work) is cut by rows into one launch per core, each on its own compiled copy of the
  kernel (Warp's CPU tiles keep their storage in a module-wide variable).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import warp as wp

__all__ = ["LaunchPolicy", "cpu_threads", "launch_threads", "DEFAULT_BLOCK_DIM"]

DEFAULT_BLOCK_DIM = 32  # threads per block of the hill-climb and the predictor scoring on CUDA (one warp; SearchConfig.block_dim's default)
_POOLS: dict = {}


def cpu_threads() -> int:
    """Threads for CPU launches: ``WARPOSE_CPU_THREADS`` or the cores this process may use."""
    env = os.environ.get("WARPOSE_CPU_THREADS")
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            pass
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def launch_threads(device) -> int:
    """CPU launches in parallel on ``device``: :func:`cpu_threads` on the CPU, 1 on CUDA (the
    default of :attr:`LaunchPolicy.threads`, and of the per-thread counters
    :func:`warpose.search.state.make_state` allocates)."""
    return cpu_threads() if wp.get_device(device).is_cpu else 1


def _pool(n: int) -> ThreadPoolExecutor:
    if n not in _POOLS:
        _POOLS[n] = ThreadPoolExecutor(max_workers=n, thread_name_prefix="warpose-cpu")
    return _POOLS[n]


class LaunchPolicy:
    """Where and how launches run.

    Attributes:
        device: the Warp device.
        block_dim: threads per block of the hill-climb and the predictor scoring on CUDA
            (default 32: one warp; Warp's CPU runs a block as one thread). It changes the
            order of a block's sums, so a CUDA search's fitness in the last bits.
        refine_block_dim: threads per block of the elite's polish on the whole cloud.
        max_registers: register cap of the hill-climb on CUDA (``WARPOSE_MAX_REGISTERS``, 0: none).
        threads: CPU launches in parallel (1 on CUDA).
        wide_local: the local search's step as six launches each as wide as its work
            (``kernels.gauss_newton.gn_begin`` .. ``gn_accept``: a thread a row, a (row, point)
            or a (row, dof); the GPU's), or else one thread a row for the whole call
            (``gn_rows``: the CPU's, where a core runs a row's loop); the same results.
        use_graphs: capture and replay CUDA graphs (default on; the same results either way).

    The settings come from the arguments alone: ``block_dim`` from the search's configuration
    (:attr:`SearchConfig.block_dim`, which :class:`~warpose.search.run.Search` checks against
    its policy's), ``use_graphs`` from the environment's ``WARPOSE_GRAPHS`` read at the edge, by
    :func:`warpose.api.launch_settings` (the door's searches, the CLI's and ``warpose bench``),
    never here.
    """

    def __init__(self, device, *, block_dim: int | None = None, use_graphs: bool | None = None):
        self.device = wp.get_device(device)
        self.block_dim = int(block_dim or DEFAULT_BLOCK_DIM)
        self.refine_block_dim = 256
        self.max_registers = int(os.environ.get("WARPOSE_MAX_REGISTERS", 0)) if self.device.is_cuda else 0
        self.threads = launch_threads(self.device)
        self.wide_local = bool(self.device.is_cuda)
        self.use_graphs = (True if use_graphs is None else bool(use_graphs)) and self.device.is_cuda
        self._graphs: dict = {}
        self._seen: set = set()

    def split_rows(self, rows: int) -> list[tuple[int, int]]:
        """Row ranges of one launch each: one per CPU thread when there are enough rows."""
        n = self.threads if rows >= 8 * self.threads else 1
        cuts = [rows * k // n for k in range(n + 1)]
        return [(cuts[k], cuts[k + 1]) for k in range(n) if cuts[k + 1] > cuts[k]]

    def parallel(self, fns: list) -> None:
        """Run the callables, in CPU threads when there are several."""
        if len(fns) == 1:
            fns[0]()
        else:
            for f in _pool(len(fns)).map(lambda fn: fn(), fns):
                pass

    def run(self, key, fn) -> bool:
        """Run ``fn`` (a function that only launches, whatever Python state it changes it
        changes the same way every time): eagerly, or through a CUDA graph captured for
        ``key`` (the kind of generation and the buffer parity). Returns whether ``fn`` itself
        ran (False: a graph was replayed). ``fn`` must leave the host's objects as they are
        (:func:`warpose.search.step.step` does: its caller swaps the buffers), or a replay
        would differ from a run."""
        if not self.use_graphs:
            fn()
            return True
        graph = self._graphs.get(key)
        if graph is not None:
            wp.capture_launch(graph)
            return False
        if key not in self._seen:  # first time: eagerly, which loads the modules
            self._seen.add(key)
            fn()
            return True
        with wp.ScopedCapture(device=self.device) as cap:
            fn()
        self._graphs[key] = cap.graph
        wp.capture_launch(cap.graph)
        return True
