"""A gradient local search on the device: damped Gauss-Newton (Levenberg-Marquardt) steps of
every individual on a sample of its image's points, with iteratively reweighted least
squares for Eq. 1's heavy-tailed loss.

A call takes a number of steps of each row on one sample: the current predictor's K points
and ``n_extra`` points drawn uniformly from the cloud (n = K + n_extra). A step is six
launches, each as wide as its work (:func:`warpose.search.step.local_search` runs them):

1. ``gn_begin``, a thread a row: poses the individual (forward kinematics, with the world
   axis of every rotation entry);
2. ``gn_points``, a thread a (row, point): the point's nearest capsule surface (Eq. 2-3), its
   signed distance ``d`` = |p - c| - r, its term of Eq. 1, the IRLS weight
   ``w`` = rho'(|d|) / |d| of rho(|d|) = ln(1 + |d| / sigma) (|d| floored at
   ``FLOOR_SHARE * sigma``) and the row of the articulated Jacobian of ``d`` with respect to
   the search's degrees of freedom (:func:`point_jacobian`);
   ``gn_normal``, a thread a (row, entry): one structural entry of ``w J^T J`` (a dof and one of
   its ancestors) or one entry of ``w d J``, summed over the points in their order in a
   register (bit for bit what one thread per row would sum);
3. ``gn_solve``, a thread a row (on CUDA ``gn_solve_tiled``, a warp a row with the matrix in
   shared memory, the same operations: :func:`gn_solve_tiled_kernel`): solves (J^T W J + lambda diag(J^T W J) + mu I) delta = -g by an
   L^T diag L factorization along the tree of degrees of freedom (``model.dof_parent``:
   J^T W J couples a dof only with its ancestors, so
   nothing fills in; for the humanoid 11,441 multiply-adds instead of a dense Cholesky's
   79,092) and applies delta (root rotation
   through the exponential map, link parameters clamped to [0, 1]) and poses the trial;
4. ``gn_trial_points`` (a thread a (row, point)) and ``gn_accept`` (a thread a row): scores
   the trial on the same sample with Eq. 1 (self-collisions included) and keeps it
   only when it is fitter (lambda falls by 3 after a kept step and grows by 10 after a
   rejected one).

Degrees of freedom (D = G - 1): the root translation [m] (0-2), the root rotation as a
rotation vector in the world frame about the root (3-5), then genome slot s >= 7 as dof s - 1.
A step costs 2 (K + n_extra) evaluations (a Jacobian row counts one, a trial point one).

The Jacobian of a point's distance follows from the envelope theorem: at the nearest point
c of the capsule (its parameter u along the core held), d changes as -n . dc with
n = (p - c) / |p - c|, and c moves with its link: by the root's translation and rotation,
by each ancestor's rotation entries about that ancestor's origin, by each ancestor's length
along that ancestor's axis (through the child's attachment), and by its own length and
radius along its own axis.

One cohesive thing, and so one file (about 830 lines): the local search's step, its scratch,
the articulated Jacobian, the stages of a step (the solve in two forms) and their two drivers (the wide launches and
``gn_rows``), which share every function so that both form the same sums bit for bit.
"""

import warp as wp

from .batch import Clock, Images, active
from .fitness import collision_count, pair_collides
from .kinematics import SkeletonModel
from .random import below, key_of
from .tree_factor import tree_factor, tree_solve, tri

__all__ = ["GaussNewtonScratch", "FLOOR_SHARE", "pose_with_axes", "nearest_capsule", "point_jacobian",
           "gn_begin", "gn_points", "gn_normal", "gn_solve", "gn_solve_tiled_kernel", "SOLVE_BLOCK", "SOLVE_MAX_PAIRS",
           "gn_trial_points", "gn_accept", "gn_rows",
           "chain_dofs", "jacobian_rows"]

FLOOR_SHARE = wp.constant(0.02)  # IRLS floor of |d| as a share of sigma (about 1 cm on a person)


