#!/usr/bin/env bash
# Run the six flume cases of the reference study with both models (JOBS at a time, default
# 2; JOBS=1 for wall times of an otherwise idle machine: a serial run uses a second core part
# of the time, run.overlap), then the report comparing them. The wall time of each run is in
# its summary.json ("wall_time"). Usage: [JOBS=N] scripts/run_flume_cases.sh [OUT_DIR] [extra bedload run options]
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-runs}"
shift || true
mkdir -p "$out"
jobs=()
for case in S1 S2 S3 H1 H2 H3; do
    for model in saltation collision; do
        jobs+=("$case $model")
    done
done
run_one() {
    set -- $1
    .venv/bin/bedload run "$1" --model "$2" --out "$out/$1-$2" --force --no-progress --json "${@:3}" \
        > "$out/$1-$2.json" 2> "$out/$1-$2.err" || echo "$1 $2 failed: see $out/$1-$2.err"
}
export -f run_one
export out
printf '%s\n' "${jobs[@]}" | xargs -P "${JOBS:-2}" -I{} bash -c 'run_one "{}"'
.venv/bin/bedload report "$out"/S1-saltation "$out"/S1-collision "$out"/H3-saltation "$out"/H3-collision \
    --out "$out/report-S1-H3"
.venv/bin/bedload report "$out"/*-saltation "$out"/*-collision --out "$out/report-all"
