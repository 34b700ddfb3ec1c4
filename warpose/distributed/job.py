"""The driver of a distributed job: inputs to a Ray dataset, workers over it, the summary.

:func:`infer_dataset` is ``warpose infer --ray``: the inputs (paths, folders, glob patterns, URIs,
:class:`~warpose.jobs.Input` objects, or a ``ray.data.Dataset`` of rows) become rows of a Ray
dataset; ``map_batches`` runs them through :class:`~warpose.distributed.worker.SearchWorker`
actors (one a GPU, or one a CPU core where there is no GPU), each running the pipeline of
``warpose infer`` on its batches and writing each result's files into the output folder, the
result file last; the driver streams the records back for the progress bar and the summary.

The failure policy, as ``warpose infer``'s and past it:

* a bad input (missing, unreadable, empty after the clean-up) fails alone, named, with why;
* a batch whose worker raised (a bug, a device gone wrong) or died is run again, bounded:
  Ray restarts a dead actor and reruns its batch (``max_restarts``, ``max_task_retries`` =
  ``retries``), and the driver runs the inputs still missing after a pass again in a new pass
  (at most ``retries`` more), so a batch that fails every try is reported with the reason its
  workers gave (:func:`~warpose.distributed.worker.ledger_errors`), the others finished;
* a rerun skips the inputs whose result file is in the output folder (one listing of the
  folder, before any work), as ``warpose infer`` does; an input written by an earlier try of
  the same job counts as done, once.

Results equal a single-process run's for the same inputs and seed: the search's random streams
are per image, not per batch (:func:`warpose.api.infer_batch`).
"""

from __future__ import annotations

import json
import math
import os
import pickle
import tempfile
import time
import uuid
import warnings
from contextlib import ExitStack
from pathlib import Path, PurePosixPath
from typing import Callable

import numpy as np

from ..errors import InputError, OptionError, WarposeError
from ..extras import require
from ..io import loads_json
from ..jobs import (
    DEFAULT_CUDA_BATCH,
    INPUT_EXTENSIONS,
    RUN_MANIFEST,
    Input,
    IntrinsicsFinder,
    JobResult,
    Loaded,
    LoadOptions,
    Outputs,
    check_manifest,
    expand_inputs,
    output_lock,
    run_settings,
)
from ..result import InferResult
from ..search.config import SearchConfig
from ..skeleton import Skeleton, load_skeleton
from ..usd import export_results
from .cluster import DEFAULT_RETRIES, Cluster, WorkerPlan, connect, job_context, plan_workers
from .rows import encode_input
from .storage import RESULT_SUFFIX, Location, expand_remote, is_uri, local_path
from .summary import JobSummary, Progress, WorkerStats
from .worker import CallWorker, SearchWorker, WorkerSpec, drop_ledger, ledger_errors, finished, row_key

__all__ = ["infer_dataset", "map_items", "JobSummary", "WorkerStats", "Progress", "Cluster", "DEFAULT_RETRIES"]


class _Kind:
    """A device as :func:`~warpose.jobs.run_settings` reads it (only its kind)."""

    def __init__(self, kind: str):
        self.is_cuda = kind == "cuda"
        self.is_cpu = not self.is_cuda


def _stem_ext(name: str) -> tuple[str, str]:
    p = PurePosixPath(name)
    return p.stem, p.suffix.lstrip(".").lower()


