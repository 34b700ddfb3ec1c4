"""Inputs that crashed, hung or passed silently (issue 10), each refused with one clear line:
the API raises warpose's own error naming the input and the reason; the command line (a
subprocess) prints one ``warpose: error: ...`` line, exits 2 and writes nothing.
"""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faultkit import API_FAST, FAST, SMALL, api_refuses, files_under, has, one_line_error, spider_scene, warpose_cli  # noqa: E402

import warpose  # noqa: E402
from warpose import io as wio  # noqa: E402
from warpose.camera import load_intrinsics  # noqa: E402
from warpose.errors import DeviceError, InputError, OptionError, SkeletonError  # noqa: E402
from warpose.search import MAX_BUDGET, MAX_SEED, SearchConfig  # noqa: E402
from warpose.skeleton import MAX_LINKS, load_skeleton, skeleton_from_dict  # noqa: E402

try:
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st
except ImportError:  # pragma: no cover - hypothesis is part of .[test]
    given = None


@pytest.fixture(scope="module")
def scene():
    return spider_scene()


@pytest.fixture(scope="module")
def cloud(tmp_path_factory, scene):
    d = tmp_path_factory.mktemp("cloud")
    return wio.write_point_cloud(d / "cloud.ply", scene.points)


def infer_refused(tmp_path, *args, names=()) -> str:
    out = tmp_path / "out"
    line = one_line_error(warpose_cli("infer", *args, "--out", out), names)
    assert files_under(out) == []
    return line


# --------------------------------------------------------------------------------------------
# budget and seed ranges
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("extra", [[], ["--time-limit", "5"]], ids=["budget", "budget-and-time-limit"])
def test_budget_above_1e15_is_refused(tmp_path, cloud, scene, extra):
    infer_refused(tmp_path, cloud, *FAST, "--budget", "1e30", *extra, names=["--budget", "1e30", "1e+15"])
    api_refuses(OptionError, warpose.infer, scene.points, "spider", budget=1e30, population=16, device="cpu",
                names=["budget", "1e+30", "1e+15"])
    api_refuses(OptionError, SearchConfig(budget=1e16).validate, names=["budget", "1e+15"])
    assert SearchConfig(budget=MAX_BUDGET).validate().budget == 1e15
    one_line_error(warpose_cli("paper", "--budget", "1e30", "--out", tmp_path / "p"), ["--budget", "1e+15"])


@pytest.mark.parametrize("command", ["infer", "demo", "synth", "paper"])
def test_seed_beyond_2_32_is_refused_by_every_command(tmp_path, cloud, command):
    seed = str(2**80)
    args = {"infer": ["infer", cloud, *FAST], "demo": ["demo", *FAST], "synth": ["synth", "-n", "1"],
            "paper": ["paper", "--images", "1"]}[command]
    line = one_line_error(warpose_cli(*args, "--seed", seed, "--out", tmp_path / "out"), ["--seed", seed, "2**32 - 1"])
    assert "Traceback" not in line and files_under(tmp_path / "out") == []


def test_seed_range_in_the_api(scene):
    api_refuses(OptionError, warpose.infer, scene.points, "spider", seed=2**80, **API_FAST, names=["seed", "2**32 - 1"])
    api_refuses(OptionError, SearchConfig(seed=MAX_SEED + 1).validate, names=["seed", str(MAX_SEED + 1)])
    assert SearchConfig(seed=MAX_SEED).validate().seed == 2**32 - 1
    from warpose.synth import write_dataset

    api_refuses(OptionError, write_dataset, "spider", 1, "unused", seed=2**32, names=["seed", "2**32 - 1"])
    from warpose.paper import run_paper

    api_refuses(OptionError, run_paper, "unused", n_images=4, seed=MAX_SEED - 1, names=["seed", "one seed per image"])


# --------------------------------------------------------------------------------------------
# skeletons: size, zero length, zero radius
# --------------------------------------------------------------------------------------------


