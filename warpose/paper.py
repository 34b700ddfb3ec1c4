"""The synthetic-data experiment of Section 4.3: Table 2 and Fig. 6.

:func:`run_paper` generates (or reuses) a synthetic data set per skeleton, runs every
variant of Table 1 (CEV, REV, CHV, CEL, and the Static baseline) once on every image, all
variants of one image starting from the same random population, then writes the table,
the figure and a record of the run. It resumes: a (variant, image) pair whose result file
exists already (same budget) is not run again.

Output folder::

    data/<skeleton>/            the synthetic images (see :mod:`warpose.synth`)
    results/<skeleton>/<variant>/NNNN_result.json   one InferResult per image
    metrics.json                per-image metrics of every result
    table2.md                   Table 2: mean ± standard error per skeleton and variant
    fig6.png                    Fig. 6: best fitness against evaluations
    run.json                    settings, device, versions, date, counts, wall-clock

Initial populations: image ``i`` gets ``skel.random_genomes(np.random.default_rng([seed, i]),
P, points)`` (Section 3.3: the root on a random cloud point), shared by every variant; CEL's
linear skeleton drops the radius slots of the genome, so CEL gets the same individuals with
those slots removed. Variant ``v`` on image ``i`` runs with seed ``seed + i``.
"""

from __future__ import annotations

import datetime as _dt
import io as _io
import math
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import warp as wp

from . import __version__
from .camera import load_intrinsics
from .dataset import load_truth, reusable_image
from .device import resolve_device
from .errors import InputError, OptionError
from .io import check_output_folder, to_json, write_atomic
from .jobs import Input, Outputs, output_paths, run_inputs
from .metrics import METRICS, display_exponent, evaluate, format_mean_se, summarize
from .result import InferResult
from .search.config import VARIANTS, SearchConfig
from .skeleton import Skeleton, load_skeleton
from .synth import write_dataset

__all__ = ["run_paper", "PAPER_BUDGET", "PAPER_IMAGES", "PAPER_SKELETONS", "initial_population", "write_table2", "write_fig6",
           "table2_markdown", "fitness_curves", "result_path"]

_FIG_POINTS = 200
#: The protocol of Section 4.3: budget per image [evaluations], images per skeleton, the skeletons.
PAPER_BUDGET = 1e9
PAPER_IMAGES = 128
PAPER_SKELETONS = ("spider", "humanoid")


# --------------------------------------------------------------------------- helpers


def _result_name(skeleton: str, variant: str, image: int) -> str:
    """The job's name of the result of ``variant`` on image ``image`` of ``skeleton``."""
    return f"results/{skeleton}/{variant}/{image:04d}"


def result_path(out_dir, skeleton: str, variant: str, image: int) -> Path:
    """Where run_paper keeps the result of ``variant`` on image ``image`` of ``skeleton``."""
    return output_paths(_result_name(skeleton, variant, image), out_dir)["result"]


def initial_population(skel: Skeleton, points: np.ndarray, image: int, population: int, seed: int = 0) -> np.ndarray:
    """The shared initial population (1, P, G) of image ``image``: Section 3.3's protocol from
    ``np.random.default_rng([seed, image])``."""
    rng = np.random.default_rng([int(seed), int(image)])
    return skel.random_genomes(rng, int(population), points)[None]


def _canonical_variants(variants) -> list[str]:
    if isinstance(variants, str):
        variants = [variants]
    out = []
    for v in variants:
        match = [n for n in VARIANTS if n.lower() == str(v).lower()]
        if not match:
            raise OptionError(f"unknown variant {v!r}: choose from {', '.join(VARIANTS)}")
        if match[0] not in out:
            out.append(match[0])
    if not out:
        raise OptionError("give at least one variant")
    return out


def _done(path: Path, budget: float) -> bool:
    """A finished result for this budget exists at ``path``."""
    if not path.is_file():
        return False
    try:
        r = InferResult.load(path)
    except InputError:
        return False
    return math.isclose(float(r.budget), float(budget), rel_tol=1e-9)


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# --------------------------------------------------------------------------- Table 2


_HEAD = {"Fit": "Fit", "Abs": "Abs", "RMS": "RMS", "Joint": "Joint", "JointSym": "Joint*"}


