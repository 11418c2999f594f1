#!/bin/bash
# w-lane.sh PID SEED... : waits for process PID to end (0: at once), then runs issue 30's walker
# ablation W (the walker default with the quadruped's support 0.005-0.5 and p(ε) learned from
# 60k of 300k steps; config /work/table1/configs/w1-walker.toml, README.md here) on each tuning
# SEED in turn, with the binary of 5668f1e, under /work/table1/issue30/. A run with
# summary.json is skipped, one with a checkpoint is continued with --resume (label it
# *resumed*); lanes.log says when each started and ended. Run it from /work/table1 with nohup.
cd /work/table1
export LD_LIBRARY_PATH=/work/table1/bin
pid=$1; shift
while [ "$pid" != 0 ] && kill -0 "$pid" 2>/dev/null; do sleep 30; done
for seed in "$@"; do
  n=$((seed + 1)); dir=issue30/w$n-walker-support-0.5-warmup-60k-seed$seed
  [ -e "$dir/summary.json" ] && continue
  echo "$(date -u +%H:%M) start $dir" >> lanes.log
  if [ -e "$dir/checkpoint.bin" ]; then
    nice -n 5 ./bin/lp3-5668f1e train --resume "$dir" >> "issue30-w$n.log" 2>&1
  else
    sed "s/^seed = .*/seed = $seed/" configs/w1-walker.toml > "configs/w$n-walker.toml"
    nice -n 5 ./bin/lp3-5668f1e train --config "configs/w$n-walker.toml" --out "$dir" >> "issue30-w$n.log" 2>&1
  fi
  echo "$(date -u +%H:%M) end $dir rc=$?" >> lanes.log
done
