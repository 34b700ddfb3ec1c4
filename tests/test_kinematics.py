"""Forward kinematics: the ``forward_kinematics`` kernel against the float64 reference
``Skeleton.pose``, and that reference itself against hand geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

from warpose.kernels.kinematics import forward_kinematics
from warpose.skeleton import load_skeleton, quat_from_axis_angle, quat_rotate, skeleton_from_dict
from warpose.search.model import skeleton_model as model_arrays

ATOL = 5e-5
RTOL = 5e-5


# ---------------------------------------------------------------------------------------------
# helpers


def random_skeleton_dict(rng, n_links: int = 9) -> dict:
    """A random tree under the root with ball joints (3 rotations), hinges, fixed bounds,
    zero-length links, attach fractions and rest directions; links listed in random order."""
    names = [f"l{k}" for k in range(n_links)]
    links = []
    for k, n in enumerate(names):
        parent = "base" if k == 0 or rng.random() < 0.25 else names[int(rng.integers(0, k))]
        kind = rng.random()
        if kind < 0.15:
            length = [0.0, 0.0]  # zero-length joint link (ball-joint cascade)
        elif kind < 0.3:
            v = float(rng.uniform(0.1, 0.5))
            length = [v, v]  # fixed
        else:
            lo = float(rng.uniform(0.05, 0.4))
            length = [lo, lo + float(rng.uniform(0.01, 0.3))]
        if rng.random() < 0.3:
            f = float(rng.uniform(0, 1))
            radius = [f, f]
        else:
            a, b = sorted(rng.uniform(0, 1, size=2))
            radius = [float(a), float(b)]
        n_rot = int(rng.integers(0, 4))  # up to a ball joint
        rot = []
        for _ in range(n_rot):
            if rng.random() < 0.2:
                q = rng.normal(size=4)
                q /= np.linalg.norm(q)
                q2 = rng.normal(size=4)
                q2 /= np.linalg.norm(q2)
                rot.append({"lower": q.tolist(), "upper": q2.tolist()})
            else:
                lo = float(rng.uniform(-120, 60))
                hi = lo if rng.random() < 0.15 else lo + float(rng.uniform(5, 170))  # some fixed
                rot.append({"axis": rng.normal(size=3).tolist(), "range": [lo, hi]})
        d = {"name": n, "parent": parent, "length": length, "radius": radius, "rotation": rot}
        if rng.random() < 0.7:
            d["direction"] = rng.normal(size=3).tolist()
        if rng.random() < 0.6:
            d["attach"] = float(rng.uniform(0, 1))
        links.append(d)
    order = rng.permutation(n_links)
    return {"name": "random", "root": "base", "epsilon": 0.2, "links": [links[i] for i in order]}


def random_genome(skel, rng, n: int) -> np.ndarray:
    """n genomes: root anywhere in [-2, 2]^3, unit quaternion, parameters uniform in [0, 1]
    with some exactly at the bounds 0 and 1."""
    g = skel.random_genomes(rng, n)
    g[:, 0:3] = rng.uniform(-2, 2, size=(n, 3))
    if skel.n_params:
        edge = rng.random(g[:, 7:].shape)
        g[:, 7:][edge < 0.1] = 0.0
        g[:, 7:][edge > 0.9] = 1.0
    return g


def run_kernel(skel, genome: np.ndarray, device) -> dict:
    """Launch forward_kinematics on (B, M, G) genomes; outputs poisoned with NaN first."""
    B, M, G = genome.shape
    L = skel.n_links
    nan3 = np.full((B, M, L, 3), np.nan, np.float32)
    out = {
        "origin": wp.array(nan3, dtype=wp.vec3, device=device),
        "rot": wp.array(np.full((B, M, L, 4), np.nan, np.float32), dtype=wp.quat, device=device),
        "length": wp.array(np.full((B, M, L), np.nan, np.float32), dtype=float, device=device),
        "seg_a": wp.array(nan3, dtype=wp.vec3, device=device),
        "seg_b": wp.array(nan3, dtype=wp.vec3, device=device),
        "radius": wp.array(np.full((B, M, L), np.nan, np.float32), dtype=float, device=device),
    }
    wp.launch(
        forward_kinematics,
        dim=(B, M),
        inputs=[model_arrays(skel, device), wp.array(genome.astype(np.float32), dtype=float, device=device)],
        outputs=[out[k] for k in ("origin", "rot", "length", "seg_a", "seg_b", "radius")],
        device=device,
    )
    return {k: v.numpy().astype(np.float64) for k, v in out.items()}


def _rotmat(q: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices of unit quaternions (x, y, z, w): sign-free comparison."""
    e = np.eye(3)
    return np.stack([quat_rotate(q, e[i]) for i in range(3)], axis=-1)