def _input_rows(given, storage_options=None) -> tuple[list[dict], list[tuple[str, str]]]:
    """Rows of the inputs given (paths, folders, patterns, URIs, Inputs) in order, each file once,
    named as ``warpose infer`` names them; and (pattern, why) of those that gave no file."""
    if isinstance(given, (str, os.PathLike, Input)):
        given = [given]
    entries, missing, seen = [], [], set()
    for g in given:
        if isinstance(g, Input):
            entries.append(("input", g))
            continue
        if not isinstance(g, (str, os.PathLike)):
            raise InputError(f"{g!r}: an input must be a path, a URI or a warpose.jobs.Input")
        if is_uri(g) and not str(g).startswith("file://"):
            found, why = expand_remote(str(g), storage_options)
            if why:
                missing.append((str(g), why))
            for u in found:
                if u not in seen:
                    seen.add(u)
                    entries.append(("uri", u))
            continue
        files, miss = expand_inputs([str(local_path(g))])
        missing += [(str(g), why) for _, why in miss]
        for f in files:
            key = str(f.resolve())
            if key not in seen:
                seen.add(key)
                entries.append(("file", f))
    exts: dict[str, set] = {}  # stem -> the extensions of the inputs of that stem
    for kind, e in entries:
        if kind != "input":
            stem, ext = _stem_ext(str(e))
            exts.setdefault(stem, set()).add(ext)
    rows, used = [], {}
    for kind, e in entries:
        if kind == "input":
            inp, read = e, (str(e.path) if e.path is not None else "")
        else:
            stem, ext = _stem_ext(str(e))
            name = stem if len(exts[stem]) == 1 else f"{stem}_{ext}"  # x.ply and x.png: x_ply and x_png
            if kind == "file":
                inp, read = Input.file(e, name=name), str(e)
            else:
                inp, read = Input(name=name, source=e, title=PurePosixPath(e).name), e
        label = inp.label if kind != "uri" else e
        if inp.name in used:  # two inputs would write the same files
            missing.append((label, f"its outputs would be named {inp.name}, as those of {used[inp.name]}; "
                                   "give the two another name or run them apart"))
            continue
        used[inp.name] = label
        rows.append({"name": inp.name, "label": label, "input": encode_input(inp), "read": read})
    return rows, missing


def _check_remote_manifest(loc: Location, settings: dict, force: bool, say) -> bool:
    """:func:`~warpose.jobs.check_manifest` of a remote folder (its record read into a local copy)."""
    text = loc.read_text(RUN_MANIFEST)
    if text is None:
        return False
    with tempfile.TemporaryDirectory(prefix="warpose-manifest-") as tmp:
        Path(tmp, RUN_MANIFEST).write_text(text)
        try:
            return check_manifest(Path(tmp), settings, force=force, log=say)
        except WarposeError as e:
            raise type(e)(str(e).replace(tmp, loc.uri)) from None


def _num_blocks(n: int, batch: int, workers: int) -> int:
    return max(1, min(n, max(math.ceil(n / batch), workers)))


