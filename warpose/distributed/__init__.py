"""Past one machine: batch inference (and any per-item job) over a Ray cluster.

``warpose infer INPUTS --ray [ADDRESS]`` and :func:`infer_dataset` run the pipeline of
``warpose infer`` (:func:`warpose.jobs.run_inputs`) in Ray actors, one a GPU (``num_gpus=1``)
or one a CPU core where the cluster has no GPU, over a Ray dataset of the inputs
(``map_batches``); :func:`map_items` runs a per-item callable (a recording through the tracker)
the same way. Results equal a single-process run's with the same seed.

* :mod:`.job`: the driver (:func:`infer_dataset`, :func:`map_items`, the bounded retries);
* :mod:`.summary`: what a job reports (:class:`JobSummary` of :class:`warpose.jobs.JobResult`
  records, the one record type of every job; the progress, the per-worker throughput table);
* :mod:`.worker`: the actors (:class:`SearchWorker`, :class:`CallWorker`) and the ledger of why
  batches failed;
* :mod:`.rows`: what a dataset row's ``input`` may hold (a file's bytes, an array, the driver's
  NPZ encoding of an Input; never a pickle);
* :mod:`.storage`: the output folder as a local path or an ``fsspec`` URI (``s3://``), atomic
  per-item writes, remote inputs;
* :mod:`.cluster`: starting (on 127.0.0.1 only) or joining Ray (an address probed first), how
  many workers of which kind.

Ray is the optional extra ``warpose[ray]`` (``pip install 'warpose[ray]'``), imported only by
the functions that need it: importing this package does not import Ray.
"""

from .cluster import LOCAL, Cluster, WorkerPlan, connect, looks_like_address, parse_address, plan_workers
from .job import DEFAULT_RETRIES, infer_dataset, map_items
from .storage import Location, is_uri, local_path
from .summary import JobSummary, Progress, WorkerStats
from .worker import CallWorker, SearchWorker, WorkerSpec

__all__ = ["infer_dataset", "map_items", "JobSummary", "WorkerStats", "Progress", "SearchWorker",
           "CallWorker", "WorkerSpec", "Cluster", "WorkerPlan", "Location", "connect", "plan_workers", "parse_address",
           "looks_like_address", "is_uri", "local_path", "LOCAL", "DEFAULT_RETRIES"]
