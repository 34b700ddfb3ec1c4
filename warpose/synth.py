"""Synthetic depth images of randomly posed skeletons (paper Section 4.3).

A scene is one pose drawn with the initialisation protocol of Section 3.3 (a normalised
Gaussian root quaternion, every link parameter uniform in [0, 1]) whose root is placed on
the optical axis of the virtual camera, at a distance that fits the skeleton's size in the
field of view. Poses whose links intersect (the collision pairs of Eq. 1) or whose capsules
leave the image are rejected and drawn again; self-occlusion is kept. The depth image is
ray-traced analytically (:func:`warpose.render.render_depth`, a Warp kernel) and
back-projected into world points (:func:`warpose.io.depth_to_points`).

World frame: Z up, meters, the camera at the origin looking along +Y (:mod:`warpose.camera`).

The data-set folder :func:`write_dataset` writes, and the :class:`~warpose.dataset.Truth` record of
each image, are described in :mod:`warpose.dataset`.

Image ``i`` of a data set is drawn from ``np.random.default_rng([seed, i, DATA_STREAM])`` alone,
so a data set can be extended or partly regenerated and gives the same images (the extra
word keeps it apart from the ``default_rng([seed, i])`` stream that :mod:`warpose.paper`
draws the initial populations from).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera import CAMERA_TO_WORLD, Intrinsics, load_intrinsics
from .dataset import (
    DATA_STREAM,
    DATASET_FORMAT,
    DEPTH_SCALE,
    TRUTH_FORMAT,
    Truth,
    check_dataset,
    dataset_files,
    image_names,
    load_truth,
    reusable_image,
)
from .errors import InputError, OptionError
from .geometry64 import collision_pairs_hit, segment_distance
from .io import check_output_folder, depth_to_points, read_json, to_json, write_atomic, write_depth_png, write_point_cloud
from .jobs.lock import LOCK_FILE, output_lock
from .models import import_model
from .models.render import concat_parts, render_mesh_depth
from .record import PoseRecord
from .render import render_depth
from .skel.sampling import SAMPLERS, FreePoses
from .skeleton import Pose, Skeleton, load_skeleton

__all__ = [
    "Scene",
    "Truth",
    "random_scene",
    "render_scene",
    "write_dataset",
    "load_truth",
    "max_reach",
    "scene_distance",
    "collision_pairs_hit",
    "in_frame",
    "segment_distance",
    "add_depth_noise",
    "surface_points",
    "TRUTH_FORMAT",
    "DEPTH_SCALE",
    "KINECT_NOISE",
    "DATA_STREAM",
    "image_names",
    "scene_truth",
    "render_mesh_scene",
    "RENDERS",
    "check_dataset",
    "DATASET_FORMAT",
    "claim_dataset_folder",
    "SAMPLERS",
]

KINECT_NOISE = 1.425e-3  # sigma(z) = KINECT_NOISE * z^2 [m], z in m
_MIN_POINTS = 64  # a scene must give at least a predictor's worth of points
_NEAR = 0.05  # [m] nothing may come closer to the camera plane than this


# --------------------------------------------------------------------------- geometry


def _capsules(skel: Skeleton, pose: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Core segments (A, B) and radii of a pose's links, float64."""
    a, b = pose.segments()
    return a, b, np.asarray(pose.radius, dtype=np.float64)


def in_frame(skel: Skeleton, pose: Pose, intrinsics, *, margin: float = 1.0) -> bool:
    """Whether every capsule of the pose lies inside the camera's field of view.

    The view is the pyramid through the camera centre and the image rectangle shrunk by
    ``margin`` pixels (pixel centres are at integer coordinates, so the image spans
    ``[-0.5, W - 0.5]``). A capsule is the Minkowski sum of its core segment and a ball, so
    it lies inside that convex pyramid exactly when both end balls do: each end's signed
    distance to the four side planes must be at least its radius, and it must be in front
    of the camera by more than its radius plus 5 cm. Links that can never have a length
    (zero upper bound) are skipped.
    """
    intr = load_intrinsics(intrinsics)
    a, b, r = _capsules(skel, pose)
    geo = skel.table.geometric
    ends = np.concatenate([a[geo], b[geo]], axis=0)  # (2L', 3) world
    rad = np.concatenate([r[geo], r[geo]])
    if len(ends) == 0:
        return True
    cam = ends @ CAMERA_TO_WORLD  # world -> camera (x right, y down, z forward)
    x, y, z = cam[:, 0], cam[:, 1], cam[:, 2]
    m = float(margin)
    u0, u1 = -0.5 + m, intr.width - 0.5 - m
    v0, v1 = -0.5 + m, intr.height - 0.5 - m
    if u1 <= u0 or v1 <= v0:
        raise OptionError(f"frame margin {margin} px leaves no image of {intr.width}x{intr.height}")
    ku0, ku1 = (u0 - intr.cx) / intr.fx, (u1 - intr.cx) / intr.fx
    kv0, kv1 = (v0 - intr.cy) / intr.fy, (v1 - intr.cy) / intr.fy
    ok = z - rad > _NEAR
    ok &= (x - ku0 * z) / math.hypot(1.0, ku0) >= rad
    ok &= (ku1 * z - x) / math.hypot(1.0, ku1) >= rad
    ok &= (y - kv0 * z) / math.hypot(1.0, kv0) >= rad
    ok &= (kv1 * z - y) / math.hypot(1.0, kv1) >= rad
    return bool(np.all(ok))


