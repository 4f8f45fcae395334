"""The grader's own program that plays a submitted notebook-09 agent, inside the sandbox.

``python -m leo_tutorial.course.play_run JOB.json`` (started by
:mod:`leo_tutorial.course.agent_grade`, never by a student). ``JOB.json`` (written by the
grader) holds the run's ``config`` (already checked to be the course's run), the path of the
checkpoint's ``state.pt``, the log's last evaluation (``logged``: update, success, episodes),
the replay tolerance, the held-out ``episodes`` and ``seed`` the grader drew, and the
fingerprints of the course's recorded agents (``recorded``).

Nothing of the submission is executed: the checkpoint is read with
``training.checkpoints.load_weights(safe=True)``: ``torch.load(weights_only=True)``, which rebuilds tensors, numbers, strings, lists and dicts
only (numpy arrays are allowed for the RNG states a checkpoint also holds) and refuses any
other object, so a pickle that would run code is an error here, not a program. The one line
this prints on stdout (JSON) is therefore the grader's own measurement:

* ``digest``: sha256 of the agent's weights (keys, dtypes, shapes, bytes);
* ``fingerprint``: what the agent *does* (:func:`fingerprint`): its Q-maps and greedy actions on
  a fixed set of probe scenes, the same for every agent, so that a copy is recognised whatever
  its bytes (weights with noise added, re-saved in another dtype); :func:`similarity` compares two;
* ``recorded``: the recorded agent whose fingerprint it matches (:data:`SAME_AGENT`), if one
  does -- then nothing is played;
* ``replay``: the log's last evaluation played again on its own seeds
  (``config.eval_seed + i``, the logged number of episodes) with these weights;
* ``held_out``: ``episodes`` greedy episodes on the grader's seeds, played only when the replay
  agrees with the log within ``tolerance`` (a log written by hand, or weights swapped in after
  training, does not).

``JOB.json`` with ``agents`` instead (a list of ``{name, config, state}``: the course's own
recorded agents) prints ``{"fingerprints": {name: fingerprint}, "errors": {name: why}}``.
"""
from __future__ import annotations

import base64
import hashlib
import json
import sys
from typing import Any

#: The probe scenes of a fingerprint: the states of this many expert episodes made by the planner
#: from this seed (nobody's training demos or evaluation scenes), at the agent's image sizes.
PROBE_EPISODES = 6
PROBE_SEED = 90_000_017
#: Numbers kept per probe scene: the scene's Q-map of the map the agent acts with (pick or place),
#: centred, scaled to unit length and projected on this many fixed random directions.
SKETCH = 128
#: Two agents with a :func:`similarity` at least this are the same agent: the course's recorded
#: agents and their noisy or re-saved copies give 0.95-1.00 (noise of 1e-2 on every weight, which
#: ruins the agent, still 0.95); among the recorded HB4 agents, separately trained runs give -0.1 to
#: 0.57 (the same seed with another abstractor committee) and one run's checkpoints 500 updates apart 0.88-0.96.
SAME_AGENT = 0.95
_BATCH = 16
#: The TrainConfig fields that make an agent's networks and its acting (one network is built per set).
_ARCHITECTURE = ("agent", "task", "preset", "heightmap_size", "patch_size", "in_hand_size", "equivariant",
                 "autocast", "hdqn_reward", "demos")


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


# --------------------------------------------------------------------------- fingerprints
def probe_scenes(task: str, preset: Any) -> dict:
    """The probe scenes for ``task`` at ``preset``'s image sizes (the same for every agent that acts on them)."""
    import numpy as np

    from leo_tutorial import planner

    episodes = planner.generate(task, PROBE_EPISODES, seed=PROBE_SEED, progress=False,
                                heightmap_size=preset.heightmap_size, in_hand_size=preset.in_hand_size,
                                n_rotations=preset.n_rotations)
    scenes = {key: np.concatenate([getattr(e, key)[:-1] for e in episodes])
              for key in ("heightmaps", "in_hands", "holding", "abstract_states")}
    scenes["key"] = (f"{task.upper()}/{preset.heightmap_size}/{preset.in_hand_size}/{preset.n_rotations}/"
                     f"{PROBE_SEED}x{PROBE_EPISODES}/{SKETCH}")
    return scenes


