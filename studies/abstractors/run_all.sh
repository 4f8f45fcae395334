#!/bin/bash
# The abstractor measurements written to results/abstractors/: one run at a time, 1 torch thread
# (steadier than 2 on a shared 2-core machine). STEPS is the number of batch-32 updates.
set -e
cd "$(dirname "$0")/../.."
STEPS=${STEPS:-3000}
for T in ${TASKS:-HB2 HB4 BS HB1 HB3}; do
  /usr/bin/time -f "%e s wall" .venv/bin/leo abstractor train --task $T --steps $STEPS --threads 1 --no-progress \
    --out results/abstractors/${T}_cpu_invariant.pt --report results/abstractors/${T}_cpu_invariant.json
done
