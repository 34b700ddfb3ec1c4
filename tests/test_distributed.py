"""Distributed inference over a local Ray instance (``ray.init(num_cpus=2)``, one for the module):
results equal to the plain ``warpose infer`` run (same seed), a worker that raises or dies mid-job,
a bad input among good ones, a batch that fails every try, resume after an interrupted job,
output to a ``file://`` URI and to S3 (a local moto server), inputs from S3, a user's Ray dataset,
and ``warpose infer --ray``.

Skipped only where Ray (with Ray Data) is not installed: the test extra installs it.
"""

from __future__ import annotations

import json
import os
import socket
import sys
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="the ray extra is not installed")
pytest.importorskip("ray.data", reason="Ray Data is not installed (pip install 'ray[data]')")

from warpose import cli  # noqa: E402
from warpose.distributed import Cluster, SearchWorker, infer_dataset, parse_address  # noqa: E402
from warpose.distributed.storage import Location  # noqa: E402
from warpose.errors import OptionError  # noqa: E402
from warpose.jobs import Outputs  # noqa: E402
from warpose.search import SearchConfig  # noqa: E402

SEED = 5
CFG = SearchConfig(budget=6e5, population=32, seed=SEED)
FLAGS = ["--budget", "6e5", "--population", "32", "--seed", str(SEED), "--device", "cpu", "--no-picture", "--no-usd",
         "--quiet"]
NO_FILES = Outputs(picture=False, usd=False)
#: The workers of every job here: CPU cores of the module's local Ray instance.
CPU = Cluster(device="cpu")
#: What may differ between two runs of the same search (the wall clock, and where the input was read).
VARIES = ("seconds", "source")


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    if ray.is_initialized():
        ray.shutdown()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        # the test's worker classes travel by value (the tests folder is not importable in Ray's workers)
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
        yield
    finally:
        ray.shutdown()  # its GCS, raylet and workers stop with it, however the tests ended


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Five synthetic humanoid clouds and one depth PNG, and the plain run's results of them."""
    root = tmp_path_factory.mktemp("dist")
    assert cli.main(["synth", "-n", "6", "--out", str(root / "data"), "--device", "cpu", "--quiet"]) == 0
    files = [root / "data" / f"{i:04d}_cloud.ply" for i in range(5)] + [root / "data" / "0005_depth.png"]
    plain = root / "plain"
    assert cli.main(["infer", *map(str, files), "--out", str(plain), *FLAGS]) == 0
    return {"root": root, "files": files, "plain": plain}


def _results(folder: Path) -> dict:
    return {p.name: json.loads(p.read_text()) for p in sorted(Path(folder).rglob("*_result.json"))}


def _same(a: dict, b: dict, varies=VARIES):
    """Two result files of the same search: every field equal (fitness and pose exactly)."""
    assert a["fitness"] == b["fitness"]
    assert a["genome"] == b["genome"] and a["joint_positions"] == b["joint_positions"]
    for k in set(a) | set(b):
        if k not in varies:
            assert a.get(k) == b.get(k), k


def _assert_equal_to_plain(data, folder):
    got, want = _results(folder), _results(data["plain"])
    assert sorted(got) == sorted(want) and len(want) == len(data["files"])
    for name in want:
        _same(got[name], want[name], varies=("seconds",))


