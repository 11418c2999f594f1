#!/usr/bin/env bash
# The cartpole_learns test's configuration (lp3-train/tests/cartpole_learns.rs) at seeds 0-4,
# one after another; each run evaluated by lp3 eval over 10 episodes.
cd /work/cartpole-learns
for s in 0 1 2 3 4; do
  ./lp3-57db2b0 train --config seed$s.toml --out run$s --quiet > run$s.log 2>&1
  ./lp3-57db2b0 eval run$s --episodes 10 --json > eval$s.json 2>> run$s.log
done
