"""The grader's own program that plays a submitted notebook-09 agent, inside the sandbox.

``python -m leo_tutorial.course.play_run JOB.json`` (started by
:mod:`leo_tutorial.course.agent_grade`, never by a student). ``JOB.json`` (written by the
grader) holds the run's ``config`` (already checked to be the course's run), the path of the
checkpoint's ``state.pt``, the log's last evaluation (``logged``: update, success, episodes),
the replay tolerance and the held-out ``episodes`` and ``seed`` the grader drew.

Nothing of the submission is executed: the checkpoint is read with
``training.checkpoints.load_weights(safe=True)``: ``torch.load(weights_only=True)``, which rebuilds tensors, numbers, strings, lists and dicts
only (numpy arrays are allowed for the RNG states a checkpoint also holds) and refuses any
other object, so a pickle that would run code is an error here, not a program. The one line
this prints on stdout (JSON) is therefore the grader's own measurement:

* ``digest``: sha256 of the agent's weights (keys, dtypes, shapes, bytes), to tell copies;
* ``replay``: the log's last evaluation played again on its own seeds
  (``config.eval_seed + i``, the logged number of episodes) with these weights;
* ``held_out``: ``episodes`` greedy episodes on the grader's seeds, played only when the replay
  agrees with the log within ``tolerance`` (a log written by hand, or weights swapped in after
  training, does not).
"""
from __future__ import annotations

import hashlib
import json
import sys
from typing import Any


def weights_digest(weights: Any) -> str:
    """sha256 over a (nested) state dict of tensors: every key, dtype, shape and value, in key order."""
    import torch

    h = hashlib.sha256()

    def walk(prefix, value):
        if isinstance(value, dict):
            for key in sorted(value, key=str):
                walk(f"{prefix}/{key}", value[key])
        elif isinstance(value, torch.Tensor):
            t = value.detach().cpu().contiguous()
            h.update(f"{prefix}|{t.dtype}|{tuple(t.shape)}|".encode())
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
        else:
            h.update(f"{prefix}|{value!r}|".encode())

    walk("", weights)
    return h.hexdigest()


def play(job: dict) -> dict:
    import torch

    torch.set_num_threads(1)
    from leo_tutorial.training.checkpoints import load_weights
    from leo_tutorial.training.config import TrainConfig, agent_from_config
    from leo_tutorial.training.evaluate import evaluate

    config = TrainConfig(**job["config"])
    config.validate()
    weights = load_weights(job["state"], safe=True)  # no code in the student's file runs
    agent = agent_from_config(config)
    agent.load_state_dict(weights)
    out = {"digest": weights_digest(weights)}
    logged = job["logged"]
    replay = evaluate(agent, config.task, int(logged["episodes"]), config.eval_seed, n_envs=config.n_envs,
                      max_steps=config.max_steps)
    out["replay"] = {"success_rate": replay["success_rate"], "episodes": replay["episodes"]}
    if abs(replay["success_rate"] - float(logged["success_rate"])) <= float(job["tolerance"]):
        held = evaluate(agent, config.task, int(job["episodes"]), int(job["seed"]), n_envs=config.n_envs,
                        max_steps=config.max_steps)
        out["held_out"] = {"success_rate": held["success_rate"], "episodes": held["episodes"],
                           "seed": int(job["seed"]), "mean_steps": held["mean_steps"]}
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    with open(argv[0], encoding="utf-8") as fh:
        job = json.load(fh)
    try:
        result = play(job)
    except Exception as exc:  # noqa: BLE001 -- what went wrong is the grader's answer, on one line
        result = {"error": f"{type(exc).__name__}: {str(exc).splitlines()[0][:300] if str(exc) else ''}"}
    sys.stdout.write("\n" + json.dumps(result) + "\n")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
