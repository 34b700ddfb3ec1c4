"""The static side of a search: the skeleton's tables, the batch of clouds and the sizes.

:class:`SearchModel` is built once per search (:func:`make_model`) and never changes; the
kernels read it as their "Model" arguments. Its size fields (B, P, M, G, L, K, Q, T, S, H, E,
A) fix what each shape letter means in every docstring of the search: the table "Shape
letters" of ``docs/architecture.md`` lists them all, with the few others (N, C, D, R).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import warp as wp

from ..geometry64 import cloud_sigma
from ..kernels import batch as kbatch
from ..kernels import kinematics as kkin
from ..kernels.search import size_class
from ..quat import quat_conj, quat_mul, quat_normalize, quat_rotate
from ..skeleton import Skeleton
from .config import SearchConfig, Variant
from .streams import cloud_stream, half_bits, image_keys

__all__ = ["SearchModel", "make_model", "skeleton_model", "skeleton_tables", "make_images", "cloud_sigma", "tree_levels", "symmetry_maps",
           "arbitration_images", "symmetric_images", "dof_pairs", "jacobian_order", "factor_schedule"]


def tree_levels(parent: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(level_start (n_levels + 1,), level_link (L,), depth (L,), subtree_depth (L,)): the links
    grouped by depth (links under the root first), each level in link order; each link's
    depth and the deepest depth in its subtree. Linear in the number of links (parents come
    before their children)."""
    L = len(parent)
    depth = np.zeros(L, dtype=np.int64)
    for k in range(L):
        depth[k] = 0 if parent[k] < 0 else depth[parent[k]] + 1
    deepest = depth.copy()
    for k in range(L - 1, -1, -1):
        if parent[k] >= 0:
            deepest[parent[k]] = max(deepest[parent[k]], deepest[k])
    order = np.argsort(depth, kind="stable").astype(np.int32)
    counts = np.bincount(depth, minlength=int(depth.max()) + 1 if L else 1)
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    return start, order, depth.astype(np.int32), deepest.astype(np.int32)


def symmetry_maps(skel: Skeleton) -> np.ndarray:
    """Genome slot maps of the symmetry moves, (1 + n_swaps, G) int32 (child slot s takes its value
    from slot map[s]). Row 0: half a turn about the vertical, which exchanges every pair of
    identical sibling subtrees whose rest directions the turn maps onto each other (the arms,
    the legs, opposite spider legs); rows 1..n_swaps: one pair of identical siblings each. Only
    subtrees whose slot layouts match link for link are exchanged. With no pair, one row, the
    identity."""
    t = skel.table
    G = skel.n_genome
    ident = np.arange(G, dtype=np.int32)

    def layout(node):  # slot count of each link of the subtree, in order
        k = node - 1
        return [int(t.node_start[j + 2] - t.node_start[j + 1]) for j in range(k, int(t.subtree_end[k]))]

    def swap(m, a, b):
        ka, kb = a - 1, b - 1
        sa = np.arange(t.node_start[a], t.node_start[t.subtree_end[ka] + 1])
        sb = np.arange(t.node_start[b], t.node_start[t.subtree_end[kb] + 1])
        m[sa], m[sb] = sb, sa

    rows, turn, turned = [], ident.copy(), set()
    for group in skel.sibling_groups():
        for i, a in enumerate(group):
            for b in group[i + 1:]:
                if layout(a) != layout(b):
                    continue
                m = ident.copy()
                swap(m, a, b)
                rows.append(m)
                da = np.asarray(skel.links[a - 1].direction)
                db = np.asarray(skel.links[b - 1].direction)
                if np.allclose([-da[0], -da[1], da[2]], db, atol=1e-3) and a not in turned and b not in turned:
                    turned.update((a, b))
                    swap(turn, a, b)
    return np.stack([turn] + rows).astype(np.int32)