def infer_dataset(paths_or_dataset, skeleton="humanoid", *, config: SearchConfig | None = None, out=None,
                  cluster: Cluster | None = None, batch_size: int | None = None, load: LoadOptions | None = None,
                  outputs: Outputs | None = None, force: bool = False, storage_options: dict | None = None,
                  record_settings: bool = True, worker_cls=SearchWorker,
                  progress: Callable[[Progress], None] | None = None,
                  log: Callable[[str], None] | None = None) -> JobSummary:
    """Infer the pose of every input over a Ray cluster and write each result where ``out`` says.

    Args:
        paths_or_dataset: depth PNGs and point clouds: a path, folder, glob pattern or URI
            (``s3://bucket/frames/``), a list of them or of :class:`~warpose.jobs.Input`
            objects; or a ``ray.data.Dataset`` whose rows hold ``path`` (a path or URI; with
            ``bytes``, the file's contents, as ``ray.data.read_binary_files(...,
            include_paths=True)`` gives them), ``points`` and ``name``, or ``input`` and
            ``name`` (a depth PNG's, PLY's, PCD's, XYZ's or NPY's bytes, or an array of points:
            :mod:`warpose.distributed.rows`; a pickle there fails its row, never loaded);
            optional columns ``name`` (what the outputs are named after) and ``stream``.
        skeleton: a :class:`~warpose.skeleton.Skeleton` or anything ``load_skeleton`` takes.
        config: the search's settings (default :class:`~warpose.search.SearchConfig`).
        out: the output folder: a path, ``file:///...`` or an ``fsspec`` URI of
            :data:`~warpose.distributed.storage.OUTPUT_PROTOCOLS` (``s3://...``; not ``memory://``);
            None writes nothing (each item's result comes back in the summary, as its
            :class:`~warpose.jobs.JobResult`'s ``result``).
        cluster: where it runs and how hard it tries (:class:`~warpose.distributed.cluster.Cluster`:
            the address, the workers' device and number, a local instance's CPUs, the
            retries; default a local Ray instance, one worker a GPU or a CPU core).
        batch_size: inputs a worker searches at once (default 16 on CUDA, 1 on the CPU; each
            batch is cut to fit the device's memory by :mod:`warpose.memory`).
        load, outputs: how inputs are read and which files each gets (as ``warpose infer``).
        force: redo inputs whose result exists, and a folder whose recorded settings differ.
        storage_options: options of the remote file systems (credentials, an endpoint:
            ``{"client_kwargs": {"endpoint_url": ...}}``).
        record_settings: keep the run record (``warpose-run.json``) in ``out`` and compare it
            on a rerun, as ``warpose infer`` does.
        worker_cls: the actor class (a subclass of :class:`SearchWorker`).
        progress: callable(:class:`Progress`) as results come in.
        log: callable(str) for notes (skips, the workers' clean-up and intrinsics notes).

    Returns:
        The :class:`JobSummary`: every input's :class:`~warpose.jobs.JobResult`, as
        :func:`warpose.jobs.run_inputs` yields them, with the ``worker`` that searched it and the
        ``tries`` it took (a failed input is no exception).

    Raises:
        MissingExtraError: Ray (or the file system of a URI) is not installed.
        WarposeError: a bad setting, address or output folder, before any work.
    """
    require("ray", "distributed inference (warpose.distributed, --ray)")
    cluster = (cluster or Cluster()).check()  # an address where nothing answers fails in seconds, before any work
    skel = load_skeleton(skeleton) if not isinstance(skeleton, Skeleton) else skeleton
    cfg = (config or SearchConfig()).validate()
    load = load or LoadOptions()
    outputs = outputs or Outputs()
    if load.intrinsics is not None:
        IntrinsicsFinder(load.intrinsics)  # a bad camera fails before any work
    say = log or (lambda msg: None)
    loc = None if out is None else Location.of(out, storage_options)
    if loc is not None:
        loc.check()
    if outputs.stage and (loc is None or loc.remote):
        raise OptionError("a USD stage of every result (--usd) needs a local output folder")
    held = ExitStack()
    if loc is not None and loc.local is not None:  # one run a folder (jobs.lock): the driver holds it
        held.enter_context(output_lock(loc.local))
    with held:
        dataset = _is_dataset(paths_or_dataset)
        rows, missing = ([], []) if dataset else _input_rows(paths_or_dataset, storage_options)
        conn = connect(cluster.address, num_cpus=cluster.num_cpus, log=say)
        try:
            plan = plan_workers(cluster.device, cluster.workers, reads=dataset)
            settings = run_settings(skel, cfg, _Kind(plan.device), load, outputs) if (record_settings and loc is not None) else None
            recorded = False
            if settings is not None:
                recorded = (check_manifest(loc.local, settings, force=force, log=say) if loc.local is not None
                            else _check_remote_manifest(loc, settings, force, say))
            spec = WorkerSpec(job=uuid.uuid4().hex[:12], device=plan.device, cpu_threads=plan.cpu_threads, skeleton=skel,
                              config=cfg, load=load, outputs=outputs, out=loc, force=force,
                              settings=None if recorded else settings, storage_options=dict(storage_options or {}))
            bs = int(batch_size or (DEFAULT_CUDA_BATCH if plan.device == "cuda" else 1))
            summary = _execute(paths_or_dataset if dataset else rows, spec, plan, worker_cls, bs, int(cluster.retries),
                               missing, progress, say)
        finally:
            conn.close()
        if outputs.stage and loc is not None:
            paths = [str(r.result_path) for r in summary.items if r.status != "failed" and r.result_path]
            if paths:
                summary.stage = str(export_results(paths, loc.local / outputs.stage))
                say(f"USD stage of {len(paths)} frame(s): {summary.stage}")
        return summary


