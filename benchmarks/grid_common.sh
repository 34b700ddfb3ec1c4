# Shared by benchmarks/accuracy_grid.sh and benchmarks/local_grid.sh (sourced, not run):
# phase selection, log filtering and one ablation.py run of 32 images on cuda:0.
# Needs: out (folder), phases (comma-separated), GRID_PREFIX (file name prefix).
has() { [[ ",$phases," == *",$1,"* ]]; }
mkdir -p "$out"
export PYTHONUNBUFFERED=1
quiet() { grep -v "^Warp \|^Module \|^   " ; }
n=${GRID_IMAGES:-32}
run() {  # skeleton budget tag rows...
  local sk=$1 b=$2 tag=$3; shift 3
  local rows=(); for r in "$@"; do rows+=(--row "$r"); done
  timeout "${GRID_TIMEOUT:-280}" python3 benchmarks/ablation.py --skeleton "$sk" --budget "$b" --images "$n" --batch "$n" \
    --device cuda:0 "${rows[@]}" --json "$out/$GRID_PREFIX-$tag.json" 2>&1 | quiet | tee "$out/$GRID_PREFIX-$tag.txt"
}