@wp.struct
class GaussNewtonScratch:
    """Scratch of the local search (R rows, L links, E rotation entries, D dofs, n sample
    points a row).

    The current pose: origin, rot, length, radius (B, R, L) and seg_a, seg_b (B, R, L) the
    capsule core [m]; axis (B, R, E) the world axis of each rotation entry. The trial pose:
    t_origin .. t_radius, trial (B, R, G) its genome. Per sample point: jac (B, R, n, D) its
    Jacobian row (its chain's dofs; stale elsewhere), link (B, R, n) int32 the link whose
    surface it is nearest (-1: none, or no row), jidx (B, R, D) int32 the dofs of one point's
    row in order (``gn_rows``), weight (B, R, n) its IRLS weight [1/m^2], dist (B, R, n)
    its signed distance d [m], loss and t_loss (B, R, n) its term ln(1 + |d| / sigma) under the
    current and the trial pose. The normal equations: normal (B, R, D (D + 1) / 2) packed lower
    triangle, rhs (B, R, D) g, delta (B, R, D) the step. Per row: lam (B, R) the damping,
    f_cur (B, R) the current pose's Eq. 1 on the sample."""

    origin: wp.array3d[wp.vec3]
    rot: wp.array3d[wp.quat]
    length: wp.array3d[float]
    radius: wp.array3d[float]
    seg_a: wp.array3d[wp.vec3]
    seg_b: wp.array3d[wp.vec3]
    axis: wp.array3d[wp.vec3]
    t_origin: wp.array3d[wp.vec3]
    t_rot: wp.array3d[wp.quat]
    t_length: wp.array3d[float]
    t_radius: wp.array3d[float]
    t_seg_a: wp.array3d[wp.vec3]
    t_seg_b: wp.array3d[wp.vec3]
    trial: wp.array3d[float]
    normal: wp.array3d[float]
    rhs: wp.array3d[float]
    delta: wp.array3d[float]
    jac: wp.array4d[float]
    link: wp.array3d[wp.int32]
    jidx: wp.array3d[wp.int32]
    weight: wp.array3d[float]
    dist: wp.array3d[float]
    loss: wp.array3d[float]
    t_loss: wp.array3d[float]
    lam: wp.array2d[float]
    f_cur: wp.array2d[float]


@wp.func
def pose_with_axes(
    model: SkeletonModel,
    genome: wp.array3d[float],
    b: int,
    i: int,
    with_axes: int,
    # Data out (rows b, i):
    origin: wp.array3d[wp.vec3],
    rot: wp.array3d[wp.quat],
    length: wp.array3d[float],
    radius: wp.array3d[float],
    seg_a: wp.array3d[wp.vec3],
    seg_b: wp.array3d[wp.vec3],
    axis: wp.array3d[wp.vec3],
):
    """Forward kinematics of row (b, i) (as :func:`kernels.kinematics.pose_individual`) and,
    with ``with_axes``, the world axis of every rotation entry."""
    root_p = wp.vec3(genome[b, i, 0], genome[b, i, 1], genome[b, i, 2])
    root_q = wp.normalize(wp.quat(genome[b, i, 3], genome[b, i, 4], genome[b, i, 5], genome[b, i, 6]))
    z = wp.vec3(0.0, 0.0, 1.0)
    for k in range(model.n_links):
        lk = model.len_lo[k]
        if model.len_slot[k] >= 0:
            lk = lk + (model.len_hi[k] - model.len_lo[k]) * genome[b, i, model.len_slot[k]]
        fk = model.rad_lo[k]
        if model.rad_slot[k] >= 0:
            fk = fk + (model.rad_hi[k] - model.rad_lo[k]) * genome[b, i, model.rad_slot[k]]
        rk = fk * 0.5 * lk
        p = model.parent[k]
        o = root_p
        frame = root_q
        if p >= 0:
            qp = rot[b, i, p]
            o = origin[b, i, p] + wp.quat_rotate(qp, z) * (model.attach[k] * length[b, i, p])
            frame = qp
        for e in range(model.rot_start[k], model.rot_start[k + 1]):
            frame = frame * model.rot_q_lo[e]
            slot = model.rot_slot[e]
            if slot >= 0:
                if with_axes != 0:
                    axis[b, i, e] = wp.quat_rotate(frame, model.rot_axis[e])
                frame = frame * wp.quat_from_axis_angle(model.rot_axis[e], model.rot_angle[e] * genome[b, i, slot])
        q = wp.normalize(frame)
        ax = wp.quat_rotate(q, z)
        origin[b, i, k] = o
        rot[b, i, k] = q
        length[b, i, k] = lk
        radius[b, i, k] = rk
        seg_a[b, i, k] = o + ax * rk
        seg_b[b, i, k] = o + ax * (lk - rk)


@wp.func
def nearest_capsule(
    model: SkeletonModel,
    pt: wp.vec3,
    seg_a: wp.array3d[wp.vec3],
    seg_b: wp.array3d[wp.vec3],
    radius: wp.array3d[float],
    length: wp.array3d[float],
    b: int,
    i: int,
) -> wp.vec3:
    """(link, u, d) of the capsule surface nearest to ``pt``: the link (-1: none), the
    parameter u in [0, 1] of the nearest core point and the signed distance d = |p - c| - r
    (negative inside); the nearest is the one of least |d|, as Eq. 1 takes it."""
    best = float(1.0e30)
    bj = int(-1)
    bu = float(0.0)
    bd = float(0.0)
    for j in range(model.n_links):
        if model.len_hi[j] > 0.0:
            a = seg_a[b, i, j]
            ab = seg_b[b, i, j] - a
            dpa = pt - a
            dm = dpa - 0.5 * ab
            reach = 0.5 * length[b, i, j] + best
            if wp.dot(dm, dm) < reach * reach:
                l2 = wp.dot(ab, ab)
                u = float(0.0)
                if l2 > 0.0:
                    u = wp.clamp(wp.dot(dpa, ab) / l2, 0.0, 1.0)
                d = wp.length(dpa - u * ab) - radius[b, i, j]
                if wp.abs(d) < best:
                    best = wp.abs(d)
                    bj = j
                    bu = u
                    bd = d
    return wp.vec3(float(bj), bu, bd)


