#!/bin/bash
# Re-certifies a finished LP3[MO-MPO-D] run with other certification settings, from its final
# checkpoint: the copy resumes at its last learner step, so it trains nothing and only exports,
# certifies and evaluates again. Certification does not change training, so the result is what
# the run would have exported with these settings.
#   recertify.sh RUN_DIR OUT_DIR EPISODES CONFIDENCE
# e.g. recertify.sh runs/repro-walker/walker-walk__mo-mpo-d__0 w0-e5-z1.645 5 1.645
set -euo pipefail
run=$1 out=$2 episodes=$3 z=$4
rm -rf "$out"; cp -r "$run" "$out"; rm -rf "$out/plots"
sed -i "s/^certify_episodes = .*/certify_episodes = $episodes/" "$out/config.toml"
if grep -q '^certify_confidence' "$out/config.toml"; then
  sed -i "s/^certify_confidence = .*/certify_confidence = $z/" "$out/config.toml"
else
  sed -i "s/^certify_episodes = .*/&\ncertify_confidence = $z/" "$out/config.toml"
fi
lp3 train --resume "$out"
lp3 eval "$out" --episodes 10 --percentiles 0.05,0.1,0.25,0.5,0.75,0.9,0.95 --json > "$out.eval.json"
lp3 eval "$out" --episodes 50 --percentiles 0.5 --json > "$out.eval50.json"