def _check_against_reference(skel, genome, device):
    got = run_kernel(skel, genome, device)
    for k, v in got.items():
        assert np.isfinite(v).all(), f"{k}: some outputs were not written"
    ref = skel.pose(genome.astype(np.float32).astype(np.float64))
    a, b = ref.segments()
    np.testing.assert_allclose(got["length"], ref.length, atol=ATOL, rtol=RTOL)
    np.testing.assert_allclose(got["radius"], ref.radius, atol=ATOL, rtol=RTOL)
    np.testing.assert_allclose(got["origin"], ref.origin, atol=ATOL, rtol=RTOL)
    np.testing.assert_allclose(got["seg_a"], a, atol=ATOL, rtol=RTOL)
    np.testing.assert_allclose(got["seg_b"], b, atol=ATOL, rtol=RTOL)
    np.testing.assert_allclose(np.linalg.norm(got["rot"], axis=-1), 1.0, atol=ATOL)
    np.testing.assert_allclose(_rotmat(got["rot"]), _rotmat(ref.rotation), atol=ATOL, rtol=RTOL)


# ---------------------------------------------------------------------------------------------
# kernel vs reference


@pytest.mark.parametrize("preset", ["spider", "humanoid"])
def test_kernel_matches_reference_for_presets(device, rng, preset):
    """forward_kinematics equals Skeleton.pose (float64) for random genomes of a preset,
    B = 2 images x M individuals (origins, orientations, lengths, radii, capsule cores)."""
    skel = load_skeleton(preset)
    B, M = 2, 24
    g = random_genome(skel, rng, B * M).reshape(B, M, -1)
    _check_against_reference(skel, g, device)


def test_kernel_matches_reference_for_random_skeletons(device, rng):
    """forward_kinematics equals Skeleton.pose for random skeletons: trees with ball joints,
    fixed bounds, zero-length links and attach fractions, B = 2 x M individuals."""
    for _ in range(4):
        skel = skeleton_from_dict(random_skeleton_dict(rng))
        B, M = 2, 8
        g = random_genome(skel, rng, B * M).reshape(B, M, -1)
        _check_against_reference(skel, g, device)


def _pose_link_by_link(skel, genome: np.ndarray):
    """Skeleton.pose written the plain way for one genome: a link at a time in its order,
    each rotation entry's quaternion in float arithmetic (origins (L, 3), rotations (L, 4))."""
    t = skel.table
    g = [float(v) for v in genome]

    def param(slot):
        return g[slot] if slot >= 0 else 0.0

    def mul(a, b):
        ax, ay, az, aw = a
        bx, by, bz, bw = b
        return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)

    n = math.sqrt(sum(v * v for v in g[3:7]))
    root_q = tuple(v / n for v in g[3:7])
    origin, rot, length = [], [], []
    for k in range(t.n_links):
        length.append(float(t.len_lo[k]) + float(t.len_hi[k] - t.len_lo[k]) * param(int(t.len_slot[k])))
        local = (0.0, 0.0, 0.0, 1.0)
        for e in range(int(t.rot_start[k]), int(t.rot_start[k + 1])):
            ax = [float(v) for v in t.rot_axis[e]]
            na = math.sqrt(sum(v * v for v in ax))
            h = 0.5 * float(t.rot_angle[e]) * param(int(t.rot_slot[e]))
            qa = (ax[0] / na * math.sin(h), ax[1] / na * math.sin(h), ax[2] / na * math.sin(h), math.cos(h))
            local = mul(local, mul(tuple(float(v) for v in t.rot_q_lo[e]), qa))
        p = int(t.parent[k])
        if p < 0:
            origin.append(g[0:3])
            rot.append(mul(root_q, local))
        else:
            x, y, z, w = rot[p]
            pz = (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))  # R(q) e_z
            origin.append([origin[p][i] + pz[i] * float(t.attach[k]) * length[p] for i in range(3)])
            rot.append(mul(rot[p], local))
    return np.array(origin), np.array(rot), np.array(length)