def _chain_text(n: int) -> str:
    """JSON of an n-link chain, written without building n dicts (a million links is 50 MB)."""
    body = ",".join(f'{{"name":"l{i}","parent":"{"root" if i == 0 else f"l{i - 1}"}","length":[0.1,0.2],"radius":0.3}}'
                    for i in range(n))
    return '{"name":"chain","links":[' + body + "]}"


def _chain(n: int, *, radius=(0.1, 0.5), length=(0.1, 0.2)) -> dict:
    return {"name": f"chain{n}", "links": [
        {"name": f"l{i}", "parent": "root" if i == 0 else f"l{i - 1}", "length": list(length), "radius": list(radius),
         "rotation": [{"axis": [1, 0, 0], "range": [-45, 45]}]} for i in range(n)]}


def calls_by_warpose(fn) -> tuple[int, object]:
    """(how many calls warpose's own code makes while ``fn()`` runs, its value or the
    SkeletonError it raised): the work a load does, counted (Python calls and calls into C,
    made from a frame of a warpose module), not timed."""
    root = str(Path(warpose.__file__).resolve().parent)
    n = 0

    def profile(frame, event, arg):
        nonlocal n
        if frame.f_code.co_filename.startswith(root):
            n += 1

    sys.setprofile(profile)
    try:
        try:
            out = fn()
        except SkeletonError as e:
            out = e
    finally:
        sys.setprofile(None)
    return n, out


#: Calls a skeleton load makes per link (about 180 measured) and on top, with room to spare;
#: and the most a refusal by size or by link count may make (about 80 measured): it reads no link.
CALLS_PER_LINK, CALLS_BASE, CALLS_REFUSAL = 400, 2000, 500


@pytest.mark.parametrize("n", [1500, 5000, 1_000_000])
def test_long_chain_skeletons_are_refused_fast(tmp_path, n):
    """The issue's chains (a RecursionError after 64 s; still running after 180 s) are refused
    at once: above MAX_LINKS links, or a file beyond the size limit, before a link is read
    (bounded work: the calls warpose makes, not a time)."""
    p = tmp_path / f"chain{n}.json"
    p.write_text(_chain_text(n))
    calls, err = calls_by_warpose(lambda: load_skeleton(p))
    assert isinstance(err, SkeletonError), err
    assert calls <= CALLS_REFUSAL, f"{calls} calls to refuse {n} links"
    big = p.stat().st_size > 4 * 2**20
    has(str(err), [p.name, "MiB", "larger than"] if big else [f"{n} links", f"more than the {MAX_LINKS}"])
    one_line_error(warpose_cli("skeleton", p), [p.name])


def test_a_chain_at_the_limit_loads_and_its_order_is_depth_first(tmp_path):
    d = _chain(MAX_LINKS)
    d["links"].reverse()  # children before parents in the file: the loader orders them
    sk = skeleton_from_dict(d)
    assert sk.n_links == MAX_LINKS and sk.link_names == [f"l{i}" for i in range(MAX_LINKS)]
    assert list(sk.table.parent) == [-1] + list(range(MAX_LINKS - 1))
    assert list(sk.table.subtree_end) == [MAX_LINKS] * MAX_LINKS
    assert len(sk.table.pairs) == (MAX_LINKS - 1) * (MAX_LINKS - 2) // 2  # all but neighbours
    assert len(sk.joint_symmetries()) == 1


def test_a_cycle_in_a_long_chain_is_found_and_named(tmp_path):
    d = _chain(900)
    d["links"][0]["parent"] = "l899"
    with pytest.raises(SkeletonError, match=r"link 'l0': is part of a cycle \(l0 -> l899 -> l898 -> .* -> l1 -> l0\)"):
        skeleton_from_dict(d)


