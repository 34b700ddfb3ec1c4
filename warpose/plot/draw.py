"""How pictures draw: figures on their own Agg canvas, saved atomically; link colours by side
(left blue, right red, centre green) and which way a pose faces; capsules as shaded surfaces.
Matplotlib is imported at the top of the functions that need it."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np

from ..io import atomic_write
from .posed import Posed, posed_of

__all__ = ["new_figure", "save_png", "palette", "link_sides", "link_colors", "facing", "side_legend", "capsule_quads",
           "view_dir", "tips_of", "draw_capsules", "equal_3d", "SIDE_CMAPS", "SIDE_WORDS"]


def new_figure(figsize):
    """A matplotlib Figure on its own Agg canvas (no pyplot state touched)."""
    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:
        matplotlib.use("Agg")  # select the Agg backend before pyplot is ever imported
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=100)
    FigureCanvasAgg(fig)
    return fig


def save_png(fig, path) -> Path:
    """Save ``fig`` as PNG to ``path`` atomically (:func:`warpose.io.atomic_write`)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            fig.savefig(f, format="png", dpi=fig.dpi)

    return atomic_write(p, write, "picture", suffix=".tmp.png")


def palette(n: int) -> np.ndarray:
    """(n, 4) distinct RGBA colours."""
    import matplotlib

    cmap = matplotlib.colormaps["tab20" if n > 10 else "tab10"]
    k = cmap.N
    order = list(range(0, k, 2)) + list(range(1, k, 2)) if k == 20 else list(range(k))
    return np.array([cmap(order[i % k]) for i in range(n)])


def side_of(name: str) -> str:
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


def unsided(name: str) -> str:
    """A name without its side word: ``hand_l`` and ``hand_r`` -> ``hand``."""
    tokens = re.findall(r"[A-Z]?[a-z]+|[A-Z]+(?![a-z])|\d+", str(name).replace(".", "_"))
    return "_".join(t.lower() for t in tokens if t.lower() not in ("l", "r", "left", "right", "lft", "rgt"))


def link_sides(names) -> list[str]:
    """Each link's side, ``"left"``, ``"right"`` or ``"centre"``, from its name (see the
    colours of :func:`link_colors`)."""
    return [side_of(n) for n in names]


def leg_groups(names) -> list[int | None]:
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
            keys = list(dict.fromkeys(unsided(names[k]) for k in idx))
            cmap = matplotlib.colormaps[cmap_name]
            for k in idx:
                pos = keys.index(unsided(names[k]))
                out[k] = cmap(0.45 + 0.45 * pos / max(len(keys) - 1, 1))
        return out
    groups = leg_groups(names)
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
    return palette(L)


def tips_of(posed: "Posed") -> list[int]:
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
    posed = posed_or_result if isinstance(posed_or_result, Posed) else posed_of(posed_or_result)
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


def side_legend(fig, posed: "Posed", colors, *, ncol_max: int = 9, note: str = ""):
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


def capsule_quads(o, e, r, n_theta: int = 14, n_hemi: int = 4):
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


def view_dir(elev: float, azim: float) -> np.ndarray:
    el, az = np.radians(elev), np.radians(azim)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def draw_capsules(ax, posed: Posed, colors, *, elev: float, azim: float, alpha: float = 0.9, zorder: int = 2):
    """All capsules of a pose as one shaded Poly3DCollection (so faces are depth-sorted together);
    zero-radius links as lines."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    light = view_dir(elev + 25.0, azim - 30.0)
    quads, fcol = [], []
    for k in range(len(posed.origin)):
        o, e, r = posed.origin[k], posed.end[k], float(posed.radius[k])
        if r <= 1e-9:
            if np.linalg.norm(e - o) > 1e-9:
                seg = np.stack([o, e])
                ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=colors[k], lw=2.5, zorder=zorder + 1)
            continue
        q, n = capsule_quads(o, e, r)
        shade = 0.35 + 0.65 * np.clip(n @ light, 0.0, 1.0)
        c = np.clip(np.asarray(colors[k][:3])[None] * shade[:, None], 0, 1)
        quads.append(q)
        fcol.append(np.concatenate([c, np.full((len(c), 1), alpha)], axis=1))
    if quads:
        pc = Poly3DCollection(np.concatenate(quads), facecolors=np.concatenate(fcol), edgecolors="none",
                              linewidths=0.0, zorder=zorder)
        ax.add_collection3d(pc)


def equal_3d(ax, *arrays, pad: float = 0.05):
    """Equal-aspect cube limits around the given (N, 3) arrays."""
    allp = np.concatenate([a.reshape(-1, 3) for a in arrays if a is not None and a.size])
    lo, hi = allp.min(0), allp.max(0)
    c = 0.5 * (lo + hi)
    h = 0.5 * float(np.max(hi - lo)) * (1 + pad) + 1e-3
    ax.set_xlim(c[0] - h, c[0] + h)
    ax.set_ylim(c[1] - h, c[1] + h)
    ax.set_zlim(c[2] - h, c[2] + h)
    ax.set_box_aspect((1, 1, 1))
