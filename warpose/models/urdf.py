"""URDF robots as kinematic models (a small reader of its own, on :mod:`xml.etree`).

What is read: ``<link>`` with its ``<visual>`` elements (its ``<collision>`` elements where it
has no visual; ``geometry="collision"`` to prefer those), each a box, cylinder, sphere, mesh
(any format trimesh reads, ``package://`` and relative paths resolved from the file's folder
and its parents) or pybullet's capsule; ``<joint>`` of type revolute (rotation DOF with its
``<limit>``), continuous (a full turn), prismatic (a length DOF with its ``<limit>``), fixed
(the child folds into its parent), floating (only from a ``world`` link to the base) and
pybullet's spherical (a ball, unlimited). The link without a parent is the floating base,
warpose's root. Everything else (inertia, dynamics, transmissions, gazebo tags) is ignored.

Frames: a joint's ``<origin xyz rpy>`` places the child link's frame in the parent's
(``rpy`` fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)); its ``<axis>``
(default 1 0 0) is in the child's frame; a visual's ``<origin>`` is in its link's frame.
"""

from __future__ import annotations

import math
import os
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import SkeletonError, WarposeWarning
from ..skel.format import MAX_LINKS
from .tree import Body, Geometry, Joint, KinematicModel
from .fit import CapsuleFit

__all__ = ["read_urdf", "rpy_matrix", "UP_AXES"]

_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "spherical", "planar")

# rest-frame rotation that makes a model authored with the given up axis Z-up
UP_AXES = {
    "z": np.eye(3),
    "y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),  # +Y -> +Z (90 deg about X)
    "x": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),  # +X -> +Z
}


def rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _count_links(data: bytes) -> int:
    """The ``<link>`` elements of a URDF's ``<robot>``, counted while parsing and given up
    past :data:`MAX_LINKS` + 1 (so a file of 100,000 links is refused after its first
    thousand); 0 where the XML is broken (the full parse says why)."""
    parser = ET.XMLPullParser(events=("start", "end"))
    depth = count = 0
    try:
        for i in range(0, len(data), 1 << 16):
            parser.feed(data[i:i + (1 << 16)])
            for ev, el in parser.read_events():
                if ev == "start":
                    depth += 1
                    if depth == 2 and el.tag == "link":
                        count += 1
                        if count > MAX_LINKS:
                            return count
                else:
                    depth -= 1
                    if depth <= 1:
                        el.clear()  # keep memory flat
    except ET.ParseError:
        return 0
    return count


def _inside(path: str, folder: str) -> bool:
    """True where ``path`` is ``folder`` or below it (both absolute, normalised)."""
    try:
        return os.path.commonpath([path, folder]) == folder
    except ValueError:  # different drives
        return False