def max_reach(skel: Skeleton) -> float:
    """The farthest any capsule point can be from the root [m]: the largest sum of the
    links' maximum lengths along a chain from the root (a capsule spans [0, l] along its
    axis and never reaches farther than l from its start)."""
    t = skel.table
    reach = np.zeros(skel.n_links)
    for k in range(skel.n_links):  # parents come first
        p = t.parent[k]
        reach[k] = float(t.len_hi[k]) + (reach[p] if p >= 0 else 0.0)
    return float(reach.max()) if len(reach) else 0.0


def scene_distance(skel: Skeleton, intrinsics="paper", *, quantile: float = 0.9, samples: int = 512) -> float:
    """Distance [m] from the camera to the root of a synthetic pose, fitted to the skeleton's
    size: the ball about the root that holds the whole pose just fits the narrower half
    field of view for a ``quantile`` of random poses.

    The ball's radius is the pose's extent, the farthest capsule point from the root, never
    more than :func:`max_reach`. Random poses (Section 3.3) seldom stretch a chain fully, so
    the extent's ``quantile`` over ``samples`` poses of a fixed generator is used (the
    humanoid: about 0.66 of its 1.94 m reach, 3.1 m away with the paper's camera; the
    spider: 0.85 of 0.34 m, 0.7 m away). The rest that leave the image are rejected by
    :func:`random_scene`. Deterministic: it depends on the skeleton and camera alone.
    """
    intr = load_intrinsics(intrinsics)
    if not (0.0 < quantile <= 1.0):
        raise OptionError(f"quantile must be in (0, 1], got {quantile!r}")
    half_x = math.atan2(min(intr.cx + 0.5, intr.width - 0.5 - intr.cx), intr.fx)
    half_y = math.atan2(min(intr.cy + 0.5, intr.height - 0.5 - intr.cy), intr.fy)
    half = min(half_x, half_y)
    if half <= 0.0:
        raise OptionError("the camera's principal point is outside its image")
    reach = max_reach(skel)
    rho = reach
    if skel.table.geometric.any() and samples > 0:
        g = skel.random_genomes(np.random.default_rng(0x5EED), int(samples))
        g[:, 0:3] = 0.0
        pose = skel.pose(g)
        a, b = pose.segments()
        geo = skel.table.geometric
        r = pose.radius[:, geo]
        ext = np.maximum(np.linalg.norm(a[:, geo], axis=-1), np.linalg.norm(b[:, geo], axis=-1)) + r
        rho = min(float(np.quantile(ext.max(axis=1), quantile)), reach)
    rho = max(rho, 1e-3)
    return max(rho / math.sin(half), rho + 2 * _NEAR)


# --------------------------------------------------------------------------- scenes


