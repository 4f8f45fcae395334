#!/usr/bin/env bash
# Launch one recorded training run in the background:
#   bash studies/runs/launch.sh [--wait] NAME [leo train args...]
# writes $LEO_RUNS_DIR/NAME/{command.txt,started.txt,stdout.txt,stderr.txt,finished.txt} and the
# run itself in $LEO_RUNS_DIR/NAME/run (log.csv, log.jsonl, config.json; checkpoints are not
# committed). LEO_RUNS_DIR defaults to results/runs; --wait runs in the foreground instead.
set -euo pipefail
cd "$(dirname "$0")/../.."
wait_for_it=0
if [ "${1:-}" = "--wait" ]; then wait_for_it=1; shift; fi
name=$1; shift
dir=${LEO_RUNS_DIR:-results/runs}/$name
mkdir -p "$dir"
cmd=(.venv/bin/leo train "$@" --out "$dir/run" --progress false)
printf '%q ' "${cmd[@]}" > "$dir/command.txt"; echo >> "$dir/command.txt"
date -u +%FT%TZ > "$dir/started.txt"
job="$(printf '%q ' "${cmd[@]}") > '$dir/stdout.txt' 2> '$dir/stderr.txt'; echo \"exit \$? \$(date -u +%FT%TZ)\" > '$dir/finished.txt'"
if [ $wait_for_it = 1 ]; then
  bash -c "$job"; echo "finished $name: $(cat "$dir/finished.txt")"
else
  nohup bash -c "$job" >/dev/null 2>&1 &
  echo "started $name (pid $!)"
fi
