#!/bin/bash
# Waits for issue 30's Q3 (pid 15148), then lane A's Table 1 queue: walker LS 103 (the walker LS
# row's default is not changing), then humanoid (its default, the `*` entry, is under question
# after Q1: next session decides before it runs long).
while kill -0 15148 2>/dev/null; do sleep 30; done
echo "$(date -u +%H:%M) end issue30/q3-quadruped-default-seed201 (pid 15148 gone)" >> /work/table1/lanes.log
cd /work/table1 && ./lane.sh 0 walker:ls:103 humanoid:mo-mpo-d:100
