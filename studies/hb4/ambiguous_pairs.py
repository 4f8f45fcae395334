"""How much of the HB4 abstractor's disagreement on an agent's visited states comes from scenes
that start with two cubes just past the task's "side by side" tolerance?

``SIDE_BY_SIDE`` counts two cubes 0.036-0.070 m apart (centre to centre) as a base pair; a reset
spaces cubes at least 2.4 block sizes = 0.072 m apart (BulletArm's spacing). So many reset scenes
hold a pair 0.072-0.080 m apart: 2-10 mm, half a pixel to two pixels at 64 px (4.7 mm per
pixel), from a scene the task calls a base. The abstractor cannot always tell them apart; the
agent then builds the whole house on them. Until 2026-12-17 the task never called that house
built; since then a pair that carries the brick counts at any distance, as in BulletArm's own
labels (``leo_tutorial.env.tasks._pair_stage``), so only the bare-pair reading is wrong there.
The npz files under ``visited_v2/`` are labelled with the new rule, the older ones with the old.

For each episode of a ``visited.py`` npz (episode e uses env seed SEED + e), this finds the
closest cube pair of the reset scene, and splits the agreement between episodes whose closest
pair lies in the band and the others.

    .venv/bin/python studies/hb4/ambiguous_pairs.py --seed 5000000 results/hb4/visited_onpolicy_s*_1000_seed5M.npz \
        --out results/hb4/ambiguous_pairs.json
"""
from __future__ import annotations

import argparse
import json
import math

import numpy as np


def closest_cube_pair(task: str, seeds) -> dict:
    """{seed: centre distance (m) of the closest two cubes of the reset scene}."""
    import gymnasium as gym

    from leo_tutorial.env import env_id
    from leo_tutorial.env.tasks import CUBE

    env = gym.make(env_id(task), heightmap_size=64, in_hand_size=12).unwrapped
    out = {}
    try:
        for seed in seeds:
            env.reset(seed=int(seed))
            cubes = [o for o in env.scene.object_states() if o.kind == CUBE]
            out[int(seed)] = min(math.hypot(a.position[0] - b.position[0], a.position[1] - b.position[1])
                                 for k, a in enumerate(cubes) for b in cubes[k + 1:])
    finally:
        env.close()
    return out


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("visited", nargs="+")
    p.add_argument("--seed", type=int, required=True, help="the visited.py --seed the files were made with")
    p.add_argument("--band", type=float, nargs=2, default=(0.070, 0.075), metavar=("LO", "HI"))
    p.add_argument("--out", default=None)
    args = p.parse_args()
    lo, hi = args.band
    rows = []
    for path in args.visited:
        with np.load(path) as f:
            y, a, ep, success = f["true_states"], f["agent_states"], f["episode"], f["success"]
        dist = closest_cube_pair("HB4", [args.seed + int(e) for e in np.unique(ep)])
        in_band = np.array([lo <= dist[args.seed + int(e)] < hi for e in ep])
        episodes = sorted({int(e) for e in ep[in_band]})
        right = a == y
        rows.append({
            "visited": path, "band_m": [lo, hi], "episodes": int(len(np.unique(ep))),
            "episodes_in_band": len(episodes),
            "failed_in_band": sum(not bool(success[ep == e][0]) for e in episodes),
            "failed_elsewhere": sum(not bool(success[ep == e][0]) for e in np.unique(ep) if int(e) not in episodes),
            "states_in_band": int(in_band.sum()), "agreement_in_band": round(float(right[in_band].mean()), 4),
            "states_elsewhere": int((~in_band).sum()), "agreement_elsewhere": round(float(right[~in_band].mean()), 4),
            "agreement_all": round(float(right.mean()), 4),
            "agreement_in_failed_episodes": round(float(right[~success].mean()), 4) if (~success).any() else None,
            "agreement_in_successful_episodes": round(float(right[success].mean()), 4),
        })
        print(json.dumps(rows[-1]))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