@dataclass
class Scene:
    """One synthetic depth image and the pose that made it.

    Attributes:
        genome: (G,) the true genome (root position [m], quaternion (x, y, z, w), link
            parameters in [0, 1]).
        pose: the skeleton :class:`~warpose.skeleton.Pose` of ``genome`` (float64).
        depth: (H, W) float64 camera-frame z of the nearest surface [m], 0 = no hit (noisy
            and quantised to 1 mm when ``noise``).
        points: (N, 3) float64 world points [m], the back-projected valid pixels, row-major.
        intrinsics: the camera.
        link: (H, W) int32 index of the link each pixel sees, -1 = no hit.
        noise: whether depth noise was added.
        tries: poses drawn until one was accepted.
        rejected: the poses refused before it, by reason (``collision``: intersecting itself;
            ``frame``: leaving the image; ``points``: too small), and ``link_draws``: one
            link's draws refused while drawing link by link (:mod:`warpose.skel.sampling`).
        distance: camera-to-root distance [m].
        skeleton: the skeleton's name.
    """

    genome: np.ndarray
    pose: Pose
    depth: np.ndarray
    points: np.ndarray
    intrinsics: Intrinsics
    link: np.ndarray
    noise: bool = False
    tries: int = 1
    distance: float = 0.0
    skeleton: str = ""
    pixels: tuple = field(default=None, repr=False)
    rejected: dict = field(default_factory=dict)


def surface_points(pose: Pose, n: int, rng: np.random.Generator) -> np.ndarray:
    """n points (n, 3) [m] spread over the capsule surfaces of one posed individual: a random
    link, a random spot along its core segment, a random direction at its radius (a cloud
    with no camera, for tests and benchmarks)."""
    a, b = pose.segments()
    k = rng.integers(0, len(pose.radius), size=n)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return a[k] + rng.random((n, 1)) * (b[k] - a[k]) + u * pose.radius[k][:, None]


def add_depth_noise(depth: np.ndarray, rng: np.random.Generator, *, coefficient: float = KINECT_NOISE,
                    quantum: float = 1e-3) -> np.ndarray:
    """Kinect-like depth noise: Gaussian with sigma = coefficient * z^2 [m] on every valid
    pixel, then quantisation to ``quantum`` [m] (1 mm). Invalid pixels (0) stay 0; a noisy
    value that would fall to or below 0 is clipped to one quantum."""
    d = np.asarray(depth, dtype=np.float64).copy()
    hit = d > 0.0
    z = d[hit]
    z = z + rng.normal(size=z.shape) * coefficient * z * z
    z = np.maximum(np.rint(z / quantum), 1.0) * quantum
    d[hit] = z
    return d


def render_scene(skel: Skeleton, genome, intrinsics="paper", *, device=None):
    """Ray-trace one genome: (depth float64 (H, W) [m], link int32 (H, W), pose)."""
    pose = skel.pose(np.asarray(genome, dtype=np.float64))
    a, b, r = _capsules(skel, pose)
    r = np.where(skel.table.geometric, r, 0.0)  # never-long links are invisible
    depth, link = render_depth(a, b, r, load_intrinsics(intrinsics), device=device)
    return depth.astype(np.float64), link, pose


def render_mesh_scene(model, genome, intrinsics="paper", *, device=None):
    """Ray-trace one genome of an imported model against its link meshes themselves, each
    posed rigidly with its body (:meth:`warpose.models.tree.ModelMap.posed_meshes`), through
    Warp's mesh BVH: (depth float64 (H, W) [m], body index int32 (H, W), -1 = no hit, pose)."""
    g = np.asarray(genome, dtype=np.float64)
    v, f, part = concat_parts(model.posed_meshes(g))
    depth, link = render_mesh_depth(v, f, part, load_intrinsics(intrinsics), device=device)
    return depth.astype(np.float64), link, model.skeleton.pose(g)


RENDERS = ("capsules", "mesh")


