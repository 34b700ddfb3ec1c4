"""The tuning grid's pick: the row common to the tune_grid.sh JSON files given (one a budget)
whose Joint, each budget's mean over the best row's mean at that budget, sums least (ties:
the first), printed as ablation.py takes it, for the next step to measure on the 32 scenes
every table reports.

    python3 benchmarks/tune_pick.py OUT/tune-1e7.json OUT/tune-1e8.json
"""

import json
import sys

import numpy as np


def main(argv=None) -> None:
    paths = argv if argv is not None else sys.argv[1:]
    tables = [{r["row"]: float(np.mean(r["joint"])) for r in json.load(open(p))["rows"]} for p in paths]
    names = [n for n in tables[0] if all(n in t for t in tables)]
    score = {n: sum(t[n] / min(t[m] for m in names) for t in tables) for n in names}
    print(min(names, key=lambda n: score[n]))


if __name__ == "__main__":
    from warpose.errors import run_script

    run_script(main)