def test_results_equal_the_plain_run_and_the_summary_says_who_did_what(data, tmp_path):
    seen = []
    s = infer_dataset(data["files"], "humanoid", config=CFG, out=tmp_path / "out", cluster=CPU, outputs=NO_FILES,
                      progress=seen.append)
    assert s.ok and len(s.done) == len(data["files"]) and not s.skipped and s.passes == 1
    _assert_equal_to_plain(data, tmp_path / "out")
    assert (tmp_path / "out" / "warpose-run.json").is_file()
    assert [r.input.label for r in s.items] == list(map(str, data["files"]))  # one JobResult an input, in order
    assert all(r.result.fitness is not None and r.worker and r.tries == 1 for r in s.done)
    # the progress bar: items done, items per second, per-worker throughput; the table at the end
    assert seen[-1].finished == seen[-1].total == len(data["files"]) and seen[-1].rate > 0
    assert "items/s" in seen[-1].line() and sum(seen[-1].workers.values()) == len(data["files"])
    assert sum(w.items for w in s.workers) == len(data["files"]) and all(w.busy > 0 for w in s.workers)
    table = s.table()
    assert "items/s" in table and all(w.worker in table for w in s.workers)
    # a rerun skips every finished input, without searching
    again = infer_dataset(data["files"], "humanoid", config=CFG, out=tmp_path / "out", cluster=CPU, outputs=NO_FILES)
    assert len(again.skipped) == len(data["files"]) and not again.done and not again.workers
    # a result file cut part-way (a killed writer, a full disk) is no finished result: redone, with a word
    cut = sorted((tmp_path / "out").glob("*_result.json"))[0]
    cut.write_text(cut.read_text()[:200])
    said = []
    third = infer_dataset(data["files"], "humanoid", config=CFG, out=tmp_path / "out", cluster=CPU, outputs=NO_FILES,
                          log=said.append)
    assert [r.input.name + "_result.json" for r in third.done] == [cut.name]
    assert len(third.skipped) == len(data["files"]) - 1
    assert any(cut.name in m and "redone" in m for m in said), said
    _assert_equal_to_plain(data, tmp_path / "out")


def test_results_without_an_output_folder_come_back_in_the_summary(data):
    s = infer_dataset(data["files"][:2], "humanoid", config=CFG, cluster=CPU, outputs=NO_FILES)
    want = _results(data["plain"])
    for r in s.items:
        _same(r.result.to_dict(), want[f"{r.input.name}_result.json"], varies=("seconds",))


class FailsOnce(SearchWorker):
    """Raises (or dies) on its second batch, once in the whole job (a marker file says so);
    notes every result it writes in a log, to count writes."""

    def work(self, rows):
        marker = Path(os.environ["WARPOSE_TEST_MARKER"])
        if self.calls == 2 and not marker.exists():
            marker.write_text(str(os.getpid()))
            if os.environ.get("WARPOSE_TEST_MODE") == "exit":
                os._exit(1)  # the worker dies mid-job (as ray.kill or a segfault)
            raise RuntimeError("simulated worker failure")
        return super().work(rows)

    def write(self, jr, tmp):
        with open(os.environ["WARPOSE_TEST_WRITES"], "a") as f:
            f.write(jr.input.name + "\n")
        return super().write(jr, tmp)


@pytest.mark.parametrize("mode", ["raise", "exit"])
def test_a_worker_that_raises_or_dies_mid_job_has_its_batch_run_again(data, tmp_path, monkeypatch, mode):
    marker, writes = tmp_path / "marker", tmp_path / "writes.txt"
    monkeypatch.setenv("WARPOSE_TEST_MARKER", str(marker))
    monkeypatch.setenv("WARPOSE_TEST_WRITES", str(writes))
    monkeypatch.setenv("WARPOSE_TEST_MODE", mode)
    ray.shutdown()  # the workers read the variables from a fresh instance
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        s = infer_dataset(data["files"], "humanoid", config=CFG, out=tmp_path / "out", cluster=CPU,
                          outputs=NO_FILES, worker_cls=FailsOnce)
    finally:
        for k in ("WARPOSE_TEST_MARKER", "WARPOSE_TEST_WRITES", "WARPOSE_TEST_MODE"):
            monkeypatch.delenv(k)
        ray.shutdown()
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    assert marker.exists(), "the worker never failed: the test tested nothing"
    assert s.ok, s.text()
    assert len(s.done) == len(data["files"])
    names = writes.read_text().split()
    assert sorted(names) == sorted(r.input.name for r in s.items), "every item written once"
    _assert_equal_to_plain(data, tmp_path / "out")


class FailsOn0002(SearchWorker):
    """A bug that strikes one input every time."""

    def work(self, rows):
        if any(r.get("name") == "0002_cloud" for r in rows):
            raise ValueError("a bug that strikes 0002 every time")
        return super().work(rows)


