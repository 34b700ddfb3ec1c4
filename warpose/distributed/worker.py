"""The Ray actors of a distributed job: one per GPU (or per CPU core where there is no GPU).

* :class:`SearchWorker` is the callable class ``Dataset.map_batches`` runs: it takes a batch of
  input rows, skips those whose result is in the output folder already (a rerun, or a batch Ray
  runs again after its worker died), reads the others (copying remote files to a local staging
  folder), searches them with :func:`warpose.jobs.run_inputs` (the pipeline of ``warpose infer``:
  loading, clean-up, the memory planner, the failure policy) and writes each result's files with
  :func:`warpose.jobs.write_outputs` into the output folder (or uploads them to a remote one),
  the result file last. It returns one record (JSON) per input.
* :class:`CallWorker` runs a per-item callable (a recording through ``warpose track``) the same way.
* An exception that is not a bad input (a bug, a device gone wrong) propagates, so that Ray
  retries the batch (bounded); before it does, the worker notes why in the job's ledger, a small
  named actor, so the driver can say why a batch failed every try.

Record fields (what the driver reads back and makes a :class:`warpose.jobs.JobResult` of):
``index``, ``name``, ``label``, ``status`` (done, skipped, failed), ``error``, ``result`` (the
result file's text), ``outputs`` ({kind: path or URI}), ``notes``, ``log`` (messages of the
batch), ``clean``, ``intrinsics_from``, ``worker``, ``device``, ``batch`` (worker-local batch
id), ``batch_seconds``, ``batch_items``; a :class:`CallWorker`'s ``seconds``.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import socket
import tempfile
import time
import uuid
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath

import numpy as np

from ..device import resolve_device
from ..errors import InputError, WarposeError
from ..jobs import Input, LoadOptions, Outputs, result_problem, run_inputs, write_manifest, write_outputs
from ..jobs.manifest import RUN_MANIFEST
from ..kernel_cache import compile_kernels
from ..search.config import SearchConfig
from ..skeleton import Skeleton
from .rows import decode_input
from .storage import RESULT_SUFFIX, Fetcher, Location, is_uri, local_path

__all__ = ["WorkerSpec", "SearchWorker", "CallWorker", "note_failure", "ledger_errors", "drop_ledger", "row_key",
           "LEDGER_NAMESPACE"]

LEDGER_NAMESPACE = "warpose"


@dataclass
class WorkerSpec:
    """What every worker of a job is built with (pickled once per actor).

    Attributes:
        job: the job's id (names its ledger).
        device: ``"cuda"`` (one GPU a worker: Ray shows it as ``cuda:0``) or ``"cpu"``.
        cpu_threads: CPU launches in parallel per CPU worker (``WARPOSE_CPU_THREADS``), or None.
        skeleton, config, load, outputs: the search's settings, how inputs are read, which
            files each input gets (as :func:`warpose.jobs.run_inputs` takes them).
        out: the output folder, or None (results only come back).
        force: redo inputs whose result file exists.
        settings: the run record to write into ``out`` before the first result, or None.
        storage_options: options of the inputs' remote file systems.
        fn: :class:`CallWorker`'s callable ``fn(item, device) -> value``.
    """

    job: str
    device: str = "cpu"
    cpu_threads: int | None = None
    skeleton: Skeleton | None = None
    config: SearchConfig | None = None
    load: LoadOptions = field(default_factory=LoadOptions)
    outputs: Outputs = field(default_factory=Outputs)
    out: Location | None = None
    force: bool = False
    settings: dict | None = None
    storage_options: dict = field(default_factory=dict, repr=False)
    fn: object = field(default=None, repr=False)


def _ledger_name(job: str) -> str:
    return f"warpose-ledger-{job}"


class _Ledger:
    """Why batches failed: (names, worker, error) notes, kept by a named actor of the job."""

    def __init__(self):
        self.notes = []

    def add(self, names, worker, error):
        self.notes.append((list(names), worker, error))

    def all(self):
        return list(self.notes)


def note_failure(job: str, names, worker: str, exc: BaseException) -> None:
    """Note in the job's ledger why a batch of ``names`` failed on ``worker`` (never raises)."""
    import ray

    try:
        ledger = ray.remote(num_cpus=0)(_Ledger).options(
            name=_ledger_name(job), namespace=LEDGER_NAMESPACE, lifetime="detached", get_if_exists=True).remote()
        msg = " ".join(str(exc).split())
        ray.get(ledger.add.remote(list(names), worker, f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__),
                timeout=30)
    except Exception:  # the ledger is for the summary; the batch's own error goes on to Ray
        pass


