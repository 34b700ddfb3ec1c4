"""The four metrics of Section 4.3, in float64 NumPy (independent of the Warp kernels; the
geometry is :mod:`warpose.geometry64`'s).

For a posed skeleton against a cloud of N points ``p_n`` [m]:

* ``d_n`` = distance of ``p_n`` to the nearest capsule surface (Eq. 2-3): the minimum over
  links whose maximum length is non-zero of ``|dist(p_n, core segment) - r|`` (a point inside
  a capsule counts its distance to the surface, as in the kernels);
* **Fit** (Eq. 1): ``-(1 + epsilon c) mean_n ln(1 + d_n / sigma)``, ``c`` the number of
  intersecting collision pairs (``skel.table.pairs``: core-segment distance < r_i + r_j),
  ``sigma`` = :func:`warpose.geometry64.cloud_sigma` (RMS distance of the points to their centroid);
  dimensionless, higher is better (0 is a perfect fit);
* **Abs** = ``mean_n d_n`` [m];
* **RMS** = ``sqrt(mean_n d_n^2)`` [m];
* **Joint** = mean over the L + 1 joints (root, then each link's far end) of the distance
  between the inferred and the true joint positions [m];
* **Joint*** (JSON key ``JointSym``) = Joint up to the skeleton's symmetries: the smallest
  Joint over relabellings of identical sibling subtrees (:func:`joint_error_sym`) [m].

:func:`summarize` gives each metric's mean and standard error (sample standard deviation
over sqrt(n)) across images; :func:`format_mean_se` writes "mean ± se".
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from .dataset import check_dataset, load_truth
from .io import read_json
from .errors import InputError
from .geometry64 import (
    capsules_of,
    cloud_sigma,
    collision_count,
    fitness_from_distances,
    point_segment_distance,
    surface_distances,
)
from .result import InferResult, read_track
from .skeleton import Skeleton, load_skeleton

__all__ = [
    "METRICS",
    "LABELS",
    "UNITS",
    "DESCRIPTIONS",
    "point_segment_distance",
    "surface_distances",
    "collision_count",
    "fitness_from_distances",
    "capsules_of",
    "pose_metrics",
    "joint_error",
    "joint_error_sym",
    "body_size",
    "evaluate",
    "evaluate_folder",
    "evaluate_paths",
    "summarize",
    "format_mean_se",
    "display_exponent",
    "evaluate_track",
    "recovery",
    "recovery_line",
]

METRICS = ("Fit", "Abs", "RMS", "Joint", "JointSym")
#: What people read for each metric key (tables, ``warpose eval``); the keys are the JSON names.
#: ``JointSym`` is shown as **Joint***: the joint error up to the skeleton's symmetries.
LABELS = {"Fit": "Fit", "Abs": "Abs", "RMS": "RMS", "Joint": "Joint", "JointSym": "Joint*"}
UNITS = {"Fit": "", "Abs": "m", "RMS": "m", "Joint": "m", "JointSym": "m"}
DESCRIPTIONS = {"JointSym": "Joint up to the skeleton's symmetries: left/right or legs swapped count as found"}


def joint_error(joints, truth_joints) -> float:
    """Mean distance [m] between two (J, 3) joint sets, joint by joint."""
    j = np.asarray(joints, dtype=np.float64)
    t = np.asarray(truth_joints, dtype=np.float64)
    if j.shape != t.shape or j.ndim != 2 or j.shape[1] != 3:
        raise InputError(f"metrics: joint sets differ in shape ({j.shape} against the truth's {t.shape})")
    return float(np.mean(np.linalg.norm(j - t, axis=1)))


def joint_error_sym(joints, truth_joints, symmetries) -> float:
    """The joint error up to the skeleton's symmetries: the smallest mean joint distance over
    the relabellings ``symmetries`` (n_sym, L + 1) of :meth:`Skeleton.joint_symmetries` (a spider whose
    legs are found one place round, a human with left and right swapped, count as found)."""
    j = np.asarray(joints, dtype=np.float64)
    t = np.asarray(truth_joints, dtype=np.float64)
    if j.shape != t.shape:
        raise InputError(f"metrics: joint sets differ in shape ({j.shape} against the truth's {t.shape})")
    perms = np.asarray(symmetries)
    return float(np.min(np.mean(np.linalg.norm(j[perms] - t[None], axis=2), axis=1)))


def pose_metrics(points, skel: Skeleton, a, b, radius, *, joints=None, truth_joints=None, sigma=None) -> dict:
    """All four metrics of one posed skeleton (core segments a, b (L, 3), radii (L,)) against
    ``points`` (N, 3). Joint is NaN without both joint sets. Also returns ``collisions``,
    ``sigma`` and ``n_points``."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise InputError(f"metrics: points must be a non-empty (N, 3) array, got shape {p.shape}")
    s = cloud_sigma(p) if sigma is None else float(sigma)
    d = surface_distances(p, a, b, radius, skel.table.geometric)
    c = collision_count(a, b, radius, skel.table.pairs)
    out = {
        "Fit": fitness_from_distances(d, s, skel.epsilon, c),
        "Abs": float(np.mean(d)),
        "RMS": float(np.sqrt(np.mean(d * d))),
        "Joint": joint_error(joints, truth_joints) if joints is not None and truth_joints is not None else math.nan,
        "JointSym": (joint_error_sym(joints, truth_joints, skel.joint_symmetries())
                     if joints is not None and truth_joints is not None else math.nan),
        "collisions": c,
        "sigma": s,
        "n_points": int(len(p)),
    }
    return out