@wp.func
def point_jacobian(
    model: SkeletonModel,
    pt: wp.vec3,
    j: int,
    u: float,
    root_p: wp.vec3,
    s: GaussNewtonScratch,
    b: int,
    i: int,
    jac: wp.array4d[float],
    m: int,
) -> int:
    """The Jacobian row of the signed distance from ``pt`` to link j's surface (nearest core
    parameter ``u``) into ``jac[b, i, m]``: only the dofs of the chain from the root to link j
    are written (:func:`warpose.search.model.jacobian_order`); returns how many (0 when p sits on the core,
    where the normal is undefined). The order they are written in is the order
    :func:`warpose.search.model.dof_pairs` reads for each pair's products."""
    z = wp.vec3(0.0, 0.0, 1.0)
    a = s.seg_a[b, i, j]
    c = a + u * (s.seg_b[b, i, j] - a)
    e = pt - c
    el = wp.length(e)
    if el <= 1.0e-9:
        return 0
    nrm = e / el
    n = int(0)
    # the root: translation, then rotation about the root in the world frame
    for x in range(3):
        jac[b, i, m, x] = -nrm[x]
        n += 1
    vxn = wp.cross(c - root_p, nrm)
    for x in range(3):
        jac[b, i, m, 3 + x] = -vxn[x]
        n += 1
    k = j
    child = int(-1)
    while k >= 0:
        ok = s.origin[b, i, k]
        axk = wp.quat_rotate(s.rot[b, i, k], z)
        cxn = wp.cross(c - ok, nrm)
        for en in range(model.rot_start[k], model.rot_start[k + 1]):
            slot = model.rot_slot[en]
            if slot >= 0:
                jac[b, i, m, slot - 1] = -model.rot_angle[en] * wp.dot(s.axis[b, i, en], cxn)
                n += 1
        ls = model.len_slot[k]
        if ls >= 0:
            dl = model.len_hi[k] - model.len_lo[k]
            lk = s.length[b, i, k]
            fk = float(0.0)  # the radius as a share of half the length
            if lk > 0.0:
                fk = s.radius[b, i, k] / (0.5 * lk)
            v = float(0.0)
            if child < 0:  # its own capsule: both core ends and the radius move
                v = -wp.dot(nrm, axk) * (0.5 * fk * (1.0 - 2.0 * u) + u) - 0.5 * fk
            else:  # a descendant's: the child's joint slides along this link
                v = -wp.dot(nrm, axk) * model.attach[child]
            jac[b, i, m, ls - 1] = dl * v
            n += 1
        rs = model.rad_slot[k]
        if rs >= 0 and child < 0:
            dr = (model.rad_hi[k] - model.rad_lo[k]) * 0.5 * s.length[b, i, k]
            jac[b, i, m, rs - 1] = dr * (-wp.dot(nrm, axk) * (1.0 - 2.0 * u) - 1.0)
            n += 1
        child = k
        k = model.parent[k]
    return n


@wp.func
def _sample_point(images: Images, subsets: wp.array3d[wp.int32], q: int, key: wp.uint32, b: int, m: int) -> wp.vec3:
    K = subsets.shape[2]
    pi = int(0)
    if m < K:
        pi = subsets[b, q, m]
    else:
        pi = below(key, m, images.n_points[b])
    return images.points[b, pi]


@wp.func
def _point_terms(
    model: SkeletonModel,
    images: Images,
    subsets: wp.array3d[wp.int32],
    q: int,
    key: wp.uint32,
    genome: wp.array3d[float],
    s: GaussNewtonScratch,
    b: int,
    i: int,
    m: int,
    slot: int,
):
    """Sample point m of row (b, i) under the current pose: its nearest capsule surface, its
    signed distance d, its term ln(1 + |d| / sigma) of Eq. 1, its IRLS weight and its Jacobian
    row, into slot ``slot`` of the per-point scratch."""
    pt = _sample_point(images, subsets, q, key, b, m)
    near = nearest_capsule(model, pt, s.seg_a, s.seg_b, s.radius, s.length, b, i)
    j = int(near[0])
    lt = float(0.0)
    w = float(0.0)
    d = float(0.0)
    row = int(-1)
    if j >= 0:
        sigma = 1.0 / images.inv_sigma[b]
        d = near[2]
        ad = wp.abs(d)
        lt = wp.log(1.0 + ad / sigma)
        w = 1.0 / ((wp.max(ad, FLOOR_SHARE * sigma)) * (sigma + ad))
        root_p = wp.vec3(genome[b, i, 0], genome[b, i, 1], genome[b, i, 2])
        if point_jacobian(model, pt, j, near[1], root_p, s, b, i, s.jac, slot) > 0:
            row = j
    s.link[b, i, slot] = row
    s.loss[b, i, slot] = lt
    s.weight[b, i, slot] = w
    s.dist[b, i, slot] = d