def _random_skeleton(draw) -> tuple[dict, bool]:
    """A random skeleton description of up to 1e5 links: chains, stars, random trees, with
    (sometimes) a cycle, an unknown parent or a duplicate name."""
    n = draw(st.one_of(st.integers(1, 60), st.integers(900, 1100), st.integers(1, 100_000)))
    shape = draw(st.sampled_from(["chain", "star", "tree"]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    if shape == "chain":
        parent = np.arange(-1, n - 1)
    elif shape == "star":
        parent = np.full(n, -1)
    else:
        parent = np.array([-1] + [int(rng.integers(0, i)) for i in range(1, min(n, 2000))] +
                          list(rng.integers(0, 2000, size=max(0, n - 2000))))[:n]
    fault = draw(st.sampled_from([None, "cycle", "unknown", "duplicate"]))
    links = [{"name": f"k{i}", "parent": "root" if parent[i] < 0 else f"k{parent[i]}", "length": [0.05, 0.3],
              "radius": [0.0, 0.6]} for i in range(n)]
    if fault == "cycle" and n >= 2:
        links[0]["parent"], links[1]["parent"] = "k1", "k0"  # k0 <-> k1, whatever the shape
    elif fault == "unknown":
        links[-1]["parent"] = "nowhere"
    elif fault == "duplicate" and n >= 2:
        links[-1]["name"] = "k0"
    else:
        fault = None
    return {"name": "random", "links": links}, fault is None and n <= MAX_LINKS


if given is not None:
    @st.composite
    def skeleton_files(draw):
        return _random_skeleton(draw)

    @pytest.mark.in_subprocess  # chains 1e5 deep: should a reader recurse, not in the pytest process
    @settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                      HealthCheck.too_slow])
    @given(data=st.data(), toml=st.booleans())
    def test_random_skeleton_files_load_or_are_refused_with_work_linear_in_the_links(tmp_path, data, toml):
        """Random skeleton files of up to 1e5 links (chains, stars, trees; cycles, unknown
        parents, duplicate names) load or are refused with a SkeletonError, with work linear in
        the links (the calls warpose makes: at most CALLS_PER_LINK a link), and more than
        MAX_LINKS links (or a file beyond the size limit) is refused before the links are read
        (at most CALLS_REFUSAL calls). Work, not time: the machine's load does not count."""
        d, valid = data.draw(skeleton_files())
        if toml and len(d["links"]) <= 20_000:
            p = tmp_path / "random.toml"
            p.write_text('name = "random"\n' + "".join(
                f'[[links]]\nname = "{lk["name"]}"\nparent = "{lk["parent"]}"\nlength = [0.05, 0.3]\nradius = [0.0, 0.6]\n'
                for lk in d["links"]))
        else:
            p = tmp_path / "random.json"
            p.write_text(json.dumps(d))
        n = len(d["links"])
        calls, sk = calls_by_warpose(lambda: load_skeleton(p))
        if isinstance(sk, SkeletonError):
            e = sk
            assert not valid, f"a valid skeleton was refused: {e}"
            assert str(p) in str(e) or "random" in str(e) or "link '" in str(e)  # names the file or the link
        else:
            assert valid and sk.n_links == n
            order = {name: k for k, name in enumerate(sk.link_names)}
            assert all(l.parent == "root" or order[l.parent] < order[l.name] for l in sk.links)  # parents first
        bound = CALLS_REFUSAL if n > MAX_LINKS else CALLS_PER_LINK * n + CALLS_BASE
        assert calls <= bound, f"{n} links took {calls} calls (at most {bound})"


def test_a_skeleton_whose_links_all_have_zero_length_is_refused(tmp_path, scene):
    d = {"name": "flat", "links": [{"name": "a", "parent": "root", "length": 0.0, "radius": 0.5},
                                   {"name": "b", "parent": "a", "length": [0.0, 0.0], "radius": [0.0, 1.0]}]}
    p = tmp_path / "flat.json"
    p.write_text(json.dumps(d))
    api_refuses(SkeletonError, load_skeleton, p, names=["flat", "zero length", "no capsule"])
    api_refuses(SkeletonError, warpose.infer, scene.points, d, **API_FAST, names=["zero length"])
    one_line_error(warpose_cli("skeleton", p), ["flat.json", "zero length"])
    np.save(tmp_path / "c.npy", scene.points)
    infer_refused(tmp_path, tmp_path / "c.npy", *FAST[2:], "--skeleton", p, names=["flat.json", "zero length"])