def test_bad_inputs_and_a_batch_failing_every_try_are_reported_with_why_and_the_rest_finish(data, tmp_path):
    bad = tmp_path / "broken.ply"
    bad.write_text("ply\nthis is no point cloud\n")
    twin = tmp_path / "twin" / data["files"][0].name  # the same output name as an input before it
    twin.parent.mkdir()
    twin.write_bytes(data["files"][0].read_bytes())
    inputs = [*map(str, data["files"]), str(bad), str(tmp_path / "missing.ply"), str(tmp_path / "none-*.ply"),
              str(twin)]
    s = infer_dataset(inputs, "humanoid", config=CFG, out=tmp_path / "out", outputs=NO_FILES,
                      worker_cls=FailsOn0002, cluster=Cluster(device="cpu", retries=1))
    why = dict(s.failures())
    assert set(why) == {str(bad), str(tmp_path / "missing.ply"), str(tmp_path / "none-*.ply"),
                        str(data["files"][2]), str(twin)}, s.text()
    assert "would be named 0000_cloud" in why[str(twin)]
    assert "broken.ply" in why[str(bad)]
    assert "file not found" in why[str(tmp_path / "missing.ply")]
    assert "matches no file" in why[str(tmp_path / "none-*.ply")]
    assert "every try" in why[str(data["files"][2])] and "a bug that strikes 0002" in why[str(data["files"][2])]
    assert s.passes == 2  # retries=1: one more pass, no more
    assert all(line in s.text() for line in why.values())
    want = _results(data["plain"])
    got = _results(tmp_path / "out")
    assert sorted(got) == sorted(k for k in want if not k.startswith("0002"))
    for k in got:
        _same(got[k], want[k], varies=("seconds",))


class Interrupt(Exception):
    pass


def test_resume_after_an_interrupted_job(data, tmp_path):
    out = tmp_path / "out"

    def stop_after_two(p):
        if p.done >= 2:
            raise Interrupt  # as Ctrl-C in the middle of the job

    with pytest.raises(Interrupt):
        infer_dataset(data["files"], "humanoid", config=CFG, out=out, cluster=CPU, outputs=NO_FILES,
                      progress=stop_after_two)
    finished = set(_results(out))
    assert 2 <= len(finished) < len(data["files"])
    stamps = {n: (out / n).stat().st_mtime_ns for n in finished}
    s = infer_dataset(data["files"], "humanoid", config=CFG, out=out, cluster=CPU, outputs=NO_FILES)
    assert s.ok
    skipped = {f"{r.input.name}_result.json" for r in s.skipped}
    assert finished <= skipped | {f"{r.input.name}_result.json" for r in s.done}
    assert len(skipped) >= 2 and len(s.done) + len(s.skipped) == len(data["files"])
    for n in skipped & finished:
        assert (out / n).stat().st_mtime_ns == stamps[n], f"{n} was written again"
    _assert_equal_to_plain(data, out)


def test_output_to_a_file_uri(data, tmp_path):
    s = infer_dataset(data["files"][:3], "humanoid", config=CFG, out=f"file://{tmp_path}/uri-out", cluster=CPU,
                      outputs=NO_FILES)
    assert s.ok and all(r.result_path.startswith(str(tmp_path / "uri-out")) for r in s.done)
    want = _results(data["plain"])
    got = _results(tmp_path / "uri-out")
    assert len(got) == 3 and all(got[k] == {**want[k], "seconds": got[k]["seconds"]} for k in got)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def s3():
    pytest.importorskip("s3fs")
    boto3 = pytest.importorskip("boto3")
    server_mod = pytest.importorskip("moto.server")
    port = _free_port()
    server = server_mod.ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    try:
        url = f"http://127.0.0.1:{port}"
        client = boto3.client("s3", endpoint_url=url, aws_access_key_id="testing", aws_secret_access_key="testing",
                              region_name="us-east-1")
        client.create_bucket(Bucket="warpose")
        opts = {"key": "testing", "secret": "testing", "client_kwargs": {"endpoint_url": url, "region_name": "us-east-1"}}
        yield {"client": client, "options": opts, "url": url}
    finally:
        server.stop()


def _s3_results(client, prefix: str) -> dict:
    keys = [o["Key"] for o in client.list_objects_v2(Bucket="warpose", Prefix=prefix).get("Contents", [])]
    return {k.rsplit("/", 1)[1]: json.loads(client.get_object(Bucket="warpose", Key=k)["Body"].read())
            for k in keys if k.endswith("_result.json")}, keys


