"""Jobs: inputs to results on disk, the one pipeline behind every command that infers.

:func:`run_inputs` takes inputs (files, or in-memory clouds with a name) and yields a
:class:`JobResult` per input while it resumes (skips inputs done before), batches (16 images
at once on CUDA, as many as fit the device's memory), keeps going past a failing input, and
writes each result's files atomically, the result JSON last. ``warpose infer`` and ``warpose
demo``, :func:`warpose.paper.run_paper` and the examples run through it; so do later commands
that track a sequence or spread a job over machines.

* :mod:`.inputs`: :class:`Input`, finding, naming and loading inputs;
* :mod:`.outputs`: :class:`Outputs`, the files of a result and :func:`write_outputs`;
* :mod:`.manifest`: the run record of an output folder (``warpose-run.json``);
* :mod:`.lock`: :func:`output_lock`, one run at a time in an output folder (``.warpose.lock``);
* :mod:`.run`: :func:`run_inputs`, :class:`JobResult`, the batching and failure policy;
* :mod:`.budget`: the default budget and population of each kind of device (:func:`default_budget`,
  :func:`default_population`) and the least a search takes (:func:`check_budget`), checked before any work.
* :mod:`.track`: :func:`run_track`, the track job of ``warpose track`` (recordings into
  folders, resumable), on :class:`warpose.track.Tracker`.
"""

from .budget import (DEVICE_BUDGETS, DEVICE_HILL_CLIMB_STEPS, DEVICE_POPULATIONS, PAPER_BUDGET, budget_note, check_budget,
                     default_budget, default_hill_climb_steps, default_population, minimum_budget)
from .inputs import (
    INPUT_EXTENSIONS,
    Input,
    IntrinsicsFinder,
    Loaded,
    LoadOptions,
    expand_inputs,
    load_color,
    load_input,
    output_names,
    truth_skeleton_warnings,
)
from .lock import LOCK_FILE, FolderInUseError, output_lock
from .manifest import RUN_MANIFEST, check_manifest, run_settings, setting_differences, write_manifest
from .outputs import Outputs, output_paths, result_problem, write_outputs
from .run import DEFAULT_CUDA_BATCH, JobResult, default_batch_size, plan_batches, run_inputs, with_config
from .track import recording_folders, run_track

__all__ = [
    "Input",
    "Loaded",
    "LoadOptions",
    "IntrinsicsFinder",
    "Outputs",
    "JobResult",
    "run_inputs",
    "run_track",
    "recording_folders",
    "write_outputs",
    "output_paths",
    "expand_inputs",
    "output_names",
    "load_input",
    "load_color",
    "truth_skeleton_warnings",
    "default_batch_size",
    "plan_batches",
    "with_config",
    "run_settings",
    "check_manifest",
    "write_manifest",
    "setting_differences",
    "result_problem",
    "output_lock",
    "FolderInUseError",
    "LOCK_FILE",
    "RUN_MANIFEST",
    "INPUT_EXTENSIONS",
    "DEFAULT_CUDA_BATCH",
    "DEVICE_BUDGETS",
    "DEVICE_POPULATIONS",
    "DEVICE_HILL_CLIMB_STEPS",
    "default_hill_climb_steps",
    "PAPER_BUDGET",
    "default_budget",
    "default_population",
    "budget_note",
    "minimum_budget",
    "check_budget",
]