@pytest.mark.parametrize("which", ["spider", "humanoid", "random", "tree64"])
def test_reference_vectorised_over_links_equals_a_link_at_a_time(rng, which):
    """Skeleton.pose (the links vectorised, the chain a tree level at a time) equals the plain
    link-by-link loop for random genomes and genomes at their bounds, and a row of a batched
    call equals that genome posed alone exactly, for every leading shape."""
    from warpose.bench import _chain_skeleton

    skel = {"random": lambda: skeleton_from_dict(random_skeleton_dict(rng, 17)),
            "tree64": lambda: _chain_skeleton(64)}.get(which, lambda: load_skeleton(which))()
    g = random_genome(skel, rng, 12).reshape(3, 4, -1)
    g[0, 0, 7:] = 0.0
    g[0, 1, 7:] = 1.0
    batch = skel.pose(g)
    for b in range(3):
        for i in range(4):
            o, r, ln = _pose_link_by_link(skel, g[b, i])
            np.testing.assert_allclose(batch.origin[b, i], o, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(_rotmat(batch.rotation[b, i]), _rotmat(r), rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(batch.length[b, i], ln, rtol=1e-12, atol=1e-12)
            alone, row = skel.pose(g[b, i]), skel.pose(g[b])
            for f in ("origin", "rotation", "length", "radius"):
                assert np.array_equal(getattr(batch.at((b, i)), f), getattr(alone, f)), f
                assert np.array_equal(getattr(row.at(i), f), getattr(alone, f)), f


def test_random_skeleton_generator_covers_the_features(rng):
    """The random skeletons used above really contain ball joints, fixed bounds, zero-length
    links, attach fractions and several children under one parent."""
    feats = dict(ball=0, fixed=0, zero=0, attach=0, branch=0)
    for _ in range(4):
        d = random_skeleton_dict(rng)
        for l in d["links"]:
            feats["ball"] += len(l["rotation"]) == 3
            feats["fixed"] += l["length"][0] == l["length"][1] or l["radius"][0] == l["radius"][1]
            feats["zero"] += l["length"] == [0.0, 0.0]
            feats["attach"] += "attach" in l
        parents = [l["parent"] for l in d["links"]]
        feats["branch"] += len(parents) > len(set(parents))
    assert all(v > 0 for v in feats.values()), feats


def test_kernel_normalises_the_root_quaternion(device, rng):
    """A non-unit root quaternion in the genome poses as its normalised version."""
    skel = load_skeleton("spider")
    g = random_genome(skel, rng, 4)
    g2 = g.copy()
    g2[:, 3:7] *= rng.uniform(0.3, 3.0, size=(4, 1))
    k1 = run_kernel(skel, g[None], device)
    k2 = run_kernel(skel, g2[None], device)
    np.testing.assert_allclose(k2["seg_b"], k1["seg_b"], atol=ATOL, rtol=RTOL)


# ---------------------------------------------------------------------------------------------
# the NumPy reference on hand cases


def _arm(rot_range=(0.0, 180.0)) -> dict:
    return {
        "name": "arm",
        "root": "base",
        "links": [
            {"name": "upper", "parent": "base", "length": [1.0, 1.0], "radius": [0.2, 0.2], "direction": [0, 0, 1]},
            {"name": "fore", "parent": "upper", "length": [0.5, 0.5], "radius": [0.0, 0.4],
             "rotation": [{"axis": [1, 0, 0], "range": list(rot_range)}]},
        ],
    }


def test_reference_two_link_arm_with_a_right_angle():
    """A two-link arm (upper 1 m along +Z, forearm 0.5 m) with its elbow at 90 degrees about +X
    ends at (0, -0.5, 1): +Z turned 90 degrees about +X points along -Y."""
    skel = skeleton_from_dict(_arm())
    g = np.array([0, 0, 0, 0, 0, 0, 1, 0.5, 0.5])  # root, radius parameter, elbow at 90 degrees
    assert skel.n_genome == 9
    pose = skel.pose(g)
    np.testing.assert_allclose(pose.end[0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(pose.origin[1], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(pose.end[1], [0, -0.5, 1], atol=1e-12)
    np.testing.assert_allclose(pose.radius, [0.2 * 0.5 * 1.0, 0.2 * 0.5 * 0.5], atol=1e-12)
    # the same arm moved and turned by the root: 90 degrees about +Z maps -Y to +X
    g2 = g.copy()
    g2[0:3] = [1.0, 2.0, 3.0]
    g2[3:7] = quat_from_axis_angle([0, 0, 1], math.pi / 2)
    np.testing.assert_allclose(skel.pose(g2).end[1], [1.5, 2.0, 4.0], atol=1e-12)
    np.testing.assert_allclose(skel.pose(g2).joints()[0], [1.0, 2.0, 3.0], atol=1e-12)


def test_reference_capsule_spans_the_link_length():
    """A link's capsule core runs from r to l - r along its axis, so the capsule spans [0, l]."""
    skel = skeleton_from_dict(_arm())
    pose = skel.pose(np.array([0, 0, 0, 0, 0, 0, 1, 1.0, 0.0]))  # forearm radius fraction 0.4
    a, b = pose.segments()
    r = 0.4 * 0.5 * 0.5
    np.testing.assert_allclose(pose.radius[1], r, atol=1e-12)
    np.testing.assert_allclose(a[1], [0, 0, 1 + r], atol=1e-12)
    np.testing.assert_allclose(b[1], [0, 0, 1.5 - r], atol=1e-12)


def test_reference_slerp_quarter_of_minus90_to_90_is_minus45():
    """The SLERP of a rotation range [-90, 90] degrees about an axis, at t = 0.25, is the
    rotation by -45 degrees about that axis."""
    d = {"name": "s", "links": [{"name": "a", "parent": "root", "length": [1, 1], "radius": [0, 0],
                                  "rotation": [{"axis": [1, 0, 0], "range": [-90, 90]}]}]}
    skel = skeleton_from_dict(d)
    assert skel.n_params == 1
    pose = skel.pose(np.array([0, 0, 0, 0, 0, 0, 1, 0.25]))
    want = quat_from_axis_angle([1, 0, 0], math.radians(-45))
    q = pose.rotation[0]
    assert min(np.abs(q - want).max(), np.abs(q + want).max()) < 1e-12
    s = math.sqrt(0.5)
    np.testing.assert_allclose(pose.end[0], [0, s, s], atol=1e-12)  # +Z turned -45 about +X
    for t, deg in ((0.0, -90.0), (0.5, 0.0), (1.0, 90.0)):
        q = skel.pose(np.array([0, 0, 0, 0, 0, 0, 1, t])).rotation[0]
        want = quat_from_axis_angle([1, 0, 0], math.radians(deg))
        assert min(np.abs(q - want).max(), np.abs(q + want).max()) < 1e-12


def test_reference_rest_direction_and_attach_fraction():
    """A link's rest direction sets its axis, and ``attach`` places its joint that fraction
    along the parent."""
    d = {"name": "t", "root": "r", "links": [
        {"name": "a", "parent": "r", "length": [2, 2], "radius": [0, 0], "direction": [1, 0, 0]},
        {"name": "b", "parent": "a", "length": [1, 1], "radius": [0, 0], "direction": [0, 1, 0], "attach": 0.25},
    ]}
    pose = skeleton_from_dict(d).pose(np.array([0, 0, 0, 0, 0, 0, 1.0]))
    np.testing.assert_allclose(pose.end[0], [2, 0, 0], atol=1e-12)
    np.testing.assert_allclose(pose.origin[1], [0.5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(pose.end[1], [0.5, 1, 0], atol=1e-12)


def test_fixed_bounds_consume_no_genome_slot():
    """Equal lower and upper bounds (length, radius, rotation) are no free parameter: they take
    no genome slot, and a fixed rotation is still applied."""
    d = {"name": "f", "links": [
        {"name": "a", "parent": "root", "length": [0.3, 0.3], "radius": [0.5, 0.5],
         "rotation": [{"axis": [0, 1, 0], "range": [90, 90]}]},
    ]}
    skel = skeleton_from_dict(d)
    assert skel.n_genome == 7 and skel.n_params == 0 and skel.dof_count == 6
    t = skel.table
    assert t.len_slot[0] == -1 and t.rad_slot[0] == -1 and (t.rot_slot == -1).all()
    np.testing.assert_allclose(skel.pose(np.array([0, 0, 0, 0, 0, 0, 1.0])).end[0], [0.3, 0, 0], atol=1e-12)
    # one free bound out of three: exactly one slot
    d["links"][0]["length"] = [0.3, 0.6]
    skel = skeleton_from_dict(d)
    assert skel.n_genome == 8 and skel.table.len_slot[0] == 7 and skel.table.rad_slot[0] == -1


@pytest.mark.parametrize("preset, dofs, links", [("spider", 34, 8), ("humanoid", 78, 17)])
def test_presets_report_paper_sizes(preset, dofs, links):
    """The presets have the paper's sizes (Section 4.1): spider 8 links and 34 degrees of
    freedom, humanoid 17 links and 78."""
    skel = load_skeleton(preset)
    assert skel.n_links == links
    assert skel.dof_count == dofs
    assert skel.n_genome == dofs + 1  # the root's quaternion takes 4 slots for 3 rotations