QUADRUPED = {"name": "quad", "epsilon": 0.1, "links": [
    {"name": "trunk", "parent": "root", "length": 0.8, "radius": 0.5, "direction": [1, 0, 0], "attach": 0.0},
    *[{"name": f"hip_{s}", "parent": "trunk", "attach": a, "length": 0.12, "radius": 0.0, "direction": [0, y, 0]}
      for s, a, y in (("fl", 0.9, 1), ("fr", 0.9, -1), ("bl", 0.1, 1), ("br", 0.1, -1))],
    *[{"name": f"leg_{s}", "parent": f"hip_{s}", "length": [0.3, 0.4], "radius": [0.2, 0.4], "direction": [0, 0, -1],
       "rotation": [{"axis": [0, 1, 0], "range": [-40, 40]}]} for s in ("fl", "fr", "bl", "br")],
]}


def test_zero_radius_offset_links_get_no_collision_pairs(tmp_path):
    """Hips of radius 0 beside the trunk are frame offsets: no pair holds them, no leg is tested
    against the trunk it joins through its hip, the legs are still tested against each other,
    and the rest pose (a standing quadruped) has no collision."""
    sk = skeleton_from_dict(QUADRUPED)
    names = sk.link_names
    pairs = {(names[i], names[j]) for i, j in sk.table.pairs}
    assert not any("hip" in a or "hip" in b for a, b in pairs)
    assert not any("trunk" in (a, b) for a, b in pairs)  # the legs join the trunk through their hips
    assert pairs == {(f"leg_{a}", f"leg_{b}") for a, b in
                     (("fl", "fr"), ("fl", "bl"), ("fl", "br"), ("fr", "bl"), ("fr", "br"), ("bl", "br"))}
    assert sk.colliding_pairs() == []
    from warpose.metrics import collision_count

    pose = sk.pose(sk.neutral_genome())
    a, b = pose.segments()
    assert collision_count(a, b, pose.radius, sk.table.pairs) == 0
    # the same layout with thin (not zero-radius) hips: they are geometry, and collide at rest
    thick = copy.deepcopy(QUADRUPED)
    for lk in thick["links"]:
        if lk["name"].startswith("hip"):
            lk["radius"] = 0.05
    hits = skeleton_from_dict(thick).colliding_pairs()
    assert hits and all("trunk" in h or "hip" in " ".join(h) for h in hits)


def test_skeleton_command_lists_the_pairs_colliding_at_rest_and_warns(tmp_path):
    thick = copy.deepcopy(QUADRUPED)
    for lk in thick["links"]:
        if lk["name"].startswith("hip"):
            lk["radius"] = 0.05
    p = tmp_path / "thick.json"
    p.write_text(json.dumps(thick))
    proc = warpose_cli("skeleton", p)
    assert proc.returncode == 0, proc.stderr
    want = skeleton_from_dict(thick).colliding_pairs()
    line = next(ln for ln in proc.stdout.splitlines() if "colliding at the rest pose" in ln)
    assert all(f"{a}-{b}" in line for a, b in want)
    warn = [ln for ln in proc.stderr.splitlines() if ln.startswith("warpose: warning:")]
    assert len(warn) == 1 and f"{len(want)} collision pair(s)" in warn[0]
    q = tmp_path / "quad.json"
    q.write_text(json.dumps(QUADRUPED))
    proc = warpose_cli("skeleton", q)
    assert proc.returncode == 0 and "colliding at the rest pose: none" in proc.stdout
    assert "warning" not in proc.stderr


# --------------------------------------------------------------------------------------------
# point clouds: PLY values, degenerate clouds
# --------------------------------------------------------------------------------------------


