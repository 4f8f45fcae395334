"""What a LEO agent's pick map looks like on fresh scenes: its spread, its values on and off the
objects, and where its argmax lies. A map that reads the same on every pixel has forgotten the
scene (LEO-DQN-0 at lr 1e-3, probe P4). Prints JSON and writes ``results/fidelity/q_map_<NAME>.json``.

    .venv/bin/python studies/fidelity/q_map.py RUN_OR_CHECKPOINT --name P4 [--scenes 20]

RUN_OR_CHECKPOINT: a run folder (its newest checkpoint) or a ``checkpoints/step_N`` folder.
Scenes: the task's reset scenes on env seeds 3,000,000 + i (no choice was made on them); each map is
the one for the scene's own LEO goal (``max(s_bar - 1, 0)`` of the env's abstract state).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from leo_tutorial.atomic import atomic_write_text
from leo_tutorial.env import make_env
from leo_tutorial.training.checkpoints import load_agent

ROOT = Path(__file__).resolve().parents[2]
SCENE_SEED = 3_000_000


def pick_map_summary(checkpoint: str | Path, scenes: int = 20) -> dict:
    """The pick map of the agent at ``checkpoint`` on ``scenes`` reset scenes: its range (min, max,
    spread), the mean on object pixels (height > 1 cm) and off them, and the argmax pixels."""
    torch.set_num_threads(1)
    agent, config = load_agent(checkpoint)
    learner = agent.learner
    preset = config.network_preset()
    env = make_env(config.task, heightmap_size=preset.heightmap_size, in_hand_size=preset.in_hand_size,
                   n_rotations=preset.n_rotations)
    per_scene = []
    for i in range(scenes):
        obs, info = env.reset(seed=SCENE_SEED + i)
        heightmap = learner._images(obs["heightmap"][None])
        in_hand = learner._images(obs["in_hand"][None])
        state = np.array([int(info["abstract_state"])])
        with torch.no_grad():
            maps, _ = learner.q_xy(heightmap, in_hand, learner._goal(state, np.maximum(state - 1, 0)))
        pick = maps[0, 0].float().numpy()
        height = heightmap[0, 0].float().numpy()
        on = height > 0.01
        row, col = np.unravel_index(int(pick.argmax()), pick.shape)
        per_scene.append({"min": float(pick.min()), "max": float(pick.max()), "spread": float(pick.max() - pick.min()),
                          "mean_on_objects": float(pick[on].mean()), "mean_off_objects": float(pick[~on].mean()),
                          "argmax": [int(row), int(col)], "argmax_on_object": bool(on[row, col])})
    env.close()
    argmaxes = {tuple(s["argmax"]) for s in per_scene}
    return {"checkpoint": str(checkpoint), "task": config.task, "agent": config.agent, "lr": preset.lr,
            "scenes": scenes, "scene_seeds": [SCENE_SEED, SCENE_SEED + scenes - 1],
            "map_side": int(pick.shape[-1]),
            "mean_spread": round(float(np.mean([s["spread"] for s in per_scene])), 5),
            "mean_on_objects": round(float(np.mean([s["mean_on_objects"] for s in per_scene])), 4),
            "mean_off_objects": round(float(np.mean([s["mean_off_objects"] for s in per_scene])), 4),
            "argmax_on_object": sum(s["argmax_on_object"] for s in per_scene),
            "distinct_argmax_pixels": len(argmaxes), "per_scene": per_scene}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", help="a run folder or a checkpoints/step_N folder")
    parser.add_argument("--name", required=True, help="the record's name: results/fidelity/q_map_NAME.json")
    parser.add_argument("--scenes", type=int, default=20)
    args = parser.parse_args()
    if args.scenes < 1:
        raise SystemExit(f"--scenes {args.scenes}: give at least 1")
    record = pick_map_summary(args.checkpoint, args.scenes)
    record["command"] = (f".venv/bin/python studies/fidelity/q_map.py {args.checkpoint} --name {args.name} "
                         f"--scenes {args.scenes}")
    atomic_write_text(ROOT / "results" / "fidelity" / f"q_map_{args.name}.json", json.dumps(record, indent=2))
    print(json.dumps({k: v for k, v in record.items() if k != "per_scene"}, indent=2))


if __name__ == "__main__":
    main()