def fingerprint(agent: Any, scenes: dict) -> dict:
    """What ``agent`` does on the probe ``scenes``: ``probe`` (which scenes), ``states``, ``sketch``
    (per scene its Q-map, in float32, centred, unit length, projected on :data:`SKETCH` fixed random
    directions; float16, base64) and ``actions`` (its greedy actions, as it acts). The abstract
    states and goals given are the expert's (LEO's goal rule), so the fingerprint is the networks'."""
    import numpy as np
    import torch

    from leo_tutorial.agent.goals import next_goal

    learner = agent.learner
    states = scenes["abstract_states"]
    n, size = len(states), scenes["heightmaps"][0].size
    directions = np.random.default_rng(PROBE_SEED).choice([-1.0, 1.0], size=(size, SKETCH)).astype(np.float32)
    sketch, actions = [], []
    for i in range(0, n, _BATCH):
        part = slice(i, i + _BATCH)
        goals = next_goal(states[part])
        actions.append(agent.act(scenes["heightmaps"][part], scenes["in_hands"][part], scenes["holding"][part],
                                 states[part], goals, epsilon=0.0))
        with torch.no_grad():
            maps, _ = learner.q_xy(torch.as_tensor(scenes["heightmaps"][part]).float(),
                                   torch.as_tensor(scenes["in_hands"][part]).float(), learner._goal(states[part], goals))
            chosen = maps[torch.arange(maps.shape[0]), torch.as_tensor(scenes["holding"][part]).long()]
            chosen = chosen.float().reshape(maps.shape[0], -1).numpy()
        chosen = chosen - chosen.mean(axis=1, keepdims=True)
        chosen /= np.linalg.norm(chosen, axis=1, keepdims=True) + 1e-12
        projected = chosen @ directions
        sketch.append(projected / (np.linalg.norm(projected, axis=1, keepdims=True) + 1e-12))
    packed = np.concatenate(sketch).astype("<f2")
    return {"probe": scenes["key"], "states": int(n), "sketch": base64.b64encode(packed.tobytes()).decode("ascii"),
            "actions": np.concatenate(actions).astype(int).tolist()}


def _sketch(fp: dict):
    import numpy as np

    data = np.frombuffer(base64.b64decode(fp["sketch"]), dtype="<f2").astype(np.float32)
    return data.reshape(int(fp["states"]), SKETCH)


def similarity(a: dict | None, b: dict | None) -> float | None:
    """How alike two fingerprints are: the mean over the probe scenes of the correlation of the two
    agents' Q-maps (estimated from the sketches); 1.0 for the same agent. None when they were not
    taken on the same probe scenes (or one is missing or malformed)."""
    try:
        if not a or not b or a["probe"] != b["probe"] or a["states"] != b["states"]:
            return None
        return float((_sketch(a) * _sketch(b)).sum(axis=1).mean())
    except (KeyError, TypeError, ValueError):
        return None


def identical_actions(a: dict, b: dict) -> float | None:
    """The share of the probe scenes on which the two agents' greedy actions are the same (None: not comparable)."""
    got, other = a.get("actions"), b.get("actions")
    if a.get("probe") != b.get("probe") or not isinstance(got, list) or not isinstance(other, list) \
            or len(got) != len(other) or not got:
        return None
    return sum(x == y for x, y in zip(got, other)) / len(got)


def best_match(fp: dict | None, recorded: list[dict]) -> dict | None:
    """The entry of ``recorded`` (``{"name", "fingerprint"}``) most like ``fp`` when it is the same agent
    (:data:`SAME_AGENT`): ``{"name", "similarity", "actions"}``; else None."""
    best = None
    for entry in recorded:
        score = similarity(fp, entry.get("fingerprint"))
        if score is not None and score >= SAME_AGENT and (best is None or score > best["similarity"]):
            best = {"name": entry.get("name"), "similarity": round(score, 4),
                    "actions": identical_actions(fp, entry["fingerprint"])}
    return best


# --------------------------------------------------------------------------- the jobs
def _config(data: dict):
    from leo_tutorial.training.config import LEGACY_DEFAULTS, TrainConfig

    config = TrainConfig(**{**LEGACY_DEFAULTS, **data})
    config.validate()
    return config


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
    out["fingerprint"] = fingerprint(agent, probe_scenes(config.task, agent.preset))
    match = best_match(out["fingerprint"], job.get("recorded") or [])
    if match is not None:  # a recorded agent: nothing more to measure
        out["recorded"] = match
        return out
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


def fingerprint_agents(job: dict) -> dict:
    """The fingerprints of the agents ``job["agents"]`` (trusted course files): one network per
    architecture and one probe set per task and image size, reused."""
    import torch

    torch.set_num_threads(1)
    from leo_tutorial.training.checkpoints import load_weights
    from leo_tutorial.training.config import agent_from_config

    built, scenes, out = {}, {}, {"fingerprints": {}, "errors": {}}
    for entry in job["agents"]:
        try:
            config = _config(dict(entry["config"], abstractor="true", abstractor_path=None, outlier_detector=None,
                                  progress=False, threads=1, async_envs=False))
            key = json.dumps([getattr(config, k) for k in _ARCHITECTURE], default=str)
            if key not in built:
                built[key] = agent_from_config(config)
            agent = built[key]
            agent.load_state_dict(load_weights(entry["state"], safe=True))
            probe = (config.task, agent.preset.heightmap_size, agent.preset.in_hand_size, agent.preset.n_rotations)
            if probe not in scenes:
                scenes[probe] = probe_scenes(config.task, agent.preset)
            out["fingerprints"][entry["name"]] = fingerprint(agent, scenes[probe])
        except Exception as exc:  # noqa: BLE001 -- one unreadable course file is no one's agent
            out["errors"][entry["name"]] = f"{type(exc).__name__}: {str(exc)[:200]}"
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    with open(argv[0], encoding="utf-8") as fh:
        job = json.load(fh)
    try:
        result = fingerprint_agents(job) if "agents" in job else play(job)
    except Exception as exc:  # noqa: BLE001 -- what went wrong is the grader's answer, on one line
        result = {"error": f"{type(exc).__name__}: {str(exc).splitlines()[0][:300] if str(exc) else ''}"}
    sys.stdout.write("\n" + json.dumps(result) + "\n")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