@wp.func
def _trial_term(model: SkeletonModel, images: Images, subsets: wp.array3d[wp.int32], q: int, key: wp.uint32,
                s: GaussNewtonScratch, b: int, i: int, m: int) -> float:
    """Sample point m's term of Eq. 1 under row (b, i)'s trial pose."""
    pt = _sample_point(images, subsets, q, key, b, m)
    near = nearest_capsule(model, pt, s.t_seg_a, s.t_seg_b, s.t_radius, s.t_length, b, i)
    return wp.log(1.0 + wp.abs(near[2]) * images.inv_sigma[b])


@wp.func
def chain_dofs(model: SkeletonModel, j: int, idx: wp.array3d[wp.int32], b: int, i: int) -> int:
    """The dofs of a point on link j's surface into ``idx[b, i, 0:n]`` in the order
    :func:`point_jacobian` writes them (:func:`warpose.search.model.jacobian_order`); returns n."""
    n = int(0)
    for x in range(6):
        idx[b, i, n] = x
        n += 1
    k = j
    child = int(-1)
    while k >= 0:
        for en in range(model.rot_start[k], model.rot_start[k + 1]):
            slot = model.rot_slot[en]
            if slot >= 0:
                idx[b, i, n] = slot - 1
                n += 1
        if model.len_slot[k] >= 0:
            idx[b, i, n] = model.len_slot[k] - 1
            n += 1
        if model.rad_slot[k] >= 0 and child < 0:
            idx[b, i, n] = model.rad_slot[k] - 1
            n += 1
        child = k
        k = model.parent[k]
    return n


@wp.func
def _solve_trial(model: SkeletonModel, genome: wp.array3d[float], s: GaussNewtonScratch, b: int, i: int, lam: float):
    """Row (b, i)'s step from its normal equations (normal, rhs): the damped
    (J^T W J + lam diag(J^T W J) + mu I) delta = -g solved into ``delta``, the trial genome and its
    pose."""
    G = genome.shape[2]
    D = G - 1
    # the damped matrix J^T W J + lam diag(J^T W J) + mu I, factored in place as L^T diag L along
    # the dof tree (model.dof_parent: J^T W J is nonzero only between a dof and its ancestors, so
    # the factorization makes no fill-in; MuJoCo's mj_factorM), then solved for delta with -g
    big = float(0.0)
    for x in range(D):
        big = wp.max(big, s.normal[b, i, tri(x, x)])
    mu = 1.0e-6 * big + 1.0e-12
    for x in range(D):
        t = tri(x, x)
        s.normal[b, i, t] = s.normal[b, i, t] * (1.0 + lam) + mu
    tree_factor(model.dof_parent, D, s.normal, b, i)
    for x in range(D):
        s.delta[b, i, x] = -s.rhs[b, i, x]
    tree_solve(model.dof_parent, D, s.normal, s.delta, b, i)
    _trial_genome(model, genome, s, b, i)


@wp.func
def _trial_genome(model: SkeletonModel, genome: wp.array3d[float], s: GaussNewtonScratch, b: int, i: int):
    """Row (b, i)'s trial genome from its step ``delta`` (the root's translation added, its
    rotation turned by the exponential map, link parameters clamped to [0, 1]) and its pose."""
    G = genome.shape[2]
    for x in range(3):
        s.trial[b, i, x] = genome[b, i, x] + s.delta[b, i, x]
    wv = wp.vec3(s.delta[b, i, 3], s.delta[b, i, 4], s.delta[b, i, 5])
    ang = wp.length(wv)
    q0 = wp.normalize(wp.quat(genome[b, i, 3], genome[b, i, 4], genome[b, i, 5], genome[b, i, 6]))
    q1 = q0
    if ang > 1.0e-12:
        q1 = wp.normalize(wp.quat_from_axis_angle(wv / ang, ang) * q0)
    for x in range(4):
        s.trial[b, i, 3 + x] = q1[x]
    for x in range(7, G):
        s.trial[b, i, x] = wp.clamp(genome[b, i, x] + s.delta[b, i, x - 1], 0.0, 1.0)
    pose_with_axes(model, s.trial, b, i, 0, s.t_origin, s.t_rot, s.t_length, s.t_radius, s.t_seg_a, s.t_seg_b,
                   s.axis)


@wp.func
def _accept(model: SkeletonModel, genome: wp.array3d[float], s: GaussNewtonScratch, b: int, i: int, f_cur: float,
            acc: float, n: int):
    """The trial's Eq. 1 on the sample (``acc`` its terms' sum over n points, collisions
    added): kept when fitter than ``f_cur`` (lam x 0.3), else lam x 10."""
    G = genome.shape[2]
    hits = collision_count(model, s.t_seg_a, s.t_seg_b, s.t_radius, s.t_length, b, i)
    f_try = -(1.0 + model.epsilon * float(hits)) * acc / float(n)
    if f_try > f_cur:
        for x in range(G):
            genome[b, i, x] = s.trial[b, i, x]
        s.lam[b, i] = s.lam[b, i] * 0.3
    else:
        s.lam[b, i] = s.lam[b, i] * 10.0


