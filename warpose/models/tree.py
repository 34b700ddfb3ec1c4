"""A robot or character as a tree of rigid bodies, and its warpose skeleton.

The readers (:mod:`.urdf`, :mod:`.mjcf`, :mod:`.usdskel`) turn a file into a
:class:`KinematicModel`: bodies parents first, each with the joints that move it relative to
its parent and the geometry rigidly attached to it, everything in the model's world frame at
its rest pose (all joints at zero; meters). :func:`build_skeleton` turns that into warpose's
skeleton file format (built through :func:`warpose.skeleton.skeleton_from_dict`, so every
rule of the format applies) and a :class:`ModelMap` that places each body's frame and meshes
for any genome (for the mesh renderer and the tests).

Mapping (world rest frame; the warpose root frame is the world's axes with its origin at the
root body's origin):

* the root body is warpose's free root;
* each group of up to three rotational joints about one anchor is one zero-length link at
  the anchor carrying them as rotation DOFs (axes in the rest frame, ranges in degrees); a
  ball joint is three DOFs about the body's axes; more joints cascade zero-length links;
* a slide (prismatic) joint is a link along its axis whose length range is the joint's range
  (radius 0), the rest of the body attached at its end;
* each capsule of a body is a link from its pole along its axis (length pole to pole, radius
  as a fraction of half of it, both fixed unless widened); each further capsule of a link (up
  to three with the surface fit, two with the covering one) is a fixed child of the one before;
* where a link must start at a point that is not on its parent's axis (a capsule's pole away
  from the joint, a child's joint off the body's capsule), a fixed straight link of radius 0
  (an "offset", invisible to the ray tracer) joins the two points. A child body's chain hangs
  off the capsule of its parent nearest to its joint, so the two are never tested as a
  colliding pair.
* capsules of one body, of a body and its parent, of two children of one body, and any that
  overlap at the file's rest pose are never tested as a colliding pair (``exclude_pairs``).

One cohesive thing, and so one file (about 730 lines): the body tree, the mapping above that
builds the skeleton from it, and the :class:`ModelMap` that undoes the mapping for a genome.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import SkeletonError
from ..geometry64 import collision_pairs_hit
from ..quat import quat_conj, quat_mul, quat_rotate, rotation_between
from ..skel.format import MAX_LINKS, skeleton_from_dict
from ..skel.model import Skeleton
from .fit import CapsuleFit, LinkFit, fit_link, hull_of
from .surface import GAIN, MAX_CAPSULES, fit_surface, surface_samples, surface_stats

__all__ = ["Joint", "Geometry", "Body", "KinematicModel", "ModelMap", "BuildOptions", "build_skeleton",
           "quat_from_matrix", "matrix_from_quat"]

_EPS = 1e-12  # [m] points closer than this are the same point
_FULL_TURN = 179.999  # degrees: a continuous joint's range is +-this (a span below 360)
MAX_COORD = 1e6  # [m] a model's points, ranges and radii beyond this are refused (overflow, not a body)


# --------------------------------------------------------------------------- rotations


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a 3x3 rotation matrix."""
    m = np.asarray(m, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    return q / np.linalg.norm(q)


def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a unit quaternion (x, y, z, w); (..., 4) gives (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    return np.stack([quat_rotate(q, e) for e in np.eye(3)], axis=-1)


# --------------------------------------------------------------------------- the model


@dataclass
class Joint:
    """One joint moving a body relative to its parent, world rest frame.

    Attributes:
        name: the joint's name in the file.
        kind: ``"hinge"`` (revolute, continuous), ``"slide"`` (prismatic) or ``"ball"``.
        anchor: (3,) the point it turns about or starts from [m].
        axis: (3,) unit axis (a ball: ignored; its DOFs turn about ``frame``'s columns).
        range: (lower, upper) [rad] for a hinge, [m] for a slide; a ball: (0, max angle) [rad];
            None: unlimited (a full turn for a hinge or ball; refused for a slide).
        frame: (3, 3) the body's rest orientation (columns: its axes), for ball joints.
    """

    name: str
    kind: str
    anchor: np.ndarray
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    range: tuple[float, float] | None = None
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))


