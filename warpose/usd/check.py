"""What export checks before it writes: the results (shapes, and that each agrees with its own
skeleton), the clouds, the file's extension."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import InputError, OptionError, SkeletonError
from ..geometry64 import link_axes
from ..io import validate_cloud
from ..skeleton import PRESETS, load_skeleton, skeleton_from_dict
from .base import JOINT_TOLERANCE, USD_EXTENSIONS

__all__ = ["check_result", "as_results", "as_clouds", "usd_format", "result_skeleton"]


def as_results(results) -> list:
    if isinstance(results, (list, tuple)):
        out = list(results)
    else:
        out = [results]
    if not out:
        raise InputError("results: give one InferResult or a non-empty list of them")
    for i, r in enumerate(out):
        for a in ("link_names", "link_origin", "link_rotation", "link_length", "link_radius", "genome"):
            if not hasattr(r, a):
                raise InputError(f"results[{i}]: not an InferResult (no {a!r})")
        L = len(r.link_names)
        shapes = {
            "link_origin": (L, 3),
            "link_rotation": (L, 4),
            "link_length": (L,),
            "link_radius": (L,),
        }
        for a, s in shapes.items():
            v = np.asarray(getattr(r, a), dtype=np.float64)
            if v.shape != s:
                raise InputError(f"results[{i}]: {a} has shape {v.shape}, expected {s}")
            if not np.all(np.isfinite(v)):
                raise InputError(f"results[{i}]: {a} has NaN or infinite values")
        g = np.asarray(r.genome, dtype=np.float64)
        if g.ndim != 1 or g.shape[0] < 7 or not np.all(np.isfinite(g)):
            raise InputError(f"results[{i}]: genome must be a finite (G >= 7,) array")
        if list(r.link_names) != list(out[0].link_names):
            raise InputError(f"results[{i}]: its links differ from results[0]'s; one stage holds one skeleton")
    return out


def as_clouds(points, n: int) -> tuple[list[np.ndarray] | None, bool]:
    """(clouds, per_frame): one cloud for every frame, or one per frame."""
    if points is None:
        return None, False
    if isinstance(points, np.ndarray) or not isinstance(points, (list, tuple)):
        a = np.asarray(points)
        if a.ndim == 3:
            points = list(a)
        else:
            return [validate_cloud(a, min_points=0, source="points")], False
    else:
        try:
            a = np.asarray(points, dtype=np.float64)
        except (TypeError, ValueError):
            a = None  # ragged: a list of clouds of different sizes
        if a is not None and a.ndim == 2:
            return [validate_cloud(a, min_points=0, source="points")], False
    clouds = [validate_cloud(c, min_points=0, source=f"points[{i}]") for i, c in enumerate(points)]
    if len(clouds) != n:
        raise InputError(f"points: {len(clouds)} clouds for {n} frames; give one cloud, or one per frame")
    return clouds, True


def usd_format(path: Path) -> str:
    ext = path.suffix.lower()
    if ext not in USD_EXTENSIONS:
        raise OptionError(f"{path}: unknown USD extension {path.suffix!r}; use one of {', '.join(USD_EXTENSIONS)}")
    return ext


def result_skeleton(r, skeleton):
    """The skeleton a result is checked against: ``skeleton`` if given, else its own
    ``skeleton_def``, else its preset; None when there is none."""
    try:
        if skeleton is not None:
            return load_skeleton(skeleton)
        d = getattr(r, "skeleton_def", None)
        if d:
            return skeleton_from_dict(d, source=str(getattr(r, "skeleton", "result")))
        if getattr(r, "skeleton", None) in PRESETS:
            return load_skeleton(r.skeleton)
    except SkeletonError as e:
        raise InputError(f"its skeleton is invalid ({e})") from None
    return None


def check_result(result, *, skeleton=None, source: str = "result") -> None:
    """Check a result against its own skeleton before it is exported.

    The genome must fit the skeleton (one slot per parameter, link parameters in [0, 1], a
    unit root quaternion), every link rotation must be a unit quaternion, and forward
    kinematics of the genome with the skeleton must give the recorded link origins, lengths,
    radii, rotations and joint positions to :data:`JOINT_TOLERANCE` (1e-4 m). The record's
    numbers must be numbers (fitness finite, evaluations and seed integers; a seed in
    0..2**32 - 1).

    Raises:
        InputError: naming ``source`` and what disagrees.
    """
    def bad(msg):
        return InputError(f"{source}: {msg}")

    fit = getattr(result, "fitness", None)
    if isinstance(fit, bool) or not isinstance(fit, (int, float, np.integer, np.floating)) or not math.isfinite(float(fit)):
        raise bad(f"fitness must be a finite number, got {fit!r:.60}")
    for name in ("evals", "seed"):
        v = getattr(result, name, 0)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise bad(f"{name} must be a non-negative integer, got {v!r:.60}")
    if int(getattr(result, "seed", 0)) > 2**32 - 1:
        raise bad(f"seed {result.seed} is above the largest seed, 2**32 - 1")
    g = np.asarray(result.genome, dtype=np.float64)
    qn = float(np.linalg.norm(g[3:7]))
    if qn == 0.0:
        raise bad("the root quaternion (genome slots 3-6) is a zero quaternion")
    if abs(qn - 1.0) > 1e-3:
        raise bad(f"the root quaternion (genome slots 3-6) is not a unit quaternion (norm {qn:.6g})")
    rot = np.asarray(result.link_rotation, dtype=np.float64)
    norms = np.linalg.norm(rot, axis=1)
    for k in np.flatnonzero(np.abs(norms - 1.0) > 1e-3):
        what = "a zero quaternion" if norms[k] == 0.0 else f"not a unit quaternion (norm {norms[k]:.6g})"
        raise bad(f"the rotation of link {result.link_names[k]!r} is {what}")
    try:
        skel = result_skeleton(result, skeleton)
    except InputError as e:
        raise bad(str(e)) from None
    if skel is None:
        return
    if list(result.link_names) != skel.link_names:
        raise bad(f"its links {list(result.link_names)[:5]}... are not those of its skeleton {skel.name!r}")
    if g.shape != (skel.n_genome,):
        raise bad(f"genome has {g.shape[0]} slots, its skeleton {skel.name!r} needs {skel.n_genome}")
    params = g[7:]
    if params.size and (params.min() < -1e-6 or params.max() > 1.0 + 1e-6):
        k = int(np.argmax(np.maximum(-params, params - 1.0)))
        raise bad(f"genome slot {7 + k} is {params[k]:.6g}, outside the parameter range [0, 1]")
    pose = skel.pose(g)
    joints = getattr(result, "joint_positions", None)
    checks = [
        ("link origins", np.linalg.norm(pose.origin - np.asarray(result.link_origin, dtype=np.float64), axis=-1)),
        ("link lengths", np.abs(pose.length - np.asarray(result.link_length, dtype=np.float64))),
        ("link radii", np.abs(pose.radius - np.asarray(result.link_radius, dtype=np.float64))),
        ("link axes", np.linalg.norm(link_axes(pose.rotation) - link_axes(rot / norms[:, None]), axis=-1)),
    ]
    if joints is not None:
        j = np.asarray(joints, dtype=np.float64)
        if j.shape != (skel.n_links + 1, 3):
            raise bad(f"joint_positions has shape {j.shape}, its skeleton needs {(skel.n_links + 1, 3)}")
        checks.append(("joint positions", np.linalg.norm(pose.joints() - j, axis=-1)))
    # link frames must agree up to the quaternion's sign
    q = pose.rotation
    checks.append(("link rotations", np.minimum(np.linalg.norm(q - rot / norms[:, None], axis=-1),
                                                np.linalg.norm(q + rot / norms[:, None], axis=-1))))
    for what, err in checks:
        if err.size and float(err.max()) > JOINT_TOLERANCE:
            k = int(np.argmax(err))
            names = (["root"] + skel.link_names) if what == "joint positions" else skel.link_names
            raise bad(f"its {what} disagree with what its genome gives with its skeleton {skel.name!r} "
                      f"({names[k]!r} off by {float(err.max()):.3g}, more than {JOINT_TOLERANCE:g}); "
                      "the result file was changed or is corrupt")