def _ledger(job: str):
    import ray

    try:
        return ray.get_actor(_ledger_name(job), namespace=LEDGER_NAMESPACE)
    except ValueError:  # none: nothing failed
        return None


def ledger_errors(job: str) -> dict:
    """{name: [(worker, error), ...]} of the job's failed batches, in the order noted."""
    import ray

    ledger = _ledger(job)
    out: dict = {}
    if ledger is None:
        return out
    for names, worker, error in ray.get(ledger.all.remote(), timeout=60):
        for n in names:
            out.setdefault(n, []).append((worker, error))
    return out


def drop_ledger(job: str) -> None:
    import ray

    ledger = _ledger(job)
    if ledger is not None:
        ray.kill(ledger)


def row_key(row: dict) -> str:
    """What names a row's input (its outputs' name): ``name``, else the stem of ``path``, else
    ``index``; the driver and the workers key records and failures by it."""
    name = row.get("name")
    if name is not None and str(name):
        return str(name)
    path = row.get("path")
    if path:
        return PurePosixPath(str(path).rstrip("/")).stem
    return str(row.get("index"))


def _rows(batch) -> list[dict]:
    """The rows of a Ray Data batch (a dict of columns) as dicts of plain values."""
    cols = {k: list(v) for k, v in batch.items()}
    n = len(next(iter(cols.values()))) if cols else 0

    def plain(v):
        if isinstance(v, np.generic):
            return v.item()
        return v

    return [{k: plain(cols[k][i]) for k in cols} for i in range(n)]


def _columns(records: list[dict], values: list | None = None) -> dict:
    return {
        "index": np.array([int(r.get("index", -1)) for r in records], dtype=np.int64),
        "record": np.array([json.dumps(r) for r in records] or [], dtype=object),
        "value": np.array(values if values is not None else [b""] * len(records), dtype=object),
    }


class _Worker:
    """What both kinds of worker share: the device, who they are, timing and the ledger."""

    def __init__(self, spec: WorkerSpec):
        import ray

        self.spec = spec
        if spec.device == "cpu" and spec.cpu_threads and "WARPOSE_CPU_THREADS" not in os.environ:
            os.environ["WARPOSE_CPU_THREADS"] = str(int(spec.cpu_threads))
        self.device = resolve_device("cuda:0" if spec.device == "cuda" else "cpu")  # Ray shows a worker its GPU alone
        gpus = ray.get_gpu_ids() if spec.device == "cuda" else []
        self.label = f"{socket.gethostname()} pid {os.getpid()}" + (f" GPU {','.join(map(str, gpus))}" if gpus else "")
        self.calls = 0

    def __call__(self, batch) -> dict:
        self.calls += 1
        rows = _rows(batch)
        t0 = time.perf_counter()
        try:
            records, values = self.work(rows)
        except Exception as e:
            note_failure(self.spec.job, [row_key(r) for r in rows], self.label, e)
            raise
        seconds = time.perf_counter() - t0
        for r in records:
            r.update(worker=self.label, device=str(self.device), batch=f"{self.label}#{self.calls}",
                     batch_seconds=seconds, batch_items=len(rows))
        return _columns(records, values)

    def work(self, rows: list[dict]) -> tuple[list[dict], list | None]:
        raise NotImplementedError



def finished(out: Location, name: str, skeleton: Skeleton | None = None, budget: float | None = None,
             warn=None) -> bool:
    """Whether input ``name`` has a finished result in ``out``: its result file exists and, in a
    local folder, reads whole as a finite result of ``skeleton`` and ``budget``
    (:func:`warpose.jobs.result_problem`; a spoilt one is redone, with ``warn`` told why). In a
    remote folder the file's presence decides (reading every result back would cost a
    download each)."""
    if not out.exists(name + RESULT_SUFFIX):
        return False
    if out.local is None:
        return True
    why = result_problem(out.local / (name + RESULT_SUFFIX), skeleton, budget)
    if why is not None and warn is not None:
        warn(f"{why}: redone")
    return why is None


