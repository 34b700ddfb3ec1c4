"""``warpose track --ray``: recordings tracked over a Ray cluster, one recording a worker.

Each recording is one item of :func:`~warpose.distributed.job.map_items`: a
:class:`~warpose.distributed.worker.CallWorker` runs :func:`warpose.jobs.track.run_track` on it alone,
into the folder the plain ``warpose track`` gives it (:func:`warpose.jobs.track.recording_folders`,
one naming for both: the output folder itself for one recording, else a sub-folder named after
the recording). A recording tracks the same alone or among others (its frames' random streams
are its own), so the lines equal the plain run's; a rerun resumes each recording where its
folder stops, as ``warpose track`` does.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import OptionError
from ..extras import require
from ..io import check_output_folder
from ..jobs.track import recording_folders, run_track
from ..track_config import TrackConfig
from .cluster import Cluster
from .job import JobSummary, map_items
from .storage import is_uri, local_path

__all__ = ["track_recordings", "TrackOne", "recording_folders"]


@dataclass
class TrackOne:
    """``run_track`` of one (recording, folder) item on a worker's device (picklable)."""

    skeleton: object
    config: TrackConfig
    options: dict

    def __call__(self, item, device: str) -> dict:
        source, folder = item
        return run_track([source], folder, self.skeleton, self.config, device=device, **self.options)[0]


def track_recordings(inputs: list, out, skeleton="humanoid", config: TrackConfig | None = None, *,
                     cluster: Cluster | None = None, progress=None, log=None, **options) -> JobSummary:
    """Track every recording in its own worker (``warpose track --ray``).

    Args:
        inputs: recordings (folders, glob patterns, .bag or .npy files) as ``warpose track`` takes them.
        out: the output folder (a sub-folder a recording where there are several).
        skeleton, config: as :func:`warpose.jobs.track.run_track`'s.
        cluster, progress, log: as :func:`~warpose.distributed.infer_dataset`'s.
        options: the other keyword arguments of :func:`warpose.jobs.track.run_track` (clean_config,
            intrinsics, depth_scale, fps, frames, force, usd, video, plot, usd_points).

    Returns:
        The :class:`~warpose.distributed.JobSummary`: each item's ``value`` is the recording's
        summary dict (as ``run_track`` returns), a recording that failed says why.
    """
    cfg = (config or TrackConfig()).validate()
    if options.get("video", True):
        require("video", "the track video (track.mp4; --no-video to go without)")
    require("ray", "distributed runs (warpose.distributed, --ray)")
    cluster = (cluster or Cluster()).check()  # an address where nothing answers fails in seconds, before any work
    if is_uri(out) and local_path(out) is None:
        raise OptionError(f"--out {out}: warpose track --ray writes into a folder its workers share (a local path "
                          "or file:///...), not a URI")
    out = local_path(out)
    check_output_folder(out)
    folders = recording_folders(list(inputs), out)
    items = [(str(x), str(f)) for x, f in zip(inputs, folders)]
    names = [str(x) for x in inputs]
    return map_items(items, TrackOne(skeleton, cfg, dict(options)), names=names, cluster=cluster, progress=progress,
                     log=log)
