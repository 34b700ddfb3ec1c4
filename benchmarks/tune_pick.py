"""The tuning grid's pick: the row common to the tune_grid.sh JSON files given (one a budget)
whose Joint, each budget's mean over the best row's mean at that budget, sums least (ties:
the first), printed as ablation.py takes it, for the next step to measure on the 32 scenes
every table reports.

    python3 benchmarks/tune_pick.py OUT/tune-1e7.json OUT/tune-1e8.json
"""

import argparse
import json

import numpy as np

from warpose.errors import InputError


def read_table(path: str) -> dict:
    """{row: mean Joint} of one ablation.py --json file."""
    try:
        with open(path) as f:
            rows = json.load(f)["rows"]
        return {r["row"]: float(np.mean(r["joint"])) for r in rows}
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None
    except (ValueError, KeyError, TypeError):
        raise InputError(f"{path}: not an ablation.py --json file (rows with their row and joint)") from None


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("json", nargs="+", help="ablation.py --json files, one a budget")
    args = ap.parse_args(argv)
    tables = [read_table(p) for p in args.json]
    names = [n for n in tables[0] if all(n in t for t in tables)]
    if not names:
        raise InputError(f"no row is in every one of {', '.join(args.json)}")
    score = {n: sum(t[n] / min(t[m] for m in names) for t in tables) for n in names}
    print(min(names, key=lambda n: score[n]))


if __name__ == "__main__":
    from warpose.errors import run_script

    run_script(main)
