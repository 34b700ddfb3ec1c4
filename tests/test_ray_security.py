"""Issue 22, the Ray path: no code runs from a dataset (never a pickle), a local Ray instance
listens on loopback only, an address where nothing answers fails in seconds with one line, and
an output folder whose files would not outlive the workers (memory://) is refused.

One local Ray instance for the module, started by warpose itself (``connect``, 2 CPUs); the
command-line cases run in subprocesses that never reach Ray (they fail before it starts).
"""

from __future__ import annotations

import io
import os
import pickle
import re
import socket
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="the ray extra is not installed")
pytest.importorskip("ray.data", reason="Ray Data is not installed (pip install 'ray[data]')")

from faultkit import API_FAST, FAST, api_refuses, files_under, lock_holder, one_line_error, spider_scene, timeout_s, warpose_cli  # noqa: E402,F401
from warpose.camera import Intrinsics  # noqa: E402
from warpose.distributed import Cluster, infer_dataset  # noqa: E402
from warpose.distributed.cluster import LOCAL_HOST, connect, parse_address, probe_address  # noqa: E402
from warpose.distributed.job import _input_rows  # noqa: E402
from warpose.distributed.rows import decode_input, encode_input, input_kind  # noqa: E402
from warpose.distributed.storage import Location  # noqa: E402
from warpose.errors import InputError, OptionError  # noqa: E402
from warpose.jobs import Input, Outputs  # noqa: E402
from warpose.search import SearchConfig  # noqa: E402

CFG = SearchConfig(budget=API_FAST["budget"], population=API_FAST["population"], seed=3)
NO_FILES = Outputs(picture=False, usd=False)
#: A command-line refusal of an address comes well within this (Ray's own retries: minutes).
QUICK = timeout_s(30.0)  # a refusal, not a hang: scaled (the process's start-up counts)


# ------------------------------------------------------------------ LISTEN sockets from /proc


def _listening() -> dict:
    """{socket inode: (ip, port)} of every TCP socket in LISTEN state (IPv4 and IPv6)."""
    out = {}
    for path, fam in (("/proc/net/tcp", socket.AF_INET), ("/proc/net/tcp6", socket.AF_INET6)):
        try:
            lines = Path(path).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if f[3] != "0A":  # LISTEN
                continue
            addr, port = f[1].split(":")
            raw = b"".join(struct.pack("<I", int(addr[i:i + 8], 16)) for i in range(0, len(addr), 8))
            out[f[9]] = (socket.inet_ntop(fam, raw), int(port, 16))
    return out


def _descendants(root: int) -> list[int]:
    kids: dict = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
        except OSError:
            continue
        kids.setdefault(int(stat[stat.rindex(")") + 2:].split()[1]), []).append(int(d))
    out, todo = [], [root]
    while todo:
        for c in kids.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def _sockets_of(pid: int, listening: dict) -> set:
    found = set()
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return found
    for fd in fds:
        try:
            m = re.fullmatch(r"socket:\[(\d+)\]", os.readlink(f"/proc/{pid}/fd/{fd}"))
        except OSError:
            continue
        if m and m.group(1) in listening:
            found.add(m.group(1))
    return found


def _loopback(ip: str) -> bool:
    import ipaddress

    a = ipaddress.ip_address(ip)
    return a.is_loopback or (a.version == 6 and a.ipv4_mapped is not None and a.ipv4_mapped.is_loopback)


