"""Parallel stochastic hill-climbing (Section 3.3): one block of threads per individual.

Each block first scores its individual on the current predictor (its fitness is stale: the
predictor may have changed; or takes the fitness it is given), then takes ``steps[b]`` random steps, each kept only when the
fitness improves. A step perturbs one node, drawn uniformly among the root and the links:
link parameters get Gaussian noise of a log-uniform scale in [1e-3, 0.3] (clamped to
[0, 1]); the root's position gets the same scale times ``root_step[b]`` [m] and its
quaternion the same scale (then renormalised).

The block shares the work of a trial:

* the genome lives in shared memory;
* forward kinematics runs level by level down the tree, one thread per link of a level,
  into shared per-link transforms and capsule records (core start, core vector, radius,
  1/|ab|^2, half length), computed once per trial and read by every thread;
* the predictor's points (or, with ``use_full``, the image's whole cloud) and the
  collision pairs are shared out among the threads and summed with a block reduction.

On the CPU Warp runs a block as one thread, so the same code runs there unchanged.
Random steps come from counter-based streams (:mod:`kernels.random`) keyed on
(image key, purpose, generation, individual, step), so an image gets the same steps
whatever batch it is in. Shared-memory sizes are compile-time constants: the kernel is
made per size class by :func:`hill_climb_kernel`.
"""

import warp as wp

from .batch import Clock, Images, active
from .geometry import segment_segment_distance
from .kinematics import SkeletonModel
from .random import below, key_of, normal, uniform

__all__ = ["vec8", "vec12", "hill_climb_kernel", "size_class"]

vec8 = wp.types.vector(length=8, dtype=float)  # link frame: origin (3), quaternion (4), length
vec12 = wp.types.vector(length=12, dtype=float)  # capsule: a (3), ab (3), r, 1/|ab|^2, l/2, live, -, -

_KERNELS: dict = {}


def size_class(n: int, smallest: int = 16) -> int:
    """The power of two at least ``n`` (and at least ``smallest``): one compiled kernel serves
    every skeleton up to that many links or genome slots."""
    c = smallest
    while c < n:
        c *= 2
    return c


