"""Property tests (hypothesis): any valid skeleton gives a finite Eq. 1 fitness on the host and
on the device and stays within its bounds under hill-climbing; the skeleton reader never fails
with anything but SkeletonError, whatever the file holds."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import warp as wp

from warpose.errors import SkeletonError
from warpose.skeleton import Skeleton, load_skeleton, skeleton_from_dict
from warpose.search.model import cloud_sigma
from warpose.search.harness import KernelHarness

props = settings(max_examples=25, deadline=None,
                 suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


# ---------------------------------------------------------------------------------------------
# random valid skeletons

finite = dict(allow_nan=False, allow_infinity=False)


@st.composite
def bound_pair(draw, lo, hi, fixed_p=0.3):
    a = draw(st.floats(lo, hi, **finite))
    if draw(st.floats(0, 1)) < fixed_p:
        return [a, a]
    b = draw(st.floats(lo, hi, **finite))
    return sorted([a, b])


@st.composite
def dof(draw):
    if draw(st.booleans()):
        axis = draw(st.lists(st.floats(-1, 1, **finite), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-3))
        lo = draw(st.floats(-179, 179, **finite))
        hi = draw(st.floats(lo, min(lo + 359, 540), **finite))
        return {"axis": axis, "range": [lo, hi]}
    qs = []
    for _ in range(2):
        q = draw(st.lists(st.floats(-1, 1, **finite), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 1e-2))
        qs.append((np.array(q) / np.linalg.norm(q)).tolist())
    return {"lower": qs[0], "upper": qs[1]}


@st.composite
def skeletons(draw) -> dict:
    n = draw(st.integers(1, 8))
    links = []
    for k in range(n):
        parent = "root" if k == 0 else draw(st.sampled_from(["root"] + [f"l{j}" for j in range(k)]))
        # zero-length joints, or real lengths (not denormal specks, which float32 rounds to 0)
        length = [0.0, 0.0] if draw(st.floats(0, 1)) < 0.15 else draw(bound_pair(1e-3, 0.6))
        if length[0] > 0 and draw(st.floats(0, 1)) < 0.2:
            length[0] = 0.0  # a lower bound of zero length
        d = {
            "name": f"l{k}",
            "parent": parent,
            "length": length,
            "radius": draw(bound_pair(0.0, 1.0)),
            "rotation": draw(st.lists(dof(), max_size=3)),
            "attach": draw(st.floats(0, 1)),
        }
        if draw(st.booleans()):
            d["direction"] = draw(st.lists(st.floats(-1, 1, **finite), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-3))
        links.append(d)
    if not any(l["length"][1] > 0 for l in links):
        links[0]["length"] = [0.1, 0.3]  # at least one link with a surface, so Eq. 2 has a minimum
    order = draw(st.permutations(range(n)))
    return {"name": "hyp", "epsilon": draw(st.floats(0, 1)), "links": [links[i] for i in order]}


# ---------------------------------------------------------------------------------------------
# float64 NumPy Eq. 1


def _pt_seg(p, a, b):
    ab = b - a
    den = float(ab @ ab)
    s = np.zeros(len(p)) if den == 0.0 else np.clip((p - a) @ ab / den, 0.0, 1.0)
    return np.linalg.norm(p - a - s[:, None] * ab, axis=1)


def _seg_seg(p1, q1, p2, q2):
    c = [_pt_seg(p[None], p2, q2)[0] for p in (p1, q1)] + [_pt_seg(p[None], p1, q1)[0] for p in (p2, q2)]
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, b, cc, f = d1 @ d1, d2 @ d2, d1 @ d2, d1 @ r, d2 @ r
    det = a * e - b * b
    if det > 1e-14 * max(a * e, 1e-300):
        s, t = (b * f - cc * e) / det, (a * f - b * cc) / det
        if 0 <= s <= 1 and 0 <= t <= 1:
            c.append(np.linalg.norm(p1 + s * d1 - p2 - t * d2))
    return min(c)


def numpy_fitness(skel: Skeleton, genome, pts, sigma) -> tuple[float, int, int, float]:
    """(Eq. 1 with the certain collisions, certain count, possible count, mean log term) of one
    genome on points ``pts`` (sigma: that of the whole cloud)."""
    pose = skel.pose(genome)
    a, b = pose.segments()
    r = pose.radius
    d = np.min([np.abs(_pt_seg(pts, a[k], b[k]) - r[k]) for k in range(skel.n_links) if skel.table.len_hi[k] > 0], axis=0)
    lo = hi = 0
    for i, j in skel.table.pairs:
        gap = _seg_seg(a[i], b[i], a[j], b[j]) - (r[i] + r[j])
        lo += gap < -1e-4
        hi += gap < 1e-4
    m = float(np.mean(np.log1p(d / sigma)))
    return -(1.0 + skel.epsilon * lo) * m, lo, hi, m


# ---------------------------------------------------------------------------------------------
# properties of valid skeletons


@props
@given(spec=skeletons(), seed=st.integers(0, 2**32 - 1))
def test_random_skeletons_give_finite_fitness_numpy_and_kernel(device, spec, seed):
    """Any valid skeleton (random tree of 1-8 links, bounds, DOFs) gives a finite fitness in
    NumPy and on the device, and the two agree (given the device's collision count)."""
    skel = skeleton_from_dict(spec)
    rng = np.random.default_rng(seed)
    cloud = rng.normal(size=(120, 3)) * 0.4
    M, K = 4, 24
    g = skel.random_genomes(rng, M, cloud).astype(np.float32).astype(np.float64)
    pop = KernelHarness(skel, [cloud], device, M)
    pop.upload(g[None])
    sub = rng.integers(0, len(cloud), size=(1, 1, K)).astype(np.int32)
    got = pop.score_subsets(M, sub)[0, :, 0]
    full = pop.score_full(np.arange(M, dtype=np.int32)[None])[0]
    cols = pop.collisions(M)[0]
    assert np.all(np.isfinite(got)) and np.all(np.isfinite(full))
    P = cloud.astype(np.float32).astype(np.float64)
    for i in range(M):
        f_sub, lo, hi, m_sub = numpy_fitness(skel, g[i], P[sub[0, 0]], cloud_sigma(cloud))
        f_full, _, _, m_full = numpy_fitness(skel, g[i], P, cloud_sigma(cloud))
        assert np.isfinite(f_sub) and np.isfinite(f_full) and f_full <= 0.0
        assert lo <= cols[i] <= hi
        factor = 1.0 + skel.epsilon * cols[i]
        np.testing.assert_allclose(got[i], -factor * m_sub, atol=5e-5, rtol=5e-5)
        np.testing.assert_allclose(full[i], -factor * m_full, atol=5e-5, rtol=5e-5)


@props
@given(spec=skeletons(), seed=st.integers(0, 2**31 - 1))
def test_random_skeletons_stay_within_bounds_under_hill_climbing(device, spec, seed):
    """After a short hill-climb on any valid skeleton every parameter lies in [0, 1], the root
    quaternion is unit, the fitness is finite and no lower than before, and the posed lengths
    and radii lie within the skeleton's bounds."""
    skel = skeleton_from_dict(spec)
    rng = np.random.default_rng(seed)
    cloud = rng.normal(size=(80, 3)) * 0.3
    M, K = 6, 16
    g = skel.random_genomes(rng, M, cloud)
    pop = KernelHarness(skel, [cloud], device, M, seed=seed)
    pop.upload(g[None])
    sub = rng.integers(0, len(cloud), size=(1, 1, K)).astype(np.int32)
    before = pop.score_subsets(M, sub)[0, :, 0]
    out, fit = pop.hill_climb(M, sub[:, 0], 6)
    out, fit = out[0], fit[0]
    assert np.all(np.isfinite(out)) and np.all(np.isfinite(fit))
    assert np.all(out[:, 7:] >= 0.0) and np.all(out[:, 7:] <= 1.0)
    np.testing.assert_allclose(np.linalg.norm(out[:, 3:7], axis=1), 1.0, atol=1e-5)
    assert np.all(fit >= before - 1e-6)
    pose = skel.pose(out)
    lo = np.array([l.length[0] for l in skel.links])
    hi = np.array([l.length[1] for l in skel.links])
    assert np.all(pose.length >= lo - 1e-6) and np.all(pose.length <= hi + 1e-6)
    assert np.all(pose.radius >= -1e-9) and np.all(pose.radius <= 0.5 * pose.length + 1e-6)


# ---------------------------------------------------------------------------------------------
# the reader never crashes


def _read(data: bytes, suffix: str):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"skel{suffix}"
        p.write_bytes(data)
        try:
            s = load_skeleton(p)
        except SkeletonError:
            return None
        assert isinstance(s, Skeleton)
        return s


@props
@given(data=st.binary(max_size=400), suffix=st.sampled_from([".json", ".toml"]))
def test_random_bytes_only_raise_skeleton_error(data, suffix):
    """Random bytes as a skeleton file never crash the reader with anything but SkeletonError."""
    _read(data, suffix)


json_scalars = (st.none() | st.booleans() | st.integers() | st.integers(10**300, 10**400) | st.integers(-10**400, -10**300)
                | st.floats() | st.floats(-1e308, 1e308) | st.text(max_size=8))
json_values = st.recursive(
    json_scalars,
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4),
    max_leaves=12,
)
link_keys = st.sampled_from(["name", "parent", "length", "radius", "direction", "attach", "rotation"])
rot_values = st.lists(st.dictionaries(st.sampled_from(["axis", "range", "lower", "upper"]), json_values, max_size=3), max_size=4)