def _outside_ip() -> str | None:
    """This machine's address on its network (not loopback), or None."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.connect(("192.0.2.123", 9))  # no packet is sent: this only picks the route's source address
        ip = s.getsockname()[0]
    except OSError:
        return None
    finally:
        s.close()
    return None if _loopback(ip) else ip


# ------------------------------------------------------------------ the module's Ray instance


@pytest.fixture(scope="module")
def warpose_ray():
    """A local Ray instance started by warpose (what ``--ray`` with no address does)."""
    if ray.is_initialized():
        ray.shutdown()
    mine_before = _sockets_of(os.getpid(), _listening())
    notes: list = []
    conn = connect(None, num_cpus=2, log=notes.append)
    try:
        assert conn.started
        yield {"conn": conn, "notes": notes, "driver_before": mine_before}
    finally:
        conn.close()  # the Ray instance it started stops, however the tests ended


@pytest.fixture(scope="module")
def cloud(tmp_path_factory):
    scene = spider_scene()
    return np.asarray(scene.points, dtype=np.float64)


def _npy_bytes(a) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.asarray(a), allow_pickle=False)
    return buf.getvalue()


class _Boom:
    """Unpickling this creates the marker file (what a hostile dataset would do: run code)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


# ------------------------------------------------------------------ security 1: no pickle


def test_a_pickled_input_in_a_ray_dataset_is_refused_and_never_runs(warpose_ray, cloud, tmp_path):
    marker = tmp_path / "pwned"
    payload = pickle.dumps(_Boom(marker))
    assert not marker.exists()
    ds = ray.data.from_items([{"name": "evil", "input": payload}, {"name": "good", "input": _npy_bytes(cloud)}])
    s = infer_dataset(ds, "spider", config=CFG, out=tmp_path / "out", cluster=Cluster(device="cpu"), outputs=NO_FILES)
    by = {r.input.name: r for r in s.items}
    assert by["evil"].status == "failed" and "pickle" in by["evil"].error and "evil" in by["evil"].error
    assert by["good"].status == "done"  # NPY bytes (read without pickles) are an input
    assert not marker.exists()
    assert not (tmp_path / "out" / "evil_result.json").exists() and (tmp_path / "out" / "good_result.json").is_file()


def test_a_pickled_input_in_a_parquet_file_is_refused_and_never_runs(warpose_ray, tmp_path):
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    marker = tmp_path / "pwned"
    for proto in (0, 2, pickle.HIGHEST_PROTOCOL):
        pq.write_table(pa.table({"name": [f"evil{proto}"], "input": [pickle.dumps(_Boom(marker), protocol=proto)]}),
                       tmp_path / f"rows{proto}.parquet")
    ds = ray.data.read_parquet(str(tmp_path), file_extensions=["parquet"])
    s = infer_dataset(ds, "spider", config=CFG, out=tmp_path / "out", cluster=Cluster(device="cpu"), outputs=NO_FILES)
    assert len(s.failed) == 3 and not s.done
    for r in s.failed:
        assert "pickle" in r.error and r.input.name in r.error
    assert not marker.exists()
    assert files_under(tmp_path / "out") in ([], ["warpose-run.json"])


def test_a_parquet_column_of_rays_own_pickled_objects_fails_in_words_and_never_runs(warpose_ray, tmp_path):
    """Ray Data stores Python objects as pickles (``ray.data.arrow_pickled_object``); its Parquet
    reader refuses to load such a column from a file: the job says so, it does not report an
    empty dataset."""
    marker = tmp_path / "pwned"
    ray.data.from_items([{"name": "evil", "input": _Boom(marker)}]).write_parquet(str(tmp_path / "pq"))
    assert not marker.exists()
    ds = ray.data.read_parquet(str(tmp_path / "pq"))
    s = infer_dataset(ds, "spider", config=CFG, out=tmp_path / "out", cluster=Cluster(device="cpu"), outputs=NO_FILES)
    assert not s.ok and not s.done and len(s.failed) == 1
    assert "dataset" in s.failed[0].error and "unpickl" in s.failed[0].error.lower()
    assert not marker.exists()


