"""Ray itself: joining or starting an instance, how many workers of which kind, and Ray Data's
settings for the length of one job.

* :func:`connect`: no address starts a local Ray instance (or uses the one this process started
  already); ``auto`` joins the cluster running on this machine; ``HOST:PORT`` or
  ``ray://HOST:PORT`` joins that one. Only an instance started here is stopped afterwards.
* :func:`plan_workers`: one worker a GPU where the cluster has GPUs (``num_gpus=1``), else one a
  CPU core (``num_cpus=1``).
* :func:`job_context`: Ray Data quiet (warpose draws the one progress bar) and kept going past a
  batch that failed every retry (the driver reports its inputs as failed, with the reason).
"""

from __future__ import annotations

import logging
import os
import re
from contextlib import contextmanager
from dataclasses import dataclass

from ..errors import OptionError
from ..extras import require

__all__ = ["connect", "plan_workers", "WorkerPlan", "job_context", "parse_address", "LOCAL"]

#: The address that starts a local Ray instance (also what ``--ray`` alone means).
LOCAL = "local"
_ADDRESS = re.compile(r"^(ray://)?[A-Za-z0-9_.\-\[\]:]+:\d+$")


def parse_address(text: str | None) -> str | None:
    """A Ray address as the command line takes it: None or ``local`` (start one here), ``auto``
    (the cluster running on this machine), ``HOST:PORT`` or ``ray://HOST:PORT``.

    Raises:
        OptionError: anything else (naming what was given).
    """
    if text is None or text == LOCAL:
        return None
    t = text.strip()
    if t == "auto" or _ADDRESS.match(t):
        return t
    raise OptionError(f"--ray {text!r}: give no address (a local Ray instance), auto (the running cluster), "
                      "HOST:PORT or ray://HOST:PORT")


def looks_like_address(text: str) -> bool:
    try:
        return parse_address(text) is not None or text == LOCAL
    except OptionError:
        return False


class Connection:
    """A Ray connection for one job: :meth:`close` stops Ray only where this job started it."""

    def __init__(self, started: bool):
        self.started = started

    def close(self):
        if self.started:
            import ray

            ray.shutdown()
            self.started = False


def connect(address: str | None = None, *, num_cpus: int | None = None, num_gpus: int | None = None) -> Connection:
    """Join (or start) Ray; a running connection of this process is used as it is.

    Raises:
        MissingExtraError: Ray is not installed.
        OptionError: a bad address, or no cluster there (naming the address).
    """
    require("ray", "distributed inference (--ray)")
    import ray

    if ray.is_initialized():
        return Connection(started=False)
    addr = parse_address(address)
    # Ray's C++ core logs a harmless error line for every restartable actor whose constructor
    # arguments sit in the object store (Ray Data's workers all do); a worker's real failures
    # come back as exceptions and reach the job's summary. A user's own setting is kept.
    os.environ.setdefault("RAY_BACKEND_LOG_LEVEL", "fatal")
    quiet = dict(log_to_driver=False, logging_level=logging.WARNING, configure_logging=True)
    try:
        if addr is None:
            ray.init(num_cpus=num_cpus, num_gpus=num_gpus, include_dashboard=False, **quiet)
        else:
            ray.init(address=addr, **quiet)
    except ConnectionError as e:
        raise OptionError(f"--ray {addr or LOCAL}: cannot reach a Ray cluster there ({' '.join(str(e).split())}); "
                          "start one with `ray start --head`, or give no address for a local instance") from None
    except (RuntimeError, ValueError) as e:
        raise OptionError(f"--ray {addr or LOCAL}: cannot start or join Ray ({' '.join(str(e).split())})") from None
    return Connection(started=True)


@dataclass(frozen=True)
class WorkerPlan:
    """How many workers, of which kind.

    Attributes:
        workers: actors started (each searches its own batches).
        device: ``"cuda"`` (each holds one GPU) or ``"cpu"``.
        cpu_threads: CPU launches in parallel in each CPU worker (None on GPU).
        cluster_cpus, cluster_gpus: what the cluster has.
        cpu_share: CPUs a CPU worker holds (1, or 0.5 beside the reads on a one-core cluster).
    """

    workers: int
    device: str
    cpu_threads: int | None
    cluster_cpus: int
    cluster_gpus: int
    cpu_share: float = 1.0

    @property
    def remote_args(self) -> dict:
        """``map_batches``' resources of one worker."""
        return {"num_gpus": 1} if self.device == "cuda" else {"num_cpus": self.cpu_share}


def plan_workers(device: str | None = None, workers: int | None = None, *, reads: bool = False) -> WorkerPlan:
    """One worker a GPU of the cluster (``device`` None or ``cuda``), else one a CPU core.

    ``reads``: the dataset reads its rows in Ray tasks (a user's ``ray.data.read_*``), which
    need a CPU each: CPU workers then leave one core of the cluster free for them (or, on one
    core, take half of it), else the workers would hold every core and the reads wait forever.

    Raises:
        OptionError: CUDA asked for where the cluster has no GPU, or more GPU workers than GPUs.
    """
    import ray

    res = ray.cluster_resources()
    cpus, gpus = int(res.get("CPU", 0)), int(res.get("GPU", 0))
    kind = (device or ("cuda" if gpus else "cpu")).split(":")[0]
    if kind not in ("cpu", "cuda"):
        raise OptionError(f"--device {device!r} with --ray: give cpu or cuda (each worker gets a GPU of its own)")
    if kind == "cuda":
        if gpus == 0:
            raise OptionError("--device cuda with --ray: the Ray cluster has no GPU; give --device cpu")
        n = workers or gpus
        if n > gpus:
            raise OptionError(f"--workers {n}: the Ray cluster has {gpus} GPU(s), one a worker")
        return WorkerPlan(n, "cuda", None, cpus, gpus)
    if cpus == 0:
        raise OptionError("the Ray cluster has no CPU to run workers on")
    room = cpus - 1 if reads else cpus
    n = workers or max(1, room)
    if n > max(1, room):
        raise OptionError(f"--workers {n}: the Ray cluster has {cpus} CPU(s), one a worker"
                          + (" and one for reading the dataset" if reads else ""))
    share = 0.5 if reads and room < 1 else 1
    return WorkerPlan(n, "cpu", max(1, cpus // n), cpus, gpus, share)


@contextmanager
def job_context():
    """Ray Data's settings for one job, put back afterwards: no progress bars or execution logs
    of its own, and a batch that failed every retry leaves out its rows instead of stopping the
    whole job."""
    import ray.data

    ctx = ray.data.DataContext.get_current()
    names = ("enable_progress_bars", "enable_operator_progress_bars", "max_errored_blocks")
    old = {k: getattr(ctx, k) for k in names}
    loggers = [logging.getLogger(n) for n in ("ray.data", "ray.data._internal")]
    levels = [lg.level for lg in loggers]
    try:
        ctx.enable_progress_bars = False
        ctx.enable_operator_progress_bars = False
        ctx.max_errored_blocks = -1
        for lg in loggers:
            lg.setLevel(logging.CRITICAL)  # failures come back in the summary, with why
        yield ctx
    finally:
        for k, v in old.items():
            setattr(ctx, k, v)
        for lg, lv in zip(loggers, levels):
            lg.setLevel(lv)
