#!/usr/bin/env bash
# The preset study: HB1 LEO-SDQfD-5 with the perfect abstractor (so that only the Q-networks
# change), seed 0, 1000 updates, 50 eval episodes every 250, one torch thread per run, run one
# after another. Usage: bash studies/preset_study/run.sh [PRESET...]   (default: all four)
set -euo pipefail
cd "$(dirname "$0")/../.."
export LEO_RUNS_DIR=results/preset_study
common=(--task HB1 --agent leo-sdqfd --demos 5 --abstractor true --seed 0 --updates 1000
        --eval-every 250 --eval-episodes 50 --checkpoint-every 250 --threads 1)
variants=("$@")
[ ${#variants[@]} -gt 0 ] || variants=(cpu cpu-plain cpu-wide cpu-128)
for v in "${variants[@]}"; do
  case $v in
    cpu-plain) bash studies/runs/launch.sh --wait hb1-$v "${common[@]}" --preset cpu --equivariant false ;;
    *)         bash studies/runs/launch.sh --wait hb1-$v "${common[@]}" --preset "$v" ;;
  esac
done