def random_scene(skel, rng: np.random.Generator, *, intrinsics="paper", device=None, noise: bool = False,
                 max_tries: int = 1000, distance: float | None = None, margin: float = 1.0,
                 render: str = "capsules", model=None, sampler: str = "auto") -> Scene:
    """Draw a random pose in front of the camera and ray-trace its depth image.

    The pose follows the initialisation protocol of Section 3.3 (normalised Gaussian root
    quaternion, link parameters uniform in [0, 1]); its root sits on the optical axis at
    ``distance`` (default :func:`scene_distance`). A pose is drawn again when two links of a
    collision pair intersect (float64 segment distance < r_i + r_j), when a capsule leaves
    the image (see :func:`in_frame`; also any hit on the border pixels) or when fewer than
    64 pixels see it. Only the skeleton's collision pairs count as intersecting: an imported
    model's pairs that touch at its rest pose are not among them (``exclude_pairs``).

    Args:
        skel: a :class:`~warpose.skeleton.Skeleton` or anything ``load_skeleton`` takes.
        rng: the NumPy generator everything random is drawn from.
        intrinsics: the camera (preset name, dict, JSON file or Intrinsics).
        device: Warp device of the ray tracer.
        noise: add Kinect-like depth noise (sigma = 1.425e-3 z^2 m) then 1 mm quantisation.
        max_tries: poses to draw before giving up.
        distance: camera-to-root distance [m]; default from the skeleton's reach.
        margin: pixels kept free at the image border.
        render: ``"capsules"`` (the skeleton's own capsules, analytically) or ``"mesh"`` (the
            link meshes of ``model``, through Warp's mesh BVH; the link image then holds body
            indices). The pose and its rejection tests are the same for both.
        model: the :class:`~warpose.models.tree.ModelMap` of ``render="mesh"`` (or a model
            file); ``skel`` is then its skeleton.
        sampler: ``"pose"`` (whole poses), ``"links"`` (drawn link by link) or ``"auto"``
            (whole poses, link by link once 64 intersected: the laikago, the dog); see
            :class:`warpose.skel.sampling.FreePoses`. The refused are in :attr:`Scene.rejected`.

    Raises:
        InputError: no acceptable pose within ``max_tries`` draws.
    """
    if render not in RENDERS:
        raise OptionError(f"render must be one of {', '.join(RENDERS)}, got {render!r}")
    if model is not None and not hasattr(model, "posed_meshes"):
        model = import_model(model)
    if render == "mesh":
        if model is None:
            raise OptionError("render='mesh' needs a model (a URDF, MJCF or UsdSkel file) to take the meshes from")
        skel = model.skeleton
    skel = load_skeleton(skel)
    intr = load_intrinsics(intrinsics)
    if not (isinstance(max_tries, (int, np.integer)) and max_tries >= 1):
        raise OptionError(f"max_tries must be an integer >= 1, got {max_tries!r}")
    dist = scene_distance(skel, intr) if distance is None else float(distance)
    if not (math.isfinite(dist) and dist > 0):
        raise OptionError(f"distance must be a positive number of meters, got {distance!r}")
    root = np.array([0.0, dist, 0.0])  # world: on the optical axis (+Y)
    poses = FreePoses(skel, sampler)
    reasons = poses.rejected
    for tries in range(1, int(max_tries) + 1):
        g = poses.draw(rng, root)
        if g is None:
            continue
        pose = skel.pose(g)
        if not in_frame(skel, pose, intr, margin=margin):
            reasons["frame"] += 1
            continue
        if render == "mesh":
            depth, link, pose = render_mesh_scene(model, g, intr, device=device)
        else:
            depth, link, pose = render_scene(skel, g, intr, device=device)
        hit = link >= 0
        if hit[0].any() or hit[-1].any() or hit[:, 0].any() or hit[:, -1].any():
            reasons["frame"] += 1
            continue
        if int(hit.sum()) < _MIN_POINTS:
            reasons["points"] += 1
            continue
        if noise:
            depth = add_depth_noise(depth, rng)

        points, pixels = depth_to_points(depth, intr, return_pixels=True, source=f"synthetic {skel.name}")
        return Scene(genome=g, pose=pose, depth=depth, points=points, intrinsics=intr, link=link, noise=bool(noise),
                     tries=tries, distance=dist, skeleton=skel.name, pixels=pixels, rejected=dict(reasons))
    raise InputError(
        f"random_scene: no acceptable {skel.name!r} pose in {max_tries} draws at {dist:.3g} m "
        f"(rejected: {reasons['collision']} intersecting, {reasons['frame']} leaving the image, "
        f"{reasons['points']} too small" + (f"; {reasons['link_draws']} link draws intersecting" if poses.by_links else "")
        + "); raise max_tries or the distance"
    )


# --------------------------------------------------------------------------- data sets


def scene_truth(skel: Skeleton, scene: Scene, *, seed: int = 0, index: int = 0, depth_file: str = "",
                cloud_file: str = "") -> Truth:
    """The :class:`Truth` record of a scene."""
    return Truth(
        **PoseRecord.fields_of(skel, scene.genome),
        intrinsics=scene.intrinsics,
        depth_scale=DEPTH_SCALE,
        noise=scene.noise,
        seed=int(seed),
        index=int(index),
        distance=float(scene.distance),
        depth_file=depth_file,
        cloud_file=cloud_file,
        n_points=int(len(scene.points)),
    )