def map_items(items, fn, *, names=None, cluster: Cluster | None = None, worker_cls=CallWorker,
              progress: Callable[[Progress], None] | None = None,
              log: Callable[[str], None] | None = None) -> JobSummary:
    """Run ``fn(item, device)`` for every item over a Ray cluster, one item a batch (a recording
    through the tracker); a :class:`~warpose.errors.WarposeError` fails its item alone, a worker
    that raised or died has its item run again (bounded). Each record's ``value`` is ``fn``'s.

    ``fn`` must be picklable (a module-level function, or a class instance) and write its own
    outputs (atomically); ``names`` name the items (default ``item0``, ``item1``...); ``cluster``
    is as :func:`infer_dataset`'s; ``log`` gets notes (where a local Ray instance listens).
    """
    require("ray", "distributed runs (warpose.distributed, --ray)")
    cluster = (cluster or Cluster()).check()
    items = list(items)
    names = [str(n) for n in (names if names is not None else [f"item{i}" for i in range(len(items))])]
    if len(names) != len(items) or len(set(names)) != len(names):
        raise OptionError("map_items: give one distinct name an item")
    # the driver's own items (never a user's dataset): pickled as Ray pickles fn itself
    rows = [{"name": n, "label": n, "item": pickle.dumps(it)} for n, it in zip(names, items)]
    conn = connect(cluster.address, num_cpus=cluster.num_cpus, log=log)
    try:
        plan = plan_workers(cluster.device, cluster.workers)
        spec = WorkerSpec(job=uuid.uuid4().hex[:12], device=plan.device, cpu_threads=plan.cpu_threads, fn=fn)
        return _execute(rows, spec, plan, worker_cls, 1, int(cluster.retries), [], progress, lambda m: None)
    finally:
        conn.close()


def _is_dataset(x) -> bool:
    try:
        import ray.data
    except ImportError:
        return False
    return isinstance(x, ray.data.Dataset)


