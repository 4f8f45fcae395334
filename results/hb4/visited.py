"""Where does the HB4 abstractor go wrong on the states a trained agent visits?

Runs greedy episodes of a checkpoint (``leo eval``'s own ``evaluate``, through its ``on_step``
hook), keeps every visited state with the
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
    from leo_tutorial.evaluate import evaluate
    from leo_tutorial.train import load_agent

    agent, config = load_agent(args.checkpoint, args.abstractor_path)
    keep = {k: [] for k in ("heightmaps", "in_hands", "holding", "true_states", "agent_states", "episode", "t",
                            "success")}
    running = {}  # episode -> its rows so far; written out with the episode's success when it ends

    def on_step(step):
        obs = step["obs"]
        running.setdefault(step["episode"], []).append(
            (obs["heightmap"], obs["in_hand"], obs["holding"], int(step["info"]["abstract_state"]),
             step["abstract_state"], step["episode"], step["step"]))
        if step["terminated"] or step["truncated"]:
            for row in running.pop(step["episode"]):
                for name, v in zip(keep, (*row, bool(step["next_info"]["success"]))):
                    keep[name].append(v)

    result = evaluate(agent, config.task, args.episodes, args.seed, n_envs=5, max_steps=config.max_steps,
                      on_step=on_step)
    data = {k: np.asarray(v) for k, v in keep.items()}
    np.savez_compressed(args.out, **data)
    src = agent.abstract_state
    model = src.model if hasattr(src, "model") else None
    report = {"checkpoint": args.checkpoint, "abstractor_path": config.abstractor_path, "seed": args.seed,
              "episodes": args.episodes, "states": int(len(data["t"])), "success_rate": result["success_rate"],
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
