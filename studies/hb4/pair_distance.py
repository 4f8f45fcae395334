"""Where are an HB4 agent's misread states: at the bare-pair distance boundary, or elsewhere?

Plays greedy episodes of a checkpoint (``leo eval``'s ``evaluate``) and records, for every visited
state, the true abstract state, the one the agent acted on, and the centre distance (m) of the
closest pair of cubes on the ground (the distance the task's side-by-side bound, 0.036-0.070 m,
looks at). Prints success, agreement, the commonest (true, read) errors with their pair
distances, and how many errors fall in episodes that ran to the step limit.

    .venv/bin/python studies/hb4/pair_distance.py CHECKPOINT [--abstractor-path A.pt] \
        [--episodes 100] [--seed 2000000] --out results/hb4/pair_distance_NAME.json

The distance comes from the simulator (``scene.object_states()``), through a wrapper around the
env's ``_info`` installed in this process only (the envs are made in-process here).
"""
from __future__ import annotations

import argparse
import collections
import json

import numpy as np
import torch

from leo_tutorial.atomic import atomic_write_text
from leo_tutorial.env import block_env, tasks
from leo_tutorial.training.evaluate import evaluate
from leo_tutorial.training import load_agent

_plain_info = block_env.BlockConstructionEnv._info


def _info_with_pair_distance(self, **extra):
    info = _plain_info(self, **extra)
    cubes = [o for o in self.scene.object_states() if o.kind == tasks.CUBE and tasks.on_ground(o)]
    dists = [tasks._xy_dist(a, b) for i, a in enumerate(cubes) for b in cubes[i + 1:]]
    info["closest_ground_pair_m"] = min(dists) if dists else float("nan")
    return info


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint")
    p.add_argument("--abstractor-path", default=None)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=2_000_000, help="episode i uses seed SEED + i (test seeds)")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    torch.set_num_threads(1)
    block_env.BlockConstructionEnv._info = _info_with_pair_distance
    agent, config = load_agent(args.checkpoint, args.abstractor_path)
    rows = []

    def on_step(step):
        rows.append((step["episode"], int(step["info"]["abstract_state"]), step["abstract_state"],
                     step["info"]["closest_ground_pair_m"]))

    result = evaluate(agent, config.task, args.episodes, args.seed, n_envs=5, max_steps=config.max_steps,
                      on_step=on_step)
    episode = np.array([r[0] for r in rows])
    true, read, dist = (np.array([r[k] for r in rows]) for k in (1, 2, 3))
    wrong = true != read
    limit = config.max_steps or tasks.get_task(config.task).max_steps
    length = collections.Counter(episode.tolist())
    errors = collections.Counter(zip(true[wrong].tolist(), read[wrong].tolist()))
    report = {
        "checkpoint": args.checkpoint, "abstractor_path": args.abstractor_path, "seed": args.seed,
        "episodes": args.episodes, "success_rate": result["success_rate"], "states": len(rows),
        "agreement": float(1 - wrong.mean()), "wrong_states": int(wrong.sum()),
        "episodes_with_errors": len(set(episode[wrong].tolist())),
        "errors_in_step_limit_episodes": int(sum(wrong[episode == e].sum() for e in length
                                                 if length[e] == limit)),
        "errors": [{"true": t, "read": r, "states": n,
                    "closest_ground_pair_m": [round(float(x), 4) for x in
                                              np.sort(dist[wrong & (true == t) & (read == r)])]}
                   for (t, r), n in errors.most_common()],
    }
    atomic_write_text(args.out, json.dumps(report, indent=1) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k != "errors"}, indent=1))
    for e in report["errors"][:8]:
        d = e["closest_ground_pair_m"]
        print(f"true {e['true']} read {e['read']}: {e['states']} states, closest ground pair {min(d):.3f}-{max(d):.3f} m")


if __name__ == "__main__":
    main()