def _execute(source, spec: WorkerSpec, plan: WorkerPlan, worker_cls, batch: int, retries: int, missing, progress,
             say) -> JobSummary:
    """Passes of ``map_batches`` over the rows (or a user's dataset) until every row has a
    record or ``retries`` further passes are spent; the summary of what came back."""
    import ray
    import ray.data

    dataset = not isinstance(source, list)
    if not dataset:
        for i, row in enumerate(source):
            row["index"] = i
    loc = spec.out
    before = loc.results() if (loc is not None and not spec.force and spec.fn is None) else set()
    records: dict = {}  # key -> JobResult
    order: list = []
    stats: dict = {}
    seen_batches: set = set()
    logs: list = []
    n_missing = len(missing)
    for k, (pattern, why) in enumerate(missing):
        key = f"\0missing{k}"
        records[key] = JobResult(Input(name=pattern, error=why), "failed", error=f"{pattern}: {why}")
        order.append(key)
    pending = {}
    if not dataset:
        for row in source:
            key = row["name"]
            order.append(key)
            if row["name"] in before and "input" in row and finished(loc, row["name"], spec.skeleton,
                                                                      spec.config.budget, warn=say):
                records[key] = JobResult(record_input(row["name"], row["label"]), "skipped",
                                         outputs={"result": loc.name_of(row["name"] + RESULT_SUFFIX)})
                say(f"{row['label']}: already done ({loc.name_of(row['name'] + RESULT_SUFFIX)}); --force to redo")
            else:
                pending[key] = row
    total = None if dataset else len(source) + n_missing
    counts = {"done": 0, "skipped": sum(1 for r in records.values() if r.status == "skipped"), "failed": n_missing}
    per_worker: dict = {}
    t0 = time.perf_counter()

    def report():
        if progress is not None:
            progress(Progress(counts["done"], counts["skipped"], counts["failed"], total,
                              time.perf_counter() - t0, dict(per_worker)))

    report()
    tries: dict = {}
    passes = 0
    lost_why: dict = {}
    dropped: list = []
    try:
        with job_context() as dropped:
            first = dataset  # a user's dataset: one pass at least (its rows are known as they come)
            while first or pending:
                if passes > retries:
                    break
                if dataset and not first:
                    keep = set(pending)
                    ds = source.filter(lambda row: row_key(row) in keep)
                elif dataset:
                    ds = source
                else:
                    rows = list(pending.values())
                    ds = ray.data.from_items(rows, override_num_blocks=_num_blocks(len(rows), batch, plan.workers))
                n_workers = plan.workers if dataset else max(1, min(plan.workers, math.ceil(len(pending) / batch)))
                passes += 1
                first = False
                for key in pending:
                    tries[key] = tries.get(key, 0) + 1
                mapped = _map(ds, worker_cls, spec, batch, n_workers, retries, plan)
                try:
                    for out_batch in mapped.iter_batches(batch_size=None, batch_format="numpy"):
                        for text, value in zip(out_batch["record"], out_batch["value"]):
                            rec = json.loads(text)
                            key = _take(rec, value, records, order, pending, before, counts, tries, loc, logs, say)
                            if key is None:
                                continue
                            w = rec.get("worker")
                            if w is not None:
                                st = stats.setdefault(w, WorkerStats(worker=w, device=rec.get("device", "")))
                                if rec.get("status") in ("done", "failed") and rec.get("searched", True):
                                    st.items += 1
                                    per_worker[w] = per_worker.get(w, 0) + (rec.get("status") == "done")
                                b = rec.get("batch")
                                if b is not None and b not in seen_batches:
                                    seen_batches.add(b)
                                    st.batches += 1
                                    st.busy += float(rec.get("batch_seconds") or 0.0)
                        report()
                except (ray.exceptions.RayError, ray.exceptions.RayActorError) as e:
                    cause = _warpose_cause(e)
                    if cause is not None:
                        raise cause from None
                    why = _one_line(e)
                    for key in pending:
                        lost_why.setdefault(key, why)
                    say(f"warpose: warning: a pass over the dataset stopped ({why[:300]}); running its inputs again")
    finally:
        errors = ledger_errors(spec.job)
        drop_ledger(spec.job)
    seconds = time.perf_counter() - t0
    if dataset:
        for key in errors:  # rows of a user's dataset known only from the ledger
            if key not in records and key not in pending:
                pending[key] = {"name": key}
                order.append(key)
    for key, row in pending.items():  # a batch that failed every try
        notes = errors.get(key) or []
        why = notes[-1][1] if notes else lost_why.get(key, "its worker died on every try")
        where = f" on {notes[-1][0]}" if notes else ""
        label = row.get("label") or row.get("name") or key
        records[key] = JobResult(record_input(str(row.get("name", key)), str(label)), "failed", tries=tries.get(key, 1),
                                 error=f"{label}: failed on every try ({tries.get(key, 1)} pass(es)){where}: {why}")
        counts["failed"] += 1
    if dataset:  # blocks left out that no worker noted (its reads failed): named, not taken for no rows
        noted = {why for notes in errors.values() for _, why in notes}
        for k, why in enumerate(dict.fromkeys(dropped)):
            if not any(n and n in why for n in noted):
                key = f"\0read{k}"
                records[key] = JobResult(Input(name=f"(dataset read {k + 1})"), "failed",
                                         error=f"the dataset: a block of its rows failed and was left out ({why})")
                order.append(key)
                counts["failed"] += 1
    report()
    items = [records[k] for k in order if k in records]
    if dataset:
        items.sort(key=lambda r: r.input.name)
    return JobSummary(items=items, workers=list(stats.values()), seconds=seconds, plan=plan, passes=passes,
                      out=None if loc is None else loc.uri, log=logs)


