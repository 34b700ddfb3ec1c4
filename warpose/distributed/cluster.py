"""Ray itself: joining or starting an instance, how many workers of which kind, and Ray Data's
settings for the length of one job.

* :func:`connect`: no address starts a local Ray instance listening on 127.0.0.1 only, with no
  dashboard (or uses the one this process started already); ``auto`` joins the cluster running
  on this machine; ``HOST:PORT`` or ``ray://HOST:PORT`` joins that one, after a probe of the
  address that fails in seconds where nothing answers (:func:`probe_address`; Ray itself
  retries for minutes). Only an instance started here is stopped afterwards.
* :func:`plan_workers`: one worker a GPU where the cluster has GPUs (``num_gpus=1``), else one a
  CPU core (``num_cpus=1``).
* :func:`job_context`: Ray Data quiet (warpose draws the one progress bar) and kept going past a
  batch that failed every retry (the driver reports its inputs as failed, with the reason).
"""

from __future__ import annotations

import ipaddress
import logging
import os
import re
import socket
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable

from ..errors import OptionError
from ..extras import require

__all__ = ["Cluster", "DEFAULT_RETRIES", "connect", "plan_workers", "WorkerPlan", "job_context", "parse_address", "looks_like_address",
           "probe_address", "check_address", "LOCAL", "LOCAL_HOST", "PROBE_SECONDS"]

#: The address that starts a local Ray instance (also what ``--ray`` alone means).
LOCAL = "local"
#: What a local Ray instance started here listens on (every one of its servers: GCS, raylet,
#: object manager, workers, the runtime-env agent; no dashboard or metrics agent is started).
LOCAL_HOST = "127.0.0.1"
#: Seconds a Ray address gets to answer before a job gives up on it (Ray itself retries for minutes).
PROBE_SECONDS = 5.0
_ADDRESS = re.compile(r"^(ray://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.\-]+):(\d+)$")
_LOCAL_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"  # "0": Ray takes the loopback address for this node's IP
_HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"
#: Tries of a batch beyond the first (Ray's reruns of a dead worker's batch, and the driver's passes).
DEFAULT_RETRIES = 2


def _hint(text) -> str:
    return (f"--ray {text!r}: give no address (a local Ray instance), auto (the running cluster), "
            "HOST:PORT or ray://HOST:PORT")


def parse_address(text: str | None) -> str | None:
    """A Ray address as the command line takes it: None or ``local`` (start one here), ``auto``
    (the cluster running on this machine), ``HOST:PORT`` or ``ray://HOST:PORT`` (a port 1-65535).

    Raises:
        OptionError: anything else (naming what was given).
    """
    if text is None or text == LOCAL:
        return None
    t = str(text).strip()
    if t == "auto":
        return t
    m = _ADDRESS.match(t)
    if not m:
        raise OptionError(_hint(text))
    port = int(m.group(3))
    if not 1 <= port <= 65535:
        raise OptionError(f"--ray {text}: port {m.group(3)} is out of range (1-65535)")
    return t


def looks_like_address(text: str) -> bool:
    """Whether ``text`` has the shape of a Ray address (its port may still be out of range)."""
    t = str(text).strip()
    return t in (LOCAL, "auto") or bool(_ADDRESS.match(t))


def _host_port(addr: str) -> tuple[str, int]:
    m = _ADDRESS.match(addr)
    return m.group(2).strip("[]"), int(m.group(3))


def probe_address(address: str | None, timeout: float = PROBE_SECONDS) -> None:
    """Check, in at most about ``timeout`` seconds, that a Ray address answers: its TCP port
    accepts a connection and speaks HTTP/2 (gRPC, as Ray's GCS and Ray Client servers do).
    Ray's own connection retries take minutes on an address where nothing listens; this says
    so at once. None and ``local`` need no check; ``auto`` is checked where this machine names
    a running cluster (else Ray says there is none, at once).

    Raises:
        OptionError: a bad address, or nothing that answers there (naming the address and why).
    """
    addr = parse_address(address)
    if addr is None:
        return
    if addr == "auto":
        try:
            from ray._private.services import canonicalize_bootstrap_address  # where this machine's cluster is
        except ImportError:
            return
        try:
            found = canonicalize_bootstrap_address("auto")
        except Exception:  # none running: ray.init says so at once
            return
        if not found or not _ADDRESS.match(str(found)):
            return
        addr, shown = str(found), f"auto ({found})"
    else:
        shown = addr
    host, port = _host_port(addr)
    tls = os.environ.get("RAY_USE_TLS", "").strip().lower() in ("1", "true", "yes")  # speaks TLS first: connect only
    head, deadline = b"", time.monotonic() + timeout
    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            if tls:
                return
            sock.sendall(_HTTP2_PREFACE)
            while len(head) < 9:
                sock.settimeout(max(0.05, deadline - time.monotonic()))
                chunk = sock.recv(9 - len(head))
                if not chunk:
                    break
                head += chunk
    except socket.gaierror as e:
        raise OptionError(f"--ray {shown}: cannot resolve host {host!r} ({e.strerror or e})") from None
    except socket.timeout:
        raise OptionError(f"--ray {shown}: no answer from {host}:{port} within {timeout:g} s") from None
    except OSError as e:
        raise OptionError(f"--ray {shown}: cannot reach a Ray cluster there ({e.strerror or e}); start one with "
                          "`ray start --head`, or give no address for a local instance") from None
    if len(head) < 9 or head[3] != 0x04:  # an HTTP/2 server answers the preface with its SETTINGS frame
        raise OptionError(f"--ray {shown}: {host}:{port} answers, but it is no Ray cluster (no gRPC server there)")