def _result_skeleton(result) -> Skeleton:
    if getattr(result, "skeleton_def", None):
        return result.skeleton_object()
    return load_skeleton(result.skeleton)


def evaluate(result, points, truth_joints) -> dict:
    """The four metrics of an :class:`~warpose.api.InferResult` (or a result file path) against
    the cloud it was inferred from and the true joint positions.

    Args:
        result: the result (its own skeleton definition is used: CEL's is the linear one).
        points: (N, 3) world points [m].
        truth_joints: (L + 1, 3) true joint positions [m], or a :class:`~warpose.synth.Truth`.

    Returns:
        ``{"Fit", "Abs", "RMS", "Joint", "collisions", "sigma", "n_points", "kernel_fitness",
        "evals"}``; ``kernel_fitness`` is the result's own Eq. 1 value from the Warp kernels.
    """
    if isinstance(result, (str, Path)):
        result = InferResult.load(result)
    if hasattr(truth_joints, "joint_positions"):
        truth_joints = truth_joints.joint_positions
    skel = _result_skeleton(result)
    a, b, r = capsules_of(result.link_origin, result.link_rotation, result.link_length, result.link_radius)
    if len(r) != skel.n_links:
        raise InputError(f"metrics: result has {len(r)} links but its skeleton {skel.name!r} has {skel.n_links}")
    out = pose_metrics(points, skel, a, b, r, joints=result.joint_positions, truth_joints=truth_joints)
    out["kernel_fitness"] = float(result.fitness)
    out["evals"] = int(result.evals)
    return out


_INDEX_RE = re.compile(r"^(\d+)_")


def _evaluate_pair(rpath: Path, tpath: Path, idx, cache: dict) -> dict:
    if tpath not in cache:
        truth = load_truth(tpath)
        cache[tpath] = (truth, truth.load_points())
    truth, points = cache[tpath]
    result = InferResult.load(rpath)
    if np.shape(result.joint_positions) != np.shape(truth.joint_positions):
        raise InputError(
            f"{rpath}: results are for {result.skeleton}, the truth for {truth.skeleton} ({tpath}): "
            f"{len(result.joint_positions)} joints against {len(truth.joint_positions)}; "
            f"infer with --skeleton {truth.skeleton}"
        )
    m = evaluate(result, points, truth.joint_positions)
    m.update(image=idx, result=str(rpath), truth=str(tpath))
    return m


def _truth_of(rpath: Path, ddir: Path) -> tuple[int, Path]:
    """(image number, truth path) of a result file: the number its name starts with
    (``NNNN_result.json``, ``NNNN_cloud_result.json``), else the one its ``source`` starts with."""
    m = _INDEX_RE.match(rpath.name)
    if m is None:
        src = InferResult.load(rpath).source
        m = _INDEX_RE.match(Path(src).name) if src else None
    if m is None:
        raise InputError(f"{rpath}: cannot tell its image: name it NNNN_result.json after its NNNN_truth.json")
    tpath = ddir / f"{m.group(1)}_truth.json"
    if not tpath.is_file():
        raise InputError(f"{rpath}: no truth file {tpath.name} in {ddir}")
    return int(m.group(1)), tpath