def arbitration_images(skel: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """The images of a pose tried at an arbitration: (maps (T_a, G) int32, turns (T_a, 4) float64).

    Image t of a genome g takes slot s from ``g[maps[t, s]]`` and turns the root by
    ``turns[t]`` (x, y, z, w) in the root's own frame, about the pose's centre (the mean of its
    joints). Row 0 is the pose itself; then the left/right relabelling (every pair of
    identical siblings that a half turn exchanges), half a turn about the vertical (local +Z)
    with and without that relabelling, each single pair of identical siblings exchanged, and
    upside down (half a turn about local +X, and about local +Y). Duplicates are left out."""
    maps = symmetry_maps(skel)
    G = skel.n_genome
    ident = np.arange(G, dtype=np.int32)
    q_id = (0.0, 0.0, 0.0, 1.0)
    q_x, q_y, q_z = (1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0)
    rows = [(ident, q_id), (maps[0], q_id), (maps[0], q_z), (ident, q_z)]
    rows += [(maps[i], q_id) for i in range(1, len(maps))]
    rows += [(ident, q_x), (ident, q_y)]
    seen, out_m, out_q = set(), [], []
    for m, q in rows:
        key = (m.tobytes(), q)
        if key not in seen:
            seen.add(key)
            out_m.append(m)
            out_q.append(q)
    return np.stack(out_m).astype(np.int32), np.array(out_q, dtype=np.float64)


def symmetric_images(skel: Skeleton, bases: np.ndarray, maps: np.ndarray, turns: np.ndarray) -> np.ndarray:
    """The images (..., T_a, G) float64 of poses ``bases`` (..., G) under ``maps`` and
    ``turns`` (:func:`arbitration_images`): slots relabelled, the root turned in its own frame
    about the pose's centre (the mean of its joints), so the body stays where it was."""
    bases = np.asarray(bases, dtype=np.float64)
    centre = skel.pose(bases).joints().mean(axis=-2)[..., None, :]  # (..., 1, 3)
    out = bases[..., maps]  # (..., T_a, G)
    q = quat_normalize(out[..., 3:7])
    q_new = quat_normalize(quat_mul(q, turns))
    world = quat_mul(q_new, quat_conj(q))  # the turn in the world frame
    out[..., 0:3] = centre + quat_rotate(world, out[..., 0:3] - centre)
    out[..., 3:7] = q_new
    return out


def dof_parents(t) -> np.ndarray:
    """(G - 1,) int32: for each degree of freedom of the local search (the root's translation
    0-2 and rotation 3-5, then genome slot s >= 7 as dof s - 1) the previous one on the chain
    from the root to its link (-1: dof 0). A link's dofs follow one another, its first follows
    its nearest ancestor link's last (the root's 5 under the root); a point on a link moves
    only with the dofs of that chain, so the normal equations couple a dof only with its
    ancestors. Links come before their children, so every parent is a lower index."""
    D = int(t.n_genome) - 1
    par = np.full(D, -1, dtype=np.int32)
    par[1:6] = np.arange(5)
    last = np.full(t.n_links, 5, dtype=np.int32)
    for k in range(t.n_links):
        prev = 5 if t.parent[k] < 0 else int(last[t.parent[k]])
        for slot in range(int(t.node_start[k + 1]), int(t.node_start[k + 2])):
            par[slot - 1] = prev
            prev = slot - 1
        last[k] = prev
    if not np.all(par < np.arange(D)):
        raise ValueError("dof_parents: a link's genome slots come before its parent's")
    return par


def jacobian_order(t, j: int) -> list[int]:
    """The dofs of a point on link j's surface in the order the local search's Jacobian row
    writes them (:func:`kernels.gauss_newton.point_jacobian`): the root's six, then each link
    from j up to the root (its rotation entries, its length, and link j's radius)."""
    out = list(range(6))
    k = j
    while k >= 0:
        for en in range(int(t.rot_start[k]), int(t.rot_start[k + 1])):
            if t.rot_slot[en] >= 0:
                out.append(int(t.rot_slot[en]) - 1)
        if t.len_slot[k] >= 0:
            out.append(int(t.len_slot[k]) - 1)
        if k == j and t.rad_slot[k] >= 0:
            out.append(int(t.rad_slot[k]) - 1)
        k = int(t.parent[k])
    return out


def dof_pairs(t) -> tuple[np.ndarray, np.ndarray]:
    """The pairs of the normal equations' rows: (pair_start (D + 1,), pair_first (n_dof_pairs,))
    int32. Dof x's pairs are (x, a) for a = x and then each ancestor in :func:`dof_parents`,
    pair_start[x] onwards; pair_first says whether x comes before a in every Jacobian row that
    holds both (:func:`jacobian_order`), which fixes how the product w J[x] J[a] is rounded so
    that the normal equations summed a dof at a time equal those summed a point at a time.
    Pairs no row holds together (a point's row carries only its own link's radius) get 1.

    Raises:
        ValueError: two rows that order a pair differently (cannot happen for a tree whose
            links each list their slots once)."""
    par = dof_parents(t)
    D = len(par)
    pos = [dict((x, n) for n, x in enumerate(jacobian_order(t, j))) for j in range(t.n_links)]
    start = np.zeros(D + 1, dtype=np.int32)
    first = []
    for x in range(D):
        start[x] = len(first)
        a = x
        while a >= 0:
            seen = {p[x] <= p[a] for p in pos if x in p and a in p}
            if len(seen) > 1:
                raise ValueError(f"dof_pairs: dofs {x} and {a} come in both orders in the Jacobian rows")
            first.append(1 if not seen or seen.pop() else 0)
            a = int(par[a])
    start[D] = len(first)
    return start, np.array(first, dtype=np.int32)


def factor_schedule(t) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The L^T diag L factorization along the dof tree (:func:`kernels.tree_factor.tree_factor`)
    written out on the compact storage of the pairs (pair q = pair_start[x] + j holds (x, a),
    a the j-th dof up the chain from x, as :func:`dof_pairs` orders them), for a block of threads
    to run it one dof at a time: (pair_x, pair_a (n_dof_pairs,) the x and the a of every pair,
    fac_start (D + 1,), fac_target, fac_source, fac_pivot (U,)) int32. Step s eliminates dof
    k = D - 1 - s: its updates u in fac_start[s]..fac_start[s + 1] are entry[fac_target[u]] -=
    (entry[fac_pivot[u]] / d_k) x entry[fac_source[u]], i.e. (p, c) -= ((k, p) / d_k) (k, c) for
    each ancestor p of k and each c from p up, in tree_factor's order; no two of one step share
    a target, and none reads another's target, so a step's updates may run at once."""
    par = dof_parents(t)
    D = len(par)
    depth = np.zeros(D, dtype=np.int64)
    for x in range(D):
        depth[x] = depth[par[x]] + 1 if par[x] >= 0 else 0
    start = np.concatenate([[0], np.cumsum(depth + 1)])  # dof x holds depth[x] + 1 pairs: x itself and its ancestors
    pair_x = np.repeat(np.arange(D), depth + 1).astype(np.int32)
    pair_a = np.zeros(int(start[D]), dtype=np.int32)
    for x in range(D):
        a, q = x, int(start[x])
        while a >= 0:
            pair_a[q] = a
            a, q = int(par[a]), q + 1

    def q(x, a):
        return int(start[x] + depth[x] - depth[a])

    fac_start, target, source, pivot = [0], [], [], []
    for s in range(D):
        k = D - 1 - s
        p = int(par[k])
        while p >= 0:
            c = p
            while c >= 0:
                target.append(q(p, c))
                source.append(q(k, c))
                pivot.append(q(k, p))
                c = int(par[c])
            p = int(par[p])
        fac_start.append(len(target))
    as32 = lambda v: np.array(v, dtype=np.int32)  # noqa: E731
    return pair_x, pair_a, as32(fac_start), as32(target), as32(source), as32(pivot)


def skeleton_model(skel: Skeleton, device) -> kkin.SkeletonModel:
    """The skeleton's DofTable as a :class:`kernels.kinematics.SkeletonModel` on ``device``."""
    t = skel.table
    m = kkin.SkeletonModel()
    m.n_links = t.n_links

    def a(x, dtype):
        return wp.array(np.ascontiguousarray(x), dtype=dtype, device=device)

    m.parent = a(t.parent, wp.int32)
    m.attach = a(t.attach.astype(np.float32), float)
    m.len_lo = a(t.len_lo, float)
    m.len_hi = a(t.len_hi, float)
    m.len_slot = a(t.len_slot, wp.int32)
    m.rad_lo = a(t.rad_lo, float)
    m.rad_hi = a(t.rad_hi, float)
    m.rad_slot = a(t.rad_slot, wp.int32)
    m.rot_start = a(t.rot_start, wp.int32)
    m.rot_q_lo = a(t.rot_q_lo.astype(np.float32), wp.quat)
    m.rot_axis = a(t.rot_axis.astype(np.float32), wp.vec3)
    m.rot_angle = a(t.rot_angle.astype(np.float32), float)
    m.rot_slot = a(t.rot_slot, wp.int32)
    m.node_start = a(t.node_start, wp.int32)
    m.slot_node = a(t.slot_node, wp.int32)
    sub_lo = t.node_start[1 : t.n_links + 1]
    sub_hi = t.node_start[t.subtree_end + 1]
    m.sub_lo = a(sub_lo.astype(np.int32), wp.int32)
    m.sub_hi = a(sub_hi.astype(np.int32), wp.int32)
    level_start, level_link, depth, deepest = tree_levels(t.parent)
    m.n_levels = int(len(level_start) - 1)
    m.level_start = a(level_start, wp.int32)
    m.level_link = a(level_link, wp.int32)
    m.link_depth = a(depth, wp.int32)
    m.subtree_end = a(t.subtree_end.astype(np.int32), wp.int32)
    m.subtree_depth = a(deepest, wp.int32)
    m.dof_parent = a(dof_parents(t), wp.int32)
    pair_start, pair_first = dof_pairs(t)
    m.pair_start = a(pair_start, wp.int32)
    m.pair_first = a(pair_first, wp.int32)
    pair_x, pair_a, fac_start, fac_target, fac_source, fac_pivot = factor_schedule(t)
    m.pair_x = a(pair_x, wp.int32)
    m.pair_a = a(pair_a, wp.int32)
    m.fac_start = a(fac_start, wp.int32)
    one = np.zeros(1, dtype=np.int32)  # a skeleton with no updates still gets arrays to launch with
    m.fac_target = a(fac_target if len(fac_target) else one, wp.int32)
    m.fac_source = a(fac_source if len(fac_source) else one, wp.int32)
    m.fac_pivot = a(fac_pivot if len(fac_pivot) else one, wp.int32)
    dof_link = np.full(len(pair_start) - 1, -1, dtype=np.int32)
    dof_link[6:] = t.slot_node[7:] - 1
    dof_radius = np.zeros_like(dof_link)
    for k in range(t.n_links):
        if t.rad_slot[k] >= 0:
            dof_radius[t.rad_slot[k] - 1] = 1
    m.dof_link = a(dof_link, wp.int32)
    m.dof_radius = a(dof_radius, wp.int32)
    pairs = t.pairs if len(t.pairs) else np.zeros((1, 2), np.int32)
    m.n_pairs = int(len(t.pairs))
    m.pair_i = a(pairs[:, 0].astype(np.int32), wp.int32)
    m.pair_j = a(pairs[:, 1].astype(np.int32), wp.int32)
    m.epsilon = float(skel.epsilon)
    return m


def make_images(clouds: list, device, *, seed: int = 0, streams=None,
                sigma=None) -> tuple[kbatch.Images, np.ndarray, np.ndarray]:
    """The batch of clouds as :class:`kernels.batch.Images` (padded to the largest with each
    cloud's first point), with the counts (B,) and sigmas (B,) on the host. ``streams``:
    each image's random stream number (default :func:`~.streams.cloud_stream` of its cloud);
    ``sigma``: each cloud's :func:`cloud_sigma` when computed already (at validation)."""
    B = len(clouds)
    n = np.array([len(c) for c in clouds], dtype=np.int32)
    nmax = int(n.max())
    pad = np.empty((B, nmax, 3), dtype=np.float32)
    for b, c in enumerate(clouds):
        pad[b, : len(c)] = c
        pad[b, len(c):] = c[0]
    sigma = np.array([cloud_sigma(c) for c in clouds] if sigma is None else sigma, dtype=np.float64).reshape(B)
    im = kbatch.Images()
    im.points = wp.array(pad, dtype=wp.vec3, device=device)
    im.n_points = wp.array(n, dtype=wp.int32, device=device)
    im.inv_sigma = wp.array((1.0 / sigma).astype(np.float32), dtype=float, device=device)
    im.root_step = wp.array(sigma.astype(np.float32), dtype=float, device=device)
    im.key = wp.array(image_keys(seed, [cloud_stream(c) for c in clouds] if streams is None else streams), dtype=wp.uint32, device=device)
    return im, n.astype(np.int64), sigma


@dataclass
class SearchModel:
    """Everything a search reads and never writes.

    Attributes:
        skeleton: the skeleton searched (CEL: its linear version).
        skel: its tables on the device.
        images: the B clouds on the device.
        variant: the Table 1 row (which launches a generation has).
        counts: (B,) int64 points per cloud; sigma: (B,) float64 [m].
        B, P, M: images, population, rows of a generation (parents, offspring, immigrant).
        G, L: genome slots, links. K, Q, T: predictor size, predictors, trainers.
        S: hill-climbing steps per generation. S_local, X_local: Levenberg-Marquardt steps per
            individual and generation and the cloud points drawn for them; S_arb_local: those of
            each image at an arbitration. E: rotation entries.
            H: candidates scored for the runner-up
            hypotheses at the end (4 x ``cfg.hypotheses``, at most P).
        n_children: offspring per generation (2 * (P // 2)).
        pair_bits, predictor_bits: Feistel widths of the pairings.
        max_links, max_genome: shared-memory size class of the hill-climbing kernel.
        swap_maps: (1 + n_swaps, G) int32 slot maps of the symmetry moves (:func:`symmetry_maps`).
        arb_maps, arb_turns: (T_a, G) int32 and (T_a, 4) float64 host arrays, the images of a
            pose tried at an arbitration (:func:`arbitration_images`).
        A: rows of an arbitration (``arb_bases`` poses x T_a images; 0 without one).
        device: the Warp device.
    """

    skeleton: Skeleton
    skel: kkin.SkeletonModel
    images: kbatch.Images
    variant: Variant
    counts: np.ndarray
    sigma: np.ndarray
    B: int
    P: int
    M: int
    G: int
    L: int
    K: int
    Q: int
    T: int
    S: int
    H: int
    n_children: int
    pair_bits: int
    predictor_bits: int
    max_links: int
    max_genome: int
    swap_maps: wp.array
    device: object
    arb_maps: np.ndarray | None = None
    arb_turns: np.ndarray | None = None
    arb_bases: int = 0
    S_local: int = 0
    X_local: int = 0
    S_arb_local: int = 0
    E: int = 0

    @property
    def A(self) -> int:
        return 0 if self.arb_maps is None else self.arb_bases * len(self.arb_maps)

    @property
    def n_max(self) -> int:
        return int(self.counts.max())

    @property
    def immigrant_row(self) -> int:
        return self.M - 1 if self.variant.genetic else -1


_SKELETON_TABLES: dict = {}  # id(skeleton) -> (weak reference, {device alias: its tables there}, [arbitration images])


def skeleton_tables(skel: Skeleton, device, *, arbitration: bool = True) -> tuple:
    """(:func:`skeleton_model`, the symmetry moves' maps on the device, the arbitration's maps and
    turns or None, None without ``arbitration``) of ``skel`` on ``device``, made once per skeleton
    object and device and shared by every search of it (a tracker's frames, a job's chunks):
    model arrays, which no kernel writes (``tests/test_kernel_roles.py``); the host arrays are
    read-only."""
    device = wp.get_device(device)
    key = id(skel)
    hit = _SKELETON_TABLES.get(key)
    if hit is None or hit[0]() is not skel:
        hit = (weakref.ref(skel, lambda _ref, k=key: _SKELETON_TABLES.pop(k, None)), {}, [])
        _SKELETON_TABLES[key] = hit
    _, per_device, arbitration_cache = hit
    if device.alias not in per_device:
        per_device[device.alias] = (skeleton_model(skel, device),
                                    wp.array(symmetry_maps(skel), dtype=wp.int32, device=device))
    if not arbitration:
        return per_device[device.alias] + (None, None)
    if not arbitration_cache:  # host arrays: one copy for every device
        maps, turns = arbitration_images(skel)
        maps.setflags(write=False)
        turns.setflags(write=False)
        arbitration_cache.extend((maps, turns))
    return per_device[device.alias] + tuple(arbitration_cache)


def make_model(skel: Skeleton, clouds: list, cfg: SearchConfig, device, *, streams=None, sigma=None) -> SearchModel:
    """The :class:`SearchModel` of a search of ``clouds`` (B arrays (N_b, 3) [m]) with ``cfg``
    (``sigma``: the clouds' sigmas (B,) when computed already)."""
    cfg = cfg.validate()
    variant = cfg.variant_spec
    if variant.linear:
        skel = skel.linear()
    device = wp.get_device(device)
    images, counts, sigma = make_images(clouds, device, seed=int(cfg.seed), streams=streams, sigma=sigma)
    P = int(cfg.population)
    n_children = 2 * (P // 2)
    M = P + n_children + 1 if variant.genetic else P
    Q = 1 if variant.predictors == "random" else int(cfg.n_predictors)
    arbitrates = bool(cfg.elite) and int(cfg.arbitrate) > 0 and variant.searches
    skel_model, swap_maps, arb_maps, arb_turns = skeleton_tables(skel, device, arbitration=arbitrates)
    return SearchModel(
        skeleton=skel,
        skel=skel_model,
        images=images,
        variant=variant,
        counts=counts,
        sigma=sigma,
        B=len(clouds),
        P=P,
        M=M,
        G=skel.n_genome,
        L=skel.n_links,
        K=int(cfg.predictor_size),
        Q=Q,
        T=int(cfg.n_trainers),
        S=int(cfg.hill_climb_steps),
        H=min(4 * int(cfg.hypotheses), P),
        n_children=n_children,
        pair_bits=half_bits(P),
        predictor_bits=half_bits(Q),
        max_links=size_class(skel.n_links),
        max_genome=size_class(skel.n_genome),
        swap_maps=swap_maps,
        device=device,
        arb_maps=arb_maps,
        arb_turns=arb_turns,
        arb_bases=min(int(cfg.arbitrate), P) if arbitrates else 0,
        S_local=int(cfg.local_steps) if variant.searches else 0,
        S_arb_local=int(cfg.arbitrate_local_steps) if arbitrates else 0,
        X_local=int(cfg.local_points),
        E=int(skel.table.rot_start[-1]),
    )
