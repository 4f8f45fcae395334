"""Where does the finished HB4 run fail? (run: .venv/bin/python studies/diagnosis/diagnose_hb4_inv_s0.py)

1. The same 100 held-out episodes as final_eval_100.txt (seeds 2,000,000 + i), but the agent
   picks its goals from the env's true abstract state instead of its learned abstractor: if
   success rises a lot, classifier errors are what fails.
2. The learned abstractor's accuracy on the states the greedy agent visits (on-policy), per
   true abstract state, against the env's hand-coded label, and what it predicts instead.
Writes diagnosis.json next to this file.
"""
import json
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from leo_tutorial.agent.goals import TrueAbstractState
from leo_tutorial.training.evaluate import evaluate, make_envs
from leo_tutorial.training import load_agent

HERE = Path(__file__).resolve().parents[2] / "results" / "runs" / "hb4-leo-sdqfd-25-inv-s0" / "diagnosis"  # its record
RUN = HERE.parent / "run"
torch.set_num_threads(1)
agent, config = load_agent(RUN)
learned = agent.abstract_state

# 2. on-policy abstractor accuracy, recorded while the learned agent plays
seen, right, confusion = Counter(), Counter(), Counter()
true_source = TrueAbstractState()


class Recording:
    kind = learned.kind

    def __call__(self, heightmaps, in_hands, infos):
        predicted = learned(heightmaps, in_hands, infos)
        for p, t in zip(predicted, true_source(heightmaps, in_hands, infos)):
            seen[int(t)] += 1
            right[int(t)] += int(p == t)
            confusion[(int(t), int(p))] += 1
        return predicted


agent.abstract_state = Recording()
with_learned = evaluate(agent, episodes=100, seed=2_000_000, n_envs=5)
agent.abstract_state = true_source
with_true = evaluate(agent, episodes=100, seed=2_000_000, n_envs=5)
report = {
    "success_learned_abstractor": with_learned["success_rate"],
    "success_true_abstractor": with_true["success_rate"],
    "goal_success_learned": with_learned["goal_success"],
    "goal_success_true": with_true["goal_success"],
    "abstractor_on_policy_accuracy": round(sum(right.values()) / max(sum(seen.values()), 1), 4),
    "abstractor_on_policy_accuracy_per_true_state": {str(k): [right[k], seen[k]] for k in sorted(seen)},
    "predicted_labels_per_true_state": {str(t): {str(p): n for (tt, p), n in sorted(confusion.items()) if tt == t}
                                        for t in sorted(seen)},
}
(HERE / "diagnosis.json").write_text(json.dumps(report, indent=2) + "\n")
print(json.dumps(report, indent=2))