class _Reader:
    def __init__(self, path: Path):
        self.path = path
        self.src = str(path)

    def err(self, what: str, msg: str) -> SkeletonError:
        return SkeletonError(f"{self.src}: {what}: {msg}")

    def floats(self, el, attr: str, n: int, default, what: str) -> np.ndarray:
        v = el.get(attr) if el is not None else None
        if v is None:
            return np.array(default, dtype=np.float64)
        try:
            a = np.array([float(x) for x in v.replace(",", " ").split()], dtype=np.float64)
        except ValueError:
            raise self.err(what, f"{attr}={v!r} is not {n} numbers") from None
        if a.shape != (n,) or not np.all(np.isfinite(a)):
            raise self.err(what, f"{attr}={v!r} is not {n} finite numbers")
        return a

    def origin(self, el, what: str) -> tuple[np.ndarray, np.ndarray]:
        o = el.find("origin") if el is not None else None
        xyz = self.floats(o, "xyz", 3, [0, 0, 0], what)
        rpy = self.floats(o, "rpy", 3, [0, 0, 0], what)
        return rpy_matrix(*rpy), xyz

    def resolve(self, filename: str, what: str) -> Path:
        """The mesh file a ``filename`` names; a warning where it lies outside the model's folder
        (the URDF's folder or, for ``package://NAME/``, its nearest parent folder called NAME)."""
        f = filename.strip()
        if f.startswith("file://"):
            f = f[len("file://"):]
        candidates = []  # (path, the folder it should stay in)
        home = [self.path.parent]
        if f.startswith("package://"):
            rest = f[len("package://"):]
            pkg, _, sub = rest.partition("/")
            home += [d for d in self.path.parent.parents if d.name == pkg][:1]
            for d in [self.path.parent, *self.path.parent.parents]:
                if d.name == pkg:
                    candidates.append(d / sub)
                candidates.append(d / pkg / sub)
            candidates.append(self.path.parent / sub)
        else:
            p = Path(f)
            candidates.append(p if p.is_absolute() else self.path.parent / p)
        for c in candidates:
            if c.is_file():
                real = os.path.realpath(c)
                if not any(_inside(real, os.path.realpath(h)) for h in home):
                    warnings.warn(WarposeWarning(f"{self.src}: {what}: mesh file {filename!r} is outside the model's "
                                                 f"folder {self.path.parent} (reading {real})"), stacklevel=2)
                return c
        raise self.err(what, f"mesh file {filename!r} not found (looked in {candidates[0].parent})")

    def geometry(self, link, kind: str, lname: str, rot: np.ndarray, pos: np.ndarray) -> Geometry:
        """The link's visual (or collision) geometry in the world rest frame (link at rot, pos)."""
        import trimesh

        geo = Geometry()
        for i, el in enumerate(link.findall(kind)):
            what = f"link {lname!r} {kind} {i}"
            g = el.find("geometry")
            if g is None or len(g) == 0:
                raise self.err(what, "has no <geometry>")
            r, t = self.origin(el, what)
            R, T = rot @ r, rot @ t + pos
            shape = g[0]
            tag = shape.tag
            if tag == "box":
                if shape.get("size") is None:
                    raise self.err(what, "<box> needs size")
                size = self.floats(shape, "size", 3, [0, 0, 0], what)
                m = trimesh.creation.box(extents=np.abs(size))
                v, f = m.vertices, m.faces
            elif tag == "sphere":
                rad = self._positive(shape, "radius", what)
                if rad == 0:  # a point: nothing to see
                    continue
                m = trimesh.creation.icosphere(subdivisions=3, radius=rad)
                v, f = m.vertices, m.faces
            elif tag in ("cylinder", "capsule"):
                rad = self._positive(shape, "radius", what)
                length = self._positive(shape, "length", what)
                if rad == 0:
                    continue
                a, b = R @ np.array([0, 0, -length / 2]) + T, R @ np.array([0, 0, length / 2]) + T
                geo.capsules.append(CapsuleFit(a, b, rad))
                geo.names.append(what)
                continue
            elif tag == "mesh":
                fn = shape.get("filename")
                if not fn:
                    raise self.err(what, "mesh needs a filename")
                p = self.resolve(fn, what)
                scale = self.floats(shape, "scale", 3, [1, 1, 1], what) if shape.get("scale") is not None else np.ones(3)
                try:
                    m = trimesh.load(str(p), force="mesh", process=False)
                except Exception as e:  # trimesh raises many types for unreadable files
                    raise self.err(what, f"cannot read mesh {p.name} ({e})") from None
                if not hasattr(m, "vertices") or len(m.vertices) == 0:
                    raise self.err(what, f"mesh {p.name} has no vertices")
                v, f = np.asarray(m.vertices, dtype=np.float64) * scale, np.asarray(m.faces)
                if not np.all(np.isfinite(v)):
                    bad = int(np.count_nonzero(~np.all(np.isfinite(v), axis=1)))
                    raise self.err(what, f"mesh {p.name}: {bad} of its {len(v)} vertices are not finite numbers "
                                   "(NaN or infinity)")
                if f.size and (f.ndim != 2 or f.shape[1] != 3 or int(f.min()) < 0 or int(f.max()) >= len(v)):
                    raise self.err(what, f"mesh {p.name}: its faces are not triangles of its {len(v)} vertices")
            else:
                raise self.err(what, f"unknown geometry <{tag}> (box, cylinder, sphere, mesh, capsule)")
            geo.meshes.append((np.asarray(v, dtype=np.float64) @ R.T + T, np.asarray(f, dtype=np.int64)))
            geo.names.append(what)
        return geo

    def _positive(self, el, attr: str, what: str) -> float:
        v = el.get(attr)
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise self.err(what, f"<{el.tag}> needs a numeric {attr}, got {v!r}") from None
        if not (math.isfinite(x) and x >= 0):
            raise self.err(what, f"<{el.tag}> {attr} must be a number >= 0, got {v!r}")
        return x