def hill_climb_kernel(max_links: int, max_genome: int, copy: int = 0, max_registers: int = 0):
    """The hill-climbing kernel for skeletons of at most ``max_links`` links and
    ``max_genome`` genome slots (shared-memory sizes). ``copy`` > 0 gives a separately
    compiled module with the same code: Warp's CPU tiles keep their storage in a
    module-wide variable, so two CPU threads must not run one module's tile kernel at once.
    ``max_registers`` > 0 caps the registers per thread on CUDA (more blocks resident, some
    spilling); the module is compiled with fast math (approximate log, sqrt, division).
    """
    key = (int(max_links), int(max_genome), int(copy), int(max_registers))
    if key in _KERNELS:
        return _KERNELS[key]
    MAXL = int(max_links)
    MAXG = int(max_genome)
    COPY = int(copy)  # part of the generated code, so each copy is a module of its own
    limits = {"cuda_max_registers": int(max_registers)} if max_registers else {}

    @wp.kernel(enable_backward=False, module="unique", module_options={"fast_math": True}, **limits)
    def hill_climb(
        # Model:
        model: SkeletonModel,
        images: Images,
        clock: Clock,
        # Data in:
        subsets_in: wp.array3d[wp.int32],  # (B, Q, K) point indices of the predictors
        predictor_in: wp.array[wp.int32],  # (B,) the predictor to score with
        use_full: int,  # 1: score on the image's whole cloud instead of a predictor
        score_first: int,  # 1: score the individual first; 0: fitness_inout holds its fitness already
        steps_in: wp.array[wp.int32],  # (B,) random steps per individual
        purpose: int,  # stream purpose (climb or refine)
        row0: int,  # first population row of this launch
        # Data in/out:
        genome_inout: wp.array3d[float],  # (B, M, G)
        fitness_inout: wp.array2d[float],  # (B, M) fitness on the predictor
        evals_inout: wp.array[wp.int64],  # (B,) += pose-point evaluations done
    ):
        b, r, lane = wp.tid()
        i = r + row0
        if not active(clock, b):
            return
        gen = clock.generation[b]
        bd = wp.block_dim() + 0 * COPY
        L = model.n_links
        G = genome_inout.shape[2]
        g = wp.tile_zeros(shape=MAXG, dtype=float, storage="shared")
        frame_cur = wp.tile_zeros(shape=MAXL, dtype=vec8, storage="shared")
        cap_cur = wp.tile_zeros(shape=MAXL, dtype=vec12, storage="shared")
        frame_try = wp.tile_zeros(shape=MAXL, dtype=vec8, storage="shared")
        cap_try = wp.tile_zeros(shape=MAXL, dtype=vec12, storage="shared")
        for base in range(0, G, bd):
            s = base + lane
            v = float(0.0)
            if s < G:
                v = genome_inout[b, i, s]
            wp.tile_scatter_masked(g, wp.min(s, G - 1), v, s < G)

        k_row = key_of(key_of(key_of(images.key[b], purpose), gen), i)
        n_sub = subsets_in.shape[2]
        if use_full != 0:
            n_sub = images.n_points[b]
        q_pred = predictor_in[b]
        inv_s = images.inv_sigma[b]
        step_r = images.root_step[b]
        z = wp.vec3(0.0, 0.0, 1.0)
        f = float(0.0)
        cur_hits = float(0.0)
        n_trials = steps_in[b] + 1
        for t in range(n_trials):
            # trial 0 poses the individual as it is (the re-posed links: every link); trial t > 0
            # perturbs one node and re-poses its subtree, links s_lo..s_hi-1 (the root: every link)
            node = int(-1)
            scale = float(0.0)
            ks = wp.uint32(0)
            s_lo = int(0)
            s_hi = L
            d_lo = int(0)
            d_hi = model.n_levels
            if t > 0:
                ks = key_of(k_row, t)
                node = below(ks, 0, L + 1)
                scale = wp.pow(10.0, -3.0 + 2.5 * uniform(ks, 1))
                if node > 0:
                    s_lo = node - 1
                    s_hi = model.subtree_end[s_lo]
                    d_lo = model.link_depth[s_lo]
                    d_hi = model.subtree_depth[s_lo] + 1
            root_p = wp.vec3(g[0], g[1], g[2])
            root_q = wp.quat(g[3], g[4], g[5], g[6])
            if node == 0:
                root_p = root_p + (scale * step_r) * wp.vec3(normal(ks, 0), normal(ks, 1), normal(ks, 2))
                root_q = root_q + scale * wp.quat(normal(ks, 3), normal(ks, 4), normal(ks, 5), normal(ks, 6))
            root_q = wp.normalize(root_q)
            # forward kinematics of links s_lo..s_hi-1, one level of the tree at a time, into the
            # trial tiles (outside that range they hold the current pose)
            for d in range(d_lo, d_hi):
                l0 = model.level_start[d]
                l1 = model.level_start[d + 1]
                for base in range(l0, l1, bd):
                    idx = base + lane
                    k = int(0)
                    has = False
                    if idx < l1:
                        k = model.level_link[idx]
                        has = k >= s_lo and k < s_hi
                    fr = vec8()
                    cp = vec12()
                    if has:
                        knode = k + 1
                        lk = model.len_lo[k]
                        ls = model.len_slot[k]
                        if ls >= 0:
                            pv = g[ls]
                            if knode == node:
                                pv = wp.clamp(pv + scale * normal(ks, ls), 0.0, 1.0)
                            lk = lk + (model.len_hi[k] - model.len_lo[k]) * pv
                        fk = model.rad_lo[k]
                        rs = model.rad_slot[k]
                        if rs >= 0:
                            pv = g[rs]
                            if knode == node:
                                pv = wp.clamp(pv + scale * normal(ks, rs), 0.0, 1.0)
                            fk = fk + (model.rad_hi[k] - model.rad_lo[k]) * pv
                        rk = fk * 0.5 * lk
                        local = wp.quat_identity()
                        for e in range(model.rot_start[k], model.rot_start[k + 1]):
                            qe = model.rot_q_lo[e]
                            es = model.rot_slot[e]
                            if es >= 0:
                                pv = g[es]
                                if knode == node:
                                    pv = wp.clamp(pv + scale * normal(ks, es), 0.0, 1.0)
                                qe = qe * wp.quat_from_axis_angle(model.rot_axis[e], model.rot_angle[e] * pv)
                            local = local * qe
                        p = model.parent[k]
                        o = root_p
                        qk = root_q * local
                        if p >= 0:
                            pf = frame_try[p]
                            qp = wp.quat(pf[3], pf[4], pf[5], pf[6])
                            o = wp.vec3(pf[0], pf[1], pf[2]) + wp.quat_rotate(qp, z) * (model.attach[k] * pf[7])
                            qk = qp * local
                        qk = wp.normalize(qk)
                        axis = wp.quat_rotate(qk, z)
                        a = o + axis * rk
                        ab = axis * (lk - 2.0 * rk)
                        l2 = wp.dot(ab, ab)
                        inv_l2 = float(0.0)
                        if l2 > 0.0:
                            inv_l2 = 1.0 / l2
                        live = float(0.0)
                        if model.len_hi[k] > 0.0:
                            live = 1.0
                        fr = vec8(o[0], o[1], o[2], qk[0], qk[1], qk[2], qk[3], lk)
                        cp = vec12(a[0], a[1], a[2], ab[0], ab[1], ab[2], rk, inv_l2, 0.5 * lk, live, 0.0, 0.0)
                    wp.tile_scatter_masked(frame_try, k, fr, has)
                    wp.tile_scatter_masked(cap_try, k, cp, has)
            # Eq. 1 on the predictor's points, shared out among the threads
            acc = float(0.0)
            n_eval = n_sub
            if t == 0 and score_first == 0:
                n_eval = 0  # the fitness is given
            for kk in range(lane, n_eval, bd):
                pi = kk
                if use_full == 0:
                    pi = subsets_in[b, q_pred, kk]
                pt = images.points[b, pi]
                dmin = float(1.0e30)
                for j in range(L):
                    c = cap_try[j]
                    if c[9] > 0.0:
                        dpa = pt - wp.vec3(c[0], c[1], c[2])
                        ab = wp.vec3(c[3], c[4], c[5])
                        dm = dpa - 0.5 * ab
                        reach = c[8] + dmin
                        if wp.dot(dm, dm) < reach * reach:
                            u = wp.clamp(wp.dot(dpa, ab) * c[7], 0.0, 1.0)
                            dmin = wp.min(dmin, wp.abs(wp.length(dpa - u * ab) - c[6]))
                acc += wp.log(1.0 + dmin * inv_s)
            # self-collisions (pairs neither parent and child nor siblings): only pairs with a
            # link in s_lo..s_hi-1 can change; their change is added to the current count
            hits = float(0.0)
            for n in range(lane, model.n_pairs, bd):
                pi_ = model.pair_i[n]
                pj_ = model.pair_j[n]
                in_i = pi_ >= s_lo and pi_ < s_hi
                in_j = pj_ >= s_lo and pj_ < s_hi
                if in_i or in_j:
                    hits += _collides(cap_try[pi_], cap_try[pj_])
                    if t > 0:
                        hits -= _collides(cap_cur[pi_], cap_cur[pj_])
            total = wp.tile_sum(wp.tile(wp.vec2(acc, hits), preserve_type=True))
            tv = total[0]
            trial_hits = cur_hits + tv[1]
            ft = -(1.0 + model.epsilon * trial_hits) * tv[0] / float(n_sub)
            keep = False
            if t == 0:
                keep = True
                f = ft
                if score_first == 0:
                    f = fitness_inout[b, i]
            elif ft > f:
                keep = True
                f = ft
                s0 = model.node_start[node]
                s1 = model.node_start[node + 1]
                for base in range(s0, s1, bd):
                    s = base + lane
                    v = float(0.0)
                    if s < s1:
                        if node == 0:
                            if s < 3:
                                v = root_p[s]
                            else:
                                v = root_q[s - 3]
                        else:
                            v = wp.clamp(g[s] + scale * normal(ks, s), 0.0, 1.0)
                    wp.tile_scatter_masked(g, wp.min(s, G - 1), v, s < s1)
            # the trial tiles hold the whole trial pose, the current ones the current pose: a
            # kept trial's subtree becomes current, a rejected one's is restored
            if keep:
                cur_hits = trial_hits
                for base in range(s_lo, s_hi, bd):
                    k = base + lane
                    kc = wp.min(k, L - 1)
                    wp.tile_scatter_masked(frame_cur, kc, frame_try[kc], k < s_hi)
                    wp.tile_scatter_masked(cap_cur, kc, cap_try[kc], k < s_hi)
            else:
                for base in range(s_lo, s_hi, bd):
                    k = base + lane
                    kc = wp.min(k, L - 1)
                    wp.tile_scatter_masked(frame_try, kc, frame_cur[kc], k < s_hi)
                    wp.tile_scatter_masked(cap_try, kc, cap_cur[kc], k < s_hi)
        for s in range(lane, G, bd):
            genome_inout[b, i, s] = g[s]
        if lane == 0:
            fitness_inout[b, i] = f
            done = wp.int64(steps_in[b] + score_first)
            wp.atomic_add(evals_inout, b, done * wp.int64(n_sub))

    _KERNELS[key] = hill_climb
    return hill_climb


@wp.func
def _collides(ci: vec12, cj: vec12) -> float:
    """1 where two capsule records intersect (core segments closer than r_i + r_j), else 0;
    capsules whose bounding spheres (radius l / 2 about the core's midpoint) are apart cannot."""
    ai = wp.vec3(ci[0], ci[1], ci[2])
    abi = wp.vec3(ci[3], ci[4], ci[5])
    aj = wp.vec3(cj[0], cj[1], cj[2])
    abj = wp.vec3(cj[3], cj[4], cj[5])
    dc = (ai + 0.5 * abi) - (aj + 0.5 * abj)
    reach = ci[8] + cj[8]
    if wp.dot(dc, dc) >= reach * reach:
        return 0.0
    if segment_segment_distance(ai, ai + abi, aj, aj + abj) < ci[6] + cj[6]:
        return 1.0
    return 0.0