@wp.func
def _row_key(images: Images, clock: Clock, purpose: int, b: int, i: int) -> wp.uint32:
    return key_of(key_of(key_of(images.key[b], purpose), clock.generation[b]), i)


@wp.kernel
def gn_begin(
    # Model:
    model: SkeletonModel,
    clock: Clock,
    # Data in:
    genome_in: wp.array3d[float],  # (B, M, G)
    first: int,  # 1: the first step of a call (lambda starts at ``damping``)
    damping: float,  # lambda of the first step (relative to diag(J^T W J))
    row0: int,  # first row of this launch
    # Data out:
    scratch_out: GaussNewtonScratch,  # the current pose and the world axes; lam at the first step
):
    """A step's start, one thread a row: the row's pose (forward kinematics with the world axis
    of every rotation entry)."""
    b, r = wp.tid()
    i = r + row0
    if not active(clock, b):
        return
    s = scratch_out
    if first != 0:
        s.lam[b, i] = damping
    pose_with_axes(model, genome_in, b, i, 1, s.origin, s.rot, s.length, s.radius, s.seg_a, s.seg_b, s.axis)


@wp.kernel
def gn_points(
    # Model:
    model: SkeletonModel,
    images: Images,
    clock: Clock,
    # Data in:
    subsets_in: wp.array3d[wp.int32],  # (B, Q, K) point indices of the predictors
    predictor_in: wp.array[wp.int32],  # (B,) the current predictor
    genome_in: wp.array3d[float],  # (B, M, G)
    purpose: int,  # stream purpose of the extra points
    row0: int,
    # Data in/out:
    scratch_inout: GaussNewtonScratch,  # in: the current pose; out: jac, link, weight, dist, loss of each point
):
    """One thread a (row, sample point) pair: the point's nearest capsule surface, its signed
    distance d, its term ln(1 + |d| / sigma) of Eq. 1, its IRLS weight and its Jacobian row."""
    b, r, m = wp.tid()
    i = r + row0
    if not active(clock, b):
        return
    _point_terms(model, images, subsets_in, predictor_in[b], _row_key(images, clock, purpose, b, i), genome_in,
                 scratch_inout, b, i, m, m)


@wp.kernel
def gn_normal(
    # Model:
    model: SkeletonModel,
    clock: Clock,
    row0: int,
    # Data in/out:
    scratch_inout: GaussNewtonScratch,  # in: jac, link, weight, dist; out: normal (the pairs'), rhs
):
    """One thread a (row, entry) pair, the entries the structural pairs q < n_q of the normal
    equations (``model.pair_x`` / ``pair_a``: a dof x and one of its ancestors a, x itself
    included) and then the D entries of g: (J^T W J)[x, a] = sum over the sample of w J[x] J[a],
    g[x] = sum of w J[x] d, over the points whose Jacobian row holds both dofs (those on a link
    of x's link's subtree; a radius: on its own link; ``jac`` holds stale values elsewhere).
    Each entry is summed in a register, the points in their order, each product formed as a
    single thread forming the whole matrix would (the earlier of the two dofs of a point's row
    times w first, ``model.pair_first``), so the sums are those of a serial accumulation, bit
    for bit (``gn_rows``'). A thread an entry rather than a dof: no read-modify-write of
    global memory a point, and n_q + D threads a row (1,335 for the humanoid: 1,257 pairs and 78 dofs) rather than D."""
    b, r, q = wp.tid()
    i = r + row0
    if not active(clock, b):
        return
    s = scratch_inout
    n = s.loss.shape[2]
    n_q = model.pair_x.shape[0]
    pair = q < n_q
    x = q - n_q
    a = x
    first = int(1)
    if pair:
        x = model.pair_x[q]
        a = model.pair_a[q]
        first = model.pair_first[q]
    lx = model.dof_link[x]
    hi = int(0)  # x's link's subtree is links lx .. hi - 1
    if lx >= 0:
        hi = model.subtree_end[lx]
    x_own = model.dof_radius[x] != 0  # a radius: only its own link's points
    a_own = model.dof_radius[a] != 0
    la = model.dof_link[a]
    acc = float(0.0)
    for m in range(n):
        j = s.link[b, i, m]
        if j < 0:
            continue
        if lx >= 0:  # a link's dof: on the point's chain, and a radius only on its own link
            if j < lx or j >= hi:
                continue
            if x_own and j != lx:
                continue
        w = s.weight[b, i, m]
        jx = s.jac[b, i, m, x]
        if pair:
            if a_own and la != j:
                continue
            ja = s.jac[b, i, m, a]
            if first != 0:
                acc = acc + (w * jx) * ja
            else:
                acc = acc + (w * ja) * jx
        else:
            acc = acc + (w * jx) * s.dist[b, i, m]
    if pair:
        s.normal[b, i, tri(x, a)] = acc
    else:
        s.rhs[b, i, x] = acc


