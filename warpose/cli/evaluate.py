"""``warpose eval``: the four metrics of Section 4.3 and Joint* of results against the truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import metrics
from ..errors import OptionError
from .common import EXIT_OK, Reporter, add_common, json_text

NAME = "eval"


def add_parser(sub, fmt) -> argparse.ArgumentParser:
    e = sub.add_parser(NAME, help="the four metrics of Section 4.3 and Joint* for results against ground truth",
                       formatter_class=fmt, description="Fit, Abs, RMS and Joint (Section 4.3) and Joint*, the joint error "
                       "up to the skeleton's symmetries (left and right, or legs, swapped count as found), as mean and "
                       "standard error over the results, against the truth files of warpose synth. For a track.jsonl of "
                       "warpose track: the metrics per frame and the frames to recover after each cut of a warpose synth "
                       "--sequence recording.")
    e.add_argument("results", nargs="+", help="result JSON files or folders of *_result.json, or one track.jsonl")
    e.add_argument("--data", type=Path, required=True, help="folder of the synthetic data (NNNN_truth.json, NNNN_cloud.ply)")
    add_common(e, search=False)
    return e


def run(args, rep: Reporter) -> int:
    if any(str(r).lower().endswith(".jsonl") for r in args.results):
        return run_track(args, rep)
    rows = metrics.evaluate_paths([Path(r) for r in args.results], args.data)
    summ = metrics.summarize(rows)
    if args.json:
        print(json_text({"n": len(rows), "metrics": {k: {"mean": m, "se": s, "label": metrics.LABELS[k],
                                                    "unit": metrics.UNITS.get(k, "")}
                                                for k, (m, s) in summ.items()}}))
    else:
        rep.out(f"{len(rows)} result(s), mean ± standard error")
        for k, (m, s) in summ.items():
            unit = metrics.UNITS.get(k, "")
            rep.out(f"  {metrics.LABELS[k]:<7}{metrics.format_mean_se(m, s)}{' ' + unit if unit else ''}"
                    f"{'  (' + metrics.DESCRIPTIONS[k] + ')' if k in metrics.DESCRIPTIONS else ''}")
    return EXIT_OK


def run_track(args, rep: Reporter) -> int:
    """``warpose eval track.jsonl --data RECORDING``: per-frame metrics and recovery after cuts."""

    if len(args.results) != 1:
        raise OptionError("eval of a track: give one track.jsonl (and its recording as --data)")
    ev = metrics.evaluate_track(args.results[0], args.data)
    if args.json:
        print(json_text(ev))
        return EXIT_OK
    rep.out(f"{len(ev['frames'])} frame(s) of {args.results[0]}")
    rep.out(f"  {'frame':>5} {'mode':<6} {'Fit':>9} {'Joint [m]':>10} {'Joint* [m]':>10}")
    for r in ev["frames"]:
        rep.out(f"  {r['frame']:>5} {r['mode']:<6} {r['Fit']:>9.4f} {r['Joint']:>10.3f} {r['JointSym']:>10.3f}"
                + ("  cut" if r.get("cut") else ""))
    for k, (m, se) in ev["summary"].items():
        unit = metrics.UNITS.get(k, "")
        rep.out(f"  mean {metrics.LABELS[k]:<7}{metrics.format_mean_se(m, se)}{' ' + unit if unit else ''}")
    for c in ev["cuts"]:
        rep.out(f"  {metrics.recovery_line(c)}")
    return EXIT_OK
