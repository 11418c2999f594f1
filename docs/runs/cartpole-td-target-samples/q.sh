#!/bin/bash
cd /tmp/s6
for seed in 0 1; do
  for c in base m20; do
    rm -rf $c-s$seed
    ./lp3 train --config $c.toml --task cartpole-swingup --algo mo-mpo --steps 25000 --seed $seed --out $c-s$seed > $c-s$seed.log 2>&1
  done
done
