"""What a distributed job reports: its records, the progress bar, the per-worker throughput table.

A job's records are :class:`warpose.jobs.JobResult` objects, as ``warpose infer``'s are (one
record type, reported by the same code in :mod:`warpose.cli.infer`), with the fields Ray adds
(``worker``, ``tries``; :func:`~warpose.distributed.map_items`' ``value``) set. The summary
(:class:`JobSummary`) holds them in input order beside :class:`WorkerStats` of each worker;
:class:`Progress` is the state of a running job for a progress bar.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..jobs import JobResult
from .cluster import WorkerPlan

__all__ = ["JobSummary", "WorkerStats", "Progress", "record_dict"]


@dataclass
class WorkerStats:
    """Throughput of one worker over a job.

    Attributes:
        worker: host, process and GPU of the worker; ``device`` its Warp device.
        items: inputs it searched (done or failed in the search); ``batches`` how many batches.
        busy: seconds it spent in its batches [s].
    """

    worker: str
    device: str
    items: int = 0
    batches: int = 0
    busy: float = 0.0

    @property
    def items_per_second(self) -> float:
        return self.items / self.busy if self.busy > 0 else 0.0


@dataclass
class Progress:
    """The state of a running job, for a progress bar.

    Attributes:
        done, skipped, failed: inputs so far; ``total`` all of them (None: a user's dataset).
        seconds: since the work began [s]; ``workers`` {worker: items it finished}.
    """

    done: int
    skipped: int
    failed: int
    total: int | None
    seconds: float
    workers: dict

    @property
    def finished(self) -> int:
        return self.done + self.skipped + self.failed

    @property
    def rate(self) -> float:
        """Inputs searched per second (skipped ones not counted)."""
        return self.done / self.seconds if self.seconds > 0 else 0.0

    def line(self, width: int = 24, what: str = "items") -> str:
        """One line: items done (after a bar of ``width`` characters, none for 0), items per
        second, and each worker's items per second."""
        frac = (self.finished / self.total if self.total else 1.0) if self.total is not None else None
        head = f"{self.finished}/{self.total}" if self.total is not None else f"{self.finished}"
        if frac is not None and width > 0:
            fill = int(round(min(1.0, frac) * width))
            head = f"[{'#' * fill}{'.' * (width - fill)}] {head}"
        tail = f", {self.failed} failed" if self.failed else ""
        per = ", ".join(f"{w}: {n / self.seconds:.2f}/s" if self.seconds > 0 else f"{w}: 0/s"
                        for w, n in sorted(self.workers.items()))
        return f"{what} {head}{tail}, {self.rate:.2f} {what}/s" + (f" ({per})" if per else "")


@dataclass
class JobSummary:
    """The end of a distributed job.

    Attributes:
        items: one :class:`~warpose.jobs.JobResult` an input, in input order.
        workers: one :class:`WorkerStats` a worker that ran a batch.
        seconds: wall-clock time of the work [s] (Ray's start not counted).
        plan: the workers asked for (how many, of which device).
        passes: passes over the dataset (1 unless inputs of failed batches were run again).
        out: the output folder (path or URI), or None.
        log: the workers' messages (clean-up, intrinsics notes), in the order they came.
        stage: the USD stage of every result written, or None.
    """

    items: list
    workers: list
    seconds: float
    plan: WorkerPlan | None
    passes: int = 1
    out: str | None = None
    log: list = field(default_factory=list)
    stage: str | None = None

    def _status(self, s):
        return [r for r in self.items if r.status == s]

    @property
    def done(self) -> list:
        return self._status("done")

    @property
    def skipped(self) -> list:
        return self._status("skipped")

    @property
    def failed(self) -> list:
        return self._status("failed")

    @property
    def ok(self) -> bool:
        return not self.failed

    def failures(self) -> list:
        """[(label, why)] of the failed inputs."""
        return [(r.input.label, r.error) for r in self.failed]

    def text(self) -> str:
        """What the job did, in one line, and what failed and why, one line each."""
        lines = [f"{len(self.done)} done, {len(self.skipped)} skipped (done before), {len(self.failed)} failed "
                 f"of {len(self.items)} input(s) in {self.seconds:.1f} s on {len(self.workers)} worker(s)"
                 + (f", {self.passes} passes" if self.passes > 1 else "")]
        lines += [f"failed: {why}" for _, why in self.failures()]
        return "\n".join(lines)

    def table(self) -> str:
        """The per-worker throughput table (text)."""
        head = ("worker", "device", "items", "batches", "busy s", "items/s")
        rows = [(w.worker, w.device, str(w.items), str(w.batches), f"{w.busy:.1f}", f"{w.items_per_second:.3f}")
                for w in sorted(self.workers, key=lambda w: w.worker)]
        total = sum(w.items for w in self.workers)
        rows.append(("all", "", str(total), str(sum(w.batches for w in self.workers)), f"{self.seconds:.1f}",
                     f"{total / self.seconds:.3f}" if self.seconds > 0 else "0"))
        widths = [max(len(r[i]) for r in [head] + rows) for i in range(len(head))]
        fmt = lambda r: "  ".join(c.ljust(widths[i]) if i < 2 else c.rjust(widths[i]) for i, c in enumerate(r))
        return "\n".join([fmt(head), fmt(tuple("-" * w for w in widths))] + [fmt(r) for r in rows])

    def to_dict(self) -> dict:
        return {
            "items": [record_dict(r) for r in self.items],
            "workers": [{"worker": w.worker, "device": w.device, "items": w.items, "batches": w.batches,
                         "busy_seconds": w.busy, "items_per_second": w.items_per_second} for w in self.workers],
            "seconds": self.seconds, "passes": self.passes, "out": self.out, "stage": self.stage,
            "plan": None if self.plan is None else {"workers": self.plan.workers, "device": self.plan.device},
        }


def record_dict(r: JobResult) -> dict:
    """One record as plain data: its input's name and label, status, error, outputs, the
    result's fitness, evaluations, points and seconds (None where there is no result), the
    worker, tries and notes."""
    res = r.result
    return {"name": r.input.name, "label": r.input.label, "status": r.status, "error": r.error,
            "outputs": {k: str(v) for k, v in r.outputs.items()},
            "fitness": None if res is None else res.fitness, "evals": None if res is None else res.evals,
            "points": None if res is None else res.n_points, "seconds": None if res is None else res.seconds,
            "worker": r.worker, "tries": r.tries, "notes": list(r.notes)}
