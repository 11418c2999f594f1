#!/usr/bin/env bash
# Carries issue 30's runs in flight (/work/issue30/q*/) across machines, as issue 31's
# in-flight.sh carries the Table 1 rows.
#   in-flight.sh save     copies each unfinished run (no summary.json), checkpoint included, lock
#                         left out, into in-flight/ here; removes the copy of a finished one.
#   in-flight.sh restore  copies them back and prints the command that continues each
#                         (`lp3 train --resume`, the run's own binary: lp3-5668f1e, the commit
#                         that made Q1 the quadruped default; rebuild it from that commit).
set -euo pipefail
here=/work/main/docs/runs/issue30; work=/work/issue30
bin=$work/bin/lp3-5668f1e; sha=fbf89591291008816be3aaa2580c4c8ecd09afcec66f0d57c10c7eaca2de0ec6
case "${1:-}" in
  save)
    for run in "$work"/q*/; do
      [ -d "$run" ] || continue
      name=$(basename "$run"); dst=$here/in-flight/$name
      if [ -f "$run/summary.json" ]; then rm -rf "$dst"; continue; fi
      [ -f "$run/checkpoint.bin" ] || { echo "$name: no checkpoint yet, not saved"; continue; }
      rm -rf "$dst"; mkdir -p "$dst"
      for f in "$run"/*; do [ "$(basename "$f")" = lock ] || cp "$f" "$dst/"; done
      echo "saved $name"
    done ;;
  restore)
    [ "$(sha256sum "$bin" | cut -d' ' -f1)" = "$sha" ] || { echo "$bin is not lp3-5668f1e" >&2; exit 1; }
    for run in "$here"/in-flight/*/; do
      [ -d "$run" ] || continue
      dst=$work/$(basename "$run")
      [ -e "$dst" ] && { echo "$dst exists: left as it is"; continue; }
      mkdir -p "$dst" && cp "$run"/* "$dst/"
      echo "cd $work && nohup nice -n 5 $bin train --resume $dst >> $work/$(basename "$run").log 2>&1 &"
    done ;;
  *) echo "usage: in-flight.sh save|restore" >&2; exit 2 ;;
esac
