"""Many inputs to results on disk: :func:`run_inputs`, one pipeline for every command.

The pipeline, in order:

1. **Before any work**: the search settings are validated (a budget too small for any cloud is
   refused: :func:`~warpose.jobs.budget.check_budget`), the output folder is checked (a
   search whose results cannot be written is lost), and the folder's run record
   (:mod:`.manifest`) is compared with this job's settings when the job records them.
   Before all of it the folder is locked (:mod:`.lock`): a second run writing into a folder
   that a running one holds is refused, naming the holder's PID, and writes nothing.
2. **Resume**: an input whose result file exists already, is a finished result (it reads
   whole, its numbers are finite, it fits the skeleton and the budget:
   :func:`~warpose.jobs.outputs.result_problem`) and that ``resume`` accepts is skipped unless
   ``force``; a result file that is not a finished one is redone, with a warning naming it.
   Skipped inputs are reported first, before any search.
3. **Batching**: the other inputs are taken ``batch_size`` at a time (default
   :func:`default_batch_size`: 16 on CUDA, 1 on the CPU), loaded, and each batch goes through
   the search's one door, :func:`warpose.api.search_chunks`, which plans the device's memory
   once (:func:`warpose.memory.plan_search`) and searches each chunk that fits along the
   kernels' batch axis. Results do not depend on the batch an image is searched in.
4. **Failure policy**: an input that cannot be loaded, is not a cloud the search takes or is
   too large for the device (these first, before the batch's searches), or whose search fails
   is reported as failed (one line naming it) and the others go on; a file that cannot be
   written (a full disk) stops the job.
5. **Outputs** (:mod:`.outputs`): each result's files, written atomically, the result JSON last;
   then, when asked, one USD stage of every result.

:func:`run_inputs` yields one :class:`JobResult` per input: skipped ones first, then the others
in input order (a batch's inputs that fail to load before that batch's results).

Extension points: an input is anything :class:`~warpose.jobs.inputs.Input` holds (a file, or an
in-memory cloud with a name, an initial population, a random stream); a job over another kind of
input (the frames of a recording) makes Inputs and calls :func:`run_inputs`, or runs its own
search and calls :func:`write_outputs` with :class:`JobResult` objects. A job spread over
machines (Ray) splits its inputs, runs :func:`run_inputs` on each part with the same ``out``
and lets the resume rule skip what another part finished; :func:`plan_batches` is the cut.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from ..api import search_chunks
from ..device import resolve_device
from ..errors import WarposeError
from ..io import check_output_folder
from ..result import InferResult
from ..search.config import SearchConfig
from ..skeleton import Skeleton, load_skeleton
from ..usd import export_results
from .budget import check_budget
from .inputs import Input, IntrinsicsFinder, Loaded, LoadOptions, clean_summary, cloud_scale_warning, load_input
from .lock import output_lock
from .manifest import check_manifest, write_manifest
from .outputs import Outputs, output_paths, result_problem, write_outputs

__all__ = ["JobResult", "run_inputs", "default_batch_size", "plan_batches", "with_config", "DEFAULT_CUDA_BATCH"]

#: Images searched at once on a CUDA device when the job does not say (1 on the CPU).
DEFAULT_CUDA_BATCH = 16


@dataclass
class JobResult:
    """What a job did with one input.

    Attributes:
        input: the :class:`~warpose.jobs.inputs.Input`.
        status: ``"done"`` (searched, its files written), ``"skipped"`` (its result file was
            there already) or ``"failed"``.
        result: the :class:`~warpose.result.InferResult` (done), else None.
        loaded: what was searched (done), else None.
        outputs: ``{kind: path}`` of its files (the result file first; a skipped input: the
            result file found).
        error: why it failed, one line naming the input; ``exception`` the error itself.
        notes: files left out (a package that could not be imported).
        batch: the number of the batch it was searched in; the inputs of one batch share its
            wall-clock ``result.seconds``.
        worker, tries: where a distributed job ran it (:mod:`warpose.distributed`), who searched
            it and the passes it took (1 unless its batch was run again); None and 1 in one
            process. There ``outputs`` are strings (paths, or URIs of a remote folder) and
            ``loaded`` holds what the worker read of the input but its points.
        value: what the callable of :func:`warpose.distributed.map_items` returned for the
            item, else None.
    """

    input: Input
    status: str
    result: InferResult | None = None
    loaded: Loaded | None = None
    outputs: dict = field(default_factory=dict)
    error: str | None = None
    notes: list = field(default_factory=list)
    batch: int | None = None
    exception: WarposeError | None = field(default=None, repr=False)
    worker: str | None = None
    tries: int = 1
    value: object = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.status != "failed"

    @property
    def result_path(self) -> Path | str | None:
        return self.outputs.get("result")

    @property
    def joint_error(self) -> float | None:
        """Mean distance [m] between the result's joints and the input's true ones, when known."""
        truth = self.input.truth_joints
        if truth is None or self.result is None:
            return None
        return float(np.mean(np.linalg.norm(self.result.joint_positions - truth, axis=1)))

    @property
    def title(self) -> str:
        """The picture's title: the input's title (its file name, else its name), and the joint
        error where the truth is known."""
        inp = self.input
        t = inp.title or (inp.path.name if inp.path is not None else inp.name)
        err = self.joint_error
        return t if err is None else f"{t}: joint error {err:.3f} m"

    def output_names(self, out, outputs: Outputs | None = None) -> dict:
        """``{kind: path}`` of the files this input gets in ``out``."""
        return output_paths(self.input.name, out, outputs)


def default_batch_size(device) -> int:
    """Images searched at once by default: :data:`DEFAULT_CUDA_BATCH` on CUDA, 1 on the CPU
    (where a batch only queues)."""
    return DEFAULT_CUDA_BATCH if getattr(device, "is_cuda", False) else 1


def plan_batches(n: int, batch_size: int) -> list[tuple[int, int]]:
    """Consecutive (start, stop) batches of ``batch_size`` over ``n`` inputs."""
    return [(s, min(n, s + batch_size)) for s in range(0, n, batch_size)]


def _one_line(msg) -> str:
    return " ".join(str(msg).split())


def run_inputs(inputs, skeleton, config: SearchConfig, out, *, force: bool = False, batch_size: int | None = None,
               device=None, load: LoadOptions | None = None, outputs: Outputs | None = None,
               settings: dict | None = None, resume: Callable[[Path], bool] | None = None,
               log: Callable[[str], None] | None = None,
               progress: Callable[[str, float, float], None] | None = None,
               writing: Callable[["JobResult"], None] | None = None) -> Iterator[JobResult]:
    """Infer every input and write its outputs; yield one :class:`JobResult` per input.

    Args:
        inputs: :class:`~warpose.jobs.inputs.Input` objects (or paths, taken as file inputs
            named after their stems).
        skeleton: a :class:`~warpose.skeleton.Skeleton` (or anything ``load_skeleton`` takes).
        config: the whole search's settings (validated here, before any work).
        out: the output folder, or None to write nothing (results in memory only).
        force: redo inputs whose result file exists, and a folder whose run record differs.
        batch_size: images searched at once (default :func:`default_batch_size`).
        device: a Warp device or its name (default: Warp's preferred device).
        load: how files are read (:class:`~warpose.jobs.inputs.LoadOptions`).
        outputs: which files to write (:class:`~warpose.jobs.outputs.Outputs`).
        settings: the run record to keep in ``out`` (:func:`~warpose.jobs.manifest.run_settings`),
            or None for none.
        resume: whether an existing result file counts as done, beside its being a finished
            result of this skeleton and budget (default: that alone).
        log: callable(str) for notes and warnings as they happen (skips, clean-up, intrinsics).
        progress: callable(label, evaluations done, budget) during each search.
        writing: callable(JobResult) just before a searched input's files are written (a
            command says so: drawing the picture takes a moment).

    Raises:
        FolderInUseError: another process runs in ``out`` (before any work, nothing written).
        WarposeError: a bad setting or output folder (before any work), or a file that cannot
            be written. A bad input is no error: its JobResult says ``failed``.
    """
    skel = load_skeleton(skeleton) if not isinstance(skeleton, Skeleton) else skeleton
    cfg = config.validate()
    check_budget(skel, cfg)  # a budget no cloud could be searched with, before any input is read
    device = resolve_device(device) if device is None or isinstance(device, str) else device
    if out is None:
        yield from _run(inputs, skel, cfg, None, force, batch_size, device, load, outputs, settings, resume, log,
                        progress, writing)
        return
    out = Path(out)
    check_output_folder(out)  # before any work: a search whose results cannot be written is lost
    with output_lock(out):  # one run a folder: before the run record and the results are read
        yield from _run(inputs, skel, cfg, out, force, batch_size, device, load, outputs, settings, resume, log,
                        progress, writing)


def _run(inputs, skel: Skeleton, cfg: SearchConfig, out, force, batch_size, device, load, outputs, settings, resume,
         log, progress, writing=None) -> Iterator[JobResult]:
    load = load or LoadOptions()
    outputs = outputs or Outputs()
    say = log or (lambda msg: None)
    items = [x if isinstance(x, Input) else Input.file(x) for x in inputs]
    intrinsics = IntrinsicsFinder(load.intrinsics, log=say)
    recorded = False
    if out is not None and settings is not None:
        recorded = check_manifest(out, settings, force=force, log=say)

    todo, stage = [], []
    for inp in items:
        if inp.error is not None:
            yield JobResult(inp, "failed", error=_one_line(f"{inp.label}: {inp.error}"))
            continue
        target = output_paths(inp.name, out)["result"] if out is not None else None
        if target is not None and not force and target.exists():
            problem = result_problem(target, skel, cfg.budget)
            if problem is None and (resume is None or resume(target)):
                say(f"{inp.label}: already done ({target}); --force to redo")
                stage.append(target)
                yield JobResult(inp, "skipped", outputs={"result": target})
                continue
            if problem is not None:
                say(f"warpose: warning: {_one_line(problem)}: not a finished result; redoing {inp.label}")
        todo.append(inp)

    bs = int(batch_size or default_batch_size(device))
    for number, (start, stop) in enumerate(plan_batches(len(todo), bs)):
        batch = todo[start:stop]
        label = f"images {start + 1}-{stop} of {len(todo)}"
        loaded = []
        for inp in batch:
            try:
                ld = load_input(inp, load, intrinsics)
            except WarposeError as e:
                yield _failed(inp, e)
                continue
            if ld.clean_report is not None:
                say(f"{inp.label}: {clean_summary(ld.clean_report)}")
            warning = cloud_scale_warning(ld.points, skel, inp.label)
            if warning is not None:
                say(warning)
            loaded.append((inp, ld))
        if not loaded:
            continue
        chunks = search_chunks(skel, [ld.points for _, ld in loaded], cfg, device, isolate=True,
                               sources=[inp.label for inp, _ in loaded], initial=_initial(loaded),
                               streams=_streams(loaded),
                               progress=None if progress is None else
                               (lambda e, total: progress(label, float(np.min(e)), total)))
        for chunk in chunks:  # the door's memory plan: an image too large for the device fails alone, first
            part = [loaded[i] for i in chunk.indices]
            if chunk.error is not None:
                for inp, _ in part:
                    yield _failed(inp, chunk.error, batch=None if chunk.refused else number)
                continue
            if out is not None and settings is not None and not recorded:
                write_manifest(out, settings)  # only once there is something to write
                recorded = True
            for (inp, ld), found in zip(part, chunk.found):
                r = found.result
                r.source = inp.source if inp.path is None else (inp.source or str(inp.path))
                jr = JobResult(inp, "done", result=r, loaded=ld, batch=number)
                if out is not None:
                    if writing is not None:
                        writing(jr)
                    write_outputs(jr, out, outputs)
                    stage.append(jr.result_path)
                yield jr
    if out is not None and outputs.stage and stage:
        path = export_results(stage, out / outputs.stage)
        say(f"USD stage of {len(stage)} frame(s): {path}")


def _failed(inp: Input, e, batch: int | None = None) -> JobResult:
    msg = str(e)
    error = _one_line(msg if inp.label in msg else f"{inp.label}: {msg}")
    return JobResult(inp, "failed", error=error, batch=batch, exception=e if isinstance(e, WarposeError) else None)


def _initial(chunk) -> np.ndarray | None:
    """(B, P, G) initial populations of a chunk whose inputs all have one; None if none has."""
    given = [inp.initial is not None for inp, _ in chunk]
    if not any(given):
        return None
    if not all(given):
        raise ValueError("run_inputs: give every input of a batch an initial population, or none")
    return np.stack([np.asarray(inp.initial) for inp, _ in chunk])


def _streams(chunk) -> list | None:
    if all(inp.stream is None for inp, _ in chunk):
        return None
    return [int(inp.stream or 0) for inp, _ in chunk]


def with_config(config: SearchConfig | None = None, **fields) -> SearchConfig:
    """``config`` (default :class:`~warpose.search.SearchConfig`) with ``fields`` replaced where
    given (None leaves a field as it is), validated: the one place a command's options become
    search settings, so no command repeats the defaults."""
    cfg = config or SearchConfig()
    return replace(cfg, **{k: v for k, v in fields.items() if v is not None}).validate()