def evaluate_folder(results_dir, data_dir) -> list[dict]:
    """Evaluate every ``*_result.json`` of ``results_dir`` against the ``NNNN_truth.json`` (and
    the cloud file it names) in ``data_dir`` of its image: the number the result's name starts
    with (``NNNN_result.json`` as :mod:`warpose.paper` writes, ``NNNN_cloud_result.json`` as
    ``warpose infer`` writes for ``NNNN_cloud.ply``), else the one its ``source`` starts with.

    Returns:
        One metrics dict per result (see :func:`evaluate`), in image order, each with
        ``image`` (the number NNNN), ``result`` and ``truth`` (paths as strings).

    Raises:
        InputError: a folder is missing, or a result has no truth file.
    """
    rdir, ddir = Path(results_dir), Path(data_dir)
    for d, what in ((rdir, "results"), (ddir, "data")):
        if not d.is_dir():
            raise InputError(f"{d}: {what} folder not found")
    check_dataset(ddir)
    pairs = sorted(((*_truth_of(f, ddir), f) for f in rdir.glob("*_result.json") if f.is_file()),
                   key=lambda x: (x[0], x[2].name))
    cache = {}
    return [_evaluate_pair(f, t, i, cache) for i, t, f in pairs]


def evaluate_paths(paths, data_dir) -> list[dict]:
    """Evaluate result files and folders of ``*_result.json`` (see :func:`evaluate_folder`)
    against the truth in ``data_dir``, in the order given.

    Raises:
        InputError: a path or the data folder is missing, or a result cannot be paired.
    """
    ddir = Path(data_dir)
    if not ddir.is_dir():
        raise InputError(f"{ddir}: data folder not found")
    check_dataset(ddir)
    out, cache = [], {}
    for p in (Path(x) for x in ([paths] if isinstance(paths, (str, Path)) else paths)):
        if p.is_dir():
            out.extend(evaluate_folder(p, ddir))
            continue
        if not p.is_file():
            raise InputError(f"{p}: result file not found")
        i, t = _truth_of(p, ddir)
        out.append(_evaluate_pair(p, t, i, cache))
    return out


def summarize(rows, keys=METRICS) -> dict:
    """``{metric: (mean, standard error)}`` over a list of metric dicts; the standard error
    is the sample standard deviation (n - 1) over sqrt(n), NaN for a single value. Metrics
    missing from some rows are averaged over the rows that have them (NaN values skipped);
    a metric no row has is left out."""
    out = {}
    for k in keys:
        v = np.array([float(r[k]) for r in rows if k in r and r[k] is not None], dtype=np.float64)
        v = v[np.isfinite(v)]
        if len(v) == 0:
            if any(k in r for r in rows):
                out[k] = (math.nan, math.nan)
            continue
        se = float(np.std(v, ddof=1) / math.sqrt(len(v))) if len(v) > 1 else math.nan
        out[k] = (float(np.mean(v)), se)
    return out


def display_exponent(values) -> int:
    """The power of ten to show a column in, as Table 2 does ("Fit [x10^-2]"): that of the
    smallest non-zero magnitude among ``values``, so every entry shows at least one digit
    before the point. 0 when there is none."""
    v = np.abs(np.asarray([x for x in values if x is not None], dtype=np.float64))
    v = v[np.isfinite(v) & (v > 0)]
    if len(v) == 0:
        return 0
    return int(math.floor(math.log10(float(v.min()))))


def format_mean_se(mean: float, se: float, *, exponent: int = 0) -> str:
    """"mean ± se" with both divided by ``10**exponent``: the standard error to one
    significant digit and the mean to the same decimal place (e.g. ``-1.07 ± 0.03``).
    A missing (NaN) standard error gives ``mean ± n/a`` (three significant digits)."""
    scale = 10.0 ** exponent
    if mean is None or not math.isfinite(mean):
        return "n/a"
    m = mean / scale
    if se is None or not math.isfinite(se):
        return f"{m:.3g} ± n/a"
    s = se / scale
    if s == 0.0:
        return f"{m:.3g} ± 0"
    dec = -int(math.floor(math.log10(s)))
    s_r = round(s, dec)
    if s_r >= 10.0 ** (-dec + 1):  # 0.096 rounds to 0.1: one digit fewer
        dec -= 1
        s_r = round(s, dec)
    if m != 0.0:  # never more than 4 significant digits of the mean
        dec = min(dec, 3 - int(math.floor(math.log10(abs(m)))))
    if dec > 0:
        return f"{m:.{dec}f} ± {s_r:.{dec}f}"
    q = 10.0 ** (-dec)
    return f"{round(m / q) * q:.0f} ± {round(s / q) * q:.0f}"


