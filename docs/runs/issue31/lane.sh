#!/bin/bash
# lane.sh PID RUN... : waits for process PID to end (0: starts at once), then trains each RUN
# (row:algo:seed, e.g. quadruped-rwrl:mo-mpo-d:100) in turn with the row's binary under
# /work/table1 and the row's flags (PROTOCOL.md): the frozen lp3-ae0e7ea for cartpole, walker
# and the quadruped row on dm_control's start (stopped), lp3-cd1df22 (the same settings; the
# quadruped starts upright as in Real-World-RL) for quadruped-rwrl and for the rows first run
# with it, humanoid and walker-run-mo (the paper's Fig. 5); lp3-5668f1e (the quadruped default
# that learns p(ε), issue 30's Q1-Q3) for quadruped-learned; a run with summary.json is skipped,
# one with a checkpoint is continued with --resume (label it *resumed*). Two lanes keep the
# 2-core machine's two runs going; lanes.log says when each run started and ended. Copy it to
# /work/table1 with mv, never cp over a copy a running lane reads, and run it there with nohup.
cd /work/table1
export LD_LIBRARY_PATH=/work/table1/bin
pid=$1; shift
while [ "$pid" != 0 ] && kill -0 "$pid" 2>/dev/null; do sleep 30; done
for r in "$@"; do
  IFS=: read row algo seed <<< "$r"
  bin=./bin/lp3-ae0e7ea
  case $row in
    cartpole) task=cartpole-swingup; cs=("balance_velocity>=-100") ;;
    walker) task=walker-walk; cs=("joint_velocity>=-100") ;;
    quadruped) task=quadruped-walk; cs=("joint_angle>=-100") ;;
    quadruped-rwrl) task=quadruped-walk; cs=("joint_angle>=-100"); bin=./bin/lp3-cd1df22 ;;
    quadruped-learned) task=quadruped-walk; cs=("joint_angle>=-100"); bin=./bin/lp3-5668f1e ;;
    humanoid) task=humanoid-walk; cs=("joint_angle>=-100"); bin=./bin/lp3-cd1df22 ;;
    walker-run-mo) task=walker-run-mo; cs=("forward>=100" "energy>=-1500"); bin=./bin/lp3-cd1df22 ;;
    *) echo "$(date -u +%H:%M) unknown row $row: $r skipped" >> lanes.log; continue ;;
  esac
  # The Real-World-RL tasks take the rows' safety coefficient; walker-run-mo has no Real-World-RL
  # constraint, so its spec is the bare task.
  spec="$task,safety_coeff=0.3"; [ "$row" = walker-run-mo ] && spec=$task
  dir=$row/${task}__${algo}__$seed
  flags=(); for c in "${cs[@]}"; do flags+=(--constraint "$c"); done
  [ -e "$dir/summary.json" ] && continue
  echo "$(date -u +%H:%M) start $dir" >> lanes.log
  if [ -e "$dir/checkpoint.bin" ]; then
    nice -n 5 "$bin" train --resume "$dir" >> "$row-$algo-$seed.log" 2>&1
  else
    nice -n 5 "$bin" train --task "$spec" --algo "$algo" "${flags[@]}" --seed "$seed" --out "$dir" >> "$row-$algo-$seed.log" 2>&1
  fi
  echo "$(date -u +%H:%M) end $dir rc=$?" >> lanes.log
done
