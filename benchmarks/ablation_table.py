"""Markdown table of benchmarks/ablation.py reports (JSON files written with --json): one row
per configuration, Fit, Joint and Joint* as mean ± standard error over the images.

    python benchmarks/ablation_table.py benchmarks/results/h200-2026-12-16/ablation-humanoid-1e9.json ...
"""

from __future__ import annotations

import json
import sys

import numpy as np

NAMES = {
    "default": "default (all kept changes)",
    "faithful": "faithful (Algorithm 1 as written)",
    "faithful:variant=REV": "faithful, REV (random predictors)",
    "faithful:elite=1,polish_fraction=0.02": "faithful + elite and polish",
    "faithful:hill_climb_steps=16": "faithful + 16 hill-climb steps a generation",
    "half_turn=0.05,exchange=0.05": "default + symmetry moves (now the default)",
}


def cell(x, digits=3):
    x = np.asarray(x, dtype=np.float64)
    se = x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else 0.0
    return f"{x.mean():.{digits}f} ± {se:.{digits}f}"


def main(paths):
    for p in paths:
        rep = json.load(open(p))
        print(f"\n{rep['skeleton']}, {rep['budget']:.0e} evaluations per image, {rep['images']} images ({p})\n")
        print("| configuration | Fit | Joint [m] | Joint* [m] |")
        print("|---|---|---|---|")
        for r in rep["rows"]:
            print(f"| {NAMES.get(r['row'], r['row'])} | {cell(r['fit'], 4)} | {cell(r['joint'])} | {cell(r['joint_sym'])} |")


if __name__ == "__main__":
    main(sys.argv[1:])
