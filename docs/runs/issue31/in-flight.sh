#!/usr/bin/env bash
# Carries the Table 1 runs in flight across machines.
#   in-flight.sh save     copies each unfinished run under /work/table1 (no summary.json yet),
#                         its checkpoint included, its lock and temporary files left out, into
#                         in-flight/ here; a finished run's copy there is removed (collect.sh
#                         keeps its data). Commit in-flight/ afterwards.
#   in-flight.sh restore  copies in-flight/ back to /work/table1 and prints the command that
#                         continues each run (`lp3 train --resume`, same binary and settings);
#                         it refuses a copy without a checkpoint, and a binary other than the
#                         row's (the frozen lp3-ae0e7ea; lp3-cd1df22 for quadruped-rwrl,
#                         humanoid and walker-run-mo; lp3-5668f1e for quadruped-learned and
#                         for issue 30's ablations in flight, issue30/).
# The quadruped row on dm_control's start (quadruped/) is closed: its stopped runs are not carried.
set -euo pipefail
here=/work/main/docs/runs/issue31; work=/work/table1
frozen=e6fbda6bc929dcac6d4f4d07231f3f52158dbb49ec30fc77c121f01826f87c46
upright=77af58c5b5940fb24cbf6e2da1e77956fde826595996b3a4521f2c12cfecda47
learned=fbf89591291008816be3aaa2580c4c8ecd09afcec66f0d57c10c7eaca2de0ec6
# The binary of a row and its sha256.
binary() {
  case $1 in
    quadruped-learned|issue30) echo "$work/bin/lp3-5668f1e $learned" ;;
    quadruped-rwrl|humanoid|walker-run-mo) echo "$work/bin/lp3-cd1df22 $upright" ;;
    *) echo "$work/bin/lp3-ae0e7ea $frozen" ;;
  esac
}
case "${1:-}" in
  save)
    for run in "$work"/{cartpole,walker,quadruped-rwrl,quadruped-learned,humanoid,walker-run-mo,issue30}/*/; do
      [ -d "$run" ] || continue
      row=$(basename "$(dirname "$run")"); name=$(basename "$run"); dst=$here/in-flight/$row/$name
      if [ -f "$run/summary.json" ]; then rm -rf "$dst"; continue; fi
      [ -f "$run/checkpoint.bin" ] || { echo "$row/$name: no checkpoint yet, not saved"; continue; }
      rm -rf "$dst"; mkdir -p "$dst"
      for f in "$run"/*; do
        case "$(basename "$f")" in lock|*.tmp) ;; *) cp "$f" "$dst/" ;; esac
      done
      echo "saved $row/$name ($(($(wc -l < "$run/metrics.csv") - 1)) metrics rows)"
    done ;;
  restore)
    for run in "$here"/in-flight/*/*/; do
      [ -d "$run" ] || continue
      row=$(basename "$(dirname "$run")"); name=$(basename "$run"); dst=$work/$row/$name
      read -r bin sha <<< "$(binary "$row")"
      [ -x "$bin" ] || { echo "$bin missing: PROTOCOL.md says how it is rebuilt" >&2; exit 1; }
      [ "$(sha256sum "$bin" | cut -d' ' -f1)" = "$sha" ] || { echo "$bin is not the row's binary" >&2; exit 1; }
      [ -f "$run/checkpoint.bin" ] || { echo "$run has no checkpoint: not restored" >&2; continue; }
      [ -e "$dst" ] && { echo "$dst exists: left as it is"; continue; }
      mkdir -p "$dst" && cp "$run"/* "$dst/"
      echo "cd $work && LD_LIBRARY_PATH=$work/bin nohup nice -n 5 $bin train --resume $dst >> $work/$row.log 2>&1 &"
    done ;;
  *) echo "usage: in-flight.sh save|restore" >&2; exit 2 ;;
esac