def test_output_to_s3_and_inputs_from_s3(data, s3, tmp_path):
    files = data["files"][:3]
    s = infer_dataset(files, "humanoid", config=CFG, out="s3://warpose/run1", cluster=CPU,
                      outputs=Outputs(picture=False, usd=False, cloud=True), storage_options=s3["options"])
    assert s.ok and len(s.done) == 3
    got, keys = _s3_results(s3["client"], "run1/")
    assert "run1/warpose-run.json" in keys and not any(".tmp" in k or "probe" in k for k in keys)
    want = _results(data["plain"])
    assert sorted(got) == sorted(f.stem + "_result.json" for f in files)
    for k in got:
        _same(got[k], want[k])
        assert got[k]["source"] == f"s3://warpose/run1/{k[:-len('_result.json')]}_cloud.ply"  # the uploaded cloud
    # a rerun lists the bucket once and skips everything
    again = infer_dataset(files, "humanoid", config=CFG, out="s3://warpose/run1", cluster=CPU,
                          outputs=Outputs(picture=False, usd=False, cloud=True), storage_options=s3["options"])
    assert len(again.skipped) == 3 and not again.done
    # inputs read from the bucket (the depth PNG with its intrinsics.json beside it)
    for f in [files[0], data["files"][5], data["files"][5].parent / "intrinsics.json"]:
        s3["client"].upload_file(str(f), "warpose", f"in/{f.name}")
    s = infer_dataset("s3://warpose/in/", "humanoid", config=CFG, out=tmp_path / "from-s3", cluster=CPU,
                      outputs=NO_FILES, storage_options=s3["options"])
    assert s.ok and len(s.done) == 2, s.text()
    got = _results(tmp_path / "from-s3")
    for k in got:
        _same(got[k], want[k], varies=VARIES + ("intrinsics",))
        assert got[k]["source"].startswith("s3://warpose/in/")
        if "intrinsics" in want[k]:
            assert {**got[k]["intrinsics"], "from": None} == {**want[k]["intrinsics"], "from": None}
    assert got["0005_depth_result.json"]["intrinsics"]["from"] == "s3://warpose/in/intrinsics.json"


def test_a_users_ray_dataset(data, tmp_path):
    ds = ray.data.from_items([{"path": str(f)} for f in data["files"][:2]])
    s = infer_dataset(ds, "humanoid", config=CFG, out=tmp_path / "out", cluster=CPU, outputs=NO_FILES)
    assert s.ok and len(s.done) == 2
    want, got = _results(data["plain"]), _results(tmp_path / "out")
    assert sorted(got) == sorted(f.stem + "_result.json" for f in data["files"][:2])
    for k in got:
        _same(got[k], want[k], varies=("seconds",))


def test_a_dataset_of_file_contents_read_by_ray_data(data, tmp_path):
    """Rows of ``read_binary_files`` (the file's bytes and its path), read in Ray tasks beside
    the workers: the depth PNG finds the intrinsics.json beside its path."""
    files = [data["files"][1], data["files"][5]]
    ds = ray.data.read_binary_files([str(f) for f in files], include_paths=True)
    s = infer_dataset(ds, "humanoid", config=CFG, out=tmp_path / "out", cluster=CPU, outputs=NO_FILES)
    assert s.ok and len(s.done) == 2, s.text()
    want, got = _results(data["plain"]), _results(tmp_path / "out")
    assert sorted(got) == sorted(f.stem + "_result.json" for f in files)
    for k in got:
        _same(got[k], want[k], varies=("seconds",))