def check_address(address: str | None) -> None:
    """:func:`probe_address`, unless this process is connected to Ray already (then the
    address is not used)."""
    parse_address(address)
    import ray

    if not ray.is_initialized():
        probe_address(address)


def _loopback(ip: str) -> bool:
    try:
        return ipaddress.ip_address(ip).is_loopback
    except ValueError:
        return False


class Connection:
    """A Ray connection for one job: :meth:`close` stops Ray only where this job started it.

    Attributes:
        started: this job started the Ray instance (a local one).
        address: the GCS address of the instance started here, else None.
    """

    def __init__(self, started: bool, address: str | None = None):
        self.started = started
        self.address = address

    def close(self):
        if self.started:
            import ray

            ray.shutdown()
            self.started = False


def _start_local(ray, num_cpus, num_gpus, quiet) -> str:
    """Start a local Ray instance whose servers listen on 127.0.0.1 only; its GCS address.

    Ray takes this machine's network address for a node's IP, and its servers listen on the
    node's IP (or every interface); only where it is told that this is no cluster does it take
    the loopback address (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, read by Ray's
    ``ray_constants`` at import and by the processes it starts). Both are set for the start and
    put back after; the node's IP is checked, and an instance that did not bind to loopback is
    stopped again."""
    old_env = os.environ.get(_LOCAL_ENV)
    try:
        import ray._private.ray_constants as constants
    except ImportError:  # another layout: the variable alone (read at import)
        constants = None
    old_flag = getattr(constants, "ENABLE_RAY_CLUSTER", None)
    os.environ[_LOCAL_ENV] = "0"
    if constants is not None and old_flag is not None:
        constants.ENABLE_RAY_CLUSTER = False
    try:
        ctx = ray.init(address="local", num_cpus=num_cpus, num_gpus=num_gpus, include_dashboard=False,
                       dashboard_host=LOCAL_HOST, _node_ip_address=LOCAL_HOST, **quiet)
    finally:
        if old_env is None:
            os.environ.pop(_LOCAL_ENV, None)
        else:
            os.environ[_LOCAL_ENV] = old_env
        if constants is not None and old_flag is not None:
            constants.ENABLE_RAY_CLUSTER = old_flag
    info = getattr(ctx, "address_info", None) or {}
    ip = str(info.get("node_ip_address") or "")
    if not _loopback(ip):
        ray.shutdown()
        raise OptionError(f"--ray: the local Ray instance would listen on {ip or 'an unknown address'}, not on "
                          f"{LOCAL_HOST} only (Ray {getattr(ray, '__version__', '?')}); start a cluster yourself "
                          "(`ray start --head` on a private network) and give its address")
    return str(info.get("gcs_address") or info.get("address") or ip)