@st.composite
def near_skeletons(draw):
    """JSON documents shaped like skeletons with random (often invalid) values, so the
    validation rules, not just the parser, meet garbage."""
    base = draw(skeletons())
    doc = json.loads(json.dumps(base))
    for link in doc["links"]:
        for _ in range(draw(st.integers(0, 2))):
            k = draw(link_keys)
            link[k] = draw(rot_values) if k == "rotation" and draw(st.booleans()) else draw(json_values)
    for k in draw(st.lists(st.sampled_from(["name", "root", "epsilon", "links"]), max_size=2)):
        doc[k] = draw(json_values)
    return doc


@props
@given(doc=near_skeletons())
def test_skeleton_shaped_garbage_only_raises_skeleton_error(doc):
    """Skeleton-shaped JSON with random values (huge integers, NaN, wrong types, missing keys)
    is read as a skeleton or refused with SkeletonError, nothing else."""
    s = _read(json.dumps(doc).encode(), ".json")
    if s is not None:
        assert s.n_links >= 1 and all(math.isfinite(x) for l in s.links for x in (*l.length, *l.radius, *l.direction))


@props
@given(spec=skeletons())
def test_valid_skeletons_round_trip_through_files(spec):
    """A valid skeleton written as JSON loads back to the same link order and genome size."""
    s = skeleton_from_dict(spec)
    s2 = _read(json.dumps(s.to_dict()).encode(), ".json")
    assert s2 is not None and s2.link_names == s.link_names and s2.n_genome == s.n_genome
