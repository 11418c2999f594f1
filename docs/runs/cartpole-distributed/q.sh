#!/bin/bash
cd /tmp/dist
rm -rf threads remote
/usr/bin/time -f "%e s" ./lp3 train --config threads.toml --out threads > threads.log 2>&1
./lp3 actor --broker redis://127.0.0.1:6400/0 --run cartpole-remote --id host-a --envs 1 > actor-a.log 2>&1 &
./lp3 actor --broker redis://127.0.0.1:6400/0 --run cartpole-remote --id host-b --envs 1 > actor-b.log 2>&1 &
/usr/bin/time -f "%e s" ./lp3 train --config remote.toml --out remote --broker redis://127.0.0.1:6400/0 --run-id cartpole-remote > remote.log 2>&1
wait
