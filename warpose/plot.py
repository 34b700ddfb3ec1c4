"""Pictures of fitted poses, predictor usage and skeletons (PNG, matplotlib with the Agg backend).

Matplotlib (a dependency) is imported lazily inside the functions, so ``import warpose.plot``
stays cheap. Figures are built on their own Agg canvas, never through
the pyplot figure manager, and every PNG is written atomically: to a temporary file in the
target folder, then renamed over the target, so a reader never sees half a picture.

Conventions (those of :mod:`warpose.camera`): world points are Z-up meters with the camera at
the origin looking along +Y; pixel ``(u, v)`` = (column, row) =
``(fx * x / z + cx, fy * y / z + cy)`` of the camera-frame point ``(x, y, z)``, pixel centres
at integer coordinates (as :func:`warpose.io.depth_to_points` back-projects them).
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .camera import Intrinsics, load_intrinsics, world_to_camera
from .errors import InputError

__all__ = [
    "result_picture",
    "link_sides",
    "link_colors",
    "facing",
    "predictor_histogram",
    "skeleton_picture",
    "project_points",
    "skeleton_pixels",
    "MAX_CLOUD_POINTS",
    "track_plot",
]

#: At most this many cloud points are drawn in a 3D view (a fixed-seed random subset).
MAX_CLOUD_POINTS = 20_000
_NEAR = 1e-3  # [m] camera-frame z below which a point is behind the camera and not projected


# --------------------------------------------------------------------------- projection


def project_points(points, intrinsics: Intrinsics | str | dict = "kinect") -> tuple[np.ndarray, np.ndarray]:
    """Project world points into the image of the warpose camera.

    Args:
        points: (N, 3) world points [m] (Z up, camera at the origin looking along +Y).
        intrinsics: an :class:`~warpose.camera.Intrinsics` or anything
            :func:`~warpose.camera.load_intrinsics` accepts (preset name, JSON path, dict).

    Returns:
        ``(uv, z)``: ``uv`` (N, 2) float64 pixel coordinates (column u, row v), pixel centres at
        integers; ``z`` (N,) camera-frame depth [m]. Points with ``z <= 1 mm`` (at or behind the
        camera) get ``uv = NaN``.
    """
    intr = load_intrinsics(intrinsics)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cam = world_to_camera(p)
    z = cam[:, 2]
    uv = np.full((len(p), 2), np.nan)
    ok = z > _NEAR
    uv[ok, 0] = intr.fx * cam[ok, 0] / z[ok] + intr.cx
    uv[ok, 1] = intr.fy * cam[ok, 1] / z[ok] + intr.cy
    return uv, z


@dataclass
class _Posed:
    """What the pictures need of one posed skeleton (all world, float64)."""

    name: str
    link_names: list
    origin: np.ndarray  # (L, 3)
    end: np.ndarray  # (L, 3)
    radius: np.ndarray  # (L,)
    joints: np.ndarray  # (J, 3)
    info: str  # the statistics line of a title
    parent: np.ndarray | None = None  # (L,) parent link of each link, -1 the root; None unknown


def _quat_axis(q: np.ndarray) -> np.ndarray:
    """Local +Z of (L, 4) quaternions (x, y, z, w), normalised first."""
    from .skeleton import quat_normalize, quat_rotate

    return quat_rotate(quat_normalize(q), np.array([0.0, 0.0, 1.0]))


def _posed(obj) -> _Posed:
    """An InferResult, a (skeleton, genome) pair or a skeleton Pose -> :class:`_Posed`."""
    from .skeleton import Pose, load_skeleton

    if hasattr(obj, "link_origin") and hasattr(obj, "link_rotation"):  # an InferResult (duck-typed)
        try:
            origin = np.asarray(obj.link_origin, dtype=np.float64).reshape(-1, 3)
            rot = np.asarray(obj.link_rotation, dtype=np.float64).reshape(-1, 4)
            length = np.asarray(obj.link_length, dtype=np.float64).reshape(-1)
            radius = np.asarray(obj.link_radius, dtype=np.float64).reshape(-1)
            joints = np.asarray(obj.joint_positions, dtype=np.float64).reshape(-1, 3)
        except (TypeError, ValueError) as e:
            raise InputError(f"result: malformed link arrays ({e})") from None
        L = len(origin)
        if not (len(rot) == len(length) == len(radius) == L):
            raise InputError(
                f"result: link arrays disagree in length (origin {L}, rotation {len(rot)}, "
                f"length {len(length)}, radius {len(radius)})"
            )
        end = origin + _quat_axis(rot) * length[:, None]
        names = list(getattr(obj, "link_names", None) or [f"link {k}" for k in range(L)])
        parent = None
        try:
            sk = obj.skeleton_object() if getattr(obj, "skeleton_def", None) else None
            if sk is not None and sk.n_links == L:
                parent = np.asarray(sk.table.parent)
        except Exception:  # noqa: BLE001 - the picture does without the tree (no tip labels)
            parent = None
        fit = getattr(obj, "fitness", float("nan"))
        info = (
            f"skeleton {getattr(obj, 'skeleton', '?')}  |  variant {getattr(obj, 'variant', '?')}  |  "
            f"fitness {float(fit):.5g}  |  {int(getattr(obj, 'evals', 0)):,} evaluations"
        )
        return _Posed(str(getattr(obj, "skeleton", "?")), names, origin, end, radius, joints, info, parent)
    if isinstance(obj, Pose):
        if obj.origin.ndim != 2:
            raise InputError(f"pose: give the pose of one individual, got origin shape {obj.origin.shape}")
        L = obj.origin.shape[0]
        return _Posed("pose", [f"link {k}" for k in range(L)], obj.origin, obj.end, obj.radius, obj.joints(), "pose")
    if isinstance(obj, (tuple, list)) and len(obj) == 2:
        skel = load_skeleton(obj[0])
        try:
            genome = np.asarray(obj[1], dtype=np.float64)
            pose = skel.pose(genome)
        except (TypeError, ValueError) as e:
            raise InputError(f"genome for skeleton {skel.name!r}: {e}") from None
        if pose.origin.ndim != 2:
            raise InputError(f"genome: give one individual (G,), got shape {genome.shape}")
        info = f"skeleton {skel.name}  |  {skel.n_links} links, {skel.dof_count} degrees of freedom"
        return _Posed(skel.name, skel.link_names, pose.origin, pose.end, pose.radius, pose.joints(), info,
                      np.asarray(skel.table.parent))
    raise InputError(
        f"expected an InferResult, a (skeleton, genome) pair or a Pose, got {type(obj).__name__}"
    )


def skeleton_pixels(result_or_pose, intrinsics: Intrinsics | str | dict = "kinect"):
    """Where a posed skeleton lands in the image (what :func:`result_picture` overlays).

    Args:
        result_or_pose: an :class:`~warpose.api.InferResult`, a ``(skeleton, genome)`` pair
            (skeleton: a :class:`~warpose.skeleton.Skeleton`, preset name or file) or a one-individual
            :class:`~warpose.skeleton.Pose`.
        intrinsics: camera intrinsics (default the ``kinect`` preset).

    Returns:
        ``(start, end, joints)``: (L, 2) pixels (u, v) of each link's start and far end, and
        (J, 2) pixels of the joints (root first); NaN where a point is behind the camera.
    """
    p = _posed(result_or_pose)
    return project_points(p.origin, intrinsics)[0], project_points(p.end, intrinsics)[0], project_points(p.joints, intrinsics)[0]


# --------------------------------------------------------------------------- helpers


def _points(points, what: str = "points") -> np.ndarray:
    """(N, 3) float64 with non-finite rows dropped; (0, 3) for None."""
    if points is None:
        return np.zeros((0, 3))
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{what}: not an array of numbers") from None
    if p.size == 0:
        return np.zeros((0, 3))
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{what}: points must have shape (N, 3), got {p.shape}")
    return p[np.isfinite(p).all(axis=1)]


def _subsample(p: np.ndarray, n: int = MAX_CLOUD_POINTS) -> np.ndarray:
    if len(p) <= n:
        return p
    idx = np.sort(np.random.default_rng(0).choice(len(p), size=n, replace=False))
    return p[idx]


def _figure(figsize):
    """A matplotlib Figure on its own Agg canvas (no pyplot state touched)."""
    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:
        matplotlib.use("Agg")  # select the Agg backend before pyplot is ever imported
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path) -> Path:
    """Save ``fig`` as PNG to ``path`` atomically (:func:`warpose.io._atomic_write`)."""
    from .io import _atomic_write

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            fig.savefig(f, format="png", dpi=fig.dpi)

    return _atomic_write(p, write, "picture", suffix=".tmp.png")


def _link_colors(n: int) -> np.ndarray:
    """(n, 4) distinct RGBA colours."""
    import matplotlib

    cmap = matplotlib.colormaps["tab20" if n > 10 else "tab10"]
    k = cmap.N
    order = list(range(0, k, 2)) + list(range(1, k, 2)) if k == 20 else list(range(k))
    return np.array([cmap(order[i % k]) for i in range(n)])


def _side_of(name: str) -> str:
    """"left", "right" or "centre" from a link or joint name (``hand_l``, ``l_hand``, ``hand.L``,
    ``LeftHand``, ``left_foot``, ``upper_arm_r`` ...)."""
    n = str(name)
    # tokens split on separators and case changes: "LeftUpLeg" -> left, up, leg; "hand_l" -> hand, l
    tokens = [t.lower() for t in re.findall(r"[A-Z]?[a-z]+|[A-Z]+(?![a-z])|\d+", n.replace(".", "_"))]
    if any(t in ("l", "left", "lft") for t in tokens):
        return "left"
    if any(t in ("r", "right", "rgt") for t in tokens):
        return "right"
    return "centre"


def _unsided(name: str) -> str:
    """A name without its side word: ``hand_l`` and ``hand_r`` -> ``hand``."""
    tokens = re.findall(r"[A-Z]?[a-z]+|[A-Z]+(?![a-z])|\d+", str(name).replace(".", "_"))
    return "_".join(t.lower() for t in tokens if t.lower() not in ("l", "r", "left", "right", "lft", "rgt"))


def link_sides(names) -> list[str]:
    """Each link's side, ``"left"``, ``"right"`` or ``"centre"``, from its name (see the
    colours of :func:`link_colors`)."""
    return [_side_of(n) for n in names]


def _leg_groups(names) -> list[int | None]:
    """The limb a link belongs to where names end in a limb number (``upper_0``, ``lower_0``):
    that number; else None."""
    out = []
    for n in names:
        m = re.search(r"(\d+)$", str(n))
        out.append(int(m.group(1)) if m else None)
    return out


#: Colour families: left limbs blue, right limbs red (orange-red), the centre (torso, head) green.
SIDE_CMAPS = {"left": "Blues", "right": "Reds", "centre": "Greens"}
SIDE_WORDS = {"left": "left: blue", "right": "right: red", "centre": "centre: green"}


def link_colors(names) -> np.ndarray:
    """(L, 4) RGBA colours of links that make a pose's handedness visible.

    Links named left (``_l``, ``left``, ``L``...) are shades of blue, links named right shades
    of red, the others green, each family running from light (near the body) to dark (the
    tips) in link order; so a fit with left and right swapped shows blue where red should be.
    Without left/right names, links whose names end in a limb number (a spider's ``upper_0``,
    ``lower_0``) share one hue per limb, light to dark; otherwise distinct colours.
    """
    import matplotlib

    names = list(names)
    L = len(names)
    sides = link_sides(names)
    if any(sd != "centre" for sd in sides):
        out = np.zeros((L, 4))
        for side, cmap_name in SIDE_CMAPS.items():
            idx = [k for k in range(L) if sides[k] == side]
            # mirrored links (hand_l, hand_r) share a key, so they get the same shade of their family
            keys = list(dict.fromkeys(_unsided(names[k]) for k in idx))
            cmap = matplotlib.colormaps[cmap_name]
            for k in idx:
                pos = keys.index(_unsided(names[k]))
                out[k] = cmap(0.45 + 0.45 * pos / max(len(keys) - 1, 1))
        return out
    groups = _leg_groups(names)
    if all(g is not None for g in groups) and len(set(groups)) > 1:
        base = matplotlib.colormaps["tab10"]
        ids = sorted(set(groups))
        out = np.zeros((L, 4))
        for gi, g in enumerate(ids):
            idx = [k for k in range(L) if groups[k] == g]
            rgb = np.asarray(base(gi % 10)[:3])
            for j, k in enumerate(idx):
                t = j / max(len(idx) - 1, 1)  # 0 near the body: lighter; 1 the tip: darker
                c = (1 - t) * (0.55 * rgb + 0.45) + t * (0.75 * rgb)
                out[k] = (*np.clip(c, 0, 1), 1.0)
        return out
    return _link_colors(L)


def _tips(posed: "_Posed") -> list[int]:
    """Links no other link starts from (hands, feet, head, a spider's lower legs)."""
    if posed.parent is None:
        return []
    par = set(int(p) for p in np.asarray(posed.parent).reshape(-1))
    return [k for k in range(len(posed.origin)) if k not in par]


def facing(posed_or_result) -> str | None:
    """Which way a left/right-named pose faces, seen from the camera (at the origin, looking
    along +Y): ``"front"`` (the pose faces the camera: its left on the image's right),
    ``"back"`` (its back to the camera: its left on the image's left), or ``None`` for a
    skeleton without left and right links. Forward is (right-to-left) x up, up the direction
    of the centre links (pelvis to head)."""
    posed = posed_or_result if isinstance(posed_or_result, _Posed) else _posed(posed_or_result)
    sides = np.array(link_sides(posed.link_names))
    if not ((sides == "left").any() and (sides == "right").any()):
        return None
    mid = 0.5 * (posed.origin + posed.end)
    r2l = mid[sides == "left"].mean(axis=0) - mid[sides == "right"].mean(axis=0)
    up = (posed.end - posed.origin)[sides == "centre"].sum(axis=0) if (sides == "centre").any() else np.zeros(3)
    if np.linalg.norm(up) < 1e-9:
        up = np.array([0.0, 0.0, 1.0])
    fwd = np.cross(r2l, up)
    to_camera = -mid.mean(axis=0)  # the camera sits at the world origin
    return "front" if float(fwd @ to_camera) > 0 else "back"


def _side_legend(fig, posed: "_Posed", colors, *, ncol_max: int = 9, note: str = ""):
    """A legend of the links, left-side links first, then the centre, then the right, with a
    title saying which colour is which side."""
    from matplotlib.lines import Line2D

    L = len(posed.origin)
    sides = link_sides(posed.link_names)
    rank = {"left": 0, "centre": 1, "right": 2}
    order = sorted(range(L), key=lambda k: (rank[sides[k]], k))
    handles = [Line2D([], [], color=colors[k], lw=4) for k in order]
    labels = [posed.link_names[k] for k in order]
    present = [sd for sd in ("left", "right", "centre") if sd in sides]
    title = None
    if "left" in present or "right" in present:
        title = "links by side, " + ", ".join(SIDE_WORDS[sd] for sd in present) + note
    leg = fig.legend(handles, labels, loc="lower center", ncol=min(L, ncol_max), fontsize=8, frameon=False,
                     title=title, title_fontsize=9)
    return leg


def _rasterize(points: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """The nearest camera depth per pixel of the projected cloud, NaN where no point lands.

    A sparse cloud gets up to two hole-filling passes (an empty pixel takes the nearest depth of
    its 3 x 3 neighbours) so that it reads as a surface.
    """
    H, W = intr.height, intr.width
    img = np.full((H, W), np.inf)
    if len(points):
        uv, z = project_points(points, intr)
        ok = np.isfinite(uv).all(axis=1)
        u = np.rint(uv[ok, 0]).astype(np.int64)
        v = np.rint(uv[ok, 1]).astype(np.int64)
        z = z[ok]
        inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
        np.minimum.at(img, (v[inside], u[inside]), z[inside])
        filled = np.isfinite(img)
        if filled.any():
            rows, cols = np.nonzero(filled)
            box = (rows.max() - rows.min() + 1) * (cols.max() - cols.min() + 1)
            for _ in range(2):
                if filled.sum() >= 0.5 * box:
                    break
                pad = np.pad(img, 1, constant_values=np.inf)
                nb = np.min([pad[1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] for dr in (-1, 0, 1) for dc in (-1, 0, 1)], axis=0)
                img = np.where(filled, img, nb)
                filled = np.isfinite(img)
    img[~np.isfinite(img)] = np.nan
    return img


def _capsule_mesh(o, e, r, n_theta: int = 14, n_hemi: int = 4):
    """Quads (F, 4, 3) and unit normals (F, 3) of a capsule spanning o..e with radius r: a
    cylinder between the core ends plus two hemispheres."""
    o = np.asarray(o, dtype=np.float64)
    e = np.asarray(e, dtype=np.float64)
    d = e - o
    ln = float(np.linalg.norm(d))
    z = d / ln if ln > 1e-12 else np.array([0.0, 0.0, 1.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, helper)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = min(float(r), 0.5 * ln) if ln > 1e-12 else float(r)
    a = o + z * r  # core segment ends
    b = o + z * (ln - r) if ln > 1e-12 else o
    phi = np.concatenate([np.linspace(-np.pi / 2, 0.0, n_hemi + 1), np.linspace(0.0, np.pi / 2, n_hemi + 1)])
    centre = np.concatenate([np.repeat(a[None], n_hemi + 1, 0), np.repeat(b[None], n_hemi + 1, 0)])
    theta = np.linspace(0.0, 2 * np.pi, n_theta + 1)
    radial = np.cos(theta)[:, None] * x + np.sin(theta)[:, None] * y  # (T, 3)
    nrm = np.cos(phi)[:, None, None] * radial[None] + np.sin(phi)[:, None, None] * z  # (P, T, 3)
    pts = centre[:, None, :] + r * nrm
    quads = np.stack([pts[:-1, :-1], pts[:-1, 1:], pts[1:, 1:], pts[1:, :-1]], axis=2).reshape(-1, 4, 3)
    fn = (nrm[:-1, :-1] + nrm[:-1, 1:] + nrm[1:, 1:] + nrm[1:, :-1]).reshape(-1, 3)
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-12)
    return quads, fn


def _view_dir(elev: float, azim: float) -> np.ndarray:
    el, az = np.radians(elev), np.radians(azim)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def _draw_capsules(ax, posed: _Posed, colors, *, elev: float, azim: float, alpha: float = 0.9, zorder: int = 2):
    """All capsules of a pose as one shaded Poly3DCollection (so faces are depth-sorted together);
    zero-radius links as lines."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    light = _view_dir(elev + 25.0, azim - 30.0)
    quads, fcol = [], []
    for k in range(len(posed.origin)):
        o, e, r = posed.origin[k], posed.end[k], float(posed.radius[k])
        if r <= 1e-9:
            if np.linalg.norm(e - o) > 1e-9:
                seg = np.stack([o, e])
                ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=colors[k], lw=2.5, zorder=zorder + 1)
            continue
        q, n = _capsule_mesh(o, e, r)
        shade = 0.35 + 0.65 * np.clip(n @ light, 0.0, 1.0)
        c = np.clip(np.asarray(colors[k][:3])[None] * shade[:, None], 0, 1)
        quads.append(q)
        fcol.append(np.concatenate([c, np.full((len(c), 1), alpha)], axis=1))
    if quads:
        pc = Poly3DCollection(np.concatenate(quads), facecolors=np.concatenate(fcol), edgecolors="none",
                              linewidths=0.0, zorder=zorder)
        ax.add_collection3d(pc)


def _equal_3d(ax, *arrays, pad: float = 0.05):
    """Equal-aspect cube limits around the given (N, 3) arrays."""
    allp = np.concatenate([a.reshape(-1, 3) for a in arrays if a is not None and a.size])
    lo, hi = allp.min(0), allp.max(0)
    c = 0.5 * (lo + hi)
    h = 0.5 * float(np.max(hi - lo)) * (1 + pad) + 1e-3
    ax.set_xlim(c[0] - h, c[0] + h)
    ax.set_ylim(c[1] - h, c[1] + h)
    ax.set_zlim(c[2] - h, c[2] + h)
    ax.set_box_aspect((1, 1, 1))


# --------------------------------------------------------------------------- result picture


def _result_figure(result_or_pose, points, *, depth=None, intrinsics=None, title=None, color=None):
    """Build (not save) the figure of :func:`result_picture`."""
    import matplotlib
    from matplotlib import patheffects
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    posed = _posed(result_or_pose)
    pts = _points(points)
    intr = load_intrinsics("kinect" if intrinsics is None else intrinsics)
    L = len(posed.origin)
    colors = link_colors(posed.link_names)
    tips = _tips(posed)

    fig = _figure((19.5, 7.4))

    # (1) depth image (or the projected cloud) with the skeleton overlaid
    ax = fig.add_axes((0.035, 0.13, 0.29, 0.74))
    if depth is not None:
        try:
            img = np.array(depth, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError("depth: not an array of numbers") from None
        if img.ndim != 2:
            raise InputError(f"depth: must be an (H, W) image, got shape {img.shape}")
        if img.shape != (intr.height, intr.width):
            raise InputError(
                f"depth image is {img.shape[1]}x{img.shape[0]} (WxH) but the intrinsics are for "
                f"{intr.width}x{intr.height}; pass the camera's intrinsics"
            )
        img[~np.isfinite(img) | (img <= 0)] = np.nan
        panel = "depth image + fitted skeleton"
    else:
        img = _rasterize(pts, intr)
        panel = "cloud projected into the camera + fitted skeleton"
    cmap = matplotlib.colormaps["gray_r"].with_extremes(bad="#1b1f2a")
    valid = img[np.isfinite(img)]
    vmin, vmax = (np.percentile(valid, [1, 99]) if valid.size else (0.0, 1.0))
    if vmax <= vmin:
        vmin, vmax = vmin - 0.5, vmax + 0.5
    vmin, vmax = vmin - 0.15 * (vmax - vmin + 0.1), vmax + 0.1 * (vmax - vmin)
    if color is not None:  # the colour image under the skeleton instead of the depth
        rgb = np.asarray(color)
        if rgb.ndim != 3 or rgb.shape[2] not in (3, 4) or rgb.shape[:2] != (intr.height, intr.width):
            raise InputError(f"colour image: must be {intr.width}x{intr.height} RGB like the depth, got shape {rgb.shape}")
        ax.imshow(rgb, interpolation="nearest")
        panel = panel.replace("depth image", "colour image")
    else:
        im = ax.imshow(np.ma.masked_invalid(img), cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
        from mpl_toolkits.axes_grid1 import make_axes_locatable

        cb = fig.colorbar(im, cax=make_axes_locatable(ax).append_axes("right", size="3%", pad=0.06))
        cb.set_label("depth [m]")

    start = project_points(posed.origin, intr)[0]
    end = project_points(posed.end, intr)[0]
    jpx = project_points(posed.joints, intr)[0]
    ok = np.isfinite(start).all(1) & np.isfinite(end).all(1) & (np.linalg.norm(posed.end - posed.origin, axis=1) > 1e-9)
    segs = np.stack([start, end], axis=1)[ok]
    lc = LineCollection(segs, colors=colors[ok], linewidths=3.0, zorder=3, capstyle="round")
    lc.set_path_effects([patheffects.Stroke(linewidth=5.0, foreground="black"), patheffects.Normal()])
    ax.add_collection(lc)
    jok = np.isfinite(jpx).all(1)
    ax.scatter(jpx[jok, 0], jpx[jok, 1], s=22, c="white", edgecolors="black", linewidths=0.8, zorder=4)
    for k in tips:  # name the far end of every limb (hand_l, shin_r ...): which side is which
        uv = end[k]
        if np.isfinite(uv).all() and -0.5 <= uv[0] <= intr.width - 0.5 and -0.5 <= uv[1] <= intr.height - 0.5:
            t = ax.annotate(posed.link_names[k], xy=(uv[0], uv[1]), xytext=(6, -6), textcoords="offset points",
                            fontsize=8, color=colors[k], fontweight="bold", zorder=5, annotation_clip=True)
            t.set_path_effects([patheffects.Stroke(linewidth=2.5, foreground="black"), patheffects.Normal()])
    ax.set_xlim(-0.5, intr.width - 0.5)
    ax.set_ylim(intr.height - 0.5, -0.5)
    ax.set_aspect("equal")
    face = facing(posed)
    if face is not None:
        panel += ("\nthe fit faces the camera: its left (blue) on the image's right" if face == "front" else
                  "\nthe fit has its back to the camera: its left (blue) on the image's left")
    ax.set_title(panel, fontsize=10)
    ax.set_xlabel("u [pixel]")
    ax.set_ylabel("v [pixel]")

    # (2), (3) two 3D views of the cloud with the capsules
    cloud = _subsample(pts)
    views = (("front (from the camera)", 8.0, -90.0, "y"), ("side (from +X)", 8.0, 0.0, "x"))
    size = float(np.clip(4000.0 / max(len(cloud), 1), 0.4, 6.0))
    for i, (name, elev, azim, edge_on) in enumerate(views):
        a3 = fig.add_axes((0.345 + 0.33 * i, 0.08, 0.32, 0.76), projection="3d", computed_zorder=False)
        if len(cloud):  # the cloud first, the capsules (partly transparent) over it
            a3.scatter(cloud[:, 0], cloud[:, 1], cloud[:, 2], s=size, c="#1d3f8f", alpha=0.45, depthshade=False,
                       linewidths=0, zorder=1)
        _draw_capsules(a3, posed, colors, elev=elev, azim=azim, alpha=0.8, zorder=2)
        for k in tips:
            a3.text(*posed.end[k], f" {posed.link_names[k]}", fontsize=7, color=colors[k] * np.array([0.8, 0.8, 0.8, 1.0]),
                    fontweight="bold", zorder=6)
        _equal_3d(a3, cloud, posed.origin, posed.end, posed.end + posed.radius[:, None], posed.origin - posed.radius[:, None])
        a3.view_init(elev=elev, azim=azim)
        a3.set_title(f"{name}: {len(cloud):,} of {len(pts):,} points", fontsize=10)
        for axis in "xyz":
            if axis == edge_on:  # the axis pointing at the viewer: its ticks would pile up
                getattr(a3, f"set_{axis}ticklabels")([])
            else:
                getattr(a3, f"set_{axis}label")(f"{axis.upper()} [m]")
        a3.tick_params(labelsize=7)

    _side_legend(fig, posed, colors, note=" (a fit with left and right swapped explains the cloud as well: "
                 "check which side each colour is on)")
    head = f"{title}\n" if title else ""
    fig.suptitle(head + posed.info, fontsize=12, y=0.985)
    return fig


def result_picture(path, result_or_pose, points, *, depth=None, intrinsics=None, title=None, color=None) -> Path:
    """One PNG of a fitted pose: the skeleton over the depth image, and two 3D views.

    Panel 1 is the depth image (or, without one, the cloud projected into the camera and
    z-buffered) with the skeleton projected onto it: links as coloured segments from their
    start to their far end, joints as white dots. Panels 2 and 3 are a front view (from the
    camera) and a side view (from +X) of the cloud (a fixed random subset of at most
    :data:`MAX_CLOUD_POINTS` points) with the capsules drawn as shaded surfaces, one colour per
    link (the legend names them). The title gives skeleton, variant, fitness and evaluations.

    So that a fit with left and right swapped (which explains the cloud as well as the true one)
    can be seen for what it is, links are coloured by side (:func:`link_colors`: left blue,
    right red, centre green), the far end of every limb is labelled with its link's name in the
    image and the front view, and the image panel says whether the fit faces the camera or has
    its back to it (:func:`facing`).

    Args:
        path: the PNG to write (its folder is created).
        result_or_pose: an :class:`~warpose.api.InferResult`, a ``(skeleton, genome)`` pair
            (skeleton: a :class:`~warpose.skeleton.Skeleton`, preset name or file; genome (G,)),
            or a one-individual :class:`~warpose.skeleton.Pose`.
        points: (N, 3) world cloud [m] (Z up); non-finite rows are skipped; may be empty.
        depth: optional (H, W) depth image [m] (0 or NaN invalid) matching the intrinsics.
        color: optional (H, W, 3) colour image registered to the depth, drawn under the skeleton.
        intrinsics: camera intrinsics (anything :func:`~warpose.camera.load_intrinsics`
            accepts); default the ``kinect`` preset.
        title: optional first title line, above the statistics.

    Returns:
        The path written.

    Raises:
        InputError: malformed points, depth, result or genome, or a depth image whose size is
            not the intrinsics'.
    """
    fig = _result_figure(result_or_pose, points, depth=depth, intrinsics=intrinsics, title=title, color=color)
    return _save(fig, path)


# --------------------------------------------------------------------------- predictor histogram


def predictor_histogram(path, points, usage, *, depth_shape=None, pixels=None, intrinsics=None) -> Path:
    """How often each point was selected in the predictor (Fig. 8 of the paper), as a PNG.

    The cloud's silhouette is drawn in grey on a dark background; every point that was used is
    drawn on top with a colour intensity proportional to its count (the ``hot`` colour map,
    linear from 0 to the largest count; the most used points drawn last).

    With ``pixels`` (the ``(rows, cols)`` that :func:`warpose.io.depth_to_points` returns with
    ``return_pixels=True``) points sit on their own pixels of an image of ``depth_shape`` (default
    the intrinsics' size when given, else just large enough); without, they are projected
    through ``intrinsics`` (default ``kinect``).

    Args:
        path: the PNG to write.
        points: (N, 3) world cloud [m].
        usage: (N,) non-negative counts (e.g. ``InferResult._predictor_usage``).
        depth_shape: optional (H, W) of the image the pixels index.
        pixels: optional ``(rows, cols)``, two (N,) integer arrays.
        intrinsics: camera intrinsics for the projection (and the default image size).

    Returns:
        The path written.

    Raises:
        InputError: shapes that disagree, negative or non-finite counts, pixels outside
            ``depth_shape``.
    """
    import matplotlib
    from matplotlib.colors import ListedColormap, Normalize

    try:
        p = np.asarray(points, dtype=np.float64)
        cnt = np.asarray(usage, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError("predictor_histogram: points and usage must be numeric arrays") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"predictor_histogram: points must have shape (N, 3), got {p.shape}")
    if len(cnt) != len(p):
        raise InputError(f"predictor_histogram: {len(cnt)} usage counts for {len(p)} points")
    if not np.all(np.isfinite(cnt)) or (cnt < 0).any():
        raise InputError("predictor_histogram: usage counts must be finite and >= 0")

    if pixels is not None:
        try:
            rows, cols = (np.asarray(a).reshape(-1) for a in pixels)
        except (TypeError, ValueError):
            raise InputError("predictor_histogram: pixels must be a (rows, cols) pair of arrays") from None
        if len(rows) != len(p) or len(cols) != len(p):
            raise InputError(f"predictor_histogram: pixels give {len(rows)} rows and {len(cols)} cols for {len(p)} points")
        rows = rows.astype(np.int64)
        cols = cols.astype(np.int64)
        if depth_shape is not None:
            H, W = (int(x) for x in tuple(depth_shape)[:2])
        elif intrinsics is not None:
            intr = load_intrinsics(intrinsics)
            H, W = intr.height, intr.width
        else:
            H = int(rows.max()) + 1 if len(rows) else 1
            W = int(cols.max()) + 1 if len(cols) else 1
        if len(rows) and (rows.min() < 0 or cols.min() < 0 or rows.max() >= H or cols.max() >= W):
            raise InputError(f"predictor_histogram: pixels fall outside the {W}x{H} (WxH) image")
        sil = np.zeros((H, W), dtype=bool)
        sil[rows, cols] = True
        u, v = cols.astype(np.float64), rows.astype(np.float64)
        mode = "points on their depth pixels"
    else:
        intr = load_intrinsics("kinect" if intrinsics is None else intrinsics)
        H, W = intr.height, intr.width
        sil = np.isfinite(_rasterize(_points(p), intr))
        uv, _ = project_points(p, intr)
        u, v = uv[:, 0], uv[:, 1]
        mode = "points projected through the intrinsics"

    fig = _figure((10.0, 8.0))
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(sil.astype(float), cmap=ListedColormap(["#0b0b12", "#4a4d57"]), vmin=0, vmax=1, interpolation="nearest")
    used = (cnt > 0) & np.isfinite(u) & np.isfinite(v)
    top = float(cnt.max()) if cnt.size else 0.0
    norm = Normalize(vmin=0.0, vmax=max(top, 1.0))
    cmap = matplotlib.colormaps["hot"]
    if used.any():
        idx = np.nonzero(used)[0]
        idx = idx[np.argsort(cnt[idx], kind="stable")]  # most used on top
        s = 14.0 if len(idx) < 2000 else (5.0 if len(idx) < 20000 else 1.5)
        sc = ax.scatter(u[idx], v[idx], c=cnt[idx], cmap=cmap, norm=norm, s=s, linewidths=0, marker="s")
    else:
        import matplotlib.cm as cm

        sc = cm.ScalarMappable(norm=norm, cmap=cmap)
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    cb = fig.colorbar(sc, cax=make_axes_locatable(ax).append_axes("right", size="3%", pad=0.08))
    cb.set_label("times selected in the predictor")
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("u [pixel]")
    ax.set_ylabel("v [pixel]")
    ax.set_title(
        f"predictor usage ({mode})\n{int(used.sum()):,} of {len(p):,} points selected, "
        f"most often {top:g} times, {cnt.sum():g} selections in all",
        fontsize=11,
    )
    return _save(fig, path)


# --------------------------------------------------------------------------- skeleton picture


def skeleton_picture(path, skel, genome=None) -> Path:
    """A skeleton's pose in 3D with its link names (for ``warpose skeleton --draw``).

    Args:
        path: the PNG to write.
        skel: a :class:`~warpose.skeleton.Skeleton`, a preset name or a skeleton file.
        genome: optional (G,) genome; default :meth:`~warpose.skeleton.Skeleton.neutral_genome` (the rest pose)
            (root at the origin, joint angles at zero, lengths and radii mid-range).

    Returns:
        The path written.

    Raises:
        SkeletonError: an unknown or invalid skeleton.
        InputError: a genome of the wrong size.
    """
    from matplotlib.lines import Line2D

    from .skeleton import load_skeleton

    sk = load_skeleton(skel)
    g = sk.neutral_genome() if genome is None else genome
    posed = _posed((sk, g))
    L = len(posed.origin)
    colors = link_colors(posed.link_names)
    elev, azim = 18.0, -62.0

    fig = _figure((10.0, 10.0))
    fig.subplots_adjust(left=0.0, right=1.0, top=0.92, bottom=0.08)
    ax = fig.add_subplot(1, 1, 1, projection="3d", computed_zorder=False)
    _draw_capsules(ax, posed, colors, elev=elev, azim=azim, alpha=0.45, zorder=1)
    for k in range(L):
        seg = np.stack([posed.origin[k], posed.end[k]])
        ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="black", lw=1.2, zorder=3)
    j = posed.joints
    ax.scatter(j[:, 0], j[:, 1], j[:, 2], s=18, c="black", depthshade=False, zorder=4)
    ax.text(*j[0], f" {sk.root}", fontsize=8, color="0.2", zorder=5)
    span = float(np.ptp(np.concatenate([posed.origin, posed.end]), axis=0).max()) + 1e-3
    for k, name in enumerate(posed.link_names):
        mid = 0.5 * (posed.origin[k] + posed.end[k])
        # offset each label sideways from the link so labels of nearby links separate
        off = np.array([0.0, 0.0, 0.02 * span]) + 0.03 * span * np.sign(mid[0]) * np.array([1.0, 0.0, 0.0])
        ax.text(*(mid + off), name, fontsize=8, color=colors[k] * np.array([0.6, 0.6, 0.6, 1.0]),
                fontweight="bold", zorder=6)
    _equal_3d(ax, posed.origin, posed.end, posed.end + posed.radius[:, None], posed.origin - posed.radius[:, None])
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_zlabel("Z [m]")
    _side_legend(fig, posed, colors, ncol_max=6)
    what = "rest pose (joint angles zero, lengths and radii mid-range)" if genome is None else "given pose"
    fig.suptitle(f"skeleton {sk.name!r}: {sk.n_links} links, {sk.dof_count} degrees of freedom, {what}", fontsize=12)
    return _save(fig, path)


# --------------------------------------------------------------------------- track plot


def track_plot(path, rows, *, title: str | None = None) -> Path:
    """Fitness and seconds per frame over a tracked recording (``warpose track``'s track.png).

    Args:
        path: the PNG to write.
        rows: the track's results as dicts (lines of ``track.jsonl``: ``fitness`` and a
            ``track`` record with ``frame``, ``mode`` and ``seconds``).
        title: optional title.

    Returns:
        The path written. Frames that got a full search (the first, and re-inits after a
        track loss) are marked.
    """
    if not rows:
        raise InputError("track plot: no frame to plot")
    frame = np.array([r["track"]["frame"] for r in rows], dtype=np.int64)
    fit = np.array([r["fitness"] for r in rows], dtype=np.float64)
    sec = np.array([r["track"]["seconds"] for r in rows], dtype=np.float64)
    mode = [r["track"]["mode"] for r in rows]
    fig = _figure((8.0, 5.0))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(frame, fit, color="tab:blue", lw=1.2, label="fitness (Eq. 1)")
    ref = [r["track"].get("reference") for r in rows]
    rf = np.array([np.nan if x is None else x for x in ref], dtype=np.float64)
    if np.isfinite(rf).any():
        ax1.plot(frame, rf, color="tab:gray", lw=0.8, ls=":", label="loss reference (recent median, last full search)")
    for kind, color, label in (("start", "tab:green", "full search (first frame)"),
                               ("reinit", "tab:red", "track lost: full search again")):
        sel = [i for i, m in enumerate(mode) if m == kind]
        if sel:
            ax1.scatter(frame[sel], fit[sel], color=color, s=18, zorder=3, label=label)
            for i in sel:
                ax2.axvline(frame[i], color=color, lw=0.6, alpha=0.6)
    ax1.set_ylabel("fitness")
    ax1.legend(fontsize=7, loc="lower left")
    ax1.grid(alpha=0.3)
    ax2.plot(frame, sec, color="tab:orange", lw=1.2)
    ax2.set_ylabel("seconds per frame")
    ax2.set_xlabel("frame")
    ax2.set_yscale("log" if sec.max() > 20 * max(np.median(sec), 1e-9) else "linear")
    ax2.grid(alpha=0.3)
    if title:
        ax1.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)
