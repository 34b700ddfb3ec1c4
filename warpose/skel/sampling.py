"""Random poses free of self-intersection, drawn link by link.

A whole pose drawn at random (Section 3.3: every link parameter uniform in [0, 1]) intersects
itself more often the more links can meet: a quadruped whose joints all turn fully (the
laikago) is free in about 3 of 1,000 draws, a dog of 80 capsules in none of 400. Drawing link
by link instead rejects one link's draw at a time:

* links are stored depth first, parents first, so once the free parameters of links ``0..k``
  are drawn, every link up to the next one with free parameters is placed for good;
* for each link with free parameters, ``candidates`` values of them are drawn (uniform in
  [0, 1], as Section 3.3), and the first whose newly placed capsules meet no capsule placed
  before them (the skeleton's collision pairs, ``skel.table.pairs``: the pairs that touch at
  the rest pose are not among them for an imported model) is kept;
* where none of the candidates is free, the whole pose is drawn again.

Each link's parameters are uniform over what its ancestors leave free (not the whole pose
uniform over the free poses); the root's orientation is the normalised Gaussian of Section 3.3.
Everything is float64 and drawn from one NumPy generator, so a seed gives the same pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import OptionError
from ..geometry64 import collision_hits, collision_pairs_hit
from ..quat import quat_from_axis_angle, quat_mul, quat_normalize, quat_rotate

__all__ = ["LinkDraws", "draw_free_genome", "link_steps", "FreePoses", "SAMPLERS", "WHOLE_POSE_TRIES"]

SAMPLERS = ("auto", "pose", "links")
WHOLE_POSE_TRIES = 64  # sampler "auto": intersecting whole poses drawn before drawing link by link


@dataclass
class LinkDraws:
    """What drawing one pose link by link took.

    Attributes:
        rejected_draws: candidate draws of one link's parameters refused (they intersected).
        restarts: whole poses begun again (a link had no free candidate).
    """

    rejected_draws: int = 0
    restarts: int = 0


def link_steps(skel) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Per link with free parameters, in link order: (the link, its genome slots, the collision
    pairs (C, 2) whose later link is placed once those are drawn). A first step (link -1, no
    slots) holds the pairs placed by the root alone."""
    t = skel.table
    L = skel.n_links
    slots = []
    for k in range(L):
        s = [int(t.len_slot[k]), int(t.rad_slot[k])] + [int(x) for x in t.rot_slot[t.rot_start[k]:t.rot_start[k + 1]]]
        slots.append(np.array([x for x in s if x >= 0], dtype=np.int64))
    free = [k for k in range(L) if len(slots[k])]
    pairs = np.asarray(t.pairs, dtype=np.int64).reshape(-1, 2)
    later = pairs.max(axis=1) if len(pairs) else np.zeros(0, dtype=np.int64)
    bounds = free + [L]
    steps = [(-1, np.zeros(0, dtype=np.int64), pairs[later < (free[0] if free else L)])]
    for i, k in enumerate(free):
        sel = (later >= k) & (later < bounds[i + 1])
        steps.append((k, slots[k], pairs[sel]))
    return steps


def _ancestor_steps(skel, steps) -> list[int]:
    """Per step, the step of the nearest ancestor link with free parameters (-1: none)."""
    parent = skel.table.parent
    step_of = {k: i for i, (k, _, _) in enumerate(steps) if k >= 0}
    out = []
    for k, _, _ in steps:
        p = int(parent[k]) if k >= 0 else -1
        while p >= 0 and p not in step_of:
            p = int(parent[p])
        out.append(step_of[p] if p >= 0 else -1)
    return out


