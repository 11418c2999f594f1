#!/bin/bash
# lane.sh PID RUN... : waits for process PID to end (0: starts at once), then trains each RUN
# (row:algo:seed, e.g. quadruped-rwrl:mo-mpo-d:100) in turn with the row's binary under
# /work/table1 and the row's flags (PROTOCOL.md): the frozen lp3-ae0e7ea for cartpole, walker
# and the quadruped row on dm_control's start (stopped), lp3-cd1df22 (the same settings; the
# quadruped starts upright as in Real-World-RL) for quadruped-rwrl; a run with summary.json is skipped, one with a checkpoint
# is continued with --resume (label it *resumed*). Two lanes keep the 2-core machine's two runs
# going; lanes.log says when each run started and ended. Copy it to /work/table1 and run it
# there with nohup.
cd /work/table1
export LD_LIBRARY_PATH=/work/table1/bin
pid=$1; shift
while [ "$pid" != 0 ] && kill -0 "$pid" 2>/dev/null; do sleep 30; done
for r in "$@"; do
  IFS=: read row algo seed <<< "$r"
  bin=./bin/lp3-ae0e7ea
  case $row in
    cartpole) task=cartpole-swingup; c="balance_velocity>=-100" ;;
    walker) task=walker-walk; c="joint_velocity>=-100" ;;
    quadruped) task=quadruped-walk; c="joint_angle>=-100" ;;
    quadruped-rwrl) task=quadruped-walk; c="joint_angle>=-100"; bin=./bin/lp3-cd1df22 ;;
    *) echo "$(date -u +%H:%M) unknown row $row: $r skipped" >> lanes.log; continue ;;
  esac
  spec="$task,safety_coeff=0.3"; dir=$row/${task}__${algo}__$seed
  [ -e "$dir/summary.json" ] && continue
  echo "$(date -u +%H:%M) start $dir" >> lanes.log
  if [ -e "$dir/checkpoint.bin" ]; then
    nice -n 5 "$bin" train --resume "$dir" >> "$row-$algo-$seed.log" 2>&1
  else
    nice -n 5 "$bin" train --task "$spec" --algo "$algo" --constraint "$c" --seed "$seed" --out "$dir" >> "$row-$algo-$seed.log" 2>&1
  fi
  echo "$(date -u +%H:%M) end $dir rc=$?" >> lanes.log
done
