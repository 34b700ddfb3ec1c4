"""warpose.jobs.run_inputs, the one pipeline behind infer, demo, paper and the examples: resume,
batching, the failure policy, output order, the files of a result, the run record."""

from __future__ import annotations

import json

import numpy as np
import pytest

from warpose import jobs as wjobs
from warpose import memory
from warpose.device import resolve_device
from warpose.errors import OptionError
from warpose.io import write_point_cloud
from warpose.jobs import Input, LoadOptions, Outputs, run_inputs, run_settings, with_config
from warpose.result import InferResult
from warpose.search import SearchConfig
from warpose.skeleton import load_skeleton
from warpose.synth import surface_points

SKEL = load_skeleton("spider")
CFG = with_config(budget=2e5, population=16, seed=3)
QUIET = Outputs(picture=False, usd=False)


def _cloud(seed: int, n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, 3), true joints) of a random spider pose 0.7 m in front of the camera."""
    rng = np.random.default_rng(seed)
    g = SKEL.random_genomes(rng, 1)[0]
    g[0:3] = [0.0, 0.7, 0.0]
    pose = SKEL.pose(g)
    return surface_points(pose, n, rng), pose.joints()


def _run(inputs, out=None, **kw):
    kw.setdefault("device", "cpu")
    kw.setdefault("outputs", QUIET)
    return list(run_inputs(inputs, SKEL, CFG, out, **kw))


def test_in_memory_inputs_give_results_in_order_without_writing_anything(tmp_path):
    clouds = [_cloud(s) for s in range(3)]
    got = _run([Input.cloud(f"c{i}", p, truth=t) for i, (p, t) in enumerate(clouds)], batch_size=2)
    assert [j.input.name for j in got] == ["c0", "c1", "c2"] and all(j.status == "done" for j in got)
    assert [j.batch for j in got] == [0, 0, 1]  # two images searched at once, then one
    for j, (p, t) in zip(got, clouds):
        assert j.result.n_points == len(p) and j.result.source is None and j.outputs == {}
        assert j.joint_error == pytest.approx(np.mean(np.linalg.norm(j.result.joint_positions - t, axis=1)))
        assert j.title == f"{j.input.name}: joint error {j.joint_error:.3f} m"
    alone = _run([Input.cloud("c1", clouds[1][0])], batch_size=1)[0]  # results do not depend on the batch
    np.testing.assert_array_equal(alone.result.genome, got[1].result.genome)


def test_a_failing_input_is_reported_and_the_others_go_on(tmp_path):
    p, _ = _cloud(0)
    write_point_cloud(tmp_path / "a.ply", p)
    (tmp_path / "b.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 9\nproperty float x\nend_header\n")
    write_point_cloud(tmp_path / "c.npy", p + [0.0, 0.1, 0.0])
    got = _run([tmp_path / "a.ply", tmp_path / "b.ply", tmp_path / "c.npy", Input("nothing*", error="matches no file")],
               tmp_path / "out", batch_size=2)
    status = {j.input.name: j.status for j in got}
    assert status == {"nothing*": "failed", "a": "done", "b": "failed", "c": "done"}
    bad = next(j for j in got if j.input.name == "b")
    assert str(tmp_path / "b.ply") in bad.error and "\n" not in bad.error
    assert got[0].input.name == "nothing*" and got[0].error == "nothing*: matches no file"
    assert (tmp_path / "out" / "a_result.json").is_file() and not (tmp_path / "out" / "b_result.json").exists()


def test_finished_inputs_are_skipped_first_and_force_redoes_them(tmp_path):
    clouds = [_cloud(s)[0] for s in range(3)]
    out = tmp_path / "out"
    first = _run([Input.cloud("x1", clouds[1])], out)
    stamp = (out / "x1_result.json").stat().st_mtime_ns
    again = _run([Input.cloud(f"x{i}", c) for i, c in enumerate(clouds)], out)
    assert [(j.input.name, j.status) for j in again] == [("x1", "skipped"), ("x0", "done"), ("x2", "done")]
    assert again[0].result_path == out / "x1_result.json" and (out / "x1_result.json").stat().st_mtime_ns == stamp
    redo = _run([Input.cloud("x1", clouds[1])], out, force=True)
    assert redo[0].status == "done" and (out / "x1_result.json").stat().st_mtime_ns != stamp
    np.testing.assert_array_equal(redo[0].result.genome, first[0].result.genome)
    # a resume rule that refuses the file found: the input is searched again
    assert _run([Input.cloud("x1", clouds[1])], out, resume=lambda path: False)[0].status == "done"


def test_an_image_too_large_for_the_device_fails_alone(monkeypatch):
    small, big = _cloud(0, 300)[0], _cloud(1, 4000)[0]
    need = memory.search_bytes(SKEL, CFG, 300, None)
    need_big = memory.search_bytes(SKEL, CFG, 4000, None)
    assert need_big > need
    monkeypatch.setattr(memory, "available_bytes", lambda device: int(0.5 * (need + need_big) / memory.FRACTION))
    got = _run([Input.cloud("small", small), Input.cloud("big", big), Input.cloud("small2", small)], batch_size=3)
    assert [(j.input.name, j.status) for j in got] == [("big", "failed"), ("small", "done"), ("small2", "done")]
    assert "big: 4000 points need" in got[0].error and "MiB of device memory" in got[0].error


def test_a_results_files_are_named_after_its_input_and_the_result_file_holds_what_the_job_knows(tmp_path):
    p, t = _cloud(5)
    out = tmp_path / "out"
    outputs = Outputs(picture=False, usd=False, cloud=True)
    (job,) = _run([Input.cloud("sub/frame", p, truth=t)], out, outputs=outputs)
    names = job.output_names(out, outputs)
    assert names == {"result": out / "sub" / "frame_result.json", "cloud": out / "sub" / "frame_cloud.ply"}
    assert job.outputs == names
    d = json.loads(names["result"].read_text())
    assert d == json.loads(json.dumps(job.result.to_dict()))  # an in-memory input adds no keys
    assert d["source"] == str(names["cloud"])  # the cloud written names the searched points
    back = InferResult.load(names["result"])
    np.testing.assert_array_equal(back.genome, job.result.genome)
    # a file input records how it was read and cleaned
    write_point_cloud(tmp_path / "f.xyz", p)
    (f,) = _run([Input.file(tmp_path / "f.xyz")], out)
    assert json.loads((out / "f_result.json").read_text())["clean_config"] is None
    assert f.result.source == str(tmp_path / "f.xyz")


def test_the_run_record_refuses_a_resume_with_other_settings_before_any_work(tmp_path):
    p, _ = _cloud(2)
    out = tmp_path / "out"
    load = LoadOptions()
    settings = run_settings(SKEL, CFG, resolve_device("cpu"), load)
    _run([Input.cloud("a", p)], out, settings=settings, load=load)
    assert json.loads((out / "warpose-run.json").read_text())["settings"] == json.loads(json.dumps(settings))
    other = run_settings(SKEL, with_config(CFG, seed=4), resolve_device("cpu"), load)
    with pytest.raises(OptionError, match="seed 3 there, 4 now"):
        _run([Input.cloud("b", p)], out, settings=other, load=load)
    assert not (out / "b_result.json").exists()
    notes = []
    done = _run([Input.cloud("b", p)], out, settings=other, load=load, force=True, log=notes.append)
    assert done[0].status == "done" and any("--force: redoing" in n for n in notes)


def test_one_stage_of_every_result_is_written_when_asked(tmp_path):
    pytest.importorskip("pxr")
    out = tmp_path / "out"
    notes = []
    _run([Input.cloud(f"f{i}", _cloud(i)[0]) for i in range(2)], out,
         outputs=Outputs(picture=False, usd=False, stage="poses.usda"), log=notes.append)
    assert (out / "poses.usda").is_file() and any("USD stage of 2 frame(s)" in n for n in notes)


def test_a_failed_search_keeps_its_error_and_names_the_input():
    p, _ = _cloud(7, 2000)
    budget = wjobs.minimum_budget(SKEL, CFG, len(p)) - 1  # enough for the smallest cloud, not for this one
    assert budget >= wjobs.minimum_budget(SKEL, CFG, CFG.predictor_size)
    (job,) = list(run_inputs([Input.cloud("tiny budget", p)], SKEL, with_config(CFG, budget=budget), None, device="cpu"))
    assert job.status == "failed" and isinstance(job.exception, OptionError)
    assert job.error.startswith("tiny budget: ") and str(job.exception) in job.error


def test_the_default_budget_is_the_devices_and_the_cpu_says_so():
    assert wjobs.default_budget("cpu") == wjobs.DEVICE_BUDGETS["cpu"]
    assert wjobs.default_budget("cuda:0") == wjobs.DEVICE_BUDGETS["cuda"] == SearchConfig().budget
    assert wjobs.default_budget(resolve_device("cpu")) == wjobs.DEVICE_BUDGETS["cpu"]
    note = wjobs.budget_note("cpu")
    assert note.startswith("CPU: searches at 1e8 evaluations an image") and "--budget 1e9" in note
    assert wjobs.budget_note("cuda") is None  # a GPU's default is the search's own: nothing to say


def test_the_default_population_is_the_searchs_on_both_and_the_note_names_only_the_budget():
    """Since 2026-12-25 (c) a job's population is the search's own on the CPU too: the CPU's note
    names its budget and not the population or the steps it shares with a GPU."""
    assert wjobs.default_population("cuda:0") == wjobs.DEVICE_POPULATIONS["cuda"] == SearchConfig().population == 64
    assert wjobs.default_population("cpu") == wjobs.DEVICE_POPULATIONS["cpu"] == 64
    both = wjobs.budget_note("cpu", budget=True, population=True, steps=True)
    assert both == "CPU: searches at 1e8 evaluations an image (the CPU's default); pass --budget 1e9 for the paper's budget"
    assert wjobs.budget_note("cpu", budget=False, population=True, steps=True) is None
    assert wjobs.budget_note("cuda", budget=True, population=True) is None


def test_a_cpu_population_or_steps_of_its_own_are_named_in_the_note(monkeypatch):
    """Where the CPU's population and steps differ from the search's, the note names them."""
    from warpose.jobs import budget as wbudget

    monkeypatch.setitem(wbudget.DEVICE_POPULATIONS, "cpu", 256)
    monkeypatch.setitem(wbudget.DEVICE_HILL_CLIMB_STEPS, "cpu", 16)
    assert wjobs.default_population("cpu") == 256 and wjobs.default_hill_climb_steps("cpu") == 16
    assert (wjobs.budget_note("cpu", budget=True, population=True, steps=True)
            == "CPU: searches at 1e8 evaluations an image with a population of 256 and 16 hill-climbing steps a generation "
               "(the CPU's defaults); pass --budget 1e9 for the paper's budget")
    assert wjobs.budget_note("cpu", budget=False, population=True) == "CPU: a population of 256 (the CPU's default)"
    assert wjobs.budget_note("cpu", budget=False, population=False, steps=True) == \
        "CPU: 16 hill-climbing steps a generation (the CPU's default)"
    assert wjobs.budget_note("cpu", budget=False, population=False) is None
    assert wjobs.budget_note("cuda", steps=True, population=True) is None


def test_the_default_hill_climb_steps_are_the_searchs_on_both():
    assert wjobs.default_hill_climb_steps("cuda:0") == wjobs.DEVICE_HILL_CLIMB_STEPS["cuda"] == SearchConfig().hill_climb_steps == 8
    assert wjobs.default_hill_climb_steps("cpu") == wjobs.DEVICE_HILL_CLIMB_STEPS["cpu"] == 8


def test_minimum_budget_is_where_the_search_starts_refusing():
    """The least the job layer computes is the search's own limit: at it the search runs one
    generation or more, one evaluation less it refuses; check_budget refuses the same."""
    import warpose

    points, _ = _cloud(2)
    cfg = with_config(population=16, seed=1)
    need = wjobs.minimum_budget(SKEL, cfg, len(points))
    assert need > 0
    res = warpose.infer(points, SKEL, budget=need, population=16, seed=1, device="cpu")
    assert res.generations >= 1 and res.evals <= need
    with pytest.raises(OptionError, match="is below the"):
        warpose.infer(points, SKEL, budget=need - 1, population=16, seed=1, device="cpu")
    wjobs.check_budget(SKEL, with_config(cfg, budget=need), len(points))
    with pytest.raises(OptionError, match=f"{len(points)} points"):
        wjobs.check_budget(SKEL, with_config(cfg, budget=need - 1), len(points))
    # with no cloud: the least of the smallest cloud a search takes (a predictor's points)
    floor = wjobs.minimum_budget(SKEL, cfg, cfg.predictor_size)
    assert floor < need
    with pytest.raises(OptionError, match="any search of spider"):
        wjobs.check_budget(SKEL, with_config(cfg, budget=floor - 1))
    wjobs.check_budget(SKEL, with_config(cfg, budget=floor))
    assert wjobs.minimum_budget(SKEL, with_config(cfg, variant="Static"), 300) == 0  # no search, no least


def test_a_budget_no_cloud_takes_is_refused_before_any_input_is_read_or_folder_made(tmp_path):
    missing = Input.file(tmp_path / "not-there.ply")
    with pytest.raises(OptionError, match="any search of spider"):
        next(run_inputs([missing], SKEL, with_config(CFG, budget=1e3), tmp_path / "out", device="cpu"))
    assert not (tmp_path / "out").exists()


def test_a_clean_up_that_leaves_nothing_names_the_input_file(tmp_path):
    """load_input cleans through clean_cloud(source=...): the refusal names the file first, the
    step after it, once (the message the tracker's frames get too, through clean.prepare_cloud)."""
    from warpose.clean import CleanConfig
    from warpose.errors import InputError
    from warpose.jobs import IntrinsicsFinder, load_input

    path = tmp_path / "far.npy"
    np.save(path, np.random.default_rng(0).uniform(-1, 1, size=(200, 3)) + [0.0, 10.0, 0.0])
    opts = LoadOptions(clean="on", clean_config=CleanConfig(max_range=5.0))
    with pytest.raises(InputError) as e:
        load_input(Input.file(path), opts, IntrinsicsFinder(None))
    assert str(e.value).startswith(f"{path}: points to clean: background removal left no points after step 'range'")
    assert str(e.value).count(str(path)) == 1
    keep_all = CleanConfig(max_range=20.0, voxel_size=0.0, outlier_neighbors=0, keep_largest_cluster=False,
                           remove_floor=False, remove_walls=False)
    kept = load_input(Input.file(path), LoadOptions(clean="on", clean_config=keep_all), IntrinsicsFinder(None))
    assert len(kept.points) == 200 and kept.clean_report["kept"] == 200
