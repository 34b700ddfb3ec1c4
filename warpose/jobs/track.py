"""The track job: recordings tracked into folders on disk, resumable (``warpose track``).

:func:`run_track` is the job behind ``warpose track`` (and, with ``--ray``, each worker's):
recordings in (:mod:`warpose.sequence`), each frame prepared as ``warpose infer`` prepares a
depth image (:func:`warpose.clean.prepare_cloud`), tracked by :class:`warpose.track.Tracker`
(the recordings along its batch axis), and per recording a folder of outputs
(:func:`recording_folders`):

    track.jsonl      one result per line (an InferResult's JSON with a "track" record:
                     frame, time, mode start|track|reinit, lost, fitness of the tracked
                     search, reference, threshold, suspect, probe_fitness, evidence,
                     reinit_reason, seconds), appended and flushed as frames finish
    track-state.npz  the carried population after the last finished frame (for a resume)
    track-run.json   the settings the lines were made with (a resume must match them)
    track.usda       one SkelAnimation with a time sample per frame at the recording's rate,
                     the capsules and the cloud per frame as time-sampled Points
    track.mp4        the depth with the projected skeleton, one video frame per frame
    track.png        fitness and seconds per frame over the recording

A killed run is resumed by running the same command again: the finished lines are kept, the
state file gives the next frame its population, and the run ends with the lines an
uninterrupted run writes (the timing fields aside).

The run record (``track-run.json``) is :mod:`warpose.jobs.manifest`'s (``write_record``,
``read_settings``, ``setting_differences``); the folder is held by
:func:`warpose.jobs.lock.output_lock` while the job writes in it.
"""

from __future__ import annotations

import hashlib
import io as _io
import json
import math
import os
import time
import zipfile
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..clean import prepare_cloud
from ..errors import InputError, OptionError
from ..extras import require
from ..io import check_output_folder, write_atomic
from ..plot import track_plot
from ..result import InferResult, read_track
from ..sequence import Recording, open_recording, recording_name
from ..skeleton import Skeleton, load_skeleton
from ..track import FrameResult, Tracker, TrackState
from ..track_config import TrackConfig
from ..usd import export_usd
from ..video import write_track_video
from .lock import output_lock
from .manifest import read_settings, setting_differences, write_record

__all__ = ["run_track", "recording_folders", "save_state", "load_state", "STATE_FORMAT", "RUN_FORMAT", "USD_POINTS"]

STATE_FORMAT = "warpose-track-state/1"
RUN_FORMAT = "warpose-track-run/1"

#: Most cloud points per frame in track.usda by default (``run_track(usd_points=...)``, ``--usd-points``).
USD_POINTS = 4096


def _state_arrays(s: TrackState) -> dict:
    return {"frame": np.int64(s.frame), "population": s.population, "age": s.age, "best": s.best,
            "window": np.asarray(s.window, dtype=np.float64), "centroid": s.centroid,
            "anchor": np.float64(np.nan if s.anchor is None else s.anchor), "evidence": np.int64(s.evidence),
            "good": s.best if s.good is None else s.good,
            "good_centroid": s.centroid if s.good_centroid is None else s.good_centroid}


def save_state(path: Path, state: TrackState, last_line: str, settings_hash: str) -> None:
    """The tracker's state after frame ``state.frame - 1`` and that frame's line, atomically."""


    buf = _io.BytesIO()
    np.savez(buf, format=np.array(STATE_FORMAT), settings=np.array(settings_hash), last_line=np.array(last_line),
             **_state_arrays(state))
    write_atomic(path, buf.getvalue())