@dataclass
class Geometry:
    """A body's geometry, world rest frame.

    Attributes:
        meshes: triangle meshes as (vertices (V, 3) [m], faces (F, 3) int) pairs, fitted as one.
        capsules: capsules given as they are (an MJCF capsule or cylinder geom), used unfitted.
        names: where each piece came from (for messages).
    """

    meshes: list = field(default_factory=list)
    capsules: list = field(default_factory=list)
    names: list = field(default_factory=list)

    def merge(self, other: "Geometry") -> None:
        self.meshes.extend(other.meshes)
        self.capsules.extend(other.capsules)
        self.names.extend(other.names)

    def vertices(self) -> np.ndarray:
        if not self.meshes:
            return np.zeros((0, 3))
        return np.vstack([v for v, _ in self.meshes])

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """All triangle meshes (capsules included, as triangle meshes) as one (vertices, faces)."""
        parts = list(self.meshes)
        for c in self.capsules:
            parts.append(capsule_mesh(c))
        if not parts:
            return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
        verts, faces, n = [], [], 0
        for v, f in parts:
            verts.append(np.asarray(v, dtype=np.float64))
            faces.append(np.asarray(f, dtype=np.int64) + n)
            n += len(v)
        return np.vstack(verts), np.vstack(faces)


@dataclass
class Body:
    """One rigid body, world rest frame.

    Attributes:
        name: its name in the file.
        parent: index of the parent body, -1 for the root.
        pos: (3,) origin of its frame at rest [m]; rot: (3, 3) its orientation at rest.
        joints: the joints between the parent and it, applied in order.
        geometry: what it looks like.
    """

    name: str
    parent: int
    pos: np.ndarray
    rot: np.ndarray
    joints: list = field(default_factory=list)
    geometry: Geometry = field(default_factory=Geometry)


@dataclass
class KinematicModel:
    """A tree of bodies, parents first, body 0 the root (floating base).

    Attributes:
        name: the model's name; source: the file it came from.
        bodies: the bodies.
    """

    name: str
    bodies: list
    source: str = ""


# --------------------------------------------------------------------------- meshes