def _ascii_ply(path: Path, pts: np.ndarray, *, token=None, at=5) -> Path:
    rows = [" ".join(f"{v:.6f}" for v in p) for p in pts]
    if token is not None:
        rows[at] = f"{token} {pts[at, 1]:.6f} {pts[at, 2]:.6f}"
    path.write_text(f"ply\nformat ascii 1.0\nelement vertex {len(pts)}\nproperty float x\nproperty float y\n"
                    "property float z\nend_header\n" + "\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize("token", ["inf", "-inf", "nan", "NaN"])
def test_ascii_ply_with_a_non_finite_token_is_always_refused(tmp_path, scene, token):
    p = _ascii_ply(tmp_path / "bad.ply", scene.points, token=token)
    for _ in range(5):  # open3d returned garbage in 2 of 5 runs: every read must refuse
        api_refuses(InputError, wio.read_point_cloud, p, names=["bad.ply", "1 non-finite"])
    infer_refused(tmp_path, p, *FAST, names=["bad.ply", "1 non-finite"])


def test_ply_read_from_its_own_header(tmp_path, scene):
    pts = scene.points
    got = wio.read_point_cloud(_ascii_ply(tmp_path / "a.ply", pts))
    np.testing.assert_allclose(got, pts, atol=1e-6)
    # binary big-endian float32 with an extra property before x, and a face element after
    rec = np.zeros(len(pts), dtype=[("i", ">i4"), ("x", ">f4"), ("y", ">f4"), ("z", ">f4")])
    rec["x"], rec["y"], rec["z"] = pts.T
    big = tmp_path / "big.ply"
    big.write_bytes(b"ply\nformat binary_big_endian 1.0\nelement vertex %d\nproperty int i\nproperty float x\n"
                    b"property float y\nproperty float z\nelement face 0\nproperty list uchar int vertex_indices\n"
                    b"end_header\n" % len(pts) + rec.tobytes())
    np.testing.assert_allclose(wio.read_point_cloud(big), pts.astype(np.float32), rtol=0, atol=0)
    # fewer vertices than the header declares: refused, named
    short = tmp_path / "short.ply"
    short.write_bytes(big.read_bytes()[:-12 * 7])
    api_refuses(InputError, wio.read_point_cloud, short, names=["short.ply", "truncated"])
    lines = _ascii_ply(tmp_path / "s.ply", pts).read_text().splitlines()
    (tmp_path / "s.ply").write_text("\n".join(lines[:-3]) + "\n")
    api_refuses(InputError, wio.read_point_cloud, tmp_path / "s.ply", names=["s.ply", "truncated",
                                                                              f"{len(pts)} vertices declared"])
    bad = tmp_path / "word.ply"
    _ascii_ply(bad, pts, token="one")
    api_refuses(InputError, wio.read_point_cloud, bad, names=["word.ply", "vertex 5", "not 3 numbers"])


def test_identical_points_are_a_degenerate_cloud(tmp_path, scene):
    pts = np.tile([[0.1, 2.0, 0.3]], (500, 1))
    np.save(tmp_path / "same.npy", pts)
    infer_refused(tmp_path, tmp_path / "same.npy", *FAST, names=["same.npy", "only 1 distinct point", "degenerate"])
    api_refuses(InputError, warpose.infer, pts, "spider", **API_FAST, names=["1 distinct point", "degenerate"])
    # distinct points squeezed below a micron: no spread for Eq. 1
    tiny = np.random.default_rng(0).normal(size=(500, 3)) * 1e-8
    api_refuses(InputError, warpose.infer, tiny, "spider", **API_FAST, names=["spread", "degenerate"])
    # coordinates beyond float32
    huge = scene.points.copy()
    huge[0, 0] = 1e39
    api_refuses(InputError, warpose.infer, huge, "spider", **API_FAST, names=["float32"])


# --------------------------------------------------------------------------------------------
# result files before export
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def result_dict(scene):
    return warpose.infer(scene.points, "spider", **API_FAST).to_dict()


def _zero_root_quaternion(d):
    d["genome"][3:7] = [0.0, 0.0, 0.0, 0.0]


def _zero_link_rotation(d):
    d["link_rotation"][2] = [0.0, 0.0, 0.0, 0.0]


def _joints_moved(d):
    d["joint_positions"][0][2] += 1.0


def _genome_changed(d):
    d["genome"][0] += 1.0  # the root 1 m from the recorded joints


def _fitness_word(d):
    d["fitness"] = "good"


def _evals_float(d):
    d["evals"] = 1.5


def _param_out_of_range(d):
    d["genome"][9] = 1.7


RESULT_FAULTS = [
    (_zero_root_quaternion, ["zero quaternion", "root"]),
    (_zero_link_rotation, ["zero quaternion", "rotation of link"]),
    (_joints_moved, ["joint positions disagree", "off by 1", "more than 0.0001"]),
    (_genome_changed, ["disagree", "genome", "off by 1"]),
    (_fitness_word, ["fitness", "a finite number", "good"]),
    (_evals_float, ["evals", "an integer"]),
    (_param_out_of_range, ["genome slot 9", "outside the parameter range"]),
]


@pytest.mark.parametrize("breaks,names", RESULT_FAULTS, ids=[f[0].__name__[1:] for f in RESULT_FAULTS])
def test_export_refuses_a_result_that_disagrees_with_its_skeleton(tmp_path, result_dict, breaks, names):
    pytest.importorskip("pxr")
    from warpose.api import InferResult
    from warpose.usd import export_results, export_usd

    d = copy.deepcopy(result_dict)
    breaks(d)
    p = tmp_path / "bad_result.json"
    p.write_text(json.dumps(d))
    out = tmp_path / "out" / "poses.usda"
    one_line_error(warpose_cli("export", p, "--out", out), [p.name, *names])
    api_refuses(InputError, export_results, p, out, names=[p.name, *names])
    assert files_under(tmp_path / "out") == []
    try:
        r = InferResult.from_dict(d)
    except InputError:
        return  # a field of the wrong type: refused already when the file is read
    api_refuses(InputError, export_usd, r, out, names=names)


def test_export_of_a_consistent_result_still_works(tmp_path, result_dict):
    pytest.importorskip("pxr")
    p = tmp_path / "ok_result.json"
    p.write_text(json.dumps(result_dict))
    proc = warpose_cli("export", p, "--out", tmp_path / "ok.usda")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "ok.usda").is_file()


