"""The skeleton as a model: links, the float64 reference kinematics, sampling and poses.

* :class:`JointDof`, :class:`Link`: one rotational degree of freedom, one capsule link;
* :class:`Skeleton`: a validated skeleton (links in depth-first order and its
  :class:`~warpose.skel.table.DofTable`), with the float64 forward kinematics the kernels are
  tested against (:meth:`Skeleton.pose`), genome sampling (Section 3.3), the rest pose and the
  linear variant of CEL;
* :class:`Pose`: posed capsules of one or more individuals;
* :func:`build_skeleton`: a Skeleton from validated links (the file format's last step).

Reading and validating the file format is :mod:`warpose.skel.format`; the public face of all
of this is :mod:`warpose.skeleton`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..geometry64 import collision_pairs_hit
from ..quat import quat_conj, quat_from_axis_angle, quat_mul, quat_normalize, quat_rotate
from .table import ROOT_SLOTS, DofTable, compile_table, joint_symmetries, sibling_groups

__all__ = ["JointDof", "Link", "Pose", "Skeleton", "build_skeleton"]


@dataclass(frozen=True)
class JointDof:
    """One rotational degree of freedom: a SLERP from ``lower`` to ``upper``.

    Attributes:
        lower: rotation at parameter 0, quaternion (x, y, z, w), root frame at rest.
        upper: rotation at parameter 1, same frame.
    """

    lower: tuple[float, float, float, float]
    upper: tuple[float, float, float, float]

    @property
    def fixed(self) -> bool:
        return all(abs(a - b) <= 1e-12 + 1e-5 * abs(b) for a, b in zip(self.lower, self.upper))  # np.allclose


@dataclass(frozen=True)
class Link:
    """One capsule link of a skeleton (see the module docstring for the meaning of each field).

    Attributes:
        name: unique link name.
        parent: name of the parent link, or the root's name.
        length: (lower, upper) bounds of the length [m], each >= 0.
        radius: (lower, upper) bounds of the radius as a fraction of half the length, in [0, 1].
        direction: unit rest direction in the root frame.
        attach: position of the joint along the parent, 0 = parent start, 1 = parent end.
        rotation: the joint's rotational degrees of freedom, applied in order.
    """

    name: str
    parent: str
    length: tuple[float, float]
    radius: tuple[float, float]
    direction: tuple[float, float, float]
    attach: float = 1.0
    rotation: tuple[JointDof, ...] = ()


@dataclass
class Pose:
    """Posed capsules of one or more individuals (leading axes ``...``), float64.

    Attributes:
        origin: (..., L, 3) start point (joint) of each link [m], world frame.
        rotation: (..., L, 4) world orientation of each link, quaternion (x, y, z, w);
            the link's axis is its local +Z.
        length: (..., L) [m].
        radius: (..., L) [m].
        root_pos: (..., 3) [m]; root_quat: (..., 4).
    """

    origin: np.ndarray
    rotation: np.ndarray
    length: np.ndarray
    radius: np.ndarray
    root_pos: np.ndarray
    root_quat: np.ndarray

    @property
    def axis(self) -> np.ndarray:
        return quat_rotate(self.rotation, np.array([0.0, 0.0, 1.0]))

    @property
    def end(self) -> np.ndarray:
        """(..., L, 3) far end of each link [m]."""
        return self.origin + self.axis * self.length[..., None]

    def segments(self) -> tuple[np.ndarray, np.ndarray]:
        """Capsule core segments (A, B), each (..., L, 3): A = origin + r z, B = origin + (l - r) z."""
        z = self.axis
        a = self.origin + z * self.radius[..., None]
        b = self.origin + z * (self.length - self.radius)[..., None]
        return a, b

    def joints(self) -> np.ndarray:
        """(..., L + 1, 3) joint positions [m]: the root, then the far end of every link."""
        return np.concatenate([self.root_pos[..., None, :], self.end], axis=-2)

    def at(self, index) -> "Pose":
        """The pose at ``index`` (an int or a tuple) of the leading axes: one row of a batched
        forward kinematics, equal to posing that genome alone."""
        return Pose(self.origin[index], self.rotation[index], self.length[index], self.radius[index],
                    self.root_pos[index], self.root_quat[index])


@dataclass(frozen=True)
class Skeleton:
    """A validated skeleton: links in depth-first order and its degree-of-freedom table.

    Attributes:
        name: skeleton name.
        root: name of the free root frame.
        links: links, parents first, each subtree contiguous.
        epsilon: collision weight of Eq. 1 (``F = -(1 + epsilon * c) * mean log term``).
        table: the :class:`DofTable` the kernels read.
    """

    name: str
    root: str
    links: tuple[Link, ...]
    epsilon: float = 0.1
    table: DofTable = field(repr=False, compare=False, default=None)
    exclude_pairs: tuple = ()

    # -- sizes --------------------------------------------------------------------------
    @property
    def n_links(self) -> int:
        return len(self.links)

    @property
    def n_params(self) -> int:
        """Free link parameters (genome slots after the root's 7)."""
        return self.table.n_genome - ROOT_SLOTS

    @property
    def n_genome(self) -> int:
        """Floats per individual: 7 for the root (position, quaternion) + free link parameters."""
        return self.table.n_genome

    @property
    def dof_count(self) -> int:
        """Degrees of freedom of the search: 6 for the free root (3 translations, 3 rotations,
        stored as a position and a unit quaternion) plus one per free link parameter."""
        return 6 + self.n_params

    @property
    def link_names(self) -> list[str]:
        return [l.name for l in self.links]

    @property
    def joint_names(self) -> list[str]:
        """Names of :meth:`Pose.joints`: the root, then each link's far end (named after the link)."""
        return [self.root] + self.link_names

    def sibling_groups(self) -> list[list[int]]:
        """Groups of identical sibling subtrees, as lists of nodes (0 the root, k + 1 link k)
        (see :func:`warpose.skel.table.sibling_groups`): the spider's four legs, the humanoid's
        left and right arm and leg."""
        return sibling_groups(self.links, self.table)

    def joint_symmetries(self, limit: int = 5040) -> np.ndarray:
        """Relabellings of the joints under the skeleton's symmetries (see
        :func:`warpose.skel.table.joint_symmetries`): shape (n_sym, L + 1), identity first."""
        return joint_symmetries(self.links, self.table, limit)

    # -- variants -----------------------------------------------------------------------
    def linear(self) -> "Skeleton":
        """The same skeleton with every radius held at zero (the CEL variant's linear model).

        The genome layout is kept (radius slots stay, unused), so a population of the
        volumetric skeleton is a population of its linear model too."""
        links = tuple(replace(l, radius=(0.0, 0.0)) for l in self.links)
        keep = [l.radius[1] > l.radius[0] for l in self.links]
        solid = [l.length[1] > 0.0 and l.radius[1] > 0.0 for l in self.links]
        return build_skeleton(self.name + "-linear", self.root, links, self.epsilon, radius_slots=keep, solid=solid,
                      exclude=self.exclude_pairs)

    def to_dict(self) -> dict:
        """The skeleton in the file format (round-trips through :func:`skeleton_from_dict`)."""
        out = {"name": self.name, "root": self.root, "epsilon": self.epsilon, "links": []}
        if self.exclude_pairs:
            out["exclude_pairs"] = [list(p) for p in self.exclude_pairs]
        t = self.table
        for k, l in enumerate(self.links):
            d = {
                "name": l.name,
                "parent": l.parent,
                "length": list(l.length),
                "radius": list(l.radius),
                "direction": list(l.direction),
                "attach": l.attach,
                "rotation": [{"lower": list(d.lower), "upper": list(d.upper)} for d in l.rotation],
            }
            # the linear model of CEL keeps the volumetric genome layout and collision pairs:
            # say so where they differ from what the link's own bounds give
            if t.rad_slot[k] >= 0 and not l.radius[1] > l.radius[0]:
                d["radius_slot"] = True
            if t.solid is not None and bool(t.solid[k]) != (l.length[1] > 0.0 and l.radius[1] > 0.0):
                d["solid"] = bool(t.solid[k])
            out["links"].append(d)
        return out

    def describe(self) -> str:
        """A human-readable table of links, bounds and genome slots."""
        t = self.table
        lines = [
            f"skeleton {self.name!r}: {self.n_links} links, {self.dof_count} degrees of freedom "
            f"(root 6 + {self.n_params} link parameters), epsilon={self.epsilon}",
            f"  root {self.root!r}: slots 0-2 position [m], 3-6 quaternion (x, y, z, w)",
        ]
        for k, l in enumerate(self.links):
            s0, s1 = t.node_start[k + 1], t.node_start[k + 2]
            slots = f"slots {s0}-{s1 - 1}" if s1 > s0 else "no free slots"
            nrot = sum(not d.fixed for d in l.rotation)
            lines.append(
                f"  {k:2d} {l.name:<14} parent={l.parent:<14} length=[{l.length[0]:.3f}, {l.length[1]:.3f}] m "
                f"radius=[{l.radius[0]:.2f}, {l.radius[1]:.2f}] x l/2  rotations={nrot}  {slots}"
            )
        return "\n".join(lines)

    # -- sampling and kinematics ---------------------------------------------------------
    def random_genomes(self, rng: np.random.Generator, n: int, points: np.ndarray | None = None) -> np.ndarray:
        """n genomes drawn as in Section 3.3: the root on a random cloud point (or the origin),
        a normalised Gaussian quaternion, link parameters uniform in [0, 1]. Shape (n, G)."""
        g = np.empty((n, self.n_genome), dtype=np.float64)
        if points is not None and len(points):
            g[:, 0:3] = points[rng.integers(0, len(points), size=n)]
        else:
            g[:, 0:3] = 0.0
        q = rng.normal(size=(n, 4))
        g[:, 3:7] = quat_normalize(q)
        g[:, 7:] = rng.uniform(0.0, 1.0, size=(n, self.n_params))
        return g

    def neutral_genome(self) -> np.ndarray:
        """The rest pose: the root at the origin with identity orientation, every joint angle
        at zero where its range allows (else at the nearer bound), lengths and radii mid-range.
        At zero angles each link points along its ``direction``."""
        t = self.table
        g = self.rest_genome()
        for e in range(len(t.rot_slot)):
            slot = int(t.rot_slot[e])
            if slot < 0:
                continue
            inv = quat_conj(t.rot_q_lo[e])  # the rotation the SLERP must add to reach identity
            phi = 2.0 * math.atan2(float(np.dot(inv[:3], t.rot_axis[e])), float(inv[3]))
            if phi > math.pi:
                phi -= 2.0 * math.pi
            g[slot] = min(1.0, max(0.0, phi / float(t.rot_angle[e])))
        return g

    def colliding_pairs(self, genome: np.ndarray | None = None) -> list[tuple[str, str]]:
        """Names of the collision pairs (``table.pairs``) that intersect in the pose of
        ``genome`` (default: the rest pose, :meth:`neutral_genome`): core-segment distance
        below the sum of the radii, the rule of Eq. 1's collision count."""
        g = self.neutral_genome() if genome is None else np.asarray(genome, dtype=np.float64)
        hit = collision_pairs_hit(self, self.pose(g))
        names = self.link_names
        return [(names[i], names[j]) for (i, j), h in zip(self.table.pairs.tolist(), hit.tolist()) if h]

    def rest_genome(self) -> np.ndarray:
        """A genome at the root origin, identity orientation, every parameter at 0.5."""
        g = np.full(self.n_genome, 0.5)
        g[0:3] = 0.0
        g[3:7] = [0.0, 0.0, 0.0, 1.0]
        return g

    def pose(self, genome: np.ndarray) -> Pose:
        """Float64 forward kinematics of (..., G) genomes (the reference the kernels match).

        Vectorised over the links: every rotation entry's quaternion at once, each link's
        local rotation as the product of its entries (padded with exact identities), then the
        chain one tree level at a time. Each value is the same sequence of float64 operations
        whatever the leading shape, so a row of a batched call equals that genome posed alone."""
        t = self.table
        g = np.asarray(genome, dtype=np.float64)
        if g.shape[-1] != self.n_genome:
            raise ValueError(f"genome has {g.shape[-1]} slots, skeleton {self.name!r} needs {self.n_genome}")
        lead = g.shape[:-1]
        L = t.n_links
        G = self.n_genome
        root_pos = g[..., 0:3]
        root_quat = quat_normalize(g[..., 3:7])
        gz = np.concatenate([g, np.zeros(lead + (1,))], axis=-1)  # slot -1 reads the 0 at the end

        def param(slots):
            return gz[..., np.where(np.asarray(slots) >= 0, slots, G)]

        length = t.len_lo + (t.len_hi - t.len_lo) * param(t.len_slot)  # (..., L)
        radius = (t.rad_lo + (t.rad_hi - t.rad_lo) * param(t.rad_slot)) * 0.5 * length
        R = int(t.rot_start[-1])
        qe = quat_mul(t.rot_q_lo, quat_from_axis_angle(t.rot_axis, t.rot_angle * param(t.rot_slot)))  # (..., R, 4)
        ident = np.array([0.0, 0.0, 0.0, 1.0])
        qe = np.concatenate([qe, np.broadcast_to(ident, lead + (1, 4))], axis=-2)  # entry R: the identity
        count = np.diff(t.rot_start)
        local = np.broadcast_to(ident, lead + (L, 4))
        for j in range(int(count.max()) if L else 0):
            e = np.where(j < count, t.rot_start[:-1] + j, R)
            local = quat_mul(local, qe[..., e, :])
        origin = np.zeros(lead + (L, 3))
        rot = np.zeros(lead + (L, 4))
        depth = np.zeros(L, dtype=np.int64)
        for k in range(L):
            depth[k] = depth[t.parent[k]] + 1 if t.parent[k] >= 0 else 0
        z = np.array([0.0, 0.0, 1.0])
        for d in range(int(depth.max()) + 1 if L else 0):
            ks = np.nonzero(depth == d)[0]
            if d == 0:
                origin[..., ks, :] = root_pos[..., None, :]
                rot[..., ks, :] = quat_mul(root_quat[..., None, :], local[..., ks, :])
                continue
            ps = t.parent[ks]
            pz = quat_rotate(rot[..., ps, :], z)
            origin[..., ks, :] = origin[..., ps, :] + pz * (t.attach[ks] * length[..., ps])[..., None]
            rot[..., ks, :] = quat_mul(rot[..., ps, :], local[..., ks, :])
        return Pose(origin, rot, length, radius, root_pos, root_quat)



def build_skeleton(name: str, root: str, links: tuple[Link, ...], epsilon: float, radius_slots=None, solid=None,
                   exclude=()) -> Skeleton:
    """A :class:`Skeleton` of already validated links in depth-first order, with its
    :class:`~warpose.skel.table.DofTable` (``radius_slots``, ``solid``, ``exclude``: see
    :func:`~warpose.skel.table.compile_table`)."""
    table = compile_table(links, radius_slots=radius_slots, solid=solid, exclude=exclude)
    return Skeleton(name=name, root=root, links=links, epsilon=epsilon, table=table, exclude_pairs=tuple(exclude))