def draw_free_genome(skel, rng: np.random.Generator, *, root_pos=None, candidates: int = 16, backtracks: int = 3,
                     max_restarts: int = 100, steps=None) -> tuple[np.ndarray | None, LinkDraws]:
    """One genome free of self-intersection, drawn link by link (see the module docstring).

    Where none of a link's ``candidates`` draws is free, its nearest ancestor with free
    parameters is drawn again (and everything drawn after it); after ``backtracks`` such
    failures of that link, the ancestor's ancestor, and so on; past the root, the whole pose
    is begun again. Only the links a draw moves are placed
    again (float64, as :meth:`~warpose.skel.model.Skeleton.pose`).

    Args:
        skel: a :class:`~warpose.skel.model.Skeleton`.
        rng: the generator everything is drawn from.
        root_pos: (3,) the root's position [m] (default the origin).
        candidates: draws of one link's parameters tried at a time.
        backtracks: failures of a link before it sends back one ancestor further.
        max_restarts: whole poses begun again at most.
        steps: :func:`link_steps` of ``skel`` (computed when not given).

    Returns:
        (the genome, or None when no free pose was found; the counts).
    """
    steps = link_steps(skel) if steps is None else steps
    up = _ancestor_steps(skel, steps)
    t = skel.table
    ends = [int(t.subtree_end[k]) if k >= 0 else 0 for k, _, _ in steps]
    nxt = [steps[i + 1][0] if i + 1 < len(steps) else skel.n_links for i in range(len(steps))]
    counts = LinkDraws()
    root = np.zeros(3) if root_pos is None else np.asarray(root_pos, dtype=np.float64)
    M = max(1, int(candidates))
    _, _, pairs0 = steps[0]
    for _ in range(int(max_restarts) + 1):
        g = skel.random_genomes(rng, 1)[0]
        g[0:3] = root
        pose = skel.pose(g)
        cache = [pose.origin, pose.rotation, pose.length, pose.radius]
        if len(pairs0) and _pairs_hit(cache, pairs0)[0]:
            return None, counts  # links without free parameters meet: no draw can help
        fails = [0] * len(steps)
        i = 1
        while 0 < i < len(steps):
            k, slots, pairs = steps[i]
            cand = np.repeat(g[None], M, axis=0)
            cand[:, slots] = rng.uniform(0.0, 1.0, size=(M, len(slots)))
            if len(pairs):
                placed = _place(skel, cand, cache, k, min(nxt[i], ends[i]))
                free = np.flatnonzero(~_pairs_hit(placed, pairs))
            else:
                free = np.zeros(1, dtype=np.int64)
            if len(free):
                counts.rejected_draws += int(free[0])
                g = cand[free[0]]
                cache = [x[0] for x in _place(skel, g[None], cache, k, ends[i])]  # the subtree it moved
                i += 1
                continue
            counts.rejected_draws += M
            fails[i] += 1
            j = i
            for _ in range(1 + (fails[i] - 1) // max(1, int(backtracks))):  # further up as it fails again
                j = up[j] if j > 0 else 0
            i = max(j, 0)
        if i == len(steps):
            return g, counts
        counts.restarts += 1
    return None, counts


def _place(skel, g: np.ndarray, cache: list, lo: int, hi: int) -> list:
    """[origin (M, L, 3), rotation (M, L, 4), length (M, L), radius (M, L)] of genomes (M, G):
    links ``lo:hi`` placed again from ``g`` (the forward kinematics of
    :meth:`~warpose.skel.model.Skeleton.pose`), the others as in ``cache`` (one pose's arrays)."""
    t = skel.table
    M = len(g)
    origin, rot, length, radius = (np.repeat(x[None], M, axis=0) for x in cache)
    z = np.array([0.0, 0.0, 1.0])

    def param(slot):
        return g[:, slot] if slot >= 0 else np.zeros(M)

    for k in range(lo, hi):
        lk = t.len_lo[k] + (t.len_hi[k] - t.len_lo[k]) * param(t.len_slot[k])
        fk = t.rad_lo[k] + (t.rad_hi[k] - t.rad_lo[k]) * param(t.rad_slot[k])
        length[:, k] = lk
        radius[:, k] = fk * 0.5 * lk
        local = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (M, 4))
        for e in range(t.rot_start[k], t.rot_start[k + 1]):
            qe = quat_mul(t.rot_q_lo[e], quat_from_axis_angle(t.rot_axis[e], t.rot_angle[e] * param(t.rot_slot[e])))
            local = quat_mul(local, qe)
        p = t.parent[k]
        if p < 0:
            origin[:, k] = g[:, 0:3]
            rot[:, k] = quat_mul(quat_normalize(g[:, 3:7]), local)
        else:
            origin[:, k] = origin[:, p] + quat_rotate(rot[:, p], z) * (t.attach[k] * length[:, p])[:, None]
            rot[:, k] = quat_mul(rot[:, p], local)
    return [origin, rot, length, radius]


def _pairs_hit(arrays: list, pairs: np.ndarray) -> np.ndarray:
    """(M,) whether any of ``pairs`` intersects, from [origin, rotation, length, radius] arrays."""
    origin, rot, length, radius = arrays
    zax = quat_rotate(rot, np.array([0.0, 0.0, 1.0]))
    a = origin + zax * radius[..., None]
    b = origin + zax * (length - radius)[..., None]
    return np.atleast_1d(collision_hits(a, b, radius, pairs).any(axis=-1))


class FreePoses:
    """Genomes free of self-intersection, one at a time, and how many were refused.

    ``sampler``: ``"pose"``: whole poses (Section 3.3), each intersecting one refused;
    ``"links"``: every pose drawn link by link (:func:`draw_free_genome`); ``"auto"``: whole
    poses until :data:`WHOLE_POSE_TRIES` of them intersected, then link by link (so a skeleton
    whose random poses are mostly free draws them as it always did).

    Attributes:
        rejected: counts by reason: ``collision`` (whole poses refused, and poses begun again
            link by link), ``link_draws`` (one link's draws refused); ``frame`` and ``points``
            for the caller's own tests.
        by_links: whether drawing link by link has begun.
    """

    def __init__(self, skel, sampler: str = "auto"):
        if sampler not in SAMPLERS:
            raise OptionError(f"sampler must be one of {', '.join(SAMPLERS)}, got {sampler!r}")
        self.skel = skel
        self.sampler = sampler
        self.rejected = {"collision": 0, "frame": 0, "points": 0, "link_draws": 0}
        self.by_links = sampler == "links"
        self._steps = None

    def draw(self, rng: np.random.Generator, root_pos) -> np.ndarray | None:
        """One genome with its root at ``root_pos``, or None (counted) where the draw intersected."""
        if not self.by_links and self.sampler == "auto" and self.rejected["collision"] >= WHOLE_POSE_TRIES:
            self.by_links = True
        if self.by_links:
            self._steps = link_steps(self.skel) if self._steps is None else self._steps
            g, counts = draw_free_genome(self.skel, rng, root_pos=root_pos, steps=self._steps)
            self.rejected["link_draws"] += counts.rejected_draws
            self.rejected["collision"] += counts.restarts + (g is None)
            return g
        g = self.skel.random_genomes(rng, 1)[0]
        g[0:3] = root_pos
        if collision_pairs_hit(self.skel, self.skel.pose(g)).any():
            self.rejected["collision"] += 1
            return None
        return g
