"""The outputs of a job: which files a result gets, their names, and writing them.

Per input named ``NAME`` in the output folder (every file written atomically, the result JSON
last, so that a result file on disk marks its input as done for a rerun):

* ``NAME_result.json``: the result (:meth:`warpose.result.InferResult.to_dict`) and what the job
  knows of its input (:attr:`warpose.jobs.inputs.Loaded.extra`);
* ``NAME.png``: the picture (:func:`warpose.plot.result_picture`), ``NAME_predictors.png``: the
  predictor point-selection histogram (Fig. 8), ``NAME.usda``: a one-frame USD stage;
* ``NAME_cloud.ply``, ``NAME_depth.png``: the searched cloud and the depth image it came from
  (the result's ``source`` then names the cloud file).

A picture or USD file whose package cannot be imported is left out with a note (the result
stands without it). A new kind of output is a flag of :class:`Outputs`, a name in
:func:`output_paths` and a writer in :func:`write_outputs`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import to_json, write_atomic, write_depth_png, write_point_cloud
from ..plot import predictor_histogram, result_picture
from ..result import InferResult
from ..usd import export_usd

__all__ = ["Outputs", "output_paths", "write_outputs", "result_problem", "KINDS"]

#: Every kind of per-input output, in the order a result lists them (the result file first).
KINDS = ("result", "picture", "histogram", "usd", "cloud", "depth")
_SUFFIX = {"result": "_result.json", "picture": ".png", "histogram": "_predictors.png", "usd": ".usda",
           "cloud": "_cloud.ply", "depth": "_depth.png"}


@dataclass(frozen=True)
class Outputs:
    """Which files a job writes per input (the result JSON always), and for the whole job.

    Attributes:
        picture: ``NAME.png``, the fitted capsules over the cloud (and depth image).
        histogram: ``NAME_predictors.png``, where the predictors drew their points (Fig. 8).
        usd: ``NAME.usda``, a one-frame USD stage with the cloud.
        cloud: ``NAME_cloud.ply``, the searched cloud (the result's ``source`` names it).
        depth: ``NAME_depth.png``, the input's depth image (in-memory inputs that have one).
        stage: a file name in the output folder for one USD stage of every result of the job
            as time samples (``poses.usda``), or None.
    """

    picture: bool = True
    histogram: bool = False
    usd: bool = True
    cloud: bool = False
    depth: bool = False
    stage: str | None = None

    def kinds(self) -> tuple[str, ...]:
        """The kinds of file each input gets, in :data:`KINDS` order."""
        on = {"result": True, "picture": self.picture, "histogram": self.histogram, "usd": self.usd,
              "cloud": self.cloud, "depth": self.depth}
        return tuple(k for k in KINDS if on[k])


def output_paths(name: str, out, outputs: Outputs | None = None) -> dict:
    """``{kind: path}`` of the files an input named ``name`` gets in ``out`` (all kinds, or those
    ``outputs`` asks for)."""
    kinds = KINDS if outputs is None else outputs.kinds()
    return {k: Path(out) / f"{name}{_SUFFIX[k]}" for k in kinds}


def write_outputs(result, out, outputs: Outputs | None = None):
    """Write the files of one done :class:`~warpose.jobs.run.JobResult` in ``out``; fills its
    ``outputs`` (kind -> path written, the result file first) and ``notes`` (files left out),
    and returns it.

    Raises:
        InputError: a file cannot be written (a full disk; nothing is left half-written).
    """
    outputs = outputs or Outputs()
    inp, loaded, r = result.input, result.loaded, result.result
    paths = output_paths(inp.name, out, outputs)
    for p in paths.values():
        p.parent.mkdir(parents=True, exist_ok=True)
    written = {"result": paths["result"]}
    if "cloud" in paths:
        written["cloud"] = write_point_cloud(paths["cloud"], loaded.points)
        r.source = str(paths["cloud"])  # the cloud the pose was inferred from (warpose view)
    if "depth" in paths and loaded.depth is not None:
        written["depth"] = write_depth_png(paths["depth"], loaded.depth)
    if "picture" in paths:
        try:
            written["picture"] = result_picture(paths["picture"], r, loaded.points, depth=loaded.depth,
                                                intrinsics=loaded.intrinsics, title=result.title,
                                                color=inp.color if loaded.depth is not None else None)
            if "histogram" in paths and r.predictor_usage is not None:
                written["histogram"] = predictor_histogram(
                    paths["histogram"], loaded.points, r.predictor_usage,
                    depth_shape=None if loaded.depth is None else loaded.depth.shape, pixels=loaded.pixels,
                    intrinsics=loaded.intrinsics)
        except ImportError as e:
            result.notes.append(f"no picture ({e})")
    if "usd" in paths:
        try:
            written["usd"] = export_usd([r], paths["usd"], points=loaded.points)
        except ImportError as e:
            result.notes.append(f"no USD file ({e})")
    d = r.to_dict()
    d.update(loaded.extra)
    write_atomic(paths["result"], to_json(d, source=f"{paths['result']}: result"))  # last: marks the input done
    result.outputs = {k: Path(written[k]) for k in KINDS if k in written}
    return result


def result_problem(path, skeleton=None, budget: float | None = None) -> str | None:
    """Why the result file at ``path`` is no finished result of ``skeleton`` (and ``budget``),
    or None when it is one: it must read whole (a file cut part-way is not JSON), be a warpose
    result whose every number is finite (no NaN fitness or genome), and fit the skeleton (its
    name, genome length and links) and the budget. A resume redoes an input whose file fails."""
    try:
        r = InferResult.load(path)
    except InputError as e:
        return str(e)
    except RecursionError:
        return f"{path}: cannot read result JSON (nested too deep)"
    if skeleton is not None:
        if r.skeleton != skeleton.name:
            return f"{path}: a result of skeleton {r.skeleton!r}, not {skeleton.name!r}"
        if np.shape(r.genome) != (skeleton.n_genome,):
            return f"{path}: genome of shape {np.shape(r.genome)}, the skeleton's has {skeleton.n_genome} values"
        if len(r.link_names) != skeleton.n_links or np.shape(r.joint_positions) != (skeleton.n_links + 1, 3):
            return f"{path}: {len(r.link_names)} links, the skeleton has {skeleton.n_links}"
    if budget is not None and r.budget and not math.isclose(float(r.budget), float(budget), rel_tol=1e-9):
        return f"{path}: searched with budget {r.budget:g}, not {float(budget):g}"
    return None
