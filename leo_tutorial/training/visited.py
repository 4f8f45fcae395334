"""``leo visited CHECKPOINT``: the states a trained agent visits, with the env's true abstract states.

Where does an abstractor go wrong on the scenes a *learning* agent builds, rather than on the
expert's? This plays ``episodes`` greedy episodes of a checkpoint (:func:`~leo_tutorial.training.evaluate.evaluate`,
through its ``on_step`` hook, env seeds ``seed + i``; 3,000,000 + i by default, neither the
training, eval, test nor validation seeds), keeps every state the agent acted in with the
env's true abstract state (the simulator's label: for measuring only) and the label the agent
acted on, and writes them to an npz:

``heightmaps`` (M, S, S) and ``in_hands`` (M, h, h) float32 metres, ``holding`` (M,),
``true_states`` and ``agent_states`` (M,) int, ``episode`` and ``t`` (M,) int, ``success`` (M,)
bool (did that state's episode end built). ``leo abstractor train --visited FILE`` and
``studies/hb4/score_abstractor.py`` read it. The report (JSON, next to the npz) has the
agreement of the agent's labels, and for a learned abstractor its argmax agreement, confusion
(rows true) and the share of states its outlier rule flagged. It was once the script
``results/hb4/visited.py``; the files it wrote (``results/hb4/visited_*.npz``) have the same fields.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

VISITED_SEED = 3_000_000
FIELDS = ("heightmaps", "in_hands", "holding", "true_states", "agent_states", "episode", "t", "success")


def record_visited(checkpoint: str | Path, episodes: int = 40, seed: int = VISITED_SEED,
                   abstractor_path: str | None = None,
                   n_envs: int = 5) -> tuple[dict, dict]:
    """``(states, report)`` of ``episodes`` greedy episodes of ``checkpoint`` (a run directory, a
    checkpoint folder or a snapshot), acting with ``abstractor_path`` instead of the run's own
    abstractor when given; ``states`` holds the module docstring's arrays."""
    from leo_tutorial.abstractor import confusion_matrix
    from leo_tutorial.training.evaluate import evaluate
    from leo_tutorial.training.checkpoints import load_agent

    for name, value in (("episodes", episodes), ("seed", seed), ("n_envs", n_envs)):
        if isinstance(value, bool) or not isinstance(value, int) or value < (0 if name == "seed" else 1):
            raise ValueError(f"{name}={value!r} must be a {'non-negative' if name == 'seed' else 'positive'} int")
    agent, config = load_agent(checkpoint, abstractor_path)
    config.network_preset().apply_threads()
    keep = {k: [] for k in FIELDS}
    running = {}  # episode -> its rows so far; kept with the episode's outcome when it ends

    def on_step(step):
        obs = step["obs"]
        running.setdefault(step["episode"], []).append(
            (obs["heightmap"], obs["in_hand"], obs["holding"], int(step["info"]["abstract_state"]),
             int(step["abstract_state"]), step["episode"], step["step"]))
        if step["terminated"] or step["truncated"]:
            for row in running.pop(step["episode"]):
                for name, value in zip(FIELDS, (*row, bool(step["next_info"]["success"]))):
                    keep[name].append(value)

    result = evaluate(agent, config.task, episodes, seed, n_envs=n_envs, max_steps=config.max_steps, on_step=on_step)
    states = {k: np.asarray(v) for k, v in keep.items()}
    report = {"checkpoint": str(checkpoint), "abstractor_path": config.abstractor_path, "seed": seed,
              "episodes": episodes, "states": int(len(states["t"])), "success_rate": result["success_rate"],
              "agreement_agent": float((states["agent_states"] == states["true_states"]).mean())}
    model = getattr(agent.abstract_state, "model", None)
    if model is not None and len(states["t"]):
        raw = model.predict(states["heightmaps"], states["in_hands"], outlier_threshold=None)
        report["agreement_argmax"] = float((raw == states["true_states"]).mean())
        report["confusion_argmax_true_rows"] = confusion_matrix(states["true_states"], raw, model.n_classes).tolist()
        flagged = states["agent_states"] == model.outlier_class
        report["flagged"] = float(flagged.mean())
        report["flagged_but_argmax_right"] = float((flagged & (raw == states["true_states"])).mean())
    return states, report




