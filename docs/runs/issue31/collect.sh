#!/usr/bin/env bash
# Copies the finished Table 1 runs (those with summary.json) and each row's report.md into the
# repository's docs/runs/issue31/, without checkpoints or locks.
set -euo pipefail
for row in cartpole walker quadruped quadruped-rwrl quadruped-learned humanoid walker-run-mo; do
  src=/work/table1/$row; dst=/work/main/docs/runs/issue31/$row
  [ -d "$src" ] || continue
  mkdir -p "$dst"
  [ -f "$src/report.md" ] && cp "$src/report.md" "$dst/"
  for run in "$src"/*/; do
    [ -f "$run/summary.json" ] || continue
    name=$(basename "$run")
    # A repro restarted later rewrites a finished run's summary.json (its timing fields differ
    # in the last digits): the first copy stays.
    [ -f "$dst/$name/summary.json" ] && continue
    mkdir -p "$dst/$name"
    for f in config.toml metrics.csv eval.csv preference.csv summary.json policy.lp3 front.json; do
      [ -f "$run/$f" ] && cp "$run/$f" "$dst/$name/"
    done
  done
done