def test_input_bytes_are_told_by_their_format_and_pickles_are_refused_by_name(tmp_path):
    marker = tmp_path / "pwned"
    for proto in range(pickle.HIGHEST_PROTOCOL + 1):
        api_refuses(InputError, decode_input, pickle.dumps(_Boom(marker), protocol=proto), name="x", what="row 7 (x)",
                    stream=None, folder=tmp_path / "s", names=["row 7 (x)", "pickle"])
    assert not marker.exists()
    # an NPY of Python objects needs pickle to load: refused, nothing run
    obj = io.BytesIO()
    np.save(obj, np.array([_Boom(marker)], dtype=object), allow_pickle=True)
    api_refuses(InputError, decode_input, obj.getvalue(), name="x", what="row 8", stream=None, folder=tmp_path / "s",
                names=["row 8", "npy"])
    npz = io.BytesIO()
    np.savez(npz, warpose_input=np.array("{}"), points=np.array([_Boom(marker)], dtype=object))
    api_refuses(InputError, decode_input, npz.getvalue(), name="x", what="row 9", stream=None, folder=tmp_path / "s",
                names=["row 9", "python objects"])
    assert not marker.exists()
    api_refuses(InputError, decode_input, b"GIF89a....", name="x", what="row 10", stream=None, folder=tmp_path / "s",
                names=["row 10", "no format warpose reads"])
    api_refuses(InputError, decode_input, {"a": 1}, name="x", what="row 11", stream=None, folder=tmp_path / "s",
                names=["row 11", "dict"])
    pts = np.random.default_rng(0).normal(size=(50, 3))
    assert input_kind(_npy_bytes(pts)) == "npy" and input_kind(pts) == "array"
    assert input_kind(b"ply\nformat ascii 1.0\n") == "ply" and input_kind(b"# .PCD v0.7\n") == "pcd"
    assert input_kind(b"\x89PNG\r\n\x1a\n....") == "png" and input_kind(b"0.1 0.2 0.3\n0 0 1\n") == "xyz"
    staged = decode_input(b"0.1 0.2 0.3\n0 0 1\n", name="c", what="row 1", stream=None, folder=tmp_path / "s1")
    assert staged.path.suffix == ".xyz" and staged.path.parent == tmp_path / "s1"
    got = decode_input(pts.tolist(), name="arr", what="row 2", stream=4, folder=tmp_path / "s2")
    assert got.name == "arr" and got.stream == 4 and np.array_equal(got.points, pts)


def test_the_driver_sends_inputs_as_npz_never_as_a_pickle(tmp_path):
    pts = np.random.default_rng(1).normal(size=(40, 3))
    intr = Intrinsics.from_fov(80, 60, 57.0, 48.0)
    inp = Input.cloud("mem", pts, intrinsics=intr, stream=3, title="t", truth=np.zeros((4, 3)),
                      initial=np.ones((2, 5)))
    rows, missing = _input_rows([inp])
    assert not missing and rows[0]["input"][:4] == b"PK\x03\x04"
    assert b"pickle" not in rows[0]["input"] and not rows[0]["input"].startswith(b"\x80")
    back = decode_input(rows[0]["input"], name=rows[0]["name"], what="mem", stream=None, folder=tmp_path)
    assert back.name == "mem" and back.stream == 3 and back.title == "t" and back.intrinsics == intr
    assert np.array_equal(back.points, pts) and np.array_equal(back.truth_joints, np.zeros((4, 3)))
    assert np.array_equal(back.initial, np.ones((2, 5))) and back.path is None
    f = tmp_path / "a.ply"
    f.write_text("ply\n")
    rows, _ = _input_rows([str(f)])
    back = decode_input(rows[0]["input"], name=rows[0]["name"], what=rows[0]["label"], stream=None, folder=tmp_path)
    assert back.path == f and back.name == "a"


# ------------------------------------------------------------------ security 2: loopback only