def write_dataset(skel, n: int = 128, out_dir="synthetic", *, seed: int = 0, intrinsics="paper", noise: bool = False,
                  device=None, progress=None, skip_existing: bool = False, max_tries: int = 1000,
                  render: str = "capsules", model=None, force: bool = False, sampler: str = "auto",
                  stats: dict | None = None) -> list[Path]:
    """Write ``n`` synthetic images of ``skel`` to ``out_dir`` (see the module docstring).

    Image ``i`` is :func:`random_scene` with ``np.random.default_rng([seed, i, DATA_STREAM])``. Every file
    is written atomically (temporary file, then rename), the truth JSON last, so a truth file
    only exists once its image is complete.

    Args:
        skel: a :class:`~warpose.skeleton.Skeleton`, a preset name or a skeleton file.
        n: number of images.
        out_dir: the folder (created).
        seed: data-set seed.
        intrinsics: the camera; noise: add depth noise; device: Warp device of the ray tracer.
        progress: optional callable(done, total) after every image.
        skip_existing: keep images whose three files exist already, with the same seed,
            noise and camera (resume); otherwise every image is written anew.
        max_tries, render, model: see :func:`random_scene` (``render="mesh"``: the images of
            ``model``'s meshes, ``skel`` is its skeleton and may be None).
        force: write into a folder that holds another data set (or other files): the old
            data set's files are removed first (see :func:`claim_dataset_folder`).
        sampler: see :func:`random_scene`.
        stats: a dict that gets the counts of the images drawn here (reused ones are not):
            ``images``, ``poses`` drawn, and the rejected ones by reason (``collision``,
            ``frame``, ``points``, ``link_draws``; see :attr:`Scene.rejected`).

    Returns:
        The ``n`` truth-file paths, in image order.

    Raises:
        OptionError: the folder holds another data set or other files (and not ``force``).
        FolderInUseError: another warpose run writes in the folder.
        InputError: the folder cannot be written (checked before any image is drawn), or a
            file cannot be written part-way (a full disk): the message counts the images on
            disk, and ``dataset.json`` stays ``"complete": false`` so nothing takes the set
            for whole; an existing file is never replaced by a broken one.
    """
    if model is not None and not hasattr(model, "posed_meshes"):
        model = import_model(model)
    if model is not None and skel is None:
        skel = model.skeleton
    skel = load_skeleton(skel)
    intr = load_intrinsics(intrinsics)
    if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1):
        raise OptionError(f"number of images must be an integer >= 1, got {n!r}")
    if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and 0 <= seed <= 2**32 - 1):
        raise OptionError(f"seed must be an integer in 0..2**32 - 1, got {seed!r}")
    out = Path(out_dir)
    check_output_folder(out, what="data-set folder")
    manifest = {"format": DATASET_FORMAT, "images": int(n), "seed": int(seed), "skeleton": skel.name, "noise": bool(noise),
                "intrinsics": intr.to_dict(), "complete": False}
    if render != "capsules":
        manifest["render"] = render
    keep = (lambda i, tpath: reusable_image(tpath, skel, intr, seed, noise, i)) if skip_existing else None
    with output_lock(out, what="data-set folder"):
        claim_dataset_folder(out, manifest, force=force, keep=keep)
        write_atomic(out / "dataset.json", to_json(manifest, source=str(out / "dataset.json")))
        write_atomic(out / "intrinsics.json", to_json(intr.to_dict(), source=str(out / "intrinsics.json")))
        try:
            paths = _write_images(skel, int(n), out, seed, intr, noise, device, progress, skip_existing, max_tries,
                                  render=render, model=model, sampler=sampler, stats=stats)
        except InputError as e:
            done = sum(1 for i in range(int(n)) if (out / image_names(i)[2]).is_file())
            raise InputError(f"{out}: data set incomplete, {done} of {int(n)} images on disk ({e}); "
                             f"{out / 'dataset.json'} says complete: false; rerun to finish") from None
        manifest["complete"] = True
        write_atomic(out / "dataset.json", to_json(manifest, source=str(out / "dataset.json")))
    return paths


def _same_set(old, new: dict) -> list[str]:
    """What differs between a folder's ``dataset.json`` and the one about to be written, but
    the image count and whether it is complete: [] for the same data set."""
    if not isinstance(old, dict):
        return ["its dataset.json is no data-set record"]
    a = {k: v for k, v in old.items() if k not in ("images", "complete")}
    b = {k: v for k, v in json.loads(json.dumps(new)).items() if k not in ("images", "complete")}
    out = []
    for k in sorted(set(a) | set(b)):
        if a.get(k) != b.get(k):
            out.append(f"{k} differs" if isinstance(a.get(k), dict) or isinstance(b.get(k), dict)
                       else f"{k} {a.get(k)!r} there, {b.get(k)!r} now")
    return out


