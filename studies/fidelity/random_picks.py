"""How often a uniformly random first action grasps something: the signal LEO-DQN-0 and DQN-0 start
from (no demonstrations; epsilon-greedy exploration draws pixels and rotations uniformly, as
``ASRAgent.act`` does). Prints JSON and writes ``results/fidelity/random_picks_<TASK>.json``.

    .venv/bin/python studies/fidelity/random_picks.py --task HB2 --episodes 300
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from leo_tutorial.atomic import atomic_write_text
from leo_tutorial.env import make_env
from leo_tutorial.networks import PRESETS

ROOT = Path(__file__).resolve().parents[2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="HB2")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--preset", default="cpu-film", help="the network preset whose rotations are drawn")
    parser.add_argument("--seed", type=int, default=10_000, help="env seeds seed ... seed + episodes - 1")
    args = parser.parse_args()
    rotations = PRESETS[args.preset].n_rotations
    env = make_env(args.task)
    rng = np.random.default_rng(0)
    held = 0
    for i in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + i)
        height, width = np.asarray(obs["heightmap"]).shape[-2:]
        obs, *_ = env.step(np.array([rng.integers(0, height), rng.integers(0, width), rng.integers(0, rotations)]))
        held += int(obs["holding"])
    record = {"task": args.task, "episodes": args.episodes, "env_seeds": [args.seed, args.seed + args.episodes - 1],
              "rotations": rotations, "heightmap": [int(height), int(width)], "holding_after_one_random_pick": held,
              "rate": round(held / args.episodes, 4),
              "command": f".venv/bin/python studies/fidelity/random_picks.py --task {args.task} --episodes {args.episodes}"}
    atomic_write_text(ROOT / "results" / "fidelity" / f"random_picks_{args.task}.json", json.dumps(record, indent=2))
    print(json.dumps(record))


if __name__ == "__main__":
    main()