class SearchWorker(_Worker):
    """The actor that searches: ``map_batches(SearchWorker, fn_constructor_args=(spec,), ...)``.

    Subclasses may wrap :meth:`work` (a batch) or :meth:`write` (one result's files).
    """

    def __init__(self, spec: WorkerSpec):
        super().__init__(spec)
        compile_kernels(self.device, log=lambda msg: None, skeleton=spec.skeleton)  # before the first batch's clock
        self.recorded = spec.settings is None or spec.out is None

    def work(self, rows):
        spec = self.spec
        records, logs = [], []
        with tempfile.TemporaryDirectory(prefix="warpose-ray-") as tmp:
            fetcher = Fetcher(Path(tmp) / "in", spec.storage_options)
            staged, of = [], {}
            for row in rows:
                rec = {"index": int(row.get("index", -1)), "name": None, "label": None, "status": None}
                records.append(rec)
                try:
                    inp, label = self.input_of(row, fetcher)
                except WarposeError as e:
                    rec.update(name=row_key(row), status="failed",
                               label=str(row.get("label") or row.get("path") or row_key(row)),
                               error=" ".join(fetcher.unstage(str(e)).split()))
                    continue
                rec.update(name=inp.name, label=label)
                if spec.out is not None and not spec.force and finished(spec.out, inp.name, spec.skeleton,
                                                                        spec.config.budget):
                    rec.update(status="skipped", outputs={"result": spec.out.name_of(inp.name + RESULT_SUFFIX)},
                               result=spec.out.read_text(inp.name + RESULT_SUFFIX))
                    continue
                try:
                    inp = self.stage(inp, row, fetcher)
                except WarposeError as e:
                    rec.update(status="failed", error=" ".join(fetcher.unstage(str(e)).split()))
                    continue
                staged.append(inp)
                of[id(inp)] = rec
            if staged:
                for jr in run_inputs(staged, spec.skeleton, spec.config, None, force=True, batch_size=len(staged),
                                     device=self.device, load=spec.load, outputs=spec.outputs, log=logs.append):
                    rec = of[id(jr.input)]
                    if jr.status == "failed":
                        rec.update(status="failed", error=fetcher.unstage(jr.error))
                        continue
                    ld = jr.loaded
                    if isinstance(ld.extra.get("intrinsics"), dict):
                        ld.extra["intrinsics"]["from"] = fetcher.unstage(ld.extra["intrinsics"].get("from"))
                    ld.intrinsics_from = fetcher.unstage(ld.intrinsics_from)
                    outputs, text = self.write(jr, Path(tmp))
                    rec.update(status="done", result=text, outputs=outputs,
                               notes=[fetcher.unstage(n) for n in jr.notes], clean=ld.clean_report,
                               intrinsics_from=ld.intrinsics_from)
            if records:
                records[0]["log"] = [fetcher.unstage(m) for m in logs]
        return records, None

    def input_of(self, row: dict, fetcher: Fetcher) -> tuple[Input, str]:
        """The :class:`~warpose.jobs.Input` of a row and what messages call it.

        A row of :func:`warpose.distributed.infer_dataset`'s own holds the Input encoded by
        :func:`~warpose.distributed.rows.encode_input` (NPZ, no pickle); a row of a user's dataset
        holds ``input`` (a file's bytes or an array: :mod:`warpose.distributed.rows`; never a
        pickle, which fails its row), ``path`` (a local path or a URI; with ``bytes``, the
        file's contents as ``ray.data.read_binary_files`` gives them) or ``points`` (a cloud,
        (N, 3) or flat), and optionally ``name`` and ``stream``."""
        name = row.get("name")
        stream = row.get("stream")
        stream = None if stream is None or (isinstance(stream, (int, float)) and stream < 0) else int(stream)
        if row.get("input") is not None:
            index, label = int(row.get("index", -1)), row.get("label")
            what = str(label) if label else (f"the row named {name}" if name else
                                             f"row {index}" if index >= 0 else "a row without a name")
            inp = decode_input(row["input"], name=str(name) if name else None, what=what, stream=stream,
                               folder=fetcher.folder / f"row-{uuid.uuid4().hex[:12]}")
            staged = inp.path is not None and not row.get("read") and not row.get("path")
            if staged:  # a file's bytes written here: messages name the row
                fetcher.alias(inp.path, what)
            return inp, str(label) if label else (what if staged else inp.label)
        path = str(row.get("path") or "")
        if row.get("points") is not None and not path:
            if not name:
                raise InputError(f"row {row.get('index')}: an in-memory cloud needs a name column")
            pts = np.asarray(row["points"], dtype=np.float64)
            if pts.dtype == object:
                pts = np.stack([np.asarray(p, dtype=np.float64) for p in pts])
            return Input.cloud(str(name), pts.reshape(-1, 3), stream=stream), str(name)
        if not path:
            raise InputError(f"row {row.get('index')}: a row needs a path (or points and a name)")
        stem = PurePosixPath(path.rstrip("/")).stem
        return Input(name=str(name or stem), source=path, title=PurePosixPath(path).name, stream=stream), path

    def stage(self, inp: Input, row: dict, fetcher: Fetcher) -> Input:
        """The Input as this worker reads it: a local file (a remote one copied here first)."""
        read = str(row.get("read") if "read" in row else row.get("path") or "")
        if not read:
            return inp  # an in-memory cloud
        given = inp.source or (str(inp.path) if inp.path is not None else read)
        blob = row.get("bytes")
        if blob is not None:  # the file's contents came with the row
            folder = fetcher.folder / f"row{int(row.get('index', 0))}"
            folder.mkdir(parents=True, exist_ok=True)
            local = folder / PurePosixPath(read).name
            local.write_bytes(bytes(blob))
            src = local_path(read) if not is_uri(read) or read.startswith("file://") else None
            if src is not None and local.suffix.lower() == ".png" and (src.parent / "intrinsics.json").is_file():
                shutil.copyfile(src.parent / "intrinsics.json", folder / "intrinsics.json")
            fetcher.alias(local, given)
        elif is_uri(read) and not read.startswith("file://"):
            local = fetcher.fetch(read)
        else:
            local = local_path(read)
            fetcher.alias(local, given)
        return replace(inp, path=local, source=inp.source or given,
                       title=inp.title or PurePosixPath(str(given)).name)

    def write(self, jr, tmp: Path) -> tuple[dict, str]:
        """Write one done result's files (the result file last); return ({kind: path or URI}, the
        result file's text)."""
        spec = self.spec
        if spec.out is None:
            return {}, json.dumps(jr.result.to_dict())
        out = spec.out
        if out.local is not None:
            if not self.recorded:
                write_manifest(out.local, spec.settings)  # before its first result, as run_inputs does
                self.recorded = True
            write_outputs(jr, out.local, spec.outputs)
            return {k: str(p) for k, p in jr.outputs.items()}, jr.result_path.read_text()
        stage = tmp / "out"
        files = []
        if not self.recorded:
            files.append((write_manifest(_mkdir(stage), spec.settings), RUN_MANIFEST))
        write_outputs(jr, stage, spec.outputs)
        rel = {k: p.relative_to(stage).as_posix() for k, p in jr.outputs.items()}
        result_file = jr.outputs["result"]
        text = result_file.read_text()
        if "cloud" in rel:  # the result names the cloud it was inferred from: the uploaded one
            d = json.loads(text)
            d["source"] = out.name_of(rel["cloud"])
            text = json.dumps(d, indent=1)
            result_file.write_text(text)
        files += [(jr.outputs[k], rel[k]) for k in rel if k != "result"] + [(result_file, rel["result"])]
        out.upload(files)
        self.recorded = True
        return {k: out.name_of(r) for k, r in rel.items()}, text


def _mkdir(p: Path) -> Path:
    p.mkdir(parents=True, exist_ok=True)
    return p


class CallWorker(_Worker):
    """The actor that runs ``spec.fn(item, device)`` for each row (a recording through the
    tracker); a :class:`~warpose.errors.WarposeError` fails that item alone."""

    def work(self, rows):
        records, values = [], []
        for row in rows:
            item = pickle.loads(row["item"])
            rec = {"index": int(row.get("index", -1)), "name": row_key(row), "label": row.get("label") or row_key(row)}
            t0 = time.perf_counter()
            try:
                value = self.spec.fn(item, str(self.device))
                rec.update(status="done")
                values.append(pickle.dumps(value))
            except WarposeError as e:
                rec.update(status="failed", error=" ".join(str(e).split()))
                values.append(pickle.dumps(None))
            rec["seconds"] = time.perf_counter() - t0
            records.append(rec)
        return records, values
