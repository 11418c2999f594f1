#!/bin/bash
# Waits for quadruped-rwrl 102 (pid 28732), then issue 30's Q3 (the quadruped default on
# acceptance seed 201, no config), then lane A's rest of the Table 1 queue.
while kill -0 28732 2>/dev/null; do sleep 30; done
echo "$(date -u +%H:%M) start issue30/q3-quadruped-default-seed201" >> /work/table1/lanes.log
cd /work/issue30 && LD_LIBRARY_PATH=/work/table1/bin nice -n 5 ./bin/lp3-5668f1e train --task quadruped-walk,safety_coeff=0.3 --algo mo-mpo-d --constraint "joint_angle>=-100" --seed 201 --out q3-quadruped-default-seed201 >> q3.log 2>&1
echo "$(date -u +%H:%M) end issue30/q3-quadruped-default-seed201 rc=$?" >> /work/table1/lanes.log
cd /work/table1 && ./lane.sh 0 humanoid:mo-mpo-d:100 walker:ls:103