def claim_dataset_folder(out: Path, manifest: dict, *, force: bool = False, keep=None) -> None:
    """Make ``out`` ready for the data set ``manifest`` describes (``dataset.json``'s record),
    so that no image of another data set is left beside the new ones.

    The folder may be new or empty, or hold this same data set (the same record but for its
    image count, which may grow: a rerun finishes or extends it, image ``i`` is the same image).
    Anything else is refused: another data set (another seed, skeleton, camera, noise or
    recording, or more images than asked, whose extra images would stay), files of the layout
    without a record, or files that are no data set's. With ``force`` the old data set's own
    files (:func:`~warpose.dataset.dataset_files`) are removed first, but the images ``keep``
    accepts (``keep(index, truth path)``, the images a resume reuses); other files are left.

    Raises:
        OptionError: the folder holds something else (and not ``force``), naming it.
    """
    out = Path(out)
    owned = dataset_files(out)
    others = sorted(p.name for p in out.iterdir() if p not in owned and p.name != LOCK_FILE) if out.is_dir() else []
    if not owned and not others:
        return
    n = int(manifest["images"])
    record = out / "dataset.json"
    why = []
    if record in owned:
        try:
            old = read_json(record, "data-set record")
        except (InputError, RecursionError) as e:
            old, why = None, [f"its dataset.json cannot be read ({e})"]
        if old is not None:
            why = _same_set(old, manifest)
            had = old.get("images") if isinstance(old, dict) else None
            if not why and isinstance(had, int) and had > n:
                why = [f"{had} images there, {n} now"]
    else:  # image files or a camera file, but no record of what they are
        why = [f"{', '.join(sorted(p.name for p in owned)[:3])} but no dataset.json"]
    extra = sorted({i for i in owned.values() if i is not None and i >= n})
    if extra and not why:
        why = [f"images {extra[0]:04d}..{extra[-1]:04d} beyond the {n} asked"]
    if others:
        shown = ", ".join(others[:3]) + (f" and {len(others) - 3} more" if len(others) > 3 else "")
        why.append(f"{len(others)} file(s) of no data set: {shown}")
    if not why:
        return
    if not force:
        kind = "another data set" if owned else "other files"
        raise OptionError(f"{out}: the folder is not empty, it holds {kind} ({'; '.join(why)}); give a new or empty "
                          "--out, or --force to remove the old data set's files first" +
                          (" (other files are kept)" if others else ""))
    for p, i in owned.items():
        if i is not None and i < n and keep is not None and keep(i, out / image_names(i)[2]) and not p.name.startswith("."):
            continue
        try:
            p.unlink()
        except FileNotFoundError:
            pass
        except OSError as e:
            raise InputError(f"{p}: cannot remove the old data set's file ({e.strerror or e})") from None


def _write_images(skel, n, out, seed, intr, noise, device, progress, skip_existing, max_tries, render="capsules",
                  model=None, sampler="auto", stats=None) -> list[Path]:
    paths = []
    if stats is not None:
        for k in ("images", "poses", "collision", "frame", "points", "link_draws"):
            stats.setdefault(k, 0)
    for i in range(int(n)):
        dname, cname, tname = image_names(i)
        tpath = out / tname
        if skip_existing and reusable_image(tpath, skel, intr, seed, noise, i):
            paths.append(tpath)
            if progress is not None:
                progress(i + 1, int(n))
            continue
        rng = np.random.default_rng([int(seed), i, DATA_STREAM])
        scene = random_scene(skel, rng, intrinsics=intr, device=device, noise=noise, max_tries=max_tries,
                             render=render, model=model, sampler=sampler)
        if stats is not None:
            stats["images"] += 1
            stats["poses"] += scene.tries
            for k, v in scene.rejected.items():
                stats[k] = stats.get(k, 0) + int(v)
        write_depth_png(out / dname, scene.depth, depth_scale=DEPTH_SCALE)
        write_point_cloud(out / cname, scene.points)
        truth = scene_truth(skel, scene, seed=seed, index=i, depth_file=dname, cloud_file=cname)
        write_atomic(tpath, to_json(truth.to_dict(), source=str(tpath)))
        paths.append(tpath)
        if progress is not None:
            progress(i + 1, int(n))
    return paths