@contextmanager
def _no_native_stderr():
    """Ray's C++ core writes its log lines to file descriptor 2 as it starts (the log level it
    read, a token it generated, connection retries): kept off the terminal while Ray starts or
    joins. Its errors come back as exceptions."""
    try:
        saved = os.dup(2)
    except OSError:  # no descriptor 2 to keep clean
        yield
        return
    sink = os.open(os.devnull, os.O_WRONLY)
    try:
        sys.stderr.flush()
        os.dup2(sink, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(sink)


def connect(address: str | None = None, *, num_cpus: int | None = None, num_gpus: int | None = None,
            log: Callable[[str], None] | None = None) -> Connection:
    """Join (or start) Ray; a running connection of this process is used as it is.

    A local instance (no address) listens on 127.0.0.1 only, with no dashboard; ``log`` gets
    one line saying where. An address is probed first (:func:`probe_address`), so that one
    where nothing answers fails in seconds.

    Raises:
        MissingExtraError: Ray is not installed.
        OptionError: a bad address, or no cluster there (naming the address).
    """
    require("ray", "distributed inference (--ray)")
    import ray

    if ray.is_initialized():
        return Connection(started=False)
    addr = parse_address(address)
    probe_address(addr)
    # Ray's C++ core logs a harmless error line for every restartable actor whose constructor
    # arguments sit in the object store (Ray Data's workers all do); a worker's real failures
    # come back as exceptions and reach the job's summary. A user's own setting is kept.
    os.environ.setdefault("RAY_BACKEND_LOG_LEVEL", "fatal")
    quiet = dict(log_to_driver=False, logging_level=logging.WARNING, configure_logging=True)
    try:
        if addr is None:
            with _no_native_stderr():
                gcs = _start_local(ray, num_cpus, num_gpus, quiet)
            if log is not None:
                log(f"warpose: note: started a local Ray instance at {gcs}, listening on {LOCAL_HOST} only "
                    "(GCS, raylet, object store, workers; no dashboard); it stops when the job ends")
            return Connection(started=True, address=gcs)
        with _no_native_stderr():
            ray.init(address=addr, **quiet)
    except ConnectionError as e:
        raise OptionError(f"--ray {addr or LOCAL}: cannot reach a Ray cluster there ({' '.join(str(e).split())}); "
                          "start one with `ray start --head`, or give no address for a local instance") from None
    except (RuntimeError, ValueError) as e:
        raise OptionError(f"--ray {addr or LOCAL}: cannot start or join Ray ({' '.join(str(e).split())})") from None
    return Connection(started=True)


@dataclass(frozen=True)
class Cluster:
    """Where a distributed job runs and how hard it tries (``--ray``, ``--device``, ``--workers``,
    ``--retries``): what :func:`~warpose.distributed.infer_dataset`, :func:`~warpose.distributed.map_items`
    and :func:`~warpose.distributed.track.track_recordings` take as ``cluster``.

    Attributes:
        address: None starts a local Ray instance listening on 127.0.0.1 only (or uses this
            process's), ``auto`` joins the cluster running here, ``HOST:PORT`` /
            ``ray://HOST:PORT`` that one (probed first: one where nothing answers fails in
            seconds).
        device: ``cuda`` (one worker a GPU) or ``cpu`` (one worker a CPU core); default cuda
            where the cluster has GPUs.
        workers: how many workers (default: every GPU, else every CPU core of the cluster).
        num_cpus: CPUs of a local Ray instance started here (default: every core).
        retries: tries of a failed batch beyond the first (Ray's and the driver's, bounded).
    """

    address: str | None = None
    device: str | None = None
    workers: int | None = None
    num_cpus: int | None = None
    retries: int = DEFAULT_RETRIES

    def check(self) -> "Cluster":
        """Itself, once its retries are 0 or more and its address answers (in seconds), before any work."""
        if int(self.retries) < 0:
            raise OptionError(f"retries {self.retries}: give 0 or more")
        check_address(self.address)
        return self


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


#: The logger by which Ray Data says it left out a block that failed (``max_errored_blocks``).
_BLOCK_ERRORS = "ray.data._internal.execution.streaming_executor_state"


class _Dropped(logging.Handler):
    """Collects why Ray Data left out blocks: one line per block, the task's own exception."""

    def __init__(self):
        super().__init__(logging.ERROR)
        self.errors: list = []

    def emit(self, record):
        e = record.exc_info[1] if record.exc_info else None
        if e is None:
            return
        cause = getattr(e, "cause", None)
        cause = cause if isinstance(cause, BaseException) else e
        msg = " ".join(str(cause).split())
        self.errors.append(f"{type(cause).__name__}: {msg}"[:600] if msg else type(cause).__name__)


@contextmanager
def job_context():
    """Ray Data's settings for one job, put back afterwards: no progress bars or execution logs
    of its own, and a batch that failed every retry leaves out its rows instead of stopping the
    whole job. Yields a list that gets one line per block left out (why it failed), so that a
    dataset whose reads failed is not taken for an empty one."""
    import ray.data

    ctx = ray.data.DataContext.get_current()
    names = ("enable_progress_bars", "enable_operator_progress_bars", "max_errored_blocks")
    old = {k: getattr(ctx, k) for k in names}
    loggers = [logging.getLogger(n) for n in ("ray.data", "ray.data._internal")]
    levels = [lg.level for lg in loggers]
    blocks = logging.getLogger(_BLOCK_ERRORS)
    blocks_old = (blocks.level, blocks.propagate)
    dropped = _Dropped()
    try:
        ctx.enable_progress_bars = False
        ctx.enable_operator_progress_bars = False
        ctx.max_errored_blocks = -1
        for lg in loggers:
            lg.setLevel(logging.CRITICAL)  # failures come back in the summary, with why
        blocks.setLevel(logging.ERROR)
        blocks.propagate = False  # to the summary, not the terminal
        blocks.addHandler(dropped)
        yield dropped.errors
    finally:
        for k, v in old.items():
            setattr(ctx, k, v)
        for lg, lv in zip(loggers, levels):
            lg.setLevel(lv)
        blocks.removeHandler(dropped)
        blocks.setLevel(blocks_old[0])
        blocks.propagate = blocks_old[1]
