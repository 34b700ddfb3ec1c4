"""Re-read ``benchmarks/track_bench.py --out`` JSON files and measure each cut's recovery again
with today's :func:`warpose.metrics.recovery` (issue 28), from the per-frame Joint they hold.

The body's size (the recovery's absolute tests) is the JSON's ``body_size`` where it has one;
older files are given it by drawing the recording's trajectory again (no rendering: the poses
depend only on the seed and the sequence's settings, ``SequenceSpec(frames, cuts)`` as the
benchmark makes it).

    python benchmarks/track_rescore.py benchmarks/results/h200-2026-12-25/track-seed*.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def size_of(d: dict) -> float:
    """The recording's body size: the JSON's, else :func:`warpose.metrics.body_size` of its
    trajectory drawn again."""
    if d.get("body_size") is not None:
        return float(d["body_size"])
    from warpose.metrics import body_size
    from warpose.skeleton import load_skeleton
    from warpose.synth import load_intrinsics
    from warpose.synth_sequence import SEQUENCE_STREAM, SequenceSpec, make_trajectory

    skel = load_skeleton(d["skeleton"])
    spec = SequenceSpec(frames=int(d["frames"]), cuts=tuple(d["cuts"])).validate()
    rng = np.random.default_rng([int(d["seed"]), SEQUENCE_STREAM])
    return body_size(skel.pose(np.asarray(make_trajectory(skel, spec, rng, intrinsics=load_intrinsics("paper")))).joints())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+", type=Path)
    args = ap.parse_args(argv)
    from warpose.errors import InputError
    from warpose.metrics import recovery, recovery_line

    loaded = []
    for f in args.files:  # every file read and checked before the table starts
        try:
            d = json.loads(f.read_text())
            rows, cuts, seed = d["rows"], d["cuts"], d["seed"]
            joint = np.array([r["Joint"] for r in rows], dtype=np.float64)
            body = [r["JointSym"] for r in rows]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise InputError(f"{f}: not a track_bench --out JSON ({type(e).__name__}: {e})") from None
        loaded.append((d, joint, body, cuts, seed))
    print("| recording | cut | frames to recover (target <= 5) | Joint at the cut [m] | worst of the next 5 [m] |")
    print("|---|---|---|---|---|")
    for d, j, body, cuts, seed in loaded:
        for c in recovery(j, cuts, size=size_of(d), body_joint=body):
            k = c["frame"]
            got = c["frames_to_recover"]
            print(f"| seed {seed} | {k} | {got if got is not None else 'never'} | {j[k]:.3f} | "
                  f"{j[k:k + 6].max():.3f} |")
            print(f"<!-- {recovery_line(c)} -->", file=sys.stderr)
    return 0


if __name__ == "__main__":
    from warpose.errors import run_script

    run_script(main)
