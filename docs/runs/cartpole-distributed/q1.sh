#!/bin/bash
cd /tmp/dist
rm -rf threads1 remote1
/usr/bin/time -f "%e s" ./lp3 train --config threads1.toml --out threads1 > threads1.log 2>&1
./lp3 actor --broker redis://127.0.0.1:6400/0 --run cartpole-remote1 --id host-a --envs 1 > actor1-a.log 2>&1 &
./lp3 actor --broker redis://127.0.0.1:6400/0 --run cartpole-remote1 --id host-b --envs 1 > actor1-b.log 2>&1 &
/usr/bin/time -f "%e s" ./lp3 train --config remote1.toml --out remote1 --broker redis://127.0.0.1:6400/0 --run-id cartpole-remote1 > remote1.log 2>&1
wait