def load_state(path: Path) -> tuple[TrackState, str, str]:
    """(state, last line, settings hash) of a state file.

    Raises:
        InputError: not a tracker state file.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["format"]) != STATE_FORMAT:
                raise ValueError("not a warpose tracker state")
            st = TrackState(frame=int(z["frame"]), population=z["population"].astype(np.float64),
                            age=z["age"].astype(np.int64), best=z["best"].astype(np.float64),
                            window=[float(x) for x in z["window"]], centroid=z["centroid"].astype(np.float64),
                            anchor=None if np.isnan(float(z["anchor"])) else float(z["anchor"]),
                            evidence=int(z["evidence"]), good=z["good"].astype(np.float64),
                            good_centroid=z["good_centroid"].astype(np.float64))
            return st, str(z["last_line"]), str(z["settings"])
    except (OSError, ValueError, KeyError, EOFError, TypeError, IndexError, zipfile.BadZipFile) as e:
        # a cut or corrupt file (BadZipFile): refused, not guessed at; the lines stay as they are
        raise InputError(f"{path}: cannot read the tracker state ({type(e).__name__}: {e}); --force to start the "
                         "track over") from None


class _Output:
    """The files of one recording's track (see the module docstring) and its resume."""

    def __init__(self, folder: Path, settings: dict, *, force: bool):
        self.folder = Path(folder)
        self.jsonl = self.folder / "track.jsonl"
        self.state_path = self.folder / "track-state.npz"
        self.run_path = self.folder / "track-run.json"
        self.settings = settings
        self.hash = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()
        self.force = force
        self.lines: list[str] = []

    def resume(self) -> TrackState | None:
        """The state to continue from (None: start at frame 0); trims a cut-off last line."""

        self.folder.mkdir(parents=True, exist_ok=True)
        if self.force or not self.run_path.is_file():
            for p in (self.jsonl, self.state_path):
                if p.exists():
                    p.unlink()
            write_record(self.run_path, RUN_FORMAT, self.settings, hash=self.hash)
            return None
        try:
            old = read_settings(self.run_path, "track record", RUN_FORMAT)
        except InputError as e:
            raise InputError(f"{e}; --force to start over") from None
        diffs = setting_differences(old, self.settings)
        if diffs:
            rec_old = old.get("recording")
            was = rec_old.get("source") if isinstance(rec_old, dict) else None
            if was != self.settings["recording"]["source"]:
                raise OptionError(f"{self.folder} holds the track of another recording ({was}); use another --out, "
                                  "or --force to replace it")
            raise OptionError(f"{self.folder} holds a track of other settings ({'; '.join(diffs)}); use another "
                              "--out, the same settings, or --force to start the track over")
        raw = []
        if self.jsonl.exists():
            read_track(self.jsonl)  # every complete line must be a tracked frame
            text = self.jsonl.read_text()
            raw = [x for x in text.split("\n")[:-1] if x.strip()]  # the last piece: "" or a line cut off part-way
            if not text.endswith("\n") and text:

                write_atomic(self.jsonl, "".join(x + "\n" for x in raw))  # drop the cut-off line
        self.lines = raw
        if not self.state_path.is_file():
            if raw:
                raise InputError(f"{self.jsonl}: {len(raw)} frames but no {self.state_path.name} to continue from; "
                                 "--force to start the track over")
            return None
        st, last, h = load_state(self.state_path)
        if h != self.hash:
            raise InputError(f"{self.state_path}: state of other settings; --force to start the track over")
        if st.frame == len(raw) + 1:  # killed between the state and its line: the line is in the state
            self.append(last)
        elif st.frame != len(raw):
            raise InputError(f"{self.folder}: {len(raw)} lines in {self.jsonl.name} but the state is after frame "
                             f"{st.frame - 1}; --force to start the track over")
        return st

    def append(self, line: str) -> None:
        with open(self.jsonl, "a") as f:
            f.write(line + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.lines.append(line)

    def finish_frame(self, fr: FrameResult, state: TrackState) -> None:
        line = fr.line()
        save_state(self.state_path, state, line, self.hash)  # first: a kill after it still has the line
        self.append(line)


def _settings(rec, skel: Skeleton, cfg: TrackConfig, clean_cfg, dev, frames: int | None) -> dict:
    sdef = json.dumps(skel.to_dict(), sort_keys=True)
    return {"recording": rec.describe(), "skeleton": skel.name,
            "skeleton_sha256": hashlib.sha256(sdef.encode()).hexdigest(), "track": cfg.to_dict(),
            "clean": asdict(clean_cfg) if clean_cfg is not None else None,
            "device": "cuda" if getattr(dev, "is_cuda", False) else "cpu", "frames": frames}


def run_track(inputs: list, out, skeleton="humanoid", config: TrackConfig | None = None, *, device=None,
              clean_config=None, intrinsics=None, depth_scale=None, fps=None, frames: int | None = None,
              force: bool = False, usd: bool = True, video: bool = True, plot: bool = True, usd_points: int = USD_POINTS,
              progress=None, log=None, search_progress=None) -> list[dict]:
    """Track recordings into output folders (``warpose track``; see the module docstring).

    Args:
        inputs: recordings (anything :func:`~warpose.sequence.open_recording` opens).
        out: the output folder; with several recordings one sub-folder per recording (its name).
        skeleton, config, device: as for :class:`Tracker` (budgets left at None: the device's).
        clean_config: a :class:`~warpose.clean.CleanConfig` for each frame's cloud, or None.
        intrinsics, depth_scale, fps: as for :func:`~warpose.sequence.open_recording`.
        frames: track only the first ``frames`` frames of each recording.
        force: start over, discarding what the folders hold.
        usd, video, plot: write ``track.usda``, ``track.mp4`` (needs the video extra), ``track.png``.
        usd_points: most points of each frame's cloud in the USD file (0: all).
        progress: callable(done, total, frames_per_second) after every step.
        log: callable(message) for notes (and the output phases: the USD, the video).
        search_progress: callable(label, evals, budget) during a full search (:class:`Tracker`'s
            ``progress``): the first frame's too.

    Returns:
        One summary dict per recording (folder, frames, outputs, mean fitness, re-inits, fps).
    """

    cfg = (config or TrackConfig()).validate()
    skel = load_skeleton(skeleton)
    if frames is not None and not (isinstance(frames, int) and frames >= 1):
        raise OptionError(f"frames must be an integer >= 1, got {frames!r}")
    if not (isinstance(usd_points, int) and usd_points >= 0):
        raise OptionError(f"usd_points must be an integer >= 0, got {usd_points!r}")
    if video:

        require("video", "the track video (track.mp4; --no-video to go without)")
    recs = [open_recording(x, intrinsics=intrinsics, depth_scale=depth_scale, fps=fps) for x in inputs]
    out = Path(out)
    check_output_folder(out)
    with output_lock(out):  # one run writes in a folder at a time (jobs.lock)
        folders = recording_folders(recs, out)
        tracker = Tracker(skel, cfg, device=device, recordings=len(recs), progress=search_progress)
        dev = tracker.device
        if log:
            log(f"budgets on {'the GPU' if dev.is_cuda else 'the CPU'}: {tracker.config.full_budget:.3g} "
                f"evaluations for a full search (the first frame), {tracker.config.budget:.3g} a tracked frame")
        outs, states = [], []
        for rec, folder in zip(recs, folders):
            o = _Output(folder, {**_settings(rec, tracker.skeleton, tracker.config, clean_config, dev, frames),
                                 "usd_points": usd_points}, force=force)  # it changes track.usda: a resume must match
            st = o.resume()
            outs.append(o)
            states.append(st if st is not None else TrackState())
        tracker.states = states
        totals = [min(r.n_frames, frames) if frames else r.n_frames for r in recs]
        if log:
            for o, st, n in zip(outs, states, totals):
                if st.frame:
                    log(f"{o.folder}: resuming at frame {st.frame} of {n}")
        clouds: list[dict] = [dict() for _ in recs]  # frame -> cloud for the USD, of this run's frames
        its = [iter(r.frames(start=st.frame)) for r, st in zip(recs, states)]
        t_start, done_total = time.perf_counter(), sum(s.frame for s in states)
        grand = sum(totals)
        step_frames = 0
        while True:
            batch, who, times, names_ = [], [], [], []
            for r, (rec, st) in enumerate(zip(recs, states)):
                if st.frame >= totals[r]:
                    continue
                fr = next(its[r])
                batch.append(prepare_cloud(fr.depth, rec.intrinsics, clean_config, source=fr.name))
                who.append(r)
                times.append(fr.time)
                names_.append(fr.name)
            if not batch:
                break
            res = tracker.step(batch, recordings=who, times=times, sources=names_)
            for fr in res:
                outs[fr.recording].finish_frame(fr, tracker.states[fr.recording])
                clouds[fr.recording][fr.frame] = _subsample(fr.points, usd_points)
            step_frames += len(res)
            done_total += len(res)
            if progress is not None:
                el = time.perf_counter() - t_start
                progress(done_total, grand, step_frames / el if el > 0 else 0.0)
        summaries = []
        for r, (rec, o) in enumerate(zip(recs, outs)):
            summaries.append(_finish(rec, o, clouds[r], totals[r], tracker.skeleton, clean_config, usd=usd, video=video,
                                     plot=plot, usd_points=usd_points, log=log, redo=bool(clouds[r])))
        el = time.perf_counter() - t_start
        for s in summaries:
            s["frames_per_second"] = step_frames / el if step_frames and el > 0 else None
            s["frames_this_run"] = step_frames
        return summaries


def recording_folders(inputs: list, out) -> list[Path]:
    """The output folder of each recording (``warpose track``, with or without ``--ray``):
    ``out`` itself for one recording, else ``out/NAME``, NAME the recording's
    :func:`~warpose.sequence.recording_name` (its resolved path's last component, one safe path
    component: never ``..``, ``.``, empty, a ``/`` or a control character). A NAME several
    recordings share becomes ``NAME_1``, ``NAME_2``, ... in input order, skipping any name that
    another recording has as its own (``p/x``, ``q/x``, ``x_1`` give ``x_2``, ``x_3``, ``x_1``),
    names compared without case: collision-free, and the same for the same inputs.

    Args:
        inputs: the recordings: paths or patterns, :class:`~warpose.sequence.Recording` objects or arrays.
        out: the output folder.

    Raises:
        InputError: a folder would lie outside ``out`` (a link there leading elsewhere).
    """
    out = Path(out)
    if len(inputs) == 1:
        return [out]
    names = [recording_name(x.source, x.kind) if isinstance(x, Recording) else
             "array" if isinstance(x, np.ndarray) else recording_name(x) for x in inputs]
    count: dict = {}
    for n in names:
        count[n.lower()] = count.get(n.lower(), 0) + 1
    taken = {n.lower() for n in names if count[n.lower()] == 1}
    final, k = [], {}
    for n in names:
        if count[n.lower()] > 1:
            while True:
                k[n.lower()] = k.get(n.lower(), 0) + 1
                cand = f"{n}_{k[n.lower()]}"
                if cand.lower() not in taken:
                    break
            taken.add(cand.lower())
            n = cand
        final.append(n)
    base = Path(os.path.normpath(os.path.abspath(out)))
    folders = []
    for n in final:
        folder = out / n
        assert n not in ("", ".", "..") and "/" not in n and os.sep not in n, n  # recording_name's promise
        assert Path(os.path.normpath(os.path.abspath(folder))).parent == base, folder
        if not folder.resolve().is_relative_to(out.resolve()):
            raise InputError(f"{folder}: leads outside the output folder {out} (a link?); remove it or use another --out")
        folders.append(folder)
    return folders


def _subsample(points: np.ndarray, n: int) -> np.ndarray:
    """At most n points (every k-th, so the same cloud gives the same subset); n = 0: all."""
    p = np.asarray(points)
    if n == 0 or len(p) <= n:
        return p
    return p[:: int(math.ceil(len(p) / n))][:n]


def _finish(rec, o: _Output, clouds: dict, total: int, skel: Skeleton, clean_config, *, usd, video, plot, usd_points,
            log, redo: bool = True) -> dict:
    """The track's USD, video and plot from its lines (frames of an earlier run re-read and
    cleaned for the USD's cloud). Without ``redo`` (this run tracked no frame of it) an output
    already there is kept."""

    rows = [json.loads(x) for x in o.lines]
    results = [InferResult.from_dict(d, source=f"{o.jsonl}:{i + 1}") for i, d in enumerate(rows)]
    outputs = [str(o.jsonl)]
    keep = {name: not redo and (o.folder / name).is_file() for name in ("track.usda", "track.mp4", "track.png")}
    usd, video, plot = usd and not keep["track.usda"], video and not keep["track.mp4"], plot and not keep["track.png"]
    outputs += [str(o.folder / name) for name, kept in keep.items() if kept]
    if usd and results:
        if log:
            again = sum(i not in clouds for i in range(len(results)))
            log(f"{o.folder}: writing track.usda ({len(results)} frames"
                + (f", {again} of an earlier run read and cleaned again)" if again else ")"))
        pts = []
        for i in range(len(results)):
            if i not in clouds:
                fr = rec.frame(i)
                clouds[i] = _subsample(prepare_cloud(fr.depth, rec.intrinsics, clean_config, source=fr.name), usd_points)
            pts.append(clouds[i])
        outputs.append(str(export_usd(results, o.folder / "track.usda", points=pts, fps=rec.fps)))
    if video and results:
        if log:
            log(f"{o.folder}: writing track.mp4 ({len(results)} frames)")

        outputs.append(str(write_track_video(o.folder / "track.mp4", rec, results, fps=rec.fps)))
    if plot and results:

        outputs.append(str(track_plot(o.folder / "track.png", rows, title=f"{rec.name}: {skel.name}")))
    modes = [d["track"]["mode"] for d in rows]
    fit = np.array([d["fitness"] for d in rows], dtype=np.float64)
    return {"folder": str(o.folder), "recording": rec.source, "frames": len(rows), "of": total, "outputs": outputs,
            "mean_fitness": float(fit.mean()) if len(fit) else None, "reinits": modes.count("reinit"),
            "reinit_frames": [d["track"]["frame"] for d in rows if d["track"]["mode"] == "reinit"]}
