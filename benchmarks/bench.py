"""Throughput benchmark script: the same as ``warpose bench``.

    python benchmarks/bench.py --size small --out benchmarks/results/cpu.json
    python benchmarks/bench.py --size full --device cuda:0 --out benchmarks/results/h100.json
"""

import sys

from warpose.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