# --------------------------------------------------------------------------- tracks

#: A cut is recovered from once Joint is back within this factor of its level before the cut.
RECOVERY_FACTOR = 1.5
#: Frames before a cut whose mean Joint is that level.
RECOVERY_WINDOW = 5
#: A frame is on the body only with Joint at most this share of the body's size (the diagonal
#: of its true joints' bounding box): 1.1 m on a 1.8 m humanoid is off, whatever came before.
OFF_BODY = 0.2
#: ... and a frame within this share of the body's size (1.9 cm on a 1.9 m humanoid) is within
#: whatever the level: on a track at 1-5 mm, "1.5x the level" would ask for a millimetre, below
#: what a single image from scratch reaches on the same frames (2026-12-25, H200).
RECOVERY_FLOOR = 0.01


def body_size(joints) -> float:
    """The body's size [m] that :func:`recovery`'s absolute tests scale with: the largest
    diagonal of the joints' bounding box, over the frames of (T, J, 3) joints (or one frame's
    (J, 3))."""
    j = np.asarray(joints, dtype=np.float64)
    j = j.reshape((-1,) + j.shape[-2:])
    return float(np.max(np.linalg.norm(j.max(axis=1) - j.min(axis=1), axis=-1)))


def recovery(joint, cuts, *, factor: float = RECOVERY_FACTOR, window: int = RECOVERY_WINDOW,
             size: float | None = None, off_body: float = OFF_BODY, body_joint=None,
             floor: float = RECOVERY_FLOOR) -> list[dict]:
    """Frames to recover after each cut of a track, and the frames truly within.

    Args:
        joint: (T,) per-frame Joint [m].
        cuts: frames that start a cut.
        factor, window: the level before cut c is the mean Joint of frames
            ``max(previous cut, c - window) .. c - 1``. The **reference** is that level when the
            track was on before the cut (the level within ``factor`` of the track's best: the
            lowest mean Joint of ``window`` frames in a row between two cuts), else that best
            (a track off before the cut is not "back" at a level as bad). A frame is within
            when its Joint is at most ``factor`` x the reference (and, with ``size``, at most
            ``off_body`` x size); the track has recovered at the first frame f >= c within.
        size: the body's size [m] (None: no absolute test).
        off_body: see ``size``.
        floor: with ``size``, a frame (and the level before a cut) at most ``floor`` x size [m]
            is within whatever the reference: the tolerance is ``max(factor x reference,
            floor x size)``, so a track at a millimetre is not asked for 1.5 mm.
        body_joint: (T,) the error the absolute test reads (default ``joint``; a track's eval
            gives Joint*, so a body whose like limbs swapped labels is still on the body).

    Returns:
        Per cut: ``{"frame", "before", "reference", "factor", "on_before", "recovered_at",
        "frames_to_recover", "within", "frames", "next", "on_body", "tolerance"}``: ``on_before`` the track was on before
        the cut; ``recovered_at`` and ``frames_to_recover`` None when no frame is within before the
        next cut or the end (0: the cut's own frame is); ``within`` the frames within out of
        ``frames`` from the cut to the next cut (``next`` true) or the end; ``on_body`` the
        absolute bound ``off_body x size`` [m] (None without ``size``); ``tolerance`` the Joint
        [m] a frame is within at.
    """
    j = np.asarray(joint, dtype=np.float64)
    cuts = sorted(int(c) for c in cuts if 0 < int(c) < len(j))
    bounds = [0] + cuts + [len(j)]
    w = max(1, int(window))
    runs = []  # the mean Joint of every `window` frames in a row between two cuts (fewer in a shorter piece)
    for a, b in zip(bounds[:-1], bounds[1:]):
        k = min(w, b - a)
        runs += [float(np.mean(j[i:i + k])) for i in range(a, b - k + 1)] if k > 0 else []
    best = min(runs) if runs else float("nan")
    cap = math.inf if size is None else float(off_body) * float(size)
    least = 0.0 if size is None else float(floor) * float(size)
    bj = j if body_joint is None else np.asarray(body_joint, dtype=np.float64)
    out = []
    for n, c in enumerate(cuts):
        lo = max(cuts[n - 1] if n else 0, c - w)
        before = float(np.mean(j[lo:c]))
        on = bool(before <= max(factor * best, least) and float(np.mean(bj[lo:c])) <= cap)
        ref = before if on else best
        tol = max(factor * ref, least)
        end = cuts[n + 1] if n + 1 < len(cuts) else len(j)
        ok = np.flatnonzero((j[c:end] <= tol) & (bj[c:end] <= cap))
        at = int(c + ok[0]) if len(ok) else None
        out.append({"frame": c, "before": before, "reference": float(ref), "factor": float(factor), "on_before": on,
                    "recovered_at": at, "frames_to_recover": None if at is None else at - c,
                    "within": int(len(ok)), "frames": int(end - c), "next": n + 1 < len(cuts),
                    "on_body": None if size is None else cap, "tolerance": float(tol)})
    return out


