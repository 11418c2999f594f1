#!/usr/bin/env bash
# Copies the cartpole_learns seed runs (configs, evaluations, summaries, metrics) into the repo.
set -euo pipefail
dst=/work/main/docs/runs/cartpole-learns
mkdir -p "$dst"
cp /work/cartpole-learns/run.sh /work/cartpole-learns/collect.sh "$dst/"
for s in 0 1 2 3 4; do
  [ -f /work/cartpole-learns/eval$s.json ] || continue
  mkdir -p "$dst/seed$s"
  cp /work/cartpole-learns/seed$s.toml "$dst/seed$s/config.toml"
  cp /work/cartpole-learns/eval$s.json "$dst/seed$s/eval.json"
  cp /work/cartpole-learns/run$s/summary.json /work/cartpole-learns/run$s/metrics.csv "$dst/seed$s/"
done