@wp.kernel
def gn_solve(
    # Model:
    model: SkeletonModel,
    clock: Clock,
    # Data in:
    genome_in: wp.array3d[float],  # (B, M, G)
    row0: int,
    # Data in/out:
    scratch_inout: GaussNewtonScratch,  # in: normal, rhs, loss, current pose, lam; out: f_cur, delta, trial, t_*
):
    """One thread a row: the current pose's Eq. 1 on the sample (collisions included), then
    (J^T W J + lambda diag(J^T W J) + mu I) delta = -g by L^T diag L along the dof tree, and the
    trial pose."""
    b, r = wp.tid()
    i = r + row0
    if not active(clock, b):
        return
    s = scratch_inout
    n = s.loss.shape[2]
    acc = float(0.0)
    for m in range(n):
        acc += s.loss[b, i, m]
    hits = collision_count(model, s.seg_a, s.seg_b, s.radius, s.length, b, i)
    s.f_cur[b, i] = -(1.0 + model.epsilon * float(hits)) * acc / float(n)
    _solve_trial(model, genome_in, s, b, i, s.lam[b, i])


SOLVE_BLOCK = 32  # threads of gn_solve_tiled's block: one warp a row
SOLVE_MAX_PAIRS = 8192  # the most dof pairs its shared memory holds (32 KB); more: gn_solve
_SOLVE_KERNELS: dict = {}


def gn_solve_tiled_kernel(max_pairs: int, max_dofs: int):
    """``gn_solve`` with a block of threads a row and the damped normal equations in shared
    memory (compiled per size class: at most ``max_pairs`` dof pairs and ``max_dofs`` dofs).

    ``gn_solve`` factors each row's matrix in global memory in one thread, a chain of some
    11,000 dependent read-modify-writes for the humanoid; here the structural entries (one per
    dof pair, ``model.pair_x`` / ``pair_a``) are loaded into shared memory, the factorization
    runs a dof at a time with that dof's updates (``model.fac_*``,
    :func:`warpose.search.model.factor_schedule`) shared out among the threads, and the solve's
    sweeps likewise. Every entry receives the same operations in the same order as in
    :func:`kernels.tree_factor.tree_factor` and ``tree_solve`` (the last sweep's sums run in one
    thread's order), the collision count is a count and the damping's scale a maximum, so the
    step is ``gn_solve``'s bit for bit where the compiler forms the same products
    (``tests/test_gauss_newton.py``)."""
    key = (int(max_pairs), int(max_dofs))
    if key in _SOLVE_KERNELS:
        return _SOLVE_KERNELS[key]
    NP = int(max_pairs)
    ND = int(max_dofs)

    @wp.kernel(enable_backward=False, module="unique")
    def gn_solve_tiled(
        # Model:
        model: SkeletonModel,
        clock: Clock,
        # Data in:
        genome_in: wp.array3d[float],  # (B, M, G)
        row0: int,
        # Data in/out:
        scratch_inout: GaussNewtonScratch,  # in: normal, rhs, loss, current pose, lam; out: f_cur, delta, trial, t_*
    ):
        b, r, lane = wp.tid()
        i = r + row0
        if not active(clock, b):
            return
        s = scratch_inout
        bd = wp.block_dim()
        D = genome_in.shape[2] - 1
        n_q = model.pair_start[D]
        a_t = wp.tile_zeros(shape=NP, dtype=float, storage="shared")  # the damped matrix, then its factors, by pair
        x_t = wp.tile_zeros(shape=ND, dtype=float, storage="shared")  # -g, then after two sweeps z
        y_t = wp.tile_zeros(shape=ND, dtype=float, storage="shared")  # delta
        # the current pose's collisions (a count) and the diagonal's largest entry (mu's scale)
        hits = float(0.0)
        for c in range(lane, model.n_pairs, bd):
            if pair_collides(model, c, s.seg_a, s.seg_b, s.radius, s.length, b, i):
                hits += 1.0
        big = float(0.0)
        for x in range(lane, D, bd):
            big = wp.max(big, s.normal[b, i, tri(x, x)])
        hits_t = wp.tile_sum(wp.tile(hits))
        big_t = wp.tile_max(wp.tile(big))
        lam = s.lam[b, i]
        mu = 1.0e-6 * big_t[0] + 1.0e-12
        for base in range(0, n_q, bd):
            q = base + lane
            qc = wp.min(q, n_q - 1)
            xq = model.pair_x[qc]
            aq = model.pair_a[qc]
            v = s.normal[b, i, tri(xq, aq)]
            if aq == xq:
                v = v * (1.0 + lam) + mu
            wp.tile_scatter_masked(a_t, qc, v, q < n_q)
        for base in range(0, D, bd):
            x = base + lane
            xc = wp.min(x, D - 1)
            wp.tile_scatter_masked(x_t, xc, -s.rhs[b, i, xc], x < D)
        # L^T diag L, a dof at a time from the last: its pivot, its updates of its ancestors'
        # entries (all at once: none reads another's target), then its own row scaled
        for st in range(D):
            k = D - 1 - st
            qk = model.pair_start[k]
            q1 = model.pair_start[k + 1]
            dk = wp.max(a_t[qk], 1.0e-30)
            wp.tile_scatter_masked(a_t, qk, dk, lane == 0)
            u0 = model.fac_start[st]
            u1 = model.fac_start[st + 1]
            for base in range(u0, u1, bd):
                u = base + lane
                uc = wp.min(u, u1 - 1)
                tq = model.fac_target[uc]
                v = a_t[tq] - (a_t[model.fac_pivot[uc]] / dk) * a_t[model.fac_source[uc]]
                wp.tile_scatter_masked(a_t, tq, v, u < u1)
            for base in range(qk + 1, q1, bd):
                q = base + lane
                qc = wp.min(q, q1 - 1)
                wp.tile_scatter_masked(a_t, qc, a_t[qc] / dk, q < q1)
        # L^T y = x (a dof's ancestors at once), diag z = y, then L delta = z (each dof's sum over
        # its ancestors in one thread's order, as tree_solve)
        for st in range(D):
            k = D - 1 - st
            v = x_t[k]
            q1 = model.pair_start[k + 1]
            for base in range(model.pair_start[k] + 1, q1, bd):
                q = base + lane
                qc = wp.min(q, q1 - 1)
                ac = model.pair_a[qc]
                wp.tile_scatter_masked(x_t, ac, x_t[ac] - a_t[qc] * v, q < q1)
        for base in range(0, D, bd):
            x = base + lane
            xc = wp.min(x, D - 1)
            wp.tile_scatter_masked(x_t, xc, x_t[xc] / a_t[model.pair_start[xc]], x < D)
        for k in range(D):
            v = x_t[k]
            for q in range(model.pair_start[k] + 1, model.pair_start[k + 1]):
                v -= a_t[q] * y_t[model.pair_a[q]]
            wp.tile_scatter_masked(y_t, k, v, lane == 0)
        if lane == 0:
            n = s.loss.shape[2]
            acc = float(0.0)
            for m in range(n):
                acc += s.loss[b, i, m]
            s.f_cur[b, i] = -(1.0 + model.epsilon * hits_t[0]) * acc / float(n)
            for x in range(D):
                s.delta[b, i, x] = y_t[x]
            _trial_genome(model, genome_in, s, b, i)

    _SOLVE_KERNELS[key] = gn_solve_tiled
    return gn_solve_tiled