def recovery_line(c: dict) -> str:
    """One cut of :func:`recovery` in words (``warpose eval`` of a track): the level before the
    cut, then "back within Fx of R m after N frame(s)" only when a frame truly is, else "never
    within Fx of R m", with the frames within out of the frames up to the next cut or the end,
    and a note when the track was off before the cut (so "back" would mean nothing)."""
    s = f"cut at frame {c['frame']}: Joint before {c['before']:.3f} m"
    if not c.get("on_before", True):
        s += " (the track was off before the cut)"
    ref = f"{c['factor']:g}x of {c.get('reference', c['before']):.3f} m"
    if c.get("tolerance") is not None and c["tolerance"] > c["factor"] * c.get("reference", c["before"]) + 1e-12:
        ref += f" (at least {c['tolerance']:.3f} m)"
    if c.get("on_body") is not None:
        ref += f" and on the body (<= {c['on_body']:.2f} m)"
    rec = c["frames_to_recover"]
    s += f", back within {ref} after {rec} frame(s)" if rec is not None else f", never within {ref}"
    if "within" in c:
        s += f" ({c['within']} of {c['frames']} frame(s) to the {'next cut' if c.get('next') else 'end'} within)"
    return s


def evaluate_track(track_path, data_dir) -> dict:
    """The metrics of every frame of a ``track.jsonl`` against a synthetic recording
    (``warpose synth --sequence``: frame i's truth is ``NNNN_truth.json`` with NNNN = i), and
    the recovery after each of its cuts (:func:`recovery`, the body's size the largest diagonal
    of the true joints' bounding box over the frames).

    Returns:
        ``{"frames": [per-frame metrics with "frame", "mode", "cut"], "summary": {metric:
        (mean, se)}, "cuts": [...]}``.

    Raises:
        InputError: a missing file, a frame without its truth, or another skeleton's truth.
    """
    ddir = Path(data_dir)
    if not ddir.is_dir():
        raise InputError(f"{ddir}: data folder not found")
    check_dataset(ddir)
    rows = read_track(track_path)
    if not rows:
        raise InputError(f"{track_path}: holds no tracked frame")
    frames, cuts, size = [], [], 0.0
    for n, d in enumerate(rows, 1):
        t = int(d["track"]["frame"])
        tpath = ddir / f"{t:04d}_truth.json"
        if not tpath.is_file():
            raise InputError(f"{track_path}:{n}: frame {t} has no truth file {tpath.name} in {ddir}")
        truth = load_truth(tpath)
        result = InferResult.from_dict(d, source=f"{track_path}:{n}")
        if np.shape(result.joint_positions) != np.shape(truth.joint_positions):
            raise InputError(f"{track_path}:{n}: the track is of {result.skeleton}, the truth of {truth.skeleton}")
        m = evaluate(result, truth.load_points(), truth.joint_positions)
        size = max(size, body_size(truth.joint_positions))  # the body's size (OFF_BODY, RECOVERY_FLOOR)
        cut = bool(read_json(tpath, "truth").get("cut", False))
        if cut:
            cuts.append(t)
        m.update(frame=t, mode=d["track"].get("mode"), cut=cut, seconds=d["track"].get("seconds"))
        frames.append(m)
    frames.sort(key=lambda r: r["frame"])
    joint = [r["Joint"] for r in frames]
    return {"frames": frames, "summary": summarize(frames), "cuts": recovery(joint, cuts, size=size,
                                                                            body_joint=[r["JointSym"] for r in frames]),
            "track": str(track_path), "data": str(ddir)}
