#!/usr/bin/env bash
# Carries the Table 1 runs in flight across machines.
#   in-flight.sh save     copies each unfinished run under /work/table1 (no summary.json yet),
#                         its checkpoint included, its lock left out, into in-flight/ here;
#                         a finished run's copy there is removed (collect.sh keeps its data).
#   in-flight.sh restore  copies in-flight/ back to /work/table1 and prints the command that
#                         continues each run (`lp3 train --resume`, same binary and settings).
set -euo pipefail
here=/work/main/docs/runs/issue31; work=/work/table1
case "${1:-}" in
  save)
    for run in "$work"/{cartpole,walker}/*/; do
      [ -d "$run" ] || continue
      row=$(basename "$(dirname "$run")"); name=$(basename "$run"); dst=$here/in-flight/$row/$name
      if [ -f "$run/summary.json" ]; then rm -rf "$dst"; continue; fi
      mkdir -p "$dst"
      for f in "$run"/*; do [ "$(basename "$f")" = lock ] || cp "$f" "$dst/"; done
      echo "saved $row/$name ($(grep -c . "$run/metrics.csv") metrics rows)"
    done ;;
  restore)
    for run in "$here"/in-flight/*/*/; do
      [ -d "$run" ] || continue
      row=$(basename "$(dirname "$run")"); name=$(basename "$run"); dst=$work/$row/$name
      [ -e "$dst" ] && { echo "$dst exists: left as it is"; continue; }
      mkdir -p "$dst" && cp "$run"/* "$dst/"
      echo "nohup nice -n 5 ./bin/lp3-ae0e7ea train --resume $dst >> $row.log 2>&1 &"
    done ;;
  *) echo "usage: in-flight.sh save|restore" >&2; exit 2 ;;
esac
