#!/usr/bin/env bash
# Launch one recorded training run in the background:
#   bash results/runs/launch.sh NAME [leo train args...]
# writes results/runs/NAME/{command.txt,started.txt,stdout.txt,stderr.txt,finished.txt} and the
# run itself in results/runs/NAME/run (log.csv, log.jsonl, config.json; checkpoints are not committed).
set -euo pipefail
cd "$(dirname "$0")/../.."
name=$1; shift
dir=results/runs/$name
mkdir -p "$dir"
cmd=(.venv/bin/leo train "$@" --out "$dir/run" --progress false)
printf '%q ' "${cmd[@]}" > "$dir/command.txt"; echo >> "$dir/command.txt"
date -u +%FT%TZ > "$dir/started.txt"
nohup bash -c "$(printf '%q ' "${cmd[@]}") > '$dir/stdout.txt' 2> '$dir/stderr.txt'; echo \"exit \$? \$(date -u +%FT%TZ)\" > '$dir/finished.txt'" >/dev/null 2>&1 &
echo "started $name (pid $!)"
