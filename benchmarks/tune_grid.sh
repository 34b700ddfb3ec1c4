#!/usr/bin/env bash
# Issue 23's tuning grid on the GPU: every row of benchmarks/tune_rows.txt (one SearchConfig override a line, as
# benchmarks/ablation.py --row takes it; '#' starts a comment) on the 64 tuning scenes (scenes 32-95, apart from
# the 32 every table reports) at each budget given, one table and JSON a budget.
# Usage (repository root, Warp importable): bash benchmarks/tune_grid.sh OUTDIR BUDGET... [ROWS=file] [DEVICE=cuda:0]
set -uo pipefail
out=${1:?OUTDIR}; shift; mkdir -p "$out"
rows_file=${ROWS:-benchmarks/tune_rows.txt}
a=(); while read -r line; do line=${line%%#*}; line=${line// /}; [ -n "$line" ] && a+=(--row "$line"); done < "$rows_file"
for b in "$@"; do
  python3 benchmarks/ablation.py --skeleton humanoid --budget "$b" --images "${IMAGES:-64}" --batch "${IMAGES:-64}" \
    --first "${FIRST:-32}" --device "${DEVICE:-cuda:0}" "${a[@]}" --json "$out/tune-$b.json" 2>&1 \
    | grep -v "^Warp \|^Module " | tee "$out/tune-$b.txt"
done
