"""Forward kinematics on the device: genomes of a whole population to posed capsules.

Genome of one individual (G floats): root position [m] (0-2), root quaternion (x, y, z, w)
(3-6), then link parameters in [0, 1]. The skeleton's static arrays travel in
:class:`SkeletonModel` (built on the host by ``warpose.search.model.skeleton_model``).
"""

import warp as wp

__all__ = ["SkeletonModel", "genome_param", "pose_individual", "forward_kinematics"]


@wp.struct
class SkeletonModel:
    """Static arrays of one skeleton (L links, E rotation entries, C collision pairs, G genome slots)."""

    n_links: int
    parent: wp.array[wp.int32]  # (L,) parent link, -1 under the root
    attach: wp.array[float]  # (L,) joint position along the parent [fraction of its length]
    len_lo: wp.array[float]  # (L,) [m]
    len_hi: wp.array[float]
    len_slot: wp.array[wp.int32]  # (L,) genome slot, -1 fixed at len_lo
    rad_lo: wp.array[float]  # (L,) radius as a fraction of half the length
    rad_hi: wp.array[float]
    rad_slot: wp.array[wp.int32]
    rot_start: wp.array[wp.int32]  # (L + 1,) link k's entries are rot_start[k]..rot_start[k + 1]-1
    rot_q_lo: wp.array[wp.quat]  # (E,) SLERP start, parent link frame
    rot_axis: wp.array[wp.vec3]  # (E,) SLERP arc axis
    rot_angle: wp.array[float]  # (E,) SLERP arc angle [rad]
    rot_slot: wp.array[wp.int32]  # (E,) genome slot, -1 fixed
    node_start: wp.array[wp.int32]  # (L + 2,) genome slots of node n (0 = root, k + 1 = link k)
    slot_node: wp.array[wp.int32]  # (G,) node of each genome slot
    sub_lo: wp.array[wp.int32]  # (L,) first genome slot of link k's subtree (recombination)
    sub_hi: wp.array[wp.int32]  # (L,) one past its last slot
    n_levels: int  # depth levels of the tree (links whose parents are all in earlier levels)
    level_start: wp.array[wp.int32]  # (n_levels + 1,) level d is level_link[level_start[d]:level_start[d + 1]]
    level_link: wp.array[wp.int32]  # (L,) links ordered by depth
    link_depth: wp.array[wp.int32]  # (L,) depth of each link (0: under the root)
    subtree_end: wp.array[wp.int32]  # (L,) the subtree of link k is links k..subtree_end[k]-1
    subtree_depth: wp.array[wp.int32]  # (L,) deepest depth within link k's subtree
    dof_parent: wp.array[wp.int32]  # (G - 1,) previous degree of freedom on the chain from the root (-1: none)
    pair_start: wp.array[wp.int32]  # (D + 1,) dof x's pairs (x, each ancestor from x itself up) start here
    pair_first: wp.array[wp.int32]  # (n_dof_pairs,) 1: x comes before that ancestor in a point's Jacobian row
    pair_x: wp.array[wp.int32]  # (n_dof_pairs,) the dof x of pair (x, a)
    pair_a: wp.array[wp.int32]  # (n_dof_pairs,) its ancestor a (x itself first)
    fac_start: wp.array[wp.int32]  # (D + 1,) the factorization's step s (dof D - 1 - s): updates fac_start[s]..
    fac_target: wp.array[wp.int32]  # (U,) pair updated: (p, c) -= ((k, p) / d_k) (k, c) (warpose.search.model.factor_schedule)
    fac_source: wp.array[wp.int32]  # (U,) pair (k, c)
    fac_pivot: wp.array[wp.int32]  # (U,) pair (k, p)
    dof_link: wp.array[wp.int32]  # (G - 1,) the link whose genome slot the dof is (-1: the root's)
    dof_radius: wp.array[wp.int32]  # (G - 1,) 1: the dof is its link's radius
    n_pairs: int
    pair_i: wp.array[wp.int32]  # (C,) links tested for self-collision
    pair_j: wp.array[wp.int32]
    epsilon: float  # collision weight of Eq. 1


@wp.func
def genome_param(genome: wp.array3d[float], b: int, i: int, slot: wp.int32) -> float:
    if slot < 0:
        return 0.0
    return genome[b, i, slot]


@wp.func
def pose_individual(
    model: SkeletonModel,
    genome: wp.array3d[float],
    b: int,
    i: int,
    # Data out (rows b, i):
    origin: wp.array3d[wp.vec3],
    rot: wp.array3d[wp.quat],
    length: wp.array3d[float],
    seg_a: wp.array3d[wp.vec3],
    seg_b: wp.array3d[wp.vec3],
    radius: wp.array3d[float],
):
    """Pose individual (b, i): link origins, orientations, lengths and capsules."""
    root_p = wp.vec3(genome[b, i, 0], genome[b, i, 1], genome[b, i, 2])
    root_q = wp.normalize(wp.quat(genome[b, i, 3], genome[b, i, 4], genome[b, i, 5], genome[b, i, 6]))
    z = wp.vec3(0.0, 0.0, 1.0)
    for k in range(model.n_links):
        lk = model.len_lo[k] + (model.len_hi[k] - model.len_lo[k]) * genome_param(genome, b, i, model.len_slot[k])
        fk = model.rad_lo[k] + (model.rad_hi[k] - model.rad_lo[k]) * genome_param(genome, b, i, model.rad_slot[k])
        rk = fk * 0.5 * lk
        local = wp.quat_identity()
        for e in range(model.rot_start[k], model.rot_start[k + 1]):
            qe = model.rot_q_lo[e]
            slot = model.rot_slot[e]
            if slot >= 0:  # a free degree of freedom; fixed entries (rest rotations) are q_lo alone
                qe = qe * wp.quat_from_axis_angle(model.rot_axis[e], model.rot_angle[e] * genome[b, i, slot])
            local = local * qe
        p = model.parent[k]
        o = root_p
        q = root_q * local
        if p >= 0:
            qp = rot[b, i, p]
            o = origin[b, i, p] + wp.quat_rotate(qp, z) * (model.attach[k] * length[b, i, p])
            q = qp * local
        q = wp.normalize(q)
        axis = wp.quat_rotate(q, z)
        origin[b, i, k] = o
        rot[b, i, k] = q
        length[b, i, k] = lk
        radius[b, i, k] = rk
        seg_a[b, i, k] = o + axis * rk
        seg_b[b, i, k] = o + axis * (lk - rk)


@wp.kernel
def forward_kinematics(
    # Model:
    model: SkeletonModel,
    # Data in:
    genome_in: wp.array3d[float],  # (B, M, G)
    # Data out:
    origin_out: wp.array3d[wp.vec3],  # (B, M, L) [m]
    rot_out: wp.array3d[wp.quat],  # (B, M, L)
    length_out: wp.array3d[float],  # (B, M, L) [m]
    seg_a_out: wp.array3d[wp.vec3],  # (B, M, L) capsule core start [m]
    seg_b_out: wp.array3d[wp.vec3],  # (B, M, L) capsule core end [m]
    radius_out: wp.array3d[float],  # (B, M, L) [m]
):
    b, i = wp.tid()
    pose_individual(model, genome_in, b, i, origin_out, rot_out, length_out, seg_a_out, seg_b_out, radius_out)
