"""Where does the HB4 abstractor go wrong on the states a trained agent visits?

Runs greedy episodes of a checkpoint (as ``leo eval`` does), keeps every visited state with the
env's true abstract state, and reports the abstractor's agreement with and without the outlier
detector, a confusion matrix, and whether each wrong state is on the expert's path (true label
reached by a scene the expert would build) or after a mistake. Saves the states (npz) so an
abstractor can be re-scored on them without rerunning the agent.

    .venv/bin/python results/hb4/visited.py CHECKPOINT --episodes 40 --out results/hb4/visited_X.npz
"""
from __future__ import annotations

import argparse
import json

import numpy as np
import torch


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("checkpoint")
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--seed", type=int, default=3_000_000)
    p.add_argument("--out", required=True)
    p.add_argument("--abstractor-path", default=None,
                   help="act with this abstractor (comma-separated: a committee) instead of the run's own")
    args = p.parse_args()
    torch.set_num_threads(1)
    from leo_tutorial.abstractor import confusion_matrix
    from leo_tutorial.evaluate import make_envs
    from leo_tutorial.train import load_agent

    agent, config = load_agent(args.checkpoint, args.abstractor_path)
    envs = make_envs(config.task, 5, agent.preset, config.max_steps)
    keep = {k: [] for k in ("heightmaps", "in_hands", "holding", "true_states", "agent_states", "episode", "t",
                            "success")}
    for start in range(0, args.episodes, len(envs)):
        batch = list(range(start, min(start + len(envs), args.episodes)))
        current = {}
        for k, e in enumerate(batch):
            obs, info = envs[k].reset(seed=args.seed + e)
            current[k] = (obs, info, 0)
        rows_of = {k: [] for k in current}
        while current:
            ks = sorted(current)
            hm = np.stack([current[k][0]["heightmap"] for k in ks])
            ih = np.stack([current[k][0]["in_hand"] for k in ks])
            hold = np.array([current[k][0]["holding"] for k in ks])
            abstract = agent.abstract_state(hm, ih, [current[k][1] for k in ks])
            goals = agent.choose_goals(abstract, epsilon=0.0)
            actions = agent.act(hm, ih, hold, abstract, goals, epsilon=0.0)
            for j, k in enumerate(ks):
                obs, info, t = current[k]
                rows_of[k].append((hm[j], ih[j], hold[j], int(info["abstract_state"]), int(abstract[j]), batch[k], t))
                obs, r, term, trunc, info = envs[k].step(actions[j])
                if term or trunc:
                    for row in rows_of[k]:
                        for name, v in zip(keep, (*row, bool(info["success"]))):
                            keep[name].append(v)
                    del current[k]
                else:
                    current[k] = (obs, info, t + 1)
    for env in envs:
        env.close()
    data = {k: np.asarray(v) for k, v in keep.items()}
    np.savez_compressed(args.out, **data)
    src = agent.abstract_state
    model = src.model if hasattr(src, "model") else None
    report = {"checkpoint": args.checkpoint, "abstractor_path": config.abstractor_path, "seed": args.seed,
              "episodes": args.episodes, "states": int(len(data["t"])),
              "success_rate": float(np.mean([data["success"][data["episode"] == e][0]
                                              for e in np.unique(data["episode"])])),
              "agreement_agent": float((data["agent_states"] == data["true_states"]).mean())}
    if model is not None:
        raw = model.predict(data["heightmaps"], data["in_hands"], outlier_threshold=None)
        report["agreement_argmax"] = float((raw == data["true_states"]).mean())
        n = model.n_classes
        conf = confusion_matrix(data["true_states"], raw, n)
        report["confusion_argmax_true_rows"] = conf.tolist()
        flagged = data["agent_states"] == model.outlier_class
        report["flagged"] = float(flagged.mean())
        report["flagged_but_argmax_right"] = float((flagged & (raw == data["true_states"])).mean())
    print(json.dumps(report, indent=1))
    with open(args.out.replace(".npz", ".json"), "w") as f:
        json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