def test_a_local_ray_instance_started_by_warpose_listens_on_loopback_only(warpose_ray, cloud, tmp_path):
    # a job first, so that Ray Data's worker actors are up too
    s = infer_dataset([Input.cloud("c", cloud)], "spider", config=CFG, cluster=Cluster(device="cpu"), outputs=NO_FILES)
    assert s.ok and len(s.done) == 1
    listening = _listening()
    procs = _descendants(os.getpid())
    assert any("raylet" in Path(f"/proc/{p}/cmdline").read_text(errors="replace") for p in procs
               if Path(f"/proc/{p}/cmdline").exists())
    socks = {i for p in procs for i in _sockets_of(p, listening)}
    socks |= _sockets_of(os.getpid(), listening) - warpose_ray["driver_before"]  # the driver's core worker
    addrs = sorted({listening[i] for i in socks})
    assert len(addrs) >= 3, addrs  # GCS, raylet (node manager, object manager), workers
    assert all(_loopback(ip) for ip, _ in addrs), f"not loopback: {[a for a in addrs if not _loopback(a[0])]}"
    # what warpose said on starting it: the address, and what it listens on
    note = [n for n in warpose_ray["notes"] if "local Ray instance" in n]
    assert len(note) == 1 and LOCAL_HOST in note[0] and warpose_ray["conn"].address in note[0]
    gcs_port = int(warpose_ray["conn"].address.rsplit(":", 1)[1])
    assert gcs_port in {p for _, p in addrs}
    outside = _outside_ip()
    if outside is not None:  # from the machine's network address, nobody gets in
        with pytest.raises(OSError):
            socket.create_connection((outside, gcs_port), timeout=3).close()
    probe_address(warpose_ray["conn"].address)  # and the probe knows a Ray GCS when it sees one


def test_infer_ray_says_in_one_line_where_its_local_instance_listens(cloud, tmp_path):
    src = tmp_path / "c.npy"
    np.save(src, cloud)
    proc = warpose_cli("infer", "--ray", src, *FAST, "--no-usd", "--no-picture", "--out", tmp_path / "out",
                       timeout=400)
    assert proc.returncode == 0, proc.stderr
    notes = [ln for ln in proc.stderr.splitlines() if "local Ray instance" in ln]
    assert len(notes) == 1 and re.search(r"at 127\.0\.0\.1:\d+, listening on 127\.0\.0\.1 only", notes[0]), notes
    assert not re.search(r"^\[\d{4}-\d\d-\d\d .*\] ", proc.stderr, re.M), proc.stderr  # no Ray C++ log line
    assert (tmp_path / "out" / "c_result.json").is_file()


# ------------------------------------------------------------------ hangs: unreachable addresses


def _quick_refusal(args, out, names):
    t0 = time.perf_counter()
    proc = warpose_cli(*args, "--out", out, timeout=120)
    elapsed = time.perf_counter() - t0
    line = one_line_error(proc, names=names)
    assert elapsed < QUICK, f"{elapsed:.1f} s"
    assert files_under(out) == []
    assert not re.search(r"^\[\d{4}-\d\d-\d\d .*\] ", proc.stderr, re.M), proc.stderr  # no Ray C++ log line
    return line


@pytest.mark.parametrize("command", ["infer", "track"])
@pytest.mark.parametrize("address,names", [
    ("127.0.0.1:1", ["127.0.0.1:1", "cannot reach"]),
    ("127.0.0.1:99999999", ["127.0.0.1:99999999", "out of range"]),
    ("foo bar", ["foo bar", "not a ray address"]),
])
def test_an_address_where_nothing_answers_fails_in_seconds_with_one_line(command, address, names, tmp_path):
    src = tmp_path / "cloud.npy"
    np.save(src, np.random.default_rng(2).normal(size=(64, 3)))
    extra = ["--no-video"] if command == "track" else []
    _quick_refusal([command, "--ray", address, src, *FAST, *extra], tmp_path / "out", names)


