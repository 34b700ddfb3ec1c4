#!/usr/bin/env bash
# One GPU session on a lent machine: kernel tests on cuda:0 (and cpu), then the benchmark.
# Usage (repository root, warp importable): bash benchmarks/gpu_session.sh OUTDIR [SIZE] [SECTIONS]
set -uo pipefail
out=${1:-gpu-out}; size=${2:-full}
mkdir -p "$out"
python3 -c "import warp as wp; wp.init(); print('warp', wp.__version__, [str(d) for d in wp.get_devices()])" 2>&1 | tee "$out/env.txt"
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm,driver_version --format=csv 2>&1 | tee -a "$out/env.txt"
timeout 280 python3 -m pytest -q --maxfail=30 -p no:cacheprovider tests/test_gpu.py tests/test_geometry.py \
  tests/test_kinematics.py tests/test_fitness.py tests/test_search.py tests/test_raycast.py tests/test_operators.py \
  tests/test_synth.py tests/test_skeleton.py tests/test_properties.py 2>&1 | tail -n 40 | tee "$out/pytest.txt"
timeout 300 python3 -m warpose bench --size "$size" --device cuda:0 --out "$out/bench.json" 2>&1 | tee "$out/bench.txt"
