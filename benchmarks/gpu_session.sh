#!/usr/bin/env bash
# One GPU session on a lent machine (repository root, Warp importable), results under OUT.
# Usage: bash benchmarks/gpu_session.sh OUT PHASES [bench size]; PHASES: comma-separated of
#   tests     the CUDA tests (kernel tests on cuda:0 only)
#   bench     warpose bench (SIZE: quick or full)
#   e2e       end to end, the old search (a checkout in .baseline/, when carried) beside the new one
#   probe     the hill-climb kernel at several block sizes and register caps; per-kernel GPU time
#   ablation  accuracy of configurations at 1e9 and 1e8 on 32 images per skeleton (issue 14)
#   paper     warpose paper, the paper's algorithm (--faithful) and warpose's default, 32 images
#   track     benchmarks/track_bench.py (issue 15)
#   models    the mesh-rendered protocol from data made on the CPU (.gpudata/models, STAGE=infer)
# Each call of the device tool runs at most 10 minutes: give each call a few phases.
set -uo pipefail
out=${1:-gpu-out}; phases=${2:-tests,bench,e2e}; size=${3:-quick}
has() { [[ ",$phases," == *",$1,"* ]]; }
mkdir -p "$out"
export PYTHONUNBUFFERED=1
{ nvidia-smi --query-gpu=name,memory.total,clocks.max.sm,driver_version --format=csv
  python3 -c "import warp as wp; wp.init(); print('warp', wp.__version__, [str(d) for d in wp.get_devices()])"; } \
  > "$out/env.txt" 2>&1
quiet() { grep -v "^Warp \|^Module \|^   " ; }
if has tests; then
  WARPOSE_TEST_DEVICES=cuda:0 timeout 330 python3 -m pytest -q -p no:cacheprovider --maxfail=20 tests/test_gpu.py \
    tests/test_operators.py tests/test_search.py tests/test_fitness.py tests/test_kinematics.py tests/test_geometry.py \
    tests/test_batch.py 2>&1 | tail -n 30 | tee "$out/pytest.txt"
fi
if has bench; then
  timeout 300 python3 -m warpose bench --size "$size" --device cuda:0 --out "$out/bench.json" 2>&1 | quiet | tee "$out/bench.txt"
fi
if has e2e; then
  if [ -d .baseline/warpose ]; then
    PYTHONPATH=".baseline:${PYTHONPATH:-}" timeout 150 python3 benchmarks/end_to_end.py --device cuda:0 --images 1 \
      --budget 1e9 --images 64 --budget 1e8 --json "$out/e2e-baseline.json" 2>&1 | quiet | tee "$out/e2e-baseline.txt"
  fi
  timeout 120 python3 benchmarks/end_to_end.py --device cuda:0 --images 1 --budget 1e9 --images 64 --budget 1e8 \
    --images 256 --budget 1e8 --json "$out/e2e.json" 2>&1 | quiet | tee "$out/e2e.txt"
fi
if has probe; then
  { for regs in 0 128 96; do
      WARPOSE_MAX_REGISTERS=$regs timeout 60 python3 benchmarks/hill_climb_probe.py --images 1 --images 64 --block 32 \
        --block 64 --steps 16 2>&1 | quiet | sed "s/^/regs=$regs /"
    done
    timeout 60 python3 benchmarks/hill_climb_probe.py --profile-step 1 2>&1 | quiet
    timeout 60 python3 benchmarks/hill_climb_probe.py --profile-step 64 2>&1 | quiet; } | tee "$out/probe.txt"
fi
if has ablation; then
  # 1e9: each change alone on the paper's algorithm, the default (all the kept changes), the
  # default with the symmetry moves; 1e8: the default and the paper's; 1e9 at paper density
  rows=(--row default --row faithful --row faithful:variant=REV --row "faithful:elite=1,polish_fraction=0.02"
        --row "faithful:hill_climb_steps=16" --row "half_turn=0.05,exchange=0.05")
  for sk in humanoid spider; do
    timeout 200 python3 benchmarks/ablation.py --skeleton $sk --budget 1e9 --images ${ABLATION_IMAGES:-32} --batch 32 \
      --device cuda:0 "${rows[@]}" --json "$out/ablation-$sk-1e9.json" 2>&1 | quiet | tee "$out/ablation-$sk-1e9.txt"
    timeout 100 python3 benchmarks/ablation.py --skeleton $sk --budget 1e8 --images ${ABLATION_IMAGES:-32} --batch 32 \
      --device cuda:0 --row default --row faithful --json "$out/ablation-$sk-1e8.json" 2>&1 | quiet | tee "$out/ablation-$sk-1e8.txt"
    if [ -n "${ABLATION_DENSE:-}" ]; then
      timeout 150 python3 benchmarks/ablation.py --skeleton $sk --budget 1e9 --images ${ABLATION_IMAGES:-32} --batch 32 \
        --device cuda:0 --intrinsics paper-dense --row default --json "$out/ablation-$sk-1e9-dense.json" \
        2>&1 | quiet | tee "$out/ablation-$sk-1e9-dense.txt"
    fi
  done
fi
if has paper; then
  for b in ${PAPER_BUDGETS:-1e9}; do
    timeout 280 python3 -m warpose paper --out "gpu-paper-faithful-$b" --images ${PAPER_IMAGES:-32} --budget $b \
      --faithful --device cuda:0 --quiet 2>&1 | quiet | tail -n 5
    timeout 150 python3 -m warpose paper --out "gpu-paper-default-$b" --images ${PAPER_IMAGES:-32} --budget $b \
      --variants CEV --device cuda:0 --quiet 2>&1 | quiet | tail -n 5
    for f in faithful default; do
      mkdir -p "$out/paper-$f-$b"
      cp gpu-paper-$f-$b/table2.md gpu-paper-$f-$b/run.json gpu-paper-$f-$b/fig6.png "$out/paper-$f-$b/" 2>/dev/null
      cat "gpu-paper-$f-$b/table2.md" 2>/dev/null
    done
  done
fi
if has track && [ -f benchmarks/track_bench.py ]; then
  timeout 400 python3 benchmarks/track_bench.py --device cuda:0 --out "$out/track.json" 2>&1 | quiet | tee "$out/track.txt"
fi
if has models && [ -d .gpudata/models ]; then
  STAGE=infer timeout 500 bash benchmarks/models_protocol.sh cuda:0 1e9 16 .gpudata/models kuka humanoid_dm humanoid_pb a1 \
    2>&1 | quiet | tail -n 20 | tee "$out/models.txt"
  cp .gpudata/models/summary.md "$out/models-summary.md" 2>/dev/null
fi