def read_urdf(path, *, geometry: str = "visual", up: str = "z", root: str | None = None) -> KinematicModel:
    """Read a URDF file as a :class:`~warpose.models.tree.KinematicModel`.

    Args:
        path: the .urdf file.
        geometry: ``"visual"`` (default; a link without visuals uses its collision elements)
            or ``"collision"`` (the other way round).
        up: the model's up axis, ``"z"`` (URDF's convention), ``"y"`` or ``"x"``; the rest
            frame is turned so it points along warpose's +Z.
        root: start the skeleton at this link (default: the link without a parent).

    Raises:
        SkeletonError: one line naming the element: unreadable XML, an unknown joint type, a
            joint without the limits its type needs, a missing mesh file or one whose vertices
            are not finite, a link with two parents, a cycle anywhere (its joints and links
            named), several roots, more than 1000 links (counted while parsing).

    Warns:
        WarposeWarning: a mesh file outside the model's folder (named, and the path read).
    """
    p = Path(path)
    rd = _Reader(p)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise SkeletonError(f"{p}: cannot read URDF file ({e.strerror or e})") from None
    data = data.rstrip(b"\x00 \t\r\n")  # some exporters leave NUL bytes at the end
    n_links = _count_links(data)
    if n_links > MAX_LINKS:  # counted as the file is parsed, before any geometry is read or fitted
        raise SkeletonError(f"{p}: more than {MAX_LINKS} <link> elements, more than warpose takes (a skeleton "
                            f"has at most {MAX_LINKS} links; every URDF link is a body or part of one)")
    try:
        top = ET.fromstring(data)
    except ET.ParseError as e:
        raise SkeletonError(f"{p}: not valid XML ({e})") from None
    if top.tag != "robot":
        raise SkeletonError(f"{p}: not a URDF file (the top element is <{top.tag}>, expected <robot>)")
    if geometry not in ("visual", "collision"):
        raise SkeletonError(f"{p}: geometry must be 'visual' or 'collision', got {geometry!r}")
    if up not in UP_AXES:
        raise SkeletonError(f"{p}: up axis must be one of {', '.join(UP_AXES)}, got {up!r}")

    links = {}
    for el in top.findall("link"):
        n = el.get("name")
        if not n:
            raise SkeletonError(f"{p}: a <link> has no name")
        if n in links:
            raise rd.err(f"link {n!r}", "is defined twice")
        links[n] = el
    if not links:
        raise SkeletonError(f"{p}: the robot has no <link>")
    joints = []
    parent_of: dict[str, dict] = {}
    for el in top.findall("joint"):
        n = el.get("name") or "?"
        what = f"joint {n!r}"
        t = el.get("type")
        if t not in _JOINT_TYPES:
            raise rd.err(what, f"unknown joint type {t!r} (revolute, continuous, prismatic, fixed, floating, spherical)")
        if t == "planar":
            raise rd.err(what, "planar joints are not supported (a skeleton link turns about one point)")
        pe, ce = el.find("parent"), el.find("child")
        par = pe.get("link") if pe is not None else None
        chi = ce.get("link") if ce is not None else None
        for role, ln in (("parent", par), ("child", chi)):
            if not ln:
                raise rd.err(what, f"has no <{role} link=...>")
            if ln not in links:
                raise rd.err(what, f"{role} link {ln!r} is not defined")
        if chi in parent_of:
            raise rd.err(what, f"link {chi!r} is already the child of joint {parent_of[chi]['name']!r} "
                         "(a link has one parent; the joints form a cycle or a graph)")
        r, o = rd.origin(el, what)
        axis = rd.floats(el.find("axis"), "xyz", 3, [1, 0, 0], what)
        rng = None
        if t in ("revolute", "prismatic"):
            lim = el.find("limit")
            if lim is None or (lim.get("lower") is None and lim.get("upper") is None):
                raise rd.err(what, f"a {t} joint needs <limit lower=... upper=...>")
            lo = float(rd.floats(lim, "lower", 1, [0.0], what)[0])
            hi = float(rd.floats(lim, "upper", 1, [0.0], what)[0])
            if lo > hi:
                raise rd.err(what, f"limit lower {lo} is above upper {hi}")
            rng = (lo, hi)
        if t in ("revolute", "continuous", "prismatic"):
            nrm = float(np.linalg.norm(axis))
            if nrm == 0:
                raise rd.err(what, "axis is the zero vector")
            axis = axis / nrm
        j = {"name": n, "type": t, "parent": par, "child": chi, "rot": r, "pos": o, "axis": axis, "range": rng}
        parent_of[chi] = j
        joints.append(j)

    children: dict[str, list] = {n: [] for n in links}
    for j in joints:
        children[j["parent"]].append(j)
    # a cycle anywhere (beside the tree too): follow parents from every link
    state: dict[str, int] = {}  # 1: on the current walk, 2: leads to a root
    for start in links:
        walk, n = [], start
        while n in parent_of and state.get(n, 0) == 0:
            state[n] = 1
            walk.append(n)
            n = parent_of[n]["parent"]
        if state.get(n, 0) == 1:
            loop = walk[walk.index(n):]
            cyc = " -> ".join(loop + [n])
            names = ", ".join(repr(parent_of[x]["name"]) for x in loop)
            raise rd.err(f"joint{'s' if len(loop) > 1 else ''} {names}",
                         f"the joints form a cycle ({cyc}, each link the child of the next); a URDF is a tree")
        for x in walk:
            state[x] = 2
    if root is None:
        roots = [n for n in links if n not in parent_of]
        if len(roots) > 1:
            # links that no joint reaches besides the tree: name them
            raise rd.err(f"link {roots[1]!r}", f"is a second root (so is {roots[0]!r}); every link but the base "
                         "needs a parent joint")
        root = roots[0]
        # a 'world' link fixed or floating to one base: the base is the root
        while len(children[root]) == 1 and not links[root].findall("visual") and not links[root].findall("collision") \
                and children[root][0]["type"] in ("fixed", "floating"):
            root = children[root][0]["child"]
    elif root not in links:
        raise SkeletonError(f"{p}: root link {root!r} is not defined")
    for j in joints:
        if j["type"] == "floating" and j["child"] != root:
            raise rd.err(f"joint {j['name']!r}", "a floating joint may only carry the base (the root)")

    up_r = UP_AXES[up]
    other = "collision" if geometry == "visual" else "visual"
    bodies: list[Body] = []

    def link_geometry(name, rot, pos):
        el = links[name]
        kind = geometry if el.findall(geometry) else other
        return rd.geometry(el, kind, name, rot, pos)

    def place(j: dict, body_index: int, rot: np.ndarray, pos: np.ndarray) -> tuple:
        """Joint j's child link below body ``body_index`` (frame rot, pos): its body index and frame."""
        crot = rot @ j["rot"]
        cpos = rot @ j["pos"] + pos
        geo = link_geometry(j["child"], crot, cpos)
        t = j["type"]
        if t in ("fixed", "floating"):  # fold into the parent body
            bodies[body_index].geometry.merge(geo)
            return body_index, crot, cpos
        axis = crot @ j["axis"]
        if t == "spherical":
            jt = Joint(j["name"], "ball", cpos.copy(), axis, None, crot.copy())
        elif t == "prismatic":
            jt = Joint(j["name"], "slide", cpos.copy(), axis, j["range"])
        else:
            rng = None if t == "continuous" else j["range"]
            jt = Joint(j["name"], "hinge", cpos.copy(), axis, rng)
        bodies.append(Body(j["child"], body_index, cpos.copy(), crot.copy(), [jt], geo))
        return len(bodies) - 1, crot, cpos

    r0, p0 = up_r, np.zeros(3)
    bodies.append(Body(root, -1, p0, r0, [], link_geometry(root, r0, p0)))
    # depth first, children in file order, without recursion (a chain of any length)
    stack = [(0, r0, p0, iter(children[root]))]
    while stack:
        body_index, rot, pos, todo = stack[-1]
        j = next(todo, None)
        if j is None:
            stack.pop()
            continue
        bi, crot, cpos = place(j, body_index, rot, pos)
        stack.append((bi, crot, cpos, iter(children[j["child"]])))
    name = top.get("name") or p.stem
    return KinematicModel(name=name, bodies=bodies, source=str(p))
