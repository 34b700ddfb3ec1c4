"""The run record of an output folder, ``warpose-run.json``: the settings its results were made with.

A job that records its settings (``warpose infer --out``) writes the record before its first
result and, on a rerun in the same folder, compares its settings with the recorded ones before
any work: a resume with other settings would mix results of two runs in one folder, so it is
refused naming each difference (or, with ``force``, the inputs are redone with the new ones).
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

__all__ = ["RUN_MANIFEST", "RUN_FORMAT", "run_settings", "check_manifest", "write_manifest"]

RUN_MANIFEST = "warpose-run.json"  # the settings of the results in an output folder
RUN_FORMAT = "warpose-run/1"


def run_settings(skel, cfg, device, load_options) -> dict:
    """What decides the results of a job in an output folder: the skeleton (name and a hash of
    its definition), the search settings, the kind of device, how inputs are read and cleaned."""
    sdef = json.dumps(skel.to_dict(), sort_keys=True)
    given = load_intrinsics(load_options.intrinsics) if load_options.intrinsics is not None else None
    return {
        "skeleton": skel.name,
        "skeleton_sha256": hashlib.sha256(sdef.encode()).hexdigest(),
        "variant": canonical_variant(cfg.variant),
        "seed": int(cfg.seed),
        "budget": float(cfg.budget),
        "time_limit": cfg.time_limit,
        "population": int(cfg.population),
        "hill_climb_steps": int(cfg.hill_climb_steps),
        "hypotheses": int(cfg.hypotheses),
        "device": "cuda" if device.is_cuda else "cpu",
        "clean": load_options.clean,
        "clean_config": asdict(load_options.clean_config),
        "intrinsics": given.to_dict() if given is not None else None,
        "depth_scale": float(load_options.depth_scale),
    }


def check_manifest(out: Path, settings: dict, *, force: bool, log=None) -> bool:
    """Compare a job's settings with those recorded in ``out`` (:data:`RUN_MANIFEST`).

    Returns True when the folder's record is there and equal (nothing to write), False when it
    must be written (a new folder, or ``force``). Settings one side does not record (None:
    intrinsics of a run without depth images) are not compared.

    Raises:
        OptionError: the recorded settings differ (and not ``force``), naming each difference.
        InputError: the record cannot be read (and not ``force``).
    """
    path = Path(out) / RUN_MANIFEST
    if not path.is_file():
        return False
    try:
        old = read_json(path, "run record")
        recorded = old["settings"]
        if old.get("format") != RUN_FORMAT or not isinstance(recorded, dict):
            raise ValueError("not a warpose run record")
    except InputError as e:
        if force:
            return False
        raise InputError(f"{e}; --force to replace it") from None
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        if force:
            return False
        raise InputError(f"{path}: cannot read the folder's run record ({e}); --force to replace it") from None
    diffs = []
    for k in sorted(set(settings) | set(recorded)):
        a, b = recorded.get(k), settings.get(k)
        if a is None or b is None or a == b:
            continue
        if k == "clean_config":
            sub = [f"{f} {a.get(f)!r} there, {b.get(f)!r} now" for f in sorted(set(a) | set(b)) if a.get(f) != b.get(f)]
            diffs.append("clean-up " + ", ".join(sub))
        elif k == "skeleton_sha256":
            diffs.append("skeleton definition differs")
        else:
            diffs.append(f"{k.replace('_', '-')} {a!r} there, {b!r} now")
    if not diffs:
        return True
    if force:
        if log is not None:
            log(f"{out}: settings differ from the folder's ({'; '.join(diffs)}); --force: redoing with the new ones")
        return False
    raise OptionError(f"{out} holds results of other settings ({'; '.join(diffs)}); use another --out, "
                      f"the same settings, or --force to redo the inputs with the new ones")


def write_manifest(out: Path, settings: dict) -> Path:
    """Record ``settings`` in ``out`` (:data:`RUN_MANIFEST`), atomically."""
    path = Path(out) / RUN_MANIFEST
    record = {"format": RUN_FORMAT, "settings": settings, "warpose_version": __version__}
    return write_atomic(path, to_json(record, source=str(path)))
