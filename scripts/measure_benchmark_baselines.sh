#!/usr/bin/env bash
# The benchmark's baseline figures in README.md ("Results") and docs/eval.md ("Sanity of the benchmark"),
# re-measured on the current split version. 2-core CPU: about 15 min for test at half resolution
# (oracle and heuristic), 10 min for val and smoke (four baselines each, full resolution).
#   bash scripts/measure_benchmark_baselines.sh [OUT]     (default OUT: runs/baselines)
set -euo pipefail
OUT=${1:-runs/baselines}
S="--split test --image-scale 0.5 --workers 2 --no-progress"
for b in oracle heuristic; do
  unilm-nav eval --baseline "$b" $S --out "$OUT/test/$b"
done
unilm-nav eval compare "$OUT/test/oracle" "$OUT/test/heuristic" --out "$OUT/test/compare"
for split in val smoke; do
  for b in oracle heuristic no_last_mile random; do
    unilm-nav eval --baseline "$b" --split "$split" --workers 2 --no-progress --out "$OUT/$split/$b"
  done
  unilm-nav eval compare "$OUT/$split"/{oracle,heuristic,no_last_mile,random} --out "$OUT/$split/compare"
done
echo "tables: $OUT/{test,val,smoke}/compare/compare.md; README's figure: $OUT/test/compare/compare_stage_rates.png"
