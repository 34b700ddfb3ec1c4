#!/usr/bin/env bash
# One GPU session on a lent machine: kernel tests on cuda:0, then the benchmark.
# Usage (repository root, warp installed or on PYTHONPATH): bash benchmarks/gpu_session.sh OUTDIR [SIZE]
set -uo pipefail
out=${1:-gpu-out}; size=${2:-full}
mkdir -p "$out"
python3 -c "import warp as wp; wp.init(); print('warp', wp.__version__, [str(d) for d in wp.get_devices()])" 2>&1 | tee "$out/env.txt"
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm,driver_version --format=csv 2>&1 | tee -a "$out/env.txt"
timeout 300 python3 -m pytest -q --maxfail=30 -p no:cacheprovider tests/ -k "not install and not blender" 2>&1 | tail -n 40 | tee "$out/pytest.txt"
timeout 400 python3 -m warpose bench --size "$size" --device cuda:0 --out "$out/bench.json" 2>&1 | tee "$out/bench.txt"