def capsule_mesh(c: CapsuleFit, sections: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """A triangle mesh of a capsule (for rendering a capsule geom)."""
    import trimesh

    h = float(np.linalg.norm(c.b - c.a))
    m = trimesh.creation.capsule(height=h, radius=c.radius, count=[sections, sections])
    # trimesh's capsule runs along z, centred at the origin
    z = np.array([0.0, 0.0, 1.0])
    q = rotation_between(z, c.axis)
    v = quat_rotate(q, m.vertices) + 0.5 * (c.a + c.b)
    return v, np.asarray(m.faces, dtype=np.int64)


# --------------------------------------------------------------------------- building


@dataclass(frozen=True)
class BuildOptions:
    """How a model becomes a skeleton.

    Attributes:
        widen_length: widen every link length's bounds by this fraction (0.1: [0.9 l, 1.1 l]).
        widen_radius: widen every capsule radius's bounds by this fraction.
        max_ratio: (``fit="cover"``) split a link whose capsule is more than this many times
            its hull's volume.
        split: allow more than one capsule per link (either fit).
        ball_range: [deg] each DOF of an unlimited ball joint turns within +-this (the middle
            one within +-min(this, 90)).
        fit: ``"surface"``: capsules fitted to the mesh's surface (:mod:`.surface`, the
            default); ``"cover"``: the least-volume capsule around it (:mod:`.fit`).
        max_capsules: (``fit="surface"``) capsules per link at most.
        gain: (``fit="surface"``) a further capsule must lower the mean surface distance by
            this fraction.
    """

    widen_length: float = 0.0
    widen_radius: float = 0.0
    max_ratio: float = 1.5
    split: bool = True
    ball_range: float = 179.0
    fit: str = "surface"
    max_capsules: int = MAX_CAPSULES
    gain: float = GAIN


@dataclass
class LinkReport:
    """How one body's geometry was turned into capsules (one row of the fitting report).

    Attributes:
        body: the body's name; links: names of its capsule links.
        exact: capsules given as they are (MJCF capsule and cylinder geoms, URDF cylinders).
        fit: the fit of the rest of its geometry (None: nothing to fit).
    """

    body: str
    links: list
    exact: int
    fit: LinkFit | None

    def row(self) -> dict:
        f = self.fit
        finite = lambda x: None if f is None or not math.isfinite(x) else float(x)  # noqa: E731
        return {
            "body": self.body,
            "links": self.links,
            "exact_capsules": self.exact,
            "fitted_capsules": 0 if f is None else len(f.capsules),
            "split": bool(f is not None and f.split),
            "hull_volume": None if f is None else f.hull_volume,
            "capsule_volume": None if f is None else f.volume,
            "ratio": finite(f.ratio) if f is not None else None,
            "single_ratio": finite(f.single_ratio) if f is not None else None,
            "fit": None if f is None else f.method,
            "mean_surface_distance": None if f is None or f.mean_distance is None else float(f.mean_distance),
            "worst_surface_distance": None if f is None or f.worst_distance is None else float(f.worst_distance),
            "worst_point": None if f is None or f.worst_point is None else [float(x) for x in f.worst_point],
            "means_by_capsules": [] if f is None else [float(x) for x in f.means],
        }


@dataclass
class ModelMap:
    """Where each body of a model sits for a genome of its skeleton.

    Attributes:
        model: the kinematic model (rest frame translated so the root body's origin is 0).
        skeleton: the skeleton built from it.
        body_link: (B,) index of the link whose far end and rotation carry each body's frame
            (-1: the root).
        body_ref: (B, 3) that link's far end at rest [m]; body_rest_delta (B, 4): that link's
            rest rotation (x, y, z, w) (the world rotation of its +Z frame at rest).
        report: per body, how its geometry became capsules.
        joint_slots: per joint name, [(genome slot, lower, upper)] of its DOFs: angles [rad]
            or lengths [m] are lower + (upper - lower) * genome[slot].
        rest: (G,) the genome of the file's rest pose (every joint at zero).
    """

    model: KinematicModel
    skeleton: Skeleton
    body_link: np.ndarray
    body_ref: np.ndarray
    body_rest_rot: np.ndarray
    report: list
    joint_slots: dict
    rest: np.ndarray = None

    def body_poses(self, genome: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(positions (B, 3) [m], rotations (B, 3, 3)) of every body's frame for one genome
        (world frame, float64)."""
        pose = self.skeleton.pose(np.asarray(genome, dtype=np.float64))
        B = len(self.model.bodies)
        pos = np.zeros((B, 3))
        rot = np.zeros((B, 4))
        for b in range(B):
            k = int(self.body_link[b])
            if k < 0:
                delta, end = pose.root_quat, pose.root_pos
            else:
                delta = quat_mul(pose.rotation[k], quat_conj(self.body_rest_rot[b]))
                end = pose.end[k]
            body = self.model.bodies[b]
            pos[b] = end + quat_rotate(delta, body.pos - self.body_ref[b])
            rot[b] = quat_mul(delta, quat_from_matrix(body.rot))
        return pos, matrix_from_quat(rot)

    def posed_meshes(self, genome: np.ndarray) -> list:
        """Per body, its mesh (vertices (V, 3) world [m], faces (F, 3)) posed for the genome."""
        pos, rot = self.body_poses(genome)
        out = []
        for b, body in enumerate(self.model.bodies):
            v, f = self._local_mesh(b)
            out.append((v @ rot[b].T + pos[b], f))
        return out

    def _local_mesh(self, b: int):
        cache = self.__dict__.setdefault("_mesh_cache", {})
        if b not in cache:
            body = self.model.bodies[b]
            v, f = body.geometry.mesh()
            cache[b] = ((v - body.pos) @ body.rot, f)  # world rest -> body frame
        return cache[b]

    def fit_table(self) -> list[dict]:
        return [r.row() for r in self.report]


class _Builder:
    """Accumulates links in the skeleton file format, tracking rest points (world, root origin 0)."""

    def __init__(self, root: str, source: str = ""):
        self.root = root
        self.source = source
        self.links: list[dict] = []
        self.start: list[np.ndarray] = []
        self.dir: list[np.ndarray] = []
        self.length: list[float] = []  # rest length (a slide: its length at q = 0)
        self.names = {root}

    def unique(self, name: str) -> str:
        n = self.unique_peek(name)
        self.names.add(n)
        return n

    def unique_peek(self, name: str) -> str:
        """The name :meth:`unique` would give next, not taken yet."""
        base = name or "link"
        n, i = base, 2
        while n in self.names:
            n = f"{base}.{i}"
            i += 1
        return n

    def end(self, k: int) -> np.ndarray:
        return self.start[k] + self.dir[k] * self.length[k]

    def attach_of(self, k: int, p: np.ndarray) -> float | None:
        """Fraction along link k where point p lies, None if off its axis segment."""
        if k < 0:
            return 0.0 if np.linalg.norm(p) < _EPS else None
        s, d, l = self.start[k], self.dir[k], self.length[k]
        if l <= 0:  # zero length, or a slide whose range lies above its rest (its end behind its start)
            return 1.0 if np.linalg.norm(p - (s + d * l)) < _EPS else None
        t = float((p - s) @ d)
        if t < -_EPS or t > l + _EPS or np.linalg.norm(p - s - t * d) > _EPS:
            return None
        return min(1.0, max(0.0, t / l))

    def add(self, name, parent: int, start, direction, length, *, length_bounds=None, radius=(0.0, 0.0),
            rotation=(), attach=None) -> int:
        if attach is None:
            attach = self.attach_of(parent, start)
            if attach is None:  # never on a consistent model; refused, not asserted
                raise SkeletonError(f"{self.source}: link {name!r}: its start is not on its parent's axis "
                                    "(the model's joints and bodies do not fit together)")
        if len(self.links) >= MAX_LINKS:
            raise SkeletonError(f"{self.source}: the model makes more than the {MAX_LINKS} links warpose takes "
                                f"(stopped at link {name!r})")
        d = np.asarray(direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        lb = (length, length) if length_bounds is None else length_bounds
        self.links.append({
            "name": name, "parent": self.root if parent < 0 else self.links[parent]["name"],
            "length": [float(lb[0]), float(lb[1])], "radius": [float(radius[0]), float(radius[1])],
            "direction": [float(x) for x in d], "attach": float(attach), "rotation": list(rotation),
        })
        self.start.append(np.asarray(start, dtype=np.float64))
        self.dir.append(d)
        self.length.append(float(length))
        return len(self.links) - 1

    def move(self, cursor: tuple[int, np.ndarray], target: np.ndarray, name: str, widen: float) -> tuple[int, np.ndarray]:
        """A cursor at ``target``: the same link if ``target`` is on its axis, else an offset
        link (radius 0) from the cursor's point to the target."""
        k, p = cursor
        if self.attach_of(k, target) is not None:
            return k, target
        v = target - p
        l = float(np.linalg.norm(v))
        j = self.add(self.unique(name), k, p, v / l, l, length_bounds=_widen(l, widen))
        return j, target


def _fit_geometry(geo: Geometry, verts: np.ndarray, opts: BuildOptions) -> LinkFit:
    """The capsules of a body's meshes (``opts.fit``: to the surface, or covering), with the
    distances from the mesh's surface to them measured."""
    samples = surface_samples(geo.meshes)
    if opts.fit == "cover":
        f = fit_link(verts, max_ratio=opts.max_ratio, split=opts.split)
        return f.measured(*surface_stats(samples, f.capsules))
    caps, means = fit_surface(samples, max_capsules=opts.max_capsules if opts.split else 1, gain=opts.gain, hull=verts)
    hull_vol = hull_of(verts)[1]
    vol = sum(c.volume for c in caps)
    single = vol / hull_vol if hull_vol > 0 and len(caps) == 1 else math.nan
    return LinkFit(tuple(caps), hull_vol, single, method="surface", means=tuple(means)).measured(
        *surface_stats(samples, caps))


def _widen(l: float, w: float) -> tuple[float, float]:
    return (max(0.0, l * (1.0 - w)), l * (1.0 + w))


def _nearest_on(b: _Builder, k: int, p: np.ndarray) -> tuple[float, np.ndarray]:
    """(distance, point) of the point of link k's axis segment nearest p."""
    s, d, l = b.start[k], b.dir[k], b.length[k]
    t = min(max(float((p - s) @ d), 0.0), l)
    q = s + t * d
    return float(np.linalg.norm(p - q)), q


def _pole_distance(c: CapsuleFit, p: np.ndarray) -> float:
    u = c.axis
    return min(float(np.linalg.norm(c.a - c.radius * u - p)), float(np.linalg.norm(c.b + c.radius * u - p)))


def _dof_groups(joints: list) -> list[list]:
    """Consecutive joints grouped into links: same anchor, rotational, at most 3 DOFs each."""
    groups: list[list] = []
    for j in joints:
        n = 3 if j.kind == "ball" else 1
        if j.kind == "slide":
            groups.append([j])
            continue
        g = groups[-1] if groups else None
        if (g is not None and g[0].kind != "slide" and np.linalg.norm(g[0].anchor - j.anchor) < _EPS
                and sum(3 if x.kind == "ball" else 1 for x in g) + n <= 3):
            g.append(j)
        else:
            groups.append([j])
    return groups


def _rotation_dofs(j: Joint, opts: BuildOptions) -> list[tuple[dict, float, float]]:
    """The warpose rotation DOFs of a hinge or ball joint: [(dof dict, lower, upper [rad])]."""
    if j.kind == "hinge":
        if j.range is None:
            lo, hi = -_FULL_TURN, _FULL_TURN
        else:
            lo, hi = math.degrees(j.range[0]), math.degrees(j.range[1])
            if hi - lo >= 360.0:  # a full turn or more: the span must stay below 360
                mid = 0.5 * (lo + hi)
                lo, hi = mid - _FULL_TURN, mid + _FULL_TURN
        return [({"axis": [float(x) for x in j.axis], "range": [lo, hi]}, math.radians(lo), math.radians(hi))]
    # ball: three DOFs about the body's axes, each within the cone's angle
    a = opts.ball_range if j.range is None else min(math.degrees(j.range[1]), _FULL_TURN)
    out = []
    for i in range(3):
        ai = min(a, 90.0) if i == 1 else a
        out.append(({"axis": [float(x) for x in j.frame[:, i]], "range": [-ai, ai]}, -math.radians(ai), math.radians(ai)))
    return out


def _bad_numbers(a) -> bool:
    """True where an array holds NaN, infinity, or values beyond :data:`MAX_COORD`."""
    a = np.asarray(a, dtype=np.float64)
    return a.size > 0 and not (np.all(np.isfinite(a)) and float(np.abs(a).max()) <= MAX_COORD)


def check_model(model: KinematicModel) -> None:
    """Refuse a model whose numbers cannot make a skeleton: a body, joint or piece of geometry
    with NaN, infinite or huge (> :data:`MAX_COORD`) coordinates, a joint range that is not
    lower <= upper, a mesh face naming a vertex it does not have, or more bodies and joints
    than the skeleton's :data:`~warpose.skel.format.MAX_LINKS` links hold (counted before any
    capsule is fitted).

    Raises:
        SkeletonError: naming the body and the joint or geometry at fault.
    """
    src = model.source or model.name
    if not model.bodies:
        raise SkeletonError(f"{src}: the model has no bodies")
    need = 0
    for b, body in enumerate(model.bodies):
        where = f"{src}: body {body.name!r}"
        if not (b == 0 and body.parent == -1) and not (0 <= body.parent < b):
            raise SkeletonError(f"{where}: its parent is not listed before it (an inconsistent model)")
        if _bad_numbers(body.pos) or _bad_numbers(body.rot):
            raise SkeletonError(f"{where}: its rest position or orientation is not finite (NaN, infinity or "
                                f"beyond {MAX_COORD:g} m in it or a parent)")
        for j in body.joints:
            jw = f"{where}: joint {j.name!r}"
            if _bad_numbers(j.anchor) or _bad_numbers(j.axis) or _bad_numbers(j.frame):
                raise SkeletonError(f"{jw}: its anchor or axis is not finite (NaN, infinity or beyond {MAX_COORD:g} m)")
            if j.range is not None:
                lo, hi = j.range
                if _bad_numbers([lo, hi]) or not lo <= hi:
                    raise SkeletonError(f"{jw}: its range ({lo!r}, {hi!r}) is not two finite numbers, lower <= upper")
        need += len(_dof_groups(body.joints))
        geo = body.geometry
        pieces = ", ".join(dict.fromkeys(str(n) for n in geo.names))
        for i, (v, f) in enumerate(geo.meshes):
            gw = f"{where}: mesh {i + 1} of {len(geo.meshes)}" + (f" (of {pieces})" if pieces else "")
            v = np.asarray(v)
            f = np.asarray(f)
            if v.ndim != 2 or v.shape[1] != 3 or (f.size and (f.ndim != 2 or f.shape[1] != 3)):
                raise SkeletonError(f"{gw}: the mesh is not (V, 3) vertices and (F, 3) triangles")
            if _bad_numbers(v):
                bad = int(np.count_nonzero(~np.all(np.isfinite(v), axis=1) | (np.abs(np.nan_to_num(v)) > MAX_COORD).any(axis=1)))
                raise SkeletonError(f"{gw}: {bad} of its {len(v)} mesh vertices are not finite (NaN, infinity or "
                                    f"beyond {MAX_COORD:g} m)")
            if f.size and (int(f.min()) < 0 or int(f.max()) >= len(v)):
                raise SkeletonError(f"{gw}: a face names vertex {int(f.max()) if int(f.max()) >= len(v) else int(f.min())}, "
                                    f"outside its {len(v)} vertices")
        for c in geo.capsules:
            if _bad_numbers(c.a) or _bad_numbers(c.b) or _bad_numbers([c.radius]) or not c.radius >= 0:
                raise SkeletonError(f"{where}: a capsule's ends or radius are not finite numbers (radius >= 0)")
        need += len(geo.capsules) + (1 if geo.meshes else 0)
    if need > MAX_LINKS:
        raise SkeletonError(f"{src}: {len(model.bodies)} bodies make at least {need} links, more than the {MAX_LINKS} "
                            "warpose takes (refused before fitting any capsule)")


def build_skeleton(model: KinematicModel, options: BuildOptions | None = None) -> ModelMap:
    """Build the warpose skeleton of a kinematic model (see the module docstring).

    Raises:
        SkeletonError: the model breaks a rule of the skeleton format (named by the link), or
            one of :func:`check_model` (before any capsule is fitted).
    """
    opts = options or BuildOptions()
    for name, v in (("widen_length", opts.widen_length), ("widen_radius", opts.widen_radius)):
        if not (math.isfinite(v) and 0.0 <= v < 1.0):
            raise SkeletonError(f"{model.source or model.name}: {name} must be a fraction in [0, 1), got {v!r}")
    check_model(model)
    bodies = model.bodies
    origin = bodies[0].pos.copy()
    for body in bodies:  # the root body's origin becomes the root frame's
        body.pos = body.pos - origin
        for j in body.joints:
            j.anchor = j.anchor - origin
        body.geometry.meshes = [(v - origin, f) for v, f in body.geometry.meshes]
        body.geometry.capsules = [CapsuleFit(c.a - origin, c.b - origin, c.radius) for c in body.geometry.capsules]

    root = bodies[0].name
    bld = _Builder(root, model.source or model.name)
    B = len(bodies)
    children: list[list[int]] = [[] for _ in range(B)]
    for i, body in enumerate(bodies[1:], start=1):
        children[body.parent].append(i)
    body_link = np.full(B, -1, dtype=np.int64)
    body_ref = np.zeros((B, 3))
    body_rest = np.tile([0.0, 0.0, 0.0, 1.0], (B, 1))
    capsule_links: list[list[int]] = [[] for _ in range(B)]
    report: list[LinkReport] = []
    joint_dofs: dict[str, list] = {}  # joint name -> [(link index, dof index, lo, hi)]
    nominal_radius: dict[str, float] = {}  # capsule link -> radius parameter of the file's radius
    frame_cursor: list = [None] * B

    def place_body(b: int, entry: tuple[int, np.ndarray]) -> tuple:
        """Body b's joints and capsules from ``entry``; returns its cursor (where its children start from)."""
        body = bodies[b]
        cur = entry
        for g in _dof_groups(body.joints):
            j0 = g[0]
            if j0.kind == "slide":
                if j0.range is None:
                    raise SkeletonError(f"{model.source}: joint {j0.name!r}: a prismatic joint needs limits")
                lo, hi = j0.range
                cur = bld.move(cur, j0.anchor + lo * j0.axis, f"{body.name}.offset", opts.widen_length)
                k = bld.add(bld.unique(j0.name), cur[0], cur[1], j0.axis, -lo, length_bounds=(0.0, hi - lo))
                joint_dofs[j0.name] = [(k, "length", lo, hi)]
                cur = (k, j0.anchor)
                continue
            cur = bld.move(cur, j0.anchor, f"{body.name}.offset", opts.widen_length)
            rot, meta = [], []
            for j in g:
                for d, lo, hi in _rotation_dofs(j, opts):
                    meta.append((j.name, len(rot), lo, hi))
                    rot.append(d)
            parent_dir = bld.dir[cur[0]] if cur[0] >= 0 else np.array([0.0, 0.0, 1.0])
            k = bld.add(bld.unique(g[0].name), cur[0], cur[1], parent_dir, 0.0, rotation=rot)
            for name, i, lo, hi in meta:
                joint_dofs.setdefault(name, []).append((k, i, lo, hi))
            cur = (k, j0.anchor)
        k = cur[0]
        body_link[b] = k
        if k >= 0:
            body_ref[b] = bld.end(k)
            body_rest[b] = rotation_between(np.array([0.0, 0.0, 1.0]), bld.dir[k])
        frame_cursor[b] = cur

        # geometry: exact capsules as they are, the rest fitted as one
        geo = body.geometry
        fits: list[LinkFit] = [LinkFit((c,), 0.0, math.inf, exact=True) for c in geo.capsules]
        verts = geo.vertices()
        if len(verts):
            fits.append(_fit_geometry(geo, verts, opts))
        names = []
        for fit in fits:
            prev = None
            # the piece nearer the joint first (a stable sort: equal distances keep the fit's order)
            caps = sorted(fit.capsules, key=lambda c: _pole_distance(c, cur[1]))
            for ci, c in enumerate(caps):
                here = cur[1] if prev is None else prev[1]
                if np.linalg.norm(c.b + c.radius * c.axis - here) < np.linalg.norm(c.a - c.radius * c.axis - here):
                    c = CapsuleFit(c.b, c.a, c.radius)  # start from the pole nearer the joint
                u = c.axis
                pole = c.a - c.radius * u
                l = c.length
                f = 2.0 * c.radius / l if l > 0 else 0.0
                rb = (min(1.0, max(0.0, f * (1 - opts.widen_radius))), min(1.0, f * (1 + opts.widen_radius)))
                nominal_radius[bld.unique_peek(body.name if b else f"{body.name}.capsule")] = \
                    0.5 if rb[1] <= rb[0] else (f - rb[0]) / (rb[1] - rb[0])
                if prev is not None:  # a further capsule of a link: a fixed child of the one before
                    at = bld.move(prev, pole, f"{body.name}.split", opts.widen_length)
                else:
                    at = bld.move(cur, pole, f"{body.name}.offset", opts.widen_length)
                kk = bld.add(bld.unique(body.name if b else f"{body.name}.capsule"), at[0], at[1], u, l, length_bounds=_widen(l, opts.widen_length),
                             radius=rb)
                capsule_links[b].append(kk)
                names.append(bld.links[kk]["name"])
                prev = (kk, pole)
        report.append(LinkReport(body.name, names, len(geo.capsules), None if not len(verts) else fits[-1]))
        return cur

    def child_entry(b: int, cur: tuple, c: int) -> tuple:
        """Where child body c of body b (placed, its cursor ``cur``) starts."""
        child = bodies[c]
        target = child.joints[0].anchor if child.joints else child.pos
        if child.joints and child.joints[0].kind == "slide" and child.joints[0].range is not None:
            target = child.joints[0].anchor + child.joints[0].range[0] * child.joints[0].axis
        # hang the child off the capsule whose axis passes nearest its joint: at the joint
        # itself where it lies on the axis, else from the capsule's middle (so mirrored
        # limbs attach alike and the skeleton's symmetries are found)
        start = cur
        best = math.inf
        for kk in capsule_links[b]:
            dist, q = _nearest_on(bld, kk, target)
            if dist < best:
                mid = bld.start[kk] + 0.5 * bld.length[kk] * bld.dir[kk]
                best, start = dist, (kk, q if dist < _EPS else mid)
        return bld.move(start, target, f"{bodies[b].name}->{child.name}", opts.widen_length)

    # depth first, each child placed after its elder sibling's whole subtree (an explicit stack:
    # a chain of any length, no recursion)
    stack = [(0, place_body(0, (-1, np.zeros(3))), iter(children[0]))]
    while stack:
        b, cur, rest_children = stack[-1]
        c = next(rest_children, None)
        if c is None:
            stack.pop()
            continue
        stack.append((c, place_body(c, child_entry(b, cur, c)), iter(children[c])))
    if not bld.links:
        raise SkeletonError(f"{model.source or model.name}: the model has no joints and no geometry to make links of")
    data = {"name": model.name, "root": root, "links": bld.links}
    skel = skeleton_from_dict(data, source=model.source or model.name)
    rest = _rest_genome(skel, bld, joint_dofs, nominal_radius)
    # capsules that touch at the file's rest pose are never tested as colliding (as a robot's
    # disabled "default" collision pairs): they are meant to overlap
    # and, as the paper's rule for links, capsules of one body, of a body and its parent, and of
    # two children of one body (joined bodies: their capsules meet at the joint whatever its angle)
    names = skel.link_names
    hit = collision_pairs_hit(skel, skel.pose(rest))
    owner = {n: b for b in range(B) for n in (bld.links[k]["name"] for k in capsule_links[b])}
    parent_of = [body.parent for body in bodies]

    def joined(x: int, y: int) -> bool:
        return x == y or parent_of[x] == y or parent_of[y] == x or (parent_of[x] == parent_of[y] and parent_of[x] >= 0)

    exclude = []
    for (i, j), h in zip(skel.table.pairs, hit):
        bi, bj = owner.get(names[i]), owner.get(names[j])
        if h or (bi is not None and bj is not None and joined(bi, bj)):
            exclude.append([names[i], names[j]])
    if exclude:
        data["exclude_pairs"] = exclude
        skel = skeleton_from_dict(data, source=model.source or model.name)

    # genome slots of every joint DOF (links keep their order: the builder adds them depth first)
    index = {l.name: k for k, l in enumerate(skel.links)}
    order = [index[d["name"]] for d in bld.links]
    t = skel.table
    joint_slots = {}
    for name, dofs in joint_dofs.items():
        slots = []
        for k, i, lo, hi in dofs:
            kk = order[k]
            if i == "length":
                slots.append((int(t.len_slot[kk]), lo, hi))
            else:
                slots.append((int(t.rot_slot[t.rot_start[kk] + i]), lo, hi))
        joint_slots[name] = slots
    body_link_s = np.array([order[k] if k >= 0 else -1 for k in body_link], dtype=np.int64)
    return ModelMap(model, skel, body_link_s, body_ref, body_rest, report, joint_slots, rest)


def _rest_genome(skel: Skeleton, bld: _Builder, joint_dofs: dict, nominal_radius: dict) -> np.ndarray:
    """The genome of the file's rest pose: every joint at zero (even outside its range),
    lengths and radii as in the file, the root at the origin."""
    t = skel.table
    g = np.full(skel.n_genome, 0.5)
    g[0:3] = 0.0
    g[3:7] = [0.0, 0.0, 0.0, 1.0]
    index = {l.name: k for k, l in enumerate(skel.links)}
    for name, frac in nominal_radius.items():
        slot = int(t.rad_slot[index[name]])
        if slot >= 0:
            g[slot] = frac
    for dofs in joint_dofs.values():
        for k, i, lo, hi in dofs:
            kk = index[bld.links[k]["name"]]
            slot = int(t.len_slot[kk]) if i == "length" else int(t.rot_slot[t.rot_start[kk] + i])
            if slot >= 0 and hi > lo:
                g[slot] = -lo / (hi - lo)
    return g
