"""Synthetic depth recordings: smooth random motion of a skeleton, ray-traced frame by frame.

A recording is a trajectory in genome space (:meth:`warpose.skeleton.Skeleton.pose`):

* **joint angles**: every rotation slot (``DofTable.rot_slot``) moves between random key
  values in [0, 1] (the skeleton's bounds), one key about every ``key_every`` frames (each
  piece between cuts is cut into equal spans of 2/3 to 3/2 ``key_every``), each key a
  step of at most ``motion`` (a fraction of the range) from the previous one, clipped to
  [0, 1]; between keys a cosine ease (C1: smooth, zero speed at the keys), so every frame
  stays within the bounds;
* **root orientation**: keys one random rotation of at most ``turn`` [rad] apart, eased SLERP;
* **root path**: the root starts on the optical axis at :func:`warpose.synth.scene_distance`
  and moves between random key offsets of at most ``wander`` x that distance (sideways,
  in depth and up), eased;
* **link lengths and radii** (``len_slot``, ``rad_slot``) are drawn once and held: one body.

The first key is a pose of Section 3.3 (:meth:`Skeleton.random_genomes`) that passes the
tests of :func:`warpose.synth.random_scene` (no intersecting collision pair, inside the
image). A key is drawn again (up to ``max_tries``) until every frame between it and the one
before passes those tests and shows at least 64 pixels. A **cut** (``cuts``) starts the
motion afresh from a new random pose, orientation and root offset at that frame: a sudden
jump to test how a tracker recovers; the body stays the same.

Recording folder written by :func:`write_sequence` (the layout of :func:`warpose.synth.write_dataset`,
so ``warpose eval`` and ``warpose infer`` read it as a data set, and ``warpose track`` reads
its ``NNNN_depth.png`` files in name order)::

    dataset.json      "format": "warpose-dataset/1", images (frames), seed, skeleton, noise,
                      intrinsics, "sequence": {"frames", "fps", "cuts", "key_every", "motion",
                      "turn", "wander"}, "complete"
    intrinsics.json   the camera
    NNNN_depth.png    16-bit depth [mm] of frame NNNN
    NNNN_cloud.ply    its world points [m]
    NNNN_truth.json   its true pose (:class:`warpose.synth.Truth`), plus "frame", "time" [s]
                      and "cut" (true on a frame that starts a cut)

Everything is drawn from ``np.random.default_rng([seed, SEQUENCE_STREAM])``: the same
options give the same recording.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .camera import load_intrinsics
from .errors import InputError, OptionError
from .io import check_output_folder, depth_to_points, to_json, write_atomic, write_depth_png, write_point_cloud
from .skeleton import Skeleton, load_skeleton, quat_from_axis_angle, quat_mul, quat_normalize
from .jobs.lock import output_lock
from .synth import (DATASET_FORMAT, DEPTH_SCALE, Scene, add_depth_noise, claim_dataset_folder, collision_pairs_hit,
                    image_names, in_frame, render_scene, scene_distance, scene_truth)

__all__ = ["SequenceSpec", "Sequence", "make_trajectory", "render_sequence", "write_sequence", "cut_frames",
           "SEQUENCE_STREAM", "SEQUENCE_FORMAT"]

SEQUENCE_STREAM = 0x5E9  # second word of a recording's seed sequence
SEQUENCE_FORMAT = "warpose-sequence/1"
_MIN_POINTS = 64


@dataclass(frozen=True)
class SequenceSpec:
    """How a synthetic recording moves.

    Attributes:
        frames: number of frames T.
        fps: frames per second of the recording [1/s].
        key_every: frames between motion keys (30: one key a second at 30 fps).
        motion: largest step of a joint parameter between keys, a fraction of its range.
        turn: largest turn of the root between keys [rad].
        wander: largest root offset from its start, a fraction of the camera distance.
        cuts: frames at which the motion jumps to a fresh random pose (sorted, 1 <= c < T).
        max_tries: draws of a key (or of the first pose) before giving up.
    """

    frames: int = 300
    fps: float = 30.0
    key_every: int = 30
    motion: float = 0.35
    turn: float = 0.6
    wander: float = 0.12
    cuts: tuple = ()
    max_tries: int = 200

    def validate(self) -> "SequenceSpec":
        def integer(x, lo):
            return isinstance(x, (int, np.integer)) and not isinstance(x, bool) and x >= lo

        def number(x):
            return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and math.isfinite(x)

        if not integer(self.frames, 1):
            raise OptionError(f"sequence frames must be an integer >= 1, got {self.frames!r}")
        if not (number(self.fps) and self.fps > 0):
            raise OptionError(f"fps must be a positive number, got {self.fps!r}")
        if not integer(self.key_every, 1):
            raise OptionError(f"key_every must be an integer >= 1 frame, got {self.key_every!r}")
        for name, hi in (("motion", 1.0), ("turn", math.pi), ("wander", 1.0)):
            v = getattr(self, name)
            if not (number(v) and 0.0 <= v <= hi):
                raise OptionError(f"{name} must be a number in [0, {hi:g}], got {v!r}")
        if not integer(self.max_tries, 1):
            raise OptionError(f"max_tries must be an integer >= 1, got {self.max_tries!r}")
        cuts = tuple(int(c) for c in self.cuts)
        if any(not (1 <= c < self.frames) for c in cuts) or len(set(cuts)) != len(cuts):
            raise OptionError(f"cut frames must be distinct frames in 1..{self.frames - 1}, got {list(self.cuts)}")
        return SequenceSpec(self.frames, float(self.fps), self.key_every, float(self.motion), float(self.turn),
                            float(self.wander), tuple(sorted(cuts)), self.max_tries)


def cut_frames(frames: int, n_cuts: int) -> tuple:
    """``n_cuts`` cut frames spread evenly over ``frames`` (the ``--cut N`` of ``warpose synth``):
    frame ``round(T (i + 1) / (n + 1))`` for i < n."""
    if not (isinstance(n_cuts, (int, np.integer)) and n_cuts >= 0):
        raise OptionError(f"number of cuts must be an integer >= 0, got {n_cuts!r}")
    if n_cuts and frames < 2 * n_cuts + 1:
        raise OptionError(f"{n_cuts} cut(s) need at least {2 * n_cuts + 1} frames, got {frames}")
    return tuple(sorted({int(round(frames * (i + 1) / (n_cuts + 1))) for i in range(int(n_cuts))}))


@dataclass
class Sequence:
    """A synthetic recording in memory.

    Attributes:
        genomes: (T, G) float64 true genome of every frame.
        depth: list of T (H, W) float64 depth images [m] (0 = no hit).
        points: list of T (N_t, 3) float64 world points [m].
        intrinsics: the camera; fps: frames per second.
        cuts: frames that start a cut; spec: the :class:`SequenceSpec`.
        skeleton: the skeleton.
    """

    genomes: np.ndarray
    depth: list
    points: list
    intrinsics: object
    fps: float
    cuts: tuple
    spec: SequenceSpec
    skeleton: Skeleton = field(repr=False, default=None)

    @property
    def frames(self) -> int:
        return int(len(self.genomes))


def _ease(s: np.ndarray) -> np.ndarray:
    """C1 cosine ease from 0 to 1 over s in [0, 1]."""
    return 0.5 - 0.5 * np.cos(np.pi * np.asarray(s, dtype=np.float64))


def _slerp(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    d = float(np.dot(a, b))
    if d < 0.0:
        b, d = -b, -d
    if d > 0.9995:
        return quat_normalize(a + s * (b - a))
    th = math.acos(min(1.0, d))
    return (math.sin((1 - s) * th) * a + math.sin(s * th) * b) / math.sin(th)


def _random_turn(rng: np.random.Generator, q: np.ndarray, max_angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return quat_normalize(quat_mul(quat_from_axis_angle(axis, rng.uniform(-max_angle, max_angle)), q))


class _Checker:
    """The per-frame tests of :func:`warpose.synth.random_scene` (collisions, in frame)."""

    def __init__(self, skel: Skeleton, intr):
        self.skel, self.intr = skel, intr

    def ok(self, g: np.ndarray) -> bool:

        pose = self.skel.pose(g)
        return not collision_pairs_hit(self.skel, pose).any() and in_frame(self.skel, pose, self.intr)


def make_trajectory(skel, spec: SequenceSpec, rng: np.random.Generator, *, intrinsics="paper",
                    distance: float | None = None) -> np.ndarray:
    """The (T, G) genomes of a recording (see the module docstring); every frame passes the
    collision and in-frame tests.

    Raises:
        InputError: no acceptable first pose or key within ``spec.max_tries`` draws.
    """

    skel = load_skeleton(skel)
    spec = spec.validate()
    intr = load_intrinsics(intrinsics)
    dist = scene_distance(skel, intr) if distance is None else float(distance)
    t = skel.table
    rot = np.asarray(sorted(int(s) for s in t.rot_slot if s >= 0), dtype=np.int64)
    base = np.array([0.0, dist, 0.0])
    check = _Checker(skel, intr)
    T = spec.frames
    out = np.empty((T, skel.n_genome), dtype=np.float64)
    body = skel.random_genomes(rng, 1)[0]  # lengths and radii of the one body (and a first draw)

    def fresh_key():
        for _ in range(spec.max_tries):
            g = skel.random_genomes(rng, 1)[0]
            keep = np.ones(skel.n_genome, dtype=bool)
            keep[rot] = False
            keep[:7] = False
            g[keep] = body[keep]  # the same body
            off = rng.uniform(-1.0, 1.0, size=3) * spec.wander * dist
            off[1] *= 0.5  # less wander in depth
            g[0:3] = base + off
            if check.ok(g):
                return g
        raise InputError(f"synthetic sequence: no acceptable {skel.name!r} pose in {spec.max_tries} draws at "
                         f"{dist:.3g} m; raise max_tries or the distance")

    def next_key(prev: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """A key n frames after ``prev`` and the n frames up to it (every one acceptable)."""
        for _ in range(spec.max_tries):
            g = prev.copy()
            g[rot] = np.clip(prev[rot] + rng.uniform(-spec.motion, spec.motion, size=len(rot)), 0.0, 1.0)
            g[3:7] = _random_turn(rng, prev[3:7], spec.turn)
            off = rng.uniform(-1.0, 1.0, size=3) * spec.wander * dist
            off[1] *= 0.5
            g[0:3] = base + off
            seg = _between(prev, g, n)
            if all(check.ok(x) for x in seg):
                return g, seg
        raise InputError(f"synthetic sequence: no acceptable {skel.name!r} motion key in {spec.max_tries} draws; "
                         "lower motion, turn or wander, or raise max_tries")

    starts = [0] + list(spec.cuts) + [T]
    for a, b in zip(starts[:-1], starts[1:]):  # one smooth piece between cuts
        key = fresh_key()
        out[a] = key
        span = b - 1 - a  # frames after the piece's first key
        m = max(1, int(round(span / spec.key_every))) if span else 0
        bounds = [a + int(round(k * span / m)) for k in range(m + 1)] if m else [a]
        for f0, f1 in zip(bounds[:-1], bounds[1:]):  # keys about key_every apart, the last on the piece's end
            key, seg = next_key(key, f1 - f0)
            out[f0 + 1:f1 + 1] = seg[1:]
    return out


def _between(a: np.ndarray, b: np.ndarray, n: int) -> list:
    """The n + 1 genomes from key a (s = 0) to key b (s = 1), eased."""
    out = []
    for s in _ease(np.linspace(0.0, 1.0, n + 1)):
        g = a + s * (b - a)
        g[3:7] = _slerp(a[3:7], b[3:7], float(s))
        out.append(g)
    return out


def render_sequence(skel, spec: SequenceSpec, *, seed: int = 0, intrinsics="paper", noise: bool = False,
                    device=None, distance: float | None = None, progress=None) -> Sequence:
    """Draw a trajectory (:func:`make_trajectory`) and ray-trace every frame.

    Args:
        skel: a skeleton, preset name or file.
        spec: the motion; seed: the recording's seed (``default_rng([seed, SEQUENCE_STREAM])``).
        intrinsics: the camera; noise: Kinect-like depth noise (:func:`warpose.synth.add_depth_noise`).
        device: Warp device of the ray tracer; distance: camera-to-root distance [m].
        progress: optional callable(done, total) after every frame.

    Raises:
        InputError: no acceptable motion, or a frame that shows fewer than 64 pixels.
    """

    skel = load_skeleton(skel)
    spec = spec.validate()
    intr = load_intrinsics(intrinsics)
    rng = np.random.default_rng([int(seed), SEQUENCE_STREAM])
    genomes = make_trajectory(skel, spec, rng, intrinsics=intr, distance=distance)
    depths, clouds = [], []
    for i, g in enumerate(genomes):
        depth, link, _ = render_scene(skel, g, intr, device=device)
        if int((link >= 0).sum()) < _MIN_POINTS:
            raise InputError(f"synthetic sequence: frame {i} shows {int((link >= 0).sum())} pixels of the "
                             f"skeleton, fewer than {_MIN_POINTS}; use a larger camera image or a nearer distance")
        if noise:
            depth = add_depth_noise(depth, rng)
        depths.append(depth)
        clouds.append(depth_to_points(depth, intr, source=f"synthetic frame {i}"))
        if progress is not None:
            progress(i + 1, len(genomes))
    return Sequence(genomes=genomes, depth=depths, points=clouds, intrinsics=intr, fps=spec.fps, cuts=spec.cuts,
                    spec=spec, skeleton=skel)


def write_sequence(skel, spec: SequenceSpec, out_dir, *, seed: int = 0, intrinsics="paper", noise: bool = False,
                   device=None, progress=None, force: bool = False) -> list[Path]:
    """Write a synthetic recording to ``out_dir`` (the layout of the module docstring); every
    file atomically, each truth file last, ``dataset.json`` "complete": true at the end.

    A folder that holds another recording or data set (or other files) is refused, unless
    ``force``: then the old one's files are removed first
    (:func:`~warpose.synth.claim_dataset_folder`); the same recording is written again.

    Returns:
        The T truth-file paths, in frame order.
    """


    skel = load_skeleton(skel)
    spec = spec.validate()
    intr = load_intrinsics(intrinsics)
    if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and 0 <= seed <= 2**32 - 1):
        raise OptionError(f"seed must be an integer in 0..2**32 - 1, got {seed!r}")
    out = Path(out_dir)
    check_output_folder(out, what="recording folder")
    manifest = {"format": DATASET_FORMAT, "images": spec.frames, "seed": int(seed), "skeleton": skel.name,
                "noise": bool(noise), "intrinsics": intr.to_dict(), "complete": False,
                "sequence": {"format": SEQUENCE_FORMAT, **{k: v for k, v in asdict(spec).items() if k != "max_tries"},
                             "cuts": list(spec.cuts)}}
    with output_lock(out, what="recording folder"):
        claim_dataset_folder(out, manifest, force=force)  # before the work: a refusal costs nothing
        return _write_frames(skel, spec, out, manifest, seed, intr, noise, device, progress)


def _write_frames(skel, spec, out, manifest, seed, intr, noise, device, progress) -> list[Path]:
    seq = render_sequence(skel, spec, seed=seed, intrinsics=intr, noise=noise, device=device, progress=progress)
    write_atomic(out / "dataset.json", to_json(manifest, source=str(out / "dataset.json")))
    write_atomic(out / "intrinsics.json", to_json(intr.to_dict(), source=str(out / "intrinsics.json")))
    paths = []
    for i, g in enumerate(seq.genomes):
        dname, cname, tname = image_names(i)
        write_depth_png(out / dname, seq.depth[i], depth_scale=DEPTH_SCALE)
        write_point_cloud(out / cname, seq.points[i])
        scene = Scene(genome=g, pose=skel.pose(g), depth=seq.depth[i], points=seq.points[i], intrinsics=intr,
                      link=None, noise=bool(noise), distance=float(np.linalg.norm(g[0:3])), skeleton=skel.name)
        d = scene_truth(skel, scene, seed=seed, index=i, depth_file=dname, cloud_file=cname).to_dict()
        d.update(frame=i, time=i / spec.fps, cut=i in spec.cuts)
        write_atomic(out / tname, to_json(d, source=str(out / tname)))
        paths.append(out / tname)
    manifest["complete"] = True
    write_atomic(out / "dataset.json", to_json(manifest, source=str(out / "dataset.json")))
    return paths
