"""The result of one inference (:class:`InferResult`) and its file format, ``warpose-result/1``.

A result file is the JSON of :meth:`InferResult.to_dict`, keys in :data:`FILE_ORDER`; commands
may add keys beside them (``warpose infer`` records the input's intrinsics, depth scale and
clean-up settings), which :meth:`InferResult.from_dict` ignores. Every field read back is checked
for its type, and every array for its shape against the links and the skeleton (its
``skeleton_def``, else its preset), so a hand-edited file is refused with the field it got wrong
before any command computes with it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError, SkeletonError
from .io import read_json, read_json_lines, to_json, write_atomic
from .record import PoseRecord
from .skeleton import PRESETS, Skeleton, load_skeleton, skeleton_from_dict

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
        generations, seconds: generations run on this image and wall-clock [s] (for a batch: of the
            batch's search).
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
        _check_shapes(kw, source)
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


_SKELETONS: dict[str, Skeleton] = {}  # skeleton_def (JSON text) -> skeleton, for the results of one track


def _skeleton_of(kw: dict, source: str) -> Skeleton | None:
    """The skeleton a result's fields are checked against: its ``skeleton_def``, else its preset
    (by name), else None."""
    sdef = kw.get("skeleton_def")
    try:
        if sdef:
            key = json.dumps(sdef, sort_keys=True)
            if key not in _SKELETONS:
                if len(_SKELETONS) >= 8:
                    _SKELETONS.clear()
                _SKELETONS[key] = skeleton_from_dict(sdef, source=f"{source}: skeleton_def")
            return _SKELETONS[key]
        if kw.get("skeleton") in PRESETS:
            return load_skeleton(kw["skeleton"])
    except (SkeletonError, TypeError, ValueError) as e:
        raise InputError(f"{source}: result's skeleton_def is not a valid skeleton ({e})") from None
    return None


def _check_shapes(kw: dict, source: str) -> None:
    """Every array of a result's fields has the shape its links give, and the links and genome
    are those of its skeleton (so no command meets a broadcast error or an index out of range).

    Raises:
        InputError: naming the field, its shape and the shape wanted.
    """
    def bad(what: str):
        return InputError(f"{source}: result field {what}; the result file was changed or is corrupt")

    names = kw["link_names"]
    n = len(names)
    want = {"link_origin": (n, 3), "link_rotation": (n, 4), "link_length": (n,), "link_radius": (n,),
            "joint_positions": (n + 1, 3)}
    for name, shape in want.items():
        if kw[name].shape != shape:
            raise bad(f"{name!r} has shape {kw[name].shape}, {n} links need {shape}")
    if len(kw["joint_names"]) != n + 1:
        raise bad(f"'joint_names' has {len(kw['joint_names'])} names, {n} links need {n + 1}")
    g = kw["genome"]
    if g.ndim != 1 or g.shape[0] < 7:
        raise bad(f"'genome' has shape {g.shape}, a genome is (G,) with G >= 7")
    skel = _skeleton_of(kw, source)
    if skel is not None:
        if list(names) != skel.link_names:
            raise bad(f"'link_names' are not the links of its skeleton {skel.name!r} ({n} names, "
                      f"{skel.n_links} links: {', '.join(skel.link_names[:4])}{', ...' if skel.n_links > 4 else ''})")
        if g.shape != (skel.n_genome,):
            raise bad(f"'genome' has {g.shape[0]} slots, its skeleton {skel.name!r} needs {skel.n_genome}")
    for j, h in enumerate(kw.get("hypotheses") or []):
        hg = np.asarray(h["genome"])
        if hg.shape != g.shape:
            raise bad(f"'hypotheses' [{j}] genome has shape {hg.shape}, the result's genome {g.shape}")
        if "joint_positions" in h and np.shape(h["joint_positions"]) != (n + 1, 3):
            raise bad(f"'hypotheses' [{j}] joint_positions has shape {np.shape(h['joint_positions'])}, "
                      f"{n} links need {(n + 1, 3)}")


def read_track(path) -> list[dict]:
    """The results of a ``track.jsonl`` (one dict per complete line; a trailing line cut off
    by a kill is left out).

    Raises:
        InputError: a line that is not a warpose result.
    """
    p = Path(path)
    out = []
    for n, d in read_json_lines(p, "track", complete_only=True):
        if not isinstance(d, dict) or d.get("format") != "warpose-result/1" or not isinstance(d.get("track"), dict):
            raise InputError(f"{p}:{n}: not a tracked frame (a warpose result with a \"track\" record)")
        out.append(d)
    return out
