"""How a state abstractor reads the hand holding the wrong object, before and after training on
the wrong-pick scenes (``leo_tutorial.abstractor.scenes.wrong_pick_scenes``). Prints JSON and writes
``results/fidelity/wrong_picks_<TASK>.json``; the retrained abstractor goes to
``results/abstractors/<TASK>_cpu_invariant_wrongpicks.pt``.

    .venv/bin/python studies/fidelity/wrong_picks.py --task HB2 --episodes 250 --test-episodes 50

1. Held-out wrong-pick scenes: ``--test-episodes`` expert episodes of a seed no training data uses
   (7,000,000), each scene labelled "nothing built" (2N - 2) by construction.
2. The shipped abstractor (trained on expert states only) on them: how many it reads as "nothing
   built", and what it reads instead.
3. A new abstractor, trained exactly as the shipped one was (``leo abstractor train --task TASK
   --steps 3000 --threads 1``: seed 0, the paper's samples per class, 200 held-out episodes) plus the
   wrong-pick scenes of ``--episodes`` more expert episodes; the same scenes scored again, and its
   held-out expert accuracy beside the shipped one's.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from leo_tutorial.abstractor import load_abstractor, train_abstractor
from leo_tutorial.abstractor.scenes import wrong_pick_scenes
from leo_tutorial.atomic import atomic_write_text

TEST_SEED = 7_000_000


def reading(model, scenes: dict) -> dict:
    """What ``model`` reads on ``scenes``: the share read as their label and a count per reading."""
    predicted = np.asarray(model.predict(scenes["heightmaps"].astype(np.float32),
                                         scenes["in_hands"].astype(np.float32))).reshape(-1)
    kinds = sorted(set(scenes["held_kind"].tolist()))
    return {"n": int(len(predicted)), "read_as_nothing_built": float(np.mean(predicted == scenes["labels"])),
            "readings": {str(int(k)): int(v) for k, v in zip(*np.unique(predicted, return_counts=True))},
            "per_held_kind": {kind: {"n": int(np.sum(scenes["held_kind"] == kind)),
                                     "read_as_nothing_built": float(np.mean(
                                         predicted[scenes["held_kind"] == kind]
                                         == scenes["labels"][scenes["held_kind"] == kind]))}
                              for kind in kinds}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="HB2")
    parser.add_argument("--episodes", type=int, default=250, help="expert episodes of wrong-pick training scenes")
    parser.add_argument("--test-episodes", type=int, default=50, help="expert episodes of held-out wrong-pick scenes")
    parser.add_argument("--steps", type=int, default=3000, help="abstractor training steps (the shipped: 3000)")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    task = args.task.upper()
    t0 = time.perf_counter()
    test = wrong_pick_scenes(task, args.test_episodes, seed=TEST_SEED)
    shipped_path = Path(f"results/abstractors/{task}_cpu_invariant.pt")
    shipped = load_abstractor(shipped_path, task=task)
    shipped_report = json.loads(shipped_path.with_suffix(".json").read_text())
    before = reading(shipped, test)
    out = Path(f"results/abstractors/{task}_cpu_invariant_wrongpicks.pt")
    model, report = train_abstractor(task, preset="cpu", steps=args.steps, seed=0, out=out, progress=False,
                                     test_data=200, wrong_picks=args.episodes)
    after = reading(model, test)
    result = {
        "task": task,
        "command": f".venv/bin/python studies/fidelity/wrong_picks.py --task {task} --episodes {args.episodes} "
                   f"--test-episodes {args.test_episodes} --steps {args.steps} --threads {args.threads}",
        "held_out_scenes": {"episodes": args.test_episodes, "seed": TEST_SEED, "n": int(len(test["labels"])),
                            "label": int(test["labels"][0]) if len(test["labels"]) else None,
                            "true_states": {str(int(k)): int(v) for k, v in
                                            zip(*np.unique(test["true_states"], return_counts=True))}},
        "shipped": {"checkpoint": str(shipped_path), "trained_on": "expert states only",
                    "held_out_expert_accuracy": shipped_report.get("held_out_accuracy"), "wrong_picks": before},
        "retrained": {"checkpoint": str(out), "trained_on": f"expert states + wrong-pick scenes of {args.episodes} "
                                                             "expert episodes (labels by construction)",
                      "held_out_expert_accuracy": report.get("test", {}).get("accuracy"),
                      "n_train": report["n_train"], "train_seconds": report["train_seconds"],
                      "wrong_picks": after},
        "seconds": round(time.perf_counter() - t0, 1),
    }
    atomic_write_text(Path(f"results/fidelity/wrong_picks_{task}.json"), json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
