#!/bin/bash
# Invariant vs CNN abstractor with a quarter of the paper's samples per class (HB4: 250, HB2: 125),
# same data, seed, steps and held-out set (200 episodes, seed 10000). One run at a time, 1 thread.
set -e
cd "$(dirname "$0")/../.."
STEPS=${STEPS:-3000}
for spec in ${SPECS:-HB4:250 HB2:125}; do
  T=${spec%%:*}; N=${spec##*:}
  for kind in invariant cnn; do
    flag=""; [ $kind = cnn ] && flag="--cnn"
    /usr/bin/time -f "%e s wall" .venv/bin/leo abstractor train --task $T $flag --samples-per-class $N \
      --steps $STEPS --threads 1 --no-progress --out data/abstractor/checkpoints/${T}_n${N}_${kind}.pt \
      --report results/abstractors/compare_${T}_n${N}_${kind}.json
  done
done