def test_the_command_line(data, tmp_path, capsys):
    files = list(map(str, data["files"][:2]))
    flags = [f for f in FLAGS if f != "--quiet"]
    assert cli.main(["infer", "--ray", *files, "--out", str(tmp_path / "out"), *flags]) == 0
    captured = capsys.readouterr()
    assert "items/s" in captured.err and "worker" in captured.err and "2 done" in captured.err
    assert all(f"{f}: fitness" in captured.out for f in files)
    got, want = _results(tmp_path / "out"), _results(data["plain"])
    assert all(got[k] == {**want[k], "seconds": got[k]["seconds"]} for k in got) and len(got) == 2
    # a missing input among others: exit 1, named; alone: exit 2, one line
    assert cli.main(["infer", files[0], str(tmp_path / "gone.ply"), "--ray", "--out", str(tmp_path / "o2"),
                     *FLAGS, "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert [f["input"] for f in report["failed"]] == [str(tmp_path / "gone.ply")] and report["workers"]
    # the plain run's lines (one reporting code for both paths), and the worker that searched it
    assert [sorted(r) for r in report["results"]] == [sorted(["input", "result", "outputs", "fitness", "evals", "points",
                                                             "seconds", "worker"])]
    assert report["results"][0]["input"] == files[0] and report["results"][0]["worker"]


def test_addresses_and_options_are_checked_before_any_work(tmp_path, capsys):
    with pytest.raises(OptionError, match="give 0 or more"):
        Cluster(device="cpu", retries=-1).check()
    assert Cluster(retries=0).check().retries == 0
    assert parse_address(None) is None and parse_address("local") is None
    assert parse_address("auto") == "auto" and parse_address("ray://head:10001") == "ray://head:10001"
    with pytest.raises(OptionError, match="HOST:PORT"):
        parse_address("not an address")
    assert cli.main(["infer", "x.ply", "--out", "s3://bucket/run", "--quiet"]) == 2
    assert "needs --ray" in capsys.readouterr().err
    assert cli.main(["infer", "x.ply", "--workers", "2", "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "--workers is an option of --ray" in capsys.readouterr().err
    assert cli.main(["infer", "--ray", "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "required: inputs" in capsys.readouterr().err
    assert Location.of("file:///tmp/x").local == Path("/tmp/x") and Location.of("s3://b/p/").uri == "s3://b/p"


def test_track_over_ray_equals_the_plain_track(tmp_path, capsys):
    """Two tiny synthetic recordings through ``warpose track --ray`` (one a worker) give the lines
    of the plain ``warpose track`` of both (the wall-clock fields aside), in the same folders."""
    from warpose.camera import Intrinsics
    from warpose.synth_sequence import SequenceSpec, write_sequence
    from warpose.track import read_track

    small = Intrinsics.from_fov(160, 120, 57.0, 48.0)
    recs = []
    for k in range(2):
        recs.append(tmp_path / f"rec{k}")
        write_sequence("spider", SequenceSpec(frames=4, key_every=10, motion=0.2, turn=0.3, wander=0.08), recs[-1],
                       seed=10 + k, intrinsics=small)
    flags = ["--skeleton", "spider", "--population", "32", "--budget", "2e5", "--full-budget", "1e6", "--clean", "off",
             "--device", "cpu", "--no-video", "--no-usd", "--no-plot", "--quiet"]
    assert cli.main(["track", *map(str, recs), "--out", str(tmp_path / "plain"), *flags]) == 0
    capsys.readouterr()
    assert cli.main(["track", *map(str, recs), "--ray", "--out", str(tmp_path / "ray"), *flags, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert len(report["recordings"]) == 2 and not report["failed"] and report["workers"]

    def stable(row):
        """A line without its wall-clock fields and ``track.recording``, the recording's place
        among those one process tracks (0 and 1 in the plain run; --ray tracks each alone)."""
        row = dict(row, track=dict(row["track"]))
        row.pop("seconds")
        row["track"].pop("seconds")
        row["track"].pop("recording")
        return row

    for k in range(2):
        plain = read_track(tmp_path / "plain" / f"rec{k}" / "track.jsonl")
        ray_rows = read_track(tmp_path / "ray" / f"rec{k}" / "track.jsonl")
        assert len(plain) == 4 and [stable(r) for r in ray_rows] == [stable(r) for r in plain]
    # a missing recording among others fails alone, named
    assert cli.main(["track", str(recs[0]), str(tmp_path / "gone"), "--ray", "--out", str(tmp_path / "r2"),
                     *flags, "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert [f["input"] for f in report["failed"]] == [str(tmp_path / "gone")]
    assert "recording not found" in report["failed"][0]["error"] and len(report["recordings"]) == 1
    assert read_track(tmp_path / "r2" / "rec0" / "track.jsonl")