@wp.kernel
def gn_trial_points(
    # Model:
    model: SkeletonModel,
    images: Images,
    clock: Clock,
    # Data in:
    subsets_in: wp.array3d[wp.int32],  # (B, Q, K)
    predictor_in: wp.array[wp.int32],  # (B,)
    purpose: int,
    row0: int,
    # Data in/out:
    scratch_inout: GaussNewtonScratch,  # in: the trial pose; out: t_loss of each point
):
    """One thread a (row, sample point) pair: the point's term of Eq. 1 under the trial pose."""
    b, r, m = wp.tid()
    i = r + row0
    if not active(clock, b):
        return
    s = scratch_inout
    s.t_loss[b, i, m] = _trial_term(model, images, subsets_in, predictor_in[b], _row_key(images, clock, purpose, b, i),
                                    s, b, i, m)


@wp.kernel
def gn_accept(
    # Model:
    model: SkeletonModel,
    clock: Clock,
    row0: int,
    # Data in/out:
    scratch_inout: GaussNewtonScratch,  # in: f_cur, t_loss, trial, the trial pose, lam; out: lam
    # Data out:
    genome_out: wp.array3d[float],  # (B, M, G) the trial where it is fitter (other rows untouched)
    # Data in/out:
    evals_inout: wp.array[wp.int64],  # (B,) += pose-point evaluations done
):
    """One thread a row: the trial's Eq. 1 on the sample (collisions included); kept when
    fitter (lambda / 3.33), else lambda x 10. A step costs 2 n evaluations."""
    b, r = wp.tid()
    i = r + row0
    if not active(clock, b):
        return
    s = scratch_inout
    n = s.t_loss.shape[2]
    acc = float(0.0)
    for m in range(n):
        acc += s.t_loss[b, i, m]
    _accept(model, genome_out, s, b, i, s.f_cur[b, i], acc, n)
    wp.atomic_add(evals_inout, b, wp.int64(2 * n))


