"""The run record of an output folder, ``warpose-run.json``: the settings its results were made with.

A job that records its settings (``warpose infer --out``) writes the record before its first
result and, on a rerun in the same folder, compares its settings with the recorded ones before
any work: a resume with other settings would mix results of two runs in one folder, so it is
refused naming each difference (or, with ``force``, the inputs are redone with the new ones).
The track job's record (``track-run.json``, :mod:`warpose.jobs.track`) is written and read by
the same functions (:func:`write_record`, :func:`read_settings`, :func:`setting_differences`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

from .. import __version__
from ..camera import load_intrinsics
from ..errors import InputError, OptionError
from ..io import read_json, to_json, write_atomic
from ..search.config import canonical_variant
from .outputs import Outputs

__all__ = ["RUN_MANIFEST", "RUN_FORMAT", "run_settings", "check_manifest", "write_manifest", "setting_differences",
           "write_record", "read_settings"]

RUN_MANIFEST = "warpose-run.json"  # the settings of the results in an output folder
RUN_FORMAT = "warpose-run/1"


def run_settings(skel, cfg, device, load_options, outputs=None) -> dict:
    """What decides the results of a job in an output folder and the files each result gets:
    the skeleton (name and a hash of its definition), every search setting (the time limit
    included), the kind of device, how inputs are read and cleaned, and which files each input
    gets (``outputs``, a :class:`~warpose.jobs.outputs.Outputs`; default: the default outputs).
    The USD stage of the whole job (``Outputs.stage``) is no part of it: every run writes it
    anew from all the folder's results."""
    sdef = json.dumps(skel.to_dict(), sort_keys=True)
    given = load_intrinsics(load_options.intrinsics) if load_options.intrinsics is not None else None
    search = {k: v for k, v in asdict(cfg).items() if k not in _SEARCH_KEYS}
    return {
        "skeleton": skel.name,
        "skeleton_sha256": hashlib.sha256(sdef.encode()).hexdigest(),
        "variant": canonical_variant(cfg.variant),
        "seed": int(cfg.seed),
        "budget": float(cfg.budget),
        "time_limit": None if cfg.time_limit is None else float(cfg.time_limit),
        "population": int(cfg.population),
        "hill_climb_steps": int(cfg.hill_climb_steps),
        "hypotheses": int(cfg.hypotheses),
        **search,
        "device": "cuda" if device.is_cuda else "cpu",
        "clean": load_options.clean,
        "clean_config": asdict(load_options.clean_config),
        "intrinsics": given.to_dict() if given is not None else None,
        "depth_scale": float(load_options.depth_scale),
        "outputs": list((outputs or Outputs()).kinds()),
    }


#: Search settings :func:`run_settings` records under their own names (the others follow them).
_SEARCH_KEYS = ("variant", "seed", "budget", "time_limit", "population", "hill_climb_steps", "hypotheses")
#: How a difference of a setting is named where its key would not say it.
_NAMES = {"clean_config": "clean-up", "intrinsics": "intrinsics", "skeleton_sha256": "skeleton definition"}


def _value(v) -> str:
    if v is None:
        return "none"
    if isinstance(v, list):
        return ", ".join(map(str, v)) if v else "none"
    return repr(v)


def setting_differences(recorded: dict, settings: dict) -> list[str]:
    """Each setting that differs between a folder's record and a run's, in words with the old
    and the new value (``seed 1 there, 2 now``), in key order; a setting only one side holds
    is a difference too (its value on the other side: ``not recorded``). ``settings`` is taken
    as it would be read back from JSON."""
    now = json.loads(json.dumps(settings))
    diffs = []
    for k in sorted(set(now) | set(recorded)):
        name = _NAMES.get(k, k.replace("_", "-"))
        if k not in recorded or k not in now:
            a = _value(recorded[k]) if k in recorded else "not recorded"
            b = _value(now[k]) if k in now else "not recorded"
            diffs.append(f"{name} {a} there, {b} now")
            continue
        a, b = recorded[k], now[k]
        if a == b:
            continue
        if k == "skeleton_sha256":
            diffs.append("skeleton definition differs")
        elif isinstance(a, dict) and isinstance(b, dict):
            sub = [f"{f} {_value(a.get(f))} there, {_value(b.get(f))} now" for f in sorted(set(a) | set(b))
                   if a.get(f) != b.get(f)]
            diffs.append(f"{name} " + ", ".join(sub))
        else:
            diffs.append(f"{name} {_value(a)} there, {_value(b)} now")
    return diffs


def check_manifest(out: Path, settings: dict, *, force: bool, log=None) -> bool:
    """Compare a job's settings with those recorded in ``out`` (:data:`RUN_MANIFEST`).

    Returns True when the folder's record is there and equal (nothing to write), False when it
    must be written (a new folder, or ``force``). Every setting is compared, None included (a
    run without a time limit and one with differ), and a record that lacks a setting this run
    has (an empty record, or one of an older warpose) matches nothing.

    Raises:
        OptionError: the recorded settings differ (and not ``force``), naming each difference
            with its old and new value.
        InputError: the record cannot be read or holds no settings (and not ``force``),
            naming the file.
    """
    path = Path(out) / RUN_MANIFEST
    if not path.is_file():
        return False
    try:
        recorded = read_settings(path)
    except InputError as e:
        err = e
    else:
        err = None
    if err is not None:
        if force:
            if log is not None:
                log(f"{out}: {err}; --force: replacing the run record and redoing the inputs")
            return False
        raise InputError(f"{err}; use another --out, or --force to replace the record and redo the inputs") from None
    diffs = setting_differences(recorded, settings)
    if not diffs:
        return True
    if force:
        if log is not None:
            log(f"{out}: settings differ from the folder's ({'; '.join(diffs)}); --force: redoing with the new ones")
        return False
    raise OptionError(f"{out} holds results of other settings ({'; '.join(diffs)}; recorded in {path}); use another "
                      "--out, the same settings, or --force to redo the inputs with the new ones")


def write_manifest(out: Path, settings: dict) -> Path:
    """Record ``settings`` in ``out`` (:data:`RUN_MANIFEST`), atomically."""
    return write_record(Path(out) / RUN_MANIFEST, RUN_FORMAT, settings, warpose_version=__version__)


def write_record(path: Path, fmt: str, settings: dict, **more) -> Path:
    """A run record at ``path``, atomically: ``{"format": fmt, "settings": settings, **more}``
    (:data:`RUN_MANIFEST` of a job's folder; the track job's ``track-run.json``)."""
    return write_atomic(path, to_json({"format": fmt, "settings": settings, **more}, source=str(path)))


def read_settings(path: Path, what: str = "run record", fmt: str = RUN_FORMAT) -> dict:
    """The settings a run record at ``path`` holds (:func:`write_record`'s), ``what`` naming it.

    Raises:
        InputError: the record cannot be read, is not of format ``fmt`` or holds no settings,
            naming the file.
    """
    try:
        old = read_json(path, what)
    except RecursionError:
        raise InputError(f"{path}: cannot read the folder's {what} (nested too deep)") from None
    if not isinstance(old, dict) or old.get("format") != fmt:
        raise InputError(f"{path}: not a warpose {what} (expected \"format\": \"{fmt}\")")
    recorded = old.get("settings")
    if not isinstance(recorded, dict) or not recorded:
        raise InputError(f"{path}: the {what} holds no settings, so nothing says how the folder's results were made")
    return recorded