def _map(ds, worker_cls, spec, batch, n_workers, retries, plan):
    """``ds.map_batches`` through ``n_workers`` actors of ``worker_cls``, a dead one restarted and
    its batch rerun at most ``retries`` times (Ray's own default is without end)."""
    kw = dict(fn_constructor_args=(spec,), batch_size=batch, batch_format="numpy", concurrency=n_workers,
              **plan.remote_args)
    with warnings.catch_warnings():  # Ray >= 2.61 calls max_restarts a deprecated remote argument: it still bounds
        warnings.simplefilter("ignore")
        try:
            return ds.map_batches(worker_cls, max_restarts=retries, max_task_retries=retries, **kw)
        except TypeError:  # a Ray that no longer takes them: its own (unbounded) restarts, the driver's passes
            return ds.map_batches(worker_cls, **kw)


def _take(rec, value, records, order, pending, before, counts, tries, loc, logs, say):
    """File one record that came back; the key it was filed under, or None for a duplicate."""
    for m in rec.get("log") or []:
        logs.append(m)
        say(m)
    key = rec.get("name")
    if key is None or key in records:
        return None  # a batch run twice (a retried task whose first run came back too)
    status = rec.get("status")
    if status == "skipped":
        # in the folder before the job: skipped; else an earlier try of this job wrote it: done
        status = "skipped" if key in before else "done"
        rec["searched"] = False
    inp = record_input(str(rec.get("name") or key), str(rec.get("label") or key))
    result = _result_of(rec.get("result"), inp.label) if status != "failed" else None
    loaded = None
    if status == "done":  # what the worker read of the input (its points stay there)
        loaded = Loaded(points=np.empty((0, 3)), intrinsics_from=rec.get("intrinsics_from"), clean_report=rec.get("clean"))
    r = JobResult(inp, status, result=result, loaded=loaded, outputs=rec.get("outputs") or {}, error=rec.get("error"),
                  notes=rec.get("notes") or [], worker=rec.get("worker"), tries=tries.get(key, 1),
                  value=pickle.loads(value) if value is not None and len(value) else None)
    if key not in order:
        order.append(key)
    records[key] = r
    pending.pop(key, None)
    counts[status] += 1
    return key


def record_input(name: str, label: str) -> Input:
    """The :class:`~warpose.jobs.Input` a driver's record names: the URI it was read from (an
    object store's) or its file (a label with a folder or an input's extension), else the
    input is known by its name (a cloud, a row of a user's dataset without a file)."""
    if is_uri(label) and not label.startswith("file://"):
        return Input(name=name, source=label, title=PurePosixPath(label).name)
    if label and label != name and ("/" in label or os.sep in label or Path(label).suffix.lower() in INPUT_EXTENSIONS):
        return Input(name=name, path=Path(label))
    return Input(name=name)


def _result_of(text, label: str) -> InferResult | None:
    """The result a worker sent back as its file's text (None where none came, or it does not read)."""
    if not text:
        return None
    try:
        return InferResult.from_dict(loads_json(text, f"{label}: result"), source=f"{label}: result")
    except InputError:
        return None


def _warpose_cause(e: BaseException):
    """The WarposeError a Ray error wraps (a worker's constructor refused: no such device), or None."""
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, WarposeError):
            return e
        cause = getattr(e, "cause", None)
        if isinstance(cause, WarposeError):
            return cause
        e = e.__cause__ or e.__context__ or (cause if isinstance(cause, BaseException) else None)
    return None


def _one_line(e) -> str:
    return " ".join(str(e).split())