@wp.kernel
def gn_rows(
    # Model:
    model: SkeletonModel,
    images: Images,
    clock: Clock,
    # Data in:
    subsets_in: wp.array3d[wp.int32],  # (B, Q, K) point indices of the predictors
    predictor_in: wp.array[wp.int32],  # (B,) the current predictor
    iterations: int,  # Levenberg-Marquardt steps per row
    damping: float,  # lambda of the first step (relative to diag(J^T W J))
    purpose: int,  # stream purpose of the extra points
    row0: int,  # first row of this launch
    # Data in/out:
    genome_inout: wp.array3d[float],  # (B, M, G)
    # Data out:
    scratch_out: GaussNewtonScratch,  # workspace: slot 0 of the per-point arrays, jidx, the normal equations, poses
    # Data in/out:
    evals_inout: wp.array[wp.int64],  # (B,) += pose-point evaluations done
):
    """One thread a row for the whole call (the CPU's variant, where a core runs a row's loop):
    each step's stages in series, with the wide kernels' functions, the normal equations summed
    a point at a time over the dofs of its Jacobian row (:func:`chain_dofs`). The sums run in
    the same order and form the same products as ``gn_normal``'s, so the two variants give the
    same steps bit for bit (``tests/test_gauss_newton.py``)."""
    b, r = wp.tid()
    i = r + row0
    if not active(clock, b):
        return
    s = scratch_out
    G = genome_inout.shape[2]
    D = G - 1
    n = s.loss.shape[2]
    q = predictor_in[b]
    key = _row_key(images, clock, purpose, b, i)
    s.lam[b, i] = damping
    for it in range(iterations):
        pose_with_axes(model, genome_inout, b, i, 1, s.origin, s.rot, s.length, s.radius, s.seg_a, s.seg_b, s.axis)
        for x in range(D):  # only a dof's entries with its ancestors are ever nonzero
            s.rhs[b, i, x] = 0.0
            a = x
            while a >= 0:
                s.normal[b, i, tri(x, a)] = 0.0
                a = model.dof_parent[a]
        acc = float(0.0)
        for m in range(n):
            _point_terms(model, images, subsets_in, q, key, genome_inout, s, b, i, m, 0)
            acc += s.loss[b, i, 0]
            j = s.link[b, i, 0]
            if j >= 0:
                w = s.weight[b, i, 0]
                d = s.dist[b, i, 0]
                nz = chain_dofs(model, j, s.jidx, b, i)
                for x in range(nz):  # each unordered pair of the row's dofs once
                    rx = s.jidx[b, i, x]
                    wx = w * s.jac[b, i, 0, rx]
                    s.rhs[b, i, rx] = s.rhs[b, i, rx] + wx * d
                    for y in range(x, nz):
                        ry = s.jidx[b, i, y]
                        t = tri(wp.max(rx, ry), wp.min(rx, ry))
                        s.normal[b, i, t] = s.normal[b, i, t] + wx * s.jac[b, i, 0, ry]
        hits = collision_count(model, s.seg_a, s.seg_b, s.radius, s.length, b, i)
        f_cur = -(1.0 + model.epsilon * float(hits)) * acc / float(n)
        _solve_trial(model, genome_inout, s, b, i, s.lam[b, i])
        acc_t = float(0.0)
        for m in range(n):
            acc_t += _trial_term(model, images, subsets_in, q, key, s, b, i, m)
        _accept(model, genome_inout, s, b, i, f_cur, acc_t, n)
    wp.atomic_add(evals_inout, b, wp.int64(2 * iterations * n))


@wp.kernel
def jacobian_rows(
    # Model:
    model: SkeletonModel,
    # Data in:
    genome_in: wp.array3d[float],  # (B, R, G)
    points_in: wp.array3d[wp.vec3],  # (B, R, n) points to differentiate at
    # Data out:
    scratch_out: GaussNewtonScratch,  # workspace: the pose and the world axes
    link_out: wp.array3d[wp.int32],  # (B, R, n) nearest link (-1 none)
    dist_out: wp.array3d[float],  # (B, R, n) signed distance [m]
    jac_out: wp.array4d[float],  # (B, R, n, D) the Jacobian row of each point (zero beforehand)
):
    """For tests and tools: each point's nearest link, signed distance and dense Jacobian row
    (the rows the local search uses)."""
    b, i = wp.tid()
    s = scratch_out
    pose_with_axes(model, genome_in, b, i, 1, s.origin, s.rot, s.length, s.radius, s.seg_a, s.seg_b, s.axis)
    root_p = wp.vec3(genome_in[b, i, 0], genome_in[b, i, 1], genome_in[b, i, 2])
    for m in range(points_in.shape[2]):
        pt = points_in[b, i, m]
        near = nearest_capsule(model, pt, s.seg_a, s.seg_b, s.radius, s.length, b, i)
        j = int(near[0])
        link_out[b, i, m] = j
        dist_out[b, i, m] = near[2]
        if j >= 0:
            point_jacobian(model, pt, j, near[1], root_p, s, b, i, jac_out, m)