def test_probe_address_api(tmp_path):
    t0 = time.perf_counter()
    api_refuses(OptionError, probe_address, "127.0.0.1:1", names=["127.0.0.1:1", "cannot reach"])
    api_refuses(OptionError, probe_address, "ray://127.0.0.1:1", names=["ray://127.0.0.1:1"])
    api_refuses(OptionError, parse_address, "127.0.0.1:99999999", names=["99999999", "out of range"])
    api_refuses(OptionError, parse_address, "foo bar", names=["foo bar"])
    api_refuses(OptionError, probe_address, "no-such-host.invalid:6379", names=["no-such-host.invalid"])
    # a port that accepts but is no Ray (gRPC) server: says so, and one that never answers times out
    for reply in (b"HTTP/1.1 400 Bad Request\r\n\r\n", None):
        srv = socket.socket()
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        port = srv.getsockname()[1]

        def serve(srv=srv, reply=reply):
            c, _ = srv.accept()
            if reply:
                c.sendall(reply)
                c.close()
            else:
                time.sleep(3)
                c.close()

        th = threading.Thread(target=serve, daemon=True)
        th.start()
        why = "no ray cluster" if reply else "no answer"
        api_refuses(OptionError, probe_address, f"127.0.0.1:{port}", 1.0, names=[f"127.0.0.1:{port}", why])
        th.join()
        srv.close()
    assert time.perf_counter() - t0 < QUICK


# ------------------------------------------------------------------ silent wrong: memory://


def test_an_output_folder_that_dies_with_its_worker_is_refused(tmp_path):
    src = tmp_path / "cloud.npy"
    np.save(src, np.random.default_rng(2).normal(size=(64, 3)))
    t0 = time.perf_counter()
    proc = warpose_cli("infer", "--ray", src, *FAST, "--out", "memory://results", timeout=120)
    one_line_error(proc, names=["memory://results", "outlive"])
    assert time.perf_counter() - t0 < QUICK and "done" not in proc.stderr
    from warpose.distributed.track import track_recordings

    api_refuses(OptionError, track_recordings, [str(src)], "memory://tracks", "spider", video=False,
                names=["memory://tracks", "not a uri"])
    for uri in ("memory://x", "http://example.invalid/x", "zip://a.zip"):
        api_refuses(OptionError, Location.of(uri).check, names=[uri])
    api_refuses(OptionError, infer_dataset, [str(src)], "spider", config=CFG, out="memory://r", outputs=NO_FILES,
                names=["memory://r", "outlive"])


def test_a_word_after_ray_that_names_an_input_is_still_an_input(tmp_path):
    from warpose.cli.common import ray_inputs

    class A:
        pass

    for word in ("a.png", "frames/", "x/*.ply", "s3://b/frames/", "rec.bag"):
        a = A()
        a.ray, a.inputs, a.workers = word, ["b.png"], None
        ray_inputs(a, "infer")
        assert a.ray == "local" and a.inputs == [word, "b.png"]
    for word in ("auto", "10.0.0.1:6379", "ray://head:10001", "[::1]:6379"):
        a = A()
        a.ray, a.inputs, a.workers = word, ["b.png"], None
        ray_inputs(a, "infer")
        assert a.ray == word


def test_infer_over_ray_into_a_folder_another_run_holds_is_refused_before_ray_starts(tmp_path, lock_holder,
                                                                                       monkeypatch):
    """The driver of infer_dataset takes the local output folder's lock (jobs.lock) before it
    starts or joins Ray: a second writer is refused naming the holder, and nothing is written
    (ray.init is never called: the refusal does no Ray work, whatever the time it takes)."""
    from warpose.jobs import FolderInUseError

    def no_ray(*a, **k):
        raise AssertionError("Ray was started or joined before the folder's lock was taken")

    out = tmp_path / "out"
    cloud = tmp_path / "c.npy"
    np.save(cloud, spider_scene().points)
    holder = lock_holder(out)
    before = files_under(out)
    monkeypatch.setattr(ray, "init", no_ray)
    api_refuses(FolderInUseError, infer_dataset, [str(cloud)], "spider", config=SearchConfig(budget=3e5, population=16),
                out=out, cluster=Cluster(device="cpu"), names=[str(out), f"pid {holder.pid}"])
    assert files_under(out) == before
