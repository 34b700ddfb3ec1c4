"""The result of one inference (:class:`InferResult`) and its file format, ``warpose-result/1``.

A result file is the JSON of :meth:`InferResult.to_dict`, keys in :data:`FILE_ORDER`; commands
may add keys beside them (``warpose infer`` records the input's intrinsics, depth scale and
clean-up settings), which :meth:`InferResult.from_dict` ignores. Every field read back is checked
for its type, so a hand-edited file is refused with the field it got wrong.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .io import read_json, to_json, write_atomic
from .record import PoseRecord

__all__ = ["InferResult", "RESULT_FORMAT", "FILE_ORDER", "read_track"]

RESULT_FORMAT = "warpose-result/1"
#: The keys of a result file, in the order they are written (``format`` follows).
FILE_ORDER = ("skeleton", "variant", "seed", "device", "genome", "link_names", "link_origin", "link_rotation",
              "link_length", "link_radius", "joint_names", "joint_positions", "fitness", "evals", "history",
              "generations", "seconds", "n_points", "sigma", "budget", "skeleton_def", "source", "hypotheses")


@dataclass(kw_only=True)
class InferResult(PoseRecord):
    """The best pose found for one cloud: a :class:`~warpose.record.PoseRecord` (the skeleton,
    the genome, the posed capsules and joints) and how it was found.

    Attributes:
        variant, seed, device: how it was found.
        fitness: Eq. 1 on the full cloud.
        evals: pose-point fitness evaluations spent.
        history: [(evals, best full-cloud fitness), ...] checkpoints.
        generations, seconds: generations run and wall-clock [s] (for a batch: of the batch).
        n_points, sigma: cloud size and the sigma of Eq. 1 [m].
        budget: the budget it was searched with [evaluations].
        source: where the cloud came from (a file name), or None.
        hypotheses: runner-up poses, best first, that differ from this one (and each other) by
            more than ``SearchConfig.hypothesis_distance``: a list of {"genome", "fitness",
            "joint_positions"} (a mirror image or a pose one leg round, for a user or a tracker
            to pick among).
        predictor_usage: (N,) how often each point served in a predictor (not saved).
    """

    variant: str
    seed: int
    device: str
    fitness: float
    evals: int
    history: list
    generations: int
    seconds: float
    n_points: int
    sigma: float
    budget: float = 0.0
    source: str | None = None
    hypotheses: list = field(default_factory=list, repr=False)
    predictor_usage: np.ndarray | None = field(default=None, repr=False)  # (N,) not saved

    def to_dict(self) -> dict:
        """The result file's fields (``"format": "warpose-result/1"``), in file order."""
        d = {}
        for name in FILE_ORDER:
            v = getattr(self, name)
            d[name] = v.tolist() if isinstance(v, np.ndarray) else v
        d["history"] = [[int(e), float(x)] for e, x in self.history]
        d["format"] = RESULT_FORMAT
        return d

    @classmethod
    def from_dict(cls, d: dict, *, source: str = "result") -> "InferResult":
        """A result from its file's fields, each checked for its type.

        Raises:
            InputError: not a warpose result, a field missing or of the wrong type.
        """
        if not isinstance(d, dict) or d.get("format") != RESULT_FORMAT:
            raise InputError(f"{source}: not a warpose result (expected \"format\": \"{RESULT_FORMAT}\")")
        optional = {"budget", "skeleton_def", "source", "hypotheses"}
        kw = {}
        for name in FILE_ORDER:
            if name not in d:
                if name in optional:
                    continue
                raise InputError(f"{source}: result is missing {name!r}")
            kw[name] = _result_field(name, d[name], source)
        return cls(**kw)

    def save(self, path: str | Path) -> Path:
        """Write the result as JSON (atomically: a temporary name, then renamed)."""
        return write_atomic(path, to_json(self.to_dict(), source=f"{path}: result"))

    @classmethod
    def load(cls, path: str | Path) -> "InferResult":
        """Read a result file.

        Raises:
            InputError: missing, unreadable or not a warpose result.
        """
        p = Path(path)
        return cls.from_dict(read_json(p, "result"), source=str(p))


_ARRAYS = ("genome", "link_origin", "link_rotation", "link_length", "link_radius", "joint_positions")
_TYPES = {"skeleton": "str", "variant": "str", "device": "str", "seed": "int", "evals": "int", "generations": "int",
          "n_points": "int", "fitness": "float", "seconds": "float", "sigma": "float", "budget": "float"}


def _result_field(name: str, v, source: str):
    """One field of a result file, checked for its type (a number must be a JSON number, not a
    string or a boolean; arrays of finite numbers)."""
    def bad(want: str):
        return InputError(f"{source}: result field {name!r} must be {want}, got {v!r:.60}")

    def is_num(x):
        return isinstance(x, (int, float)) and not isinstance(x, bool)

    kind = _TYPES.get(name)
    if kind == "str":
        if not isinstance(v, str):
            raise bad("a string")
        return v
    if kind == "int":
        if not (isinstance(v, int) and not isinstance(v, bool)):
            raise bad("an integer")
        return v
    if kind == "float":
        if not (is_num(v) and np.isfinite(float(v))):
            raise bad("a finite number")
        return float(v)
    if name in _ARRAYS:
        try:
            a = np.asarray(v)
        except (TypeError, ValueError):
            raise bad("an array of numbers") from None
        if a.dtype.kind not in "iuf" or not np.isfinite(a.astype(np.float64)).all():
            raise bad("an array of finite numbers")
        return a.astype(np.float64)
    if name in ("link_names", "joint_names"):
        if not (isinstance(v, list) and all(isinstance(x, str) for x in v)):
            raise bad("a list of names")
        return v
    if name == "history":
        if not (isinstance(v, list) and all(isinstance(h, (list, tuple)) and len(h) == 2 and is_num(h[0]) and is_num(h[1])
                                            and np.isfinite(float(h[1])) for h in v)):
            raise bad("a list of [evaluations, fitness] pairs")
        return [(int(e), float(x)) for e, x in v]
    if name == "hypotheses":
        if not (isinstance(v, list) and all(isinstance(h, dict) and "genome" in h for h in v)):
            raise bad("a list of poses with a genome")
        return [{"genome": _result_field("genome", h["genome"], source).tolist(),
                 "fitness": _result_field("fitness", h.get("fitness", float("nan")), source)
                 if h.get("fitness") is not None else None,
                 **({"joint_positions": _result_field("joint_positions", h["joint_positions"], source).tolist()}
                    if "joint_positions" in h else {})} for h in v]
    if name == "skeleton_def":
        if not isinstance(v, dict):
            raise bad("a skeleton description (an object)")
        return v
    if name == "source":
        if v is not None and not isinstance(v, str):
            raise bad("a string or null")
        return v
    return v


def read_track(path) -> list[dict]:
    """The results of a ``track.jsonl`` (one dict per complete line; a trailing line cut off
    by a kill is left out).

    Raises:
        InputError: a line that is not a warpose result.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise InputError(f"{p}: track file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{p}: cannot read ({e})") from None
    lines = text.split("\n")
    if lines and lines[-1] != "":
        lines = lines[:-1]  # no newline: cut off part-way
    out = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
        except json.JSONDecodeError as e:
            raise InputError(f"{p}:{n}: not JSON ({e})") from None
        if not isinstance(d, dict) or d.get("format") != "warpose-result/1" or not isinstance(d.get("track"), dict):
            raise InputError(f"{p}:{n}: not a tracked frame (a warpose result with a \"track\" record)")
        out.append(d)
    return out
