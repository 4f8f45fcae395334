#!/usr/bin/env bash
# Execute the solution notebooks (quick mode, LEO_QUICK=1) into book/lessons/, the book's
# copies with outputs and without widget state. solutions/ itself is left without outputs.
#   bash scripts/execute_solutions.sh                  # every lesson
#   bash scripts/execute_solutions.sh --stale          # only lessons whose source changed
#   bash scripts/execute_solutions.sh solutions/01_block_world.ipynb
set -euo pipefail
cd "$(dirname "$0")/.."
exec .venv/bin/python book/lessons.py "$@"