def table2_markdown(summary: dict, counts: dict, *, budget: float, variants, n_images: int) -> str:
    """Table 2 as Markdown from ``summary[skeleton][variant][metric] = (mean, se)`` and
    ``counts[skeleton][variant]`` (images evaluated)."""
    lines = [
        "# Table 2: performance on synthetic images",
        "",
        f"Best individual of each variant after a budget of {budget:.3g} fitness evaluations (pose-point "
        f"evaluations) per image; one run per variant and image; mean ± standard error over the images "
        f"(standard error = sample standard deviation / sqrt(n)).",
        "",
        "* Fit: Eq. 1 on the full cloud (dimensionless, higher is better, 0 = perfect);",
        "* Abs: mean distance of the cloud points to the nearest model surface [m];",
        "* RMS: root mean square of that distance [m];",
        "* Joint: mean distance between inferred and true joint positions [m];",
        "* Joint*: the same up to the skeleton's symmetries (the smallest Joint over relabellings of "
        "identical sibling subtrees: a spider's legs, a human's left and right) [m]; not in the paper.",
        "",
        "Each column is shown in the unit of its header: a header [×10^k] means shown value × 10^k "
        "(as in the paper's Table 2). Static is the best individual of the initial random population.",
    ]
    for skel, rows in summary.items():
        n = max(counts.get(skel, {}).values(), default=0)
        exps = {m: display_exponent([rows.get(v, {}).get(m, (math.nan,))[0] for v in variants]) for m in METRICS}
        lines += ["", f"## {skel.capitalize()} model ({n} of {n_images} images)", ""]
        head = ["Variant"]
        for m in METRICS:
            unit = " m" if m != "Fit" else ""
            head.append(f"{_HEAD[m]} [×10^{exps[m]}{unit}]" if exps[m] != 0 else f"{_HEAD[m]}{' [m]' if unit else ''}")
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for v in variants:
            k = counts.get(skel, {}).get(v, 0)
            name = v if k == n else f"{v} (n={k})"
            cells = [name]
            for m in METRICS:
                mean, se = rows.get(v, {}).get(m, (math.nan, math.nan))
                cells.append(format_mean_se(mean, se, exponent=exps[m]))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_table2(path, summary: dict, counts: dict, *, budget: float, variants, n_images: int) -> Path:
    return write_atomic(path, table2_markdown(summary, counts, budget=budget, variants=variants, n_images=n_images))


# --------------------------------------------------------------------------- Fig. 6