# --------------------------------------------------------------------------------------------
# strict intrinsics and devices
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("field,value,names", [
    ("fx", "525", ["fx", "must be a number", "'525'"]),
    ("fx", True, ["fx", "must be a number", "True"]),
    ("width", 80.5, ["width", "whole number of pixels", "80.5"]),
    ("height", "60", ["height", "whole number", "'60'"]),
    ("cy", None, ["cy", "must be a number"]),
])
def test_intrinsics_fields_must_be_numbers_of_the_right_kind(tmp_path, scene, field, value, names):
    d = dict(SMALL.to_dict(), **{field: value})
    p = tmp_path / "intr.json"
    p.write_text(json.dumps(d))
    api_refuses(InputError, load_intrinsics, p, names=["intr.json", *names])
    api_refuses(InputError, load_intrinsics, d, names=names)
    png = wio.write_depth_png(tmp_path / "depth.png", scene.depth)
    infer_refused(tmp_path, png, *FAST, "--intrinsics", p, names=["intr.json", *names])
    assert load_intrinsics(dict(SMALL.to_dict(), width=80.0)).width == 80  # a whole float is a whole number


def test_an_empty_device_name_is_refused(tmp_path, cloud, scene):
    infer_refused(tmp_path, cloud, *FAST[:-2], "--device", "", names=["--device", "give a device name"])
    api_refuses(DeviceError, warpose.infer, scene.points, "spider", budget=3e5, population=16, device="",
                names=["unknown device ''"])