def fitness_curves(histories: list, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Mean and standard error over runs of the best fitness on ``grid`` (evaluations).

    Each history is a list of (evals, fitness) checkpoints; a run's value at ``g`` is that of
    its last checkpoint at or before ``g`` (held step-wise, also past its last one), NaN
    before its first. Where not every run has started, mean and error are NaN. Returns
    ``(mean, se, runs)``; se is NaN for a single run.
    """
    grid = np.asarray(grid, dtype=np.float64)
    vals = np.full((len(histories), len(grid)), np.nan)
    for k, h in enumerate(histories):
        if not h:
            continue
        h = sorted(((float(e), float(f)) for e, f in h), key=lambda x: x[0])
        e = np.array([x[0] for x in h])
        f = np.array([x[1] for x in h])
        idx = np.searchsorted(e, grid, side="right") - 1
        ok = idx >= 0
        vals[k, ok] = f[idx[ok]]
    n = len(histories)
    if n == 0:
        return np.full(len(grid), np.nan), np.full(len(grid), np.nan), 0
    started = np.all(np.isfinite(vals), axis=0)
    mean = np.full(len(grid), np.nan)
    se = np.full(len(grid), np.nan)
    mean[started] = vals[:, started].mean(axis=0)
    if n > 1:
        se[started] = vals[:, started].std(axis=0, ddof=1) / math.sqrt(n)
    return mean, se, n


def write_fig6(path, histories: dict, variants, *, title_n: dict | None = None) -> Path:
    """Fig. 6: one panel per skeleton of ``histories[skeleton][variant] = [history, ...]``,
    best fitness against evaluations (log axis), mean line and standard-error band."""
    from matplotlib.figure import Figure

    skels = list(histories)
    fig = Figure(figsize=(5.5 * max(1, len(skels)), 4.2), dpi=110)
    axes = fig.subplots(1, max(1, len(skels)), squeeze=False)[0]
    colors = {"CEV": "tab:blue", "REV": "tab:orange", "CHV": "tab:green", "CEL": "tab:red", "Static": "tab:gray"}
    for ax, skel in zip(axes, skels):
        runs = [h for v in variants for h in histories[skel].get(v, []) if h]
        if not runs:
            ax.text(0.5, 0.5, "no results", ha="center", va="center", transform=ax.transAxes)
            ax.set_title(f"Synthetic {skel} model")
            continue
        lo = min(max(1.0, float(h[0][0])) for h in runs)
        hi = max(float(h[-1][0]) for h in runs)
        grid = np.geomspace(lo, max(hi, lo * 1.0001), _FIG_POINTS)
        for v in variants:
            hs = [h for h in histories[skel].get(v, []) if h]
            if not hs:
                continue
            mean, se, n = fitness_curves(hs, grid)
            c = colors.get(v)
            ok = np.isfinite(mean)
            ax.plot(grid[ok], mean[ok], label=f"{v}", color=c, drawstyle="steps-post",
                    linestyle="--" if v == "Static" else "-")
            if n > 1:
                ax.fill_between(grid[ok], (mean - se)[ok], (mean + se)[ok], color=c, alpha=0.25, step="post", linewidth=0)
        ax.set_xscale("log")
        ax.set_xlabel("fitness evaluations (pose-point)")
        ax.set_ylabel("fitness of the best individual (Eq. 1)")
        nimg = (title_n or {}).get(skel)
        ax.set_title(f"Synthetic {skel} model" + (f" ({nimg} images)" if nimg else ""))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="lower right", fontsize="small")
    fig.suptitle("Fitness of the best individual vs. computational effort (mean ± standard error)", fontsize="medium")
    fig.tight_layout()
    buf = _io.BytesIO()
    fig.savefig(buf, format="png")
    return write_atomic(path, buf.getvalue())


# --------------------------------------------------------------------------- the protocol


def run_paper(out_dir, *, budget: float = PAPER_BUDGET, n_images: int = PAPER_IMAGES, skeletons=PAPER_SKELETONS,
              variants=VARIANTS, device=None, seed: int = 0, progress=None, population: int | None = None,
              intrinsics="paper", noise: bool = False, batch_size: int = 1, config: SearchConfig | None = None) -> dict:
    """Run the synthetic experiment of Section 4.3 and write Table 2 and Fig. 6.

    Args:
        out_dir: output folder (see the module docstring); rerunning resumes in it.
        budget: fitness evaluations per run (the paper: 1e9).
        n_images: synthetic images per skeleton (the paper: 128).
        skeletons: skeleton names, files or :class:`~warpose.skeleton.Skeleton` objects.
        variants: which of CEV, REV, CHV, CEL, Static to run (table rows in this order).
        device: Warp device (``cpu``, ``cuda``, ``cuda:N``); default Warp's preferred one.
        seed: seed of the data sets, the initial populations and the searches.
        progress: optional callable(done, total, label) after every (skeleton, variant,
            image) pair, run or skipped; nothing is printed otherwise.
        population: individuals per population (default the SearchConfig's: 64, or 256 with ``--faithful``).
        intrinsics: camera of the synthetic images (the paper: 640 x 480 over 57 x 48 deg).
        noise: add Kinect-like depth noise to the synthetic images.
        batch_size: images of one variant searched together along the kernels' batch axis
            (``infer_batch``); image i always has random stream i, so results do not depend
            on the batch size.
        config: optional :class:`~warpose.search.SearchConfig` of the other search settings.

    Returns:
        ``{"summary": {skeleton: {variant: {metric: (mean, se)}}}, "counts": {skeleton:
        {variant: images}}, "metrics": [per-image metric dicts], "run": the run.json record,
        "paths": {"table2", "fig6", "run", "metrics"}}``.
    """
    t_start = time.perf_counter()
    date = _now()
    out = Path(out_dir)
    if not (isinstance(n_images, (int, np.integer)) and not isinstance(n_images, bool) and n_images >= 1):
        raise OptionError(f"number of images must be an integer >= 1, got {n_images!r}")
    if not (isinstance(batch_size, (int, np.integer)) and batch_size >= 1):
        raise OptionError(f"batch size must be an integer >= 1, got {batch_size!r}")
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise OptionError(f"seed must be a non-negative integer, got {seed!r}")
    if int(seed) + int(n_images) - 1 > 2**32 - 1:  # image i is searched with seed + i
        raise OptionError(f"seed {seed} + {int(n_images) - 1} (one seed per image) is above the largest seed, 2**32 - 1")
    variants = _canonical_variants(variants)
    cfg = (config or SearchConfig()).validate()
    P = int(population) if population is not None else int(cfg.population)
    budget = float(budget)
    SearchConfig(variant="CEV", budget=budget, population=P).validate()  # fail early on bad options
    if isinstance(skeletons, (str, Skeleton, Path)):
        skeletons = [skeletons]
    skels = [load_skeleton(s) for s in skeletons]
    names = [s.name for s in skels]
    if len(set(names)) != len(names):
        raise OptionError(f"skeletons must have distinct names, got {names}")
    intr = load_intrinsics(intrinsics)
    dev = resolve_device(device)

    check_output_folder(out, what="paper output folder")
    out.mkdir(parents=True, exist_ok=True)

    total = len(skels) * len(variants) * int(n_images)
    done = 0
    n_run = n_skipped = 0
    data_seconds, search_seconds = {}, {}
    summary, counts, all_rows, histories = {}, {}, [], {}

    for skel in skels:
        ddir = out / "data" / skel.name
        t0 = time.perf_counter()
        fresh = {i for i in range(int(n_images))
                 if not reusable_image(ddir / f"{i:04d}_truth.json", skel, intr, seed, noise, i)}
        truth_paths = write_dataset(skel, int(n_images), ddir, seed=seed, intrinsics=intr, noise=noise, device=device,
                                    skip_existing=True, force=True)  # the paper's own data: stale images go
        data_seconds[skel.name] = time.perf_counter() - t0
        truths = [load_truth(p) for p in truth_paths]
        clouds = [t.load_points() for t in truths]
        inits = [initial_population(skel, clouds[i], i, P, seed) for i in range(int(n_images))]
        search_seconds[skel.name] = {}
        for v in variants:
            inputs = []
            for i in range(int(n_images)):
                rp = result_path(out, skel.name, v, i)
                if i in fresh and rp.exists():
                    rp.unlink()  # its image was regenerated: the old result is stale
                # CEL's linear model shares the genome layout, so every variant starts from inits[i]
                inputs.append(Input.cloud(_result_name(skel.name, v, i), clouds[i], source=str(truths[i].cloud_path()),
                                          initial=inits[i][0], stream=i))
            spent, batches = 0.0, set()
            jobs = run_inputs(inputs, skel, replace(cfg, variant=v, budget=budget, population=P, seed=int(seed)), out,
                              batch_size=int(batch_size), device=dev, outputs=Outputs(picture=False, usd=False),
                              resume=lambda path: _done(path, budget))
            image = {inp.name: i for i, inp in enumerate(inputs)}
            for job in jobs:
                i = image[job.input.name]
                if job.status == "failed":  # the protocol needs every image: the first error stops it
                    raise job.exception or InputError(job.error)
                done += 1
                if job.status == "skipped":
                    n_skipped += 1
                    label = f"{skel.name} {v} {i:04d} (done before)"
                else:
                    n_run += 1
                    if job.batch not in batches:  # the inputs of a batch share its wall-clock
                        batches.add(job.batch)
                        spent += float(job.result.seconds)
                    label = f"{skel.name} {v} {i:04d}"
                if progress is not None:
                    progress(done, total, label)
            search_seconds[skel.name][v] = spent

        # evaluate every result of this skeleton
        summary[skel.name], counts[skel.name], histories[skel.name] = {}, {}, {}
        for v in variants:
            rows, hs = [], []
            for i in range(int(n_images)):
                rp = result_path(out, skel.name, v, i)
                if not rp.is_file():
                    continue
                r = InferResult.load(rp)
                m = evaluate(r, clouds[i], truths[i].joint_positions)
                m.update(skeleton=skel.name, variant=v, image=i, seconds=float(r.seconds))
                rows.append(m)
                hs.append(r.history)
            all_rows.extend(rows)
            summary[skel.name][v] = summarize(rows)
            counts[skel.name][v] = len(rows)
            histories[skel.name][v] = hs

    paths = {
        "table2": out / "table2.md",
        "fig6": out / "fig6.png",
        "metrics": out / "metrics.json",
        "run": out / "run.json",
    }
    write_atomic(paths["metrics"], to_json(all_rows, source=str(paths["metrics"]), nan_as_null=True))
    write_table2(paths["table2"], summary, counts, budget=budget, variants=variants, n_images=int(n_images))
    write_fig6(paths["fig6"], histories, variants, title_n={k: max(c.values(), default=0) for k, c in counts.items()})

    run = {
        "format": "warpose-paper-run/1",
        "settings": {
            "budget": budget,
            "n_images": int(n_images),
            "skeletons": names,
            "variants": variants,
            "seed": int(seed),
            "population": P,
            "intrinsics": intr.to_dict(),
            "noise": bool(noise),
            "batch_size": int(batch_size),
            "search": {k: v for k, v in cfg.__dict__.items() if k not in ("variant", "budget", "population", "seed")},
        },
        "device": str(dev),
        "device_name": str(getattr(dev, "name", dev)),
        "warpose_version": __version__,
        "warp_version": getattr(wp.config, "version", None),
        "numpy_version": np.__version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "date": date,
        "finished": _now(),
        "images": {k: max(c.values(), default=0) for k, c in counts.items()},
        "results": counts,
        "runs": {"run": n_run, "skipped": n_skipped, "total": total},
        "wall_clock_s": time.perf_counter() - t_start,
        "data_seconds": data_seconds,
        "search_seconds": search_seconds,
        "outputs": {k: p.name for k, p in paths.items()},
    }
    write_atomic(paths["run"], to_json(run, source=str(paths["run"]), nan_as_null=True))
    return {"summary": summary, "counts": counts, "metrics": all_rows, "run": run, "paths": paths}
