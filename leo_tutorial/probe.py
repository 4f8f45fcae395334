"""The imitation probe: can the goal-conditioned Q-networks copy the expert, without RL?

    leo probe imitation --task HB4 --preset cpu --updates 1000 --out results/probe/hb4_cpu.json
    leo probe imitation --task HB4 --preset cpu --set goal_pathway=film --set lr=3e-4

Why: in LEO every expert step is one goal reached, so a network that cannot pick the
expert's action for each (state, goal) from the demonstrations cannot finish a 10-goal chain
however long RL runs (a chain of 10 goals at 0.9 each finishes 35 % of episodes; at 0.98,
82 %). The probe isolates that from exploration and from the abstractor:

1. ``demos`` expert episodes (the training demos, the same seeds ``leo train`` uses) go into
   the permanent expert store; nothing else is ever added;
2. ``updates`` gradient steps of the agent's own loss (TD + strict margin, batch of the
   preset) on that store, with hard target updates every ``target_update`` steps;
3. on ``heldout`` *other* expert episodes, for every state s_t with its true abstract state
   and goal ``g = max(s_t - 1, 0)``, the greedy goal-conditioned action is compared with the
   expert's (pixel within 1 px in both directions, same rotation index), and **executed in the
   simulator** from the expert's exact scene (restored from the episode's first poses by
   replaying the expert's first t actions): *one-step goal success* is whether the next true
   abstract state is g (for g = 0: whether the structure is complete);
4. ``whole_episode_success``: from each held-out first scene the greedy agent plays the task
   (goals from the true abstract state, no reset on a miss, the task's step limit).

Only the expert store is used, so in LEO's reward convention every target is 0 (goal reached)
or 1 (the last step): the strict margin loss alone tells the expert's action from the others.
RL adds the -1 of missed goals on top, so the probe is a lower bound of what RL can use, and a
fast way (minutes) to compare network designs.
"""
from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import torch
from tqdm.auto import tqdm

if TYPE_CHECKING:
    from leo_tutorial.agent import Agent
    from leo_tutorial.env.block_env import BlockConstructionEnv
    from leo_tutorial.networks.presets import Preset
    from leo_tutorial.planner import Episode

HELDOUT_SEED_OFFSET = 50_000  #: held-out expert episodes use planner seed = seed + this


def parse_overrides(pairs: list[str]) -> dict:
    """``["lr=3e-4", "goal_pathway=film"]`` -> ``{"lr": 3e-4, "goal_pathway": "film"}``, typed by
    the Preset field; unknown names or unparsable values raise ValueError."""
    from leo_tutorial.networks.presets import Preset

    fields = {f.name: f for f in dataclasses.fields(Preset)}
    overrides = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise ValueError(f"--set {pair!r}: use NAME=VALUE with NAME a preset field, e.g. lr=3e-4")
        name, text = pair.split("=", 1)
        if name not in fields or name == "name":
            raise ValueError(f"--set {name!r}: not a preset field; choose one of {sorted(set(fields) - {'name'})}")
        kind = str(fields[name].type)
        try:
            if text.lower() == "none":
                value = None
            elif kind.startswith("tuple"):
                value = tuple(int(v) for v in text.split(","))
            elif "bool" in kind:
                value = {"1": True, "true": True, "0": False, "false": False}[text.lower()]
            elif "int" in kind and "float" not in kind:
                value = int(text)
            elif "float" in kind:
                value = float(text)
            else:
                value = text
        except (KeyError, ValueError):
            raise ValueError(f"--set {pair!r}: {text!r} is not a valid {kind} for {name}") from None
        overrides[name] = value
    return overrides


def probe_preset(preset: str | Preset = "cpu", overrides: dict | None = None) -> Preset:
    """The preset called ``preset`` with ``overrides`` applied (a ``Preset``)."""
    from leo_tutorial.networks import get_preset

    base = get_preset(preset) if isinstance(preset, str) else preset
    return dataclasses.replace(base, **(overrides or {})) if overrides else base


def _states(episodes):
    """Every (state, expert action) of the episodes as arrays, plus (episode, t) indices."""
    from leo_tutorial.agent.goals import next_goal

    keys = {"heightmap": [], "in_hand": [], "holding": [], "abstract_state": [], "action": [], "episode": [], "t": []}
    for e, episode in enumerate(episodes):
        for t in range(len(episode.actions)):
            for key, value in (("heightmap", episode.heightmaps[t]), ("in_hand", episode.in_hands[t]),
                               ("holding", episode.holding[t]), ("abstract_state", episode.abstract_states[t]),
                               ("action", episode.actions[t]), ("episode", e), ("t", t)):
                keys[key].append(value)
    out = {k: np.asarray(v) for k, v in keys.items()}
    out["goal"] = next_goal(out["abstract_state"])
    return out


def greedy_actions(agent: Agent, states: dict, chunk: int = 64) -> np.ndarray:
    """The agent's greedy goal-conditioned actions (N, 3) for ``_states`` arrays."""
    actions = []
    for start in range(0, len(states["holding"]), chunk):
        part = slice(start, start + chunk)
        actions.append(agent.act(states["heightmap"][part], states["in_hand"][part], states["holding"][part],
                                 states["abstract_state"][part], states["goal"][part], epsilon=0.0))
    return np.concatenate(actions)


def action_agreement(actions: np.ndarray, expert: np.ndarray) -> dict:
    """Pixel agreement within 1 px (Chebyshev distance <= 1) and exact rotation agreement."""
    near = np.abs(actions[:, :2] - expert[:, :2]).max(axis=1) <= 1
    return {"pixel_within_1px": float(near.mean()), "rotation_equal": float((actions[:, 2] == expert[:, 2]).mean()),
            "pixel_and_rotation": float((near & (actions[:, 2] == expert[:, 2])).mean())}


def one_step_goal_success(env: BlockConstructionEnv, episodes: list[Episode], states: dict,
                          actions: np.ndarray) -> np.ndarray:
    """(N,) bool: does the greedy action, executed from the expert's exact scene, reach the goal?"""
    from leo_tutorial.agent.goals import goal_reward
    from leo_tutorial.planner import replay_to

    reached = np.zeros(len(actions), bool)
    for i in range(len(actions)):
        episode = episodes[states["episode"][i]]
        t = int(states["t"][i])
        _, info = replay_to(env, episode, t)
        if int(info["abstract_state"]) != int(states["abstract_state"][i]):
            raise RuntimeError(f"replaying expert episode {states['episode'][i]} to step {t} gave abstract state "
                               f"{info['abstract_state']}, not {states['abstract_state'][i]}: the scene is not "
                               "deterministic")
        _, reward, _, truncated, info = env.step(np.asarray(actions[i]))
        reached[i] = goal_reward(int(states["goal"][i]), int(info["abstract_state"]), reward, truncated)[1]
    return reached


def whole_episodes(agent: Agent, env: BlockConstructionEnv, episodes: list[Episode]) -> float:
    """Success rate of the greedy agent (true abstract states) playing the task from each
    episode's first scene (``evaluate`` with the episodes' recorded first poses)."""
    from leo_tutorial.training.evaluate import evaluate

    starts = [{"options": {"poses": episode.start_poses}} for episode in episodes]
    return evaluate(agent, episodes=len(episodes), envs=[env], starts=starts)["success_rate"]


def imitation_probe(task: str = "HB4", preset: str | Preset = "cpu", updates: int = 1000, demos: int | None = None,
                    heldout: int = 40, seed: int = 0, target_update: int = 100, overrides: dict | None = None,
                    threads: int | None = 1, progress: bool = True, dynamic_filter: Callable | None = None) -> dict:
    """Train on ``demos`` expert episodes only, then score on ``heldout`` others (module docstring).

    Returns a JSON-ready dict: the preset (with overrides), ``seconds_per_update``, per split
    (``train``, ``heldout``) the action agreement, and for held-out states
    ``one_step_goal_success`` (all goals), ``goal_success`` {g: rate}, ``worst_goal``, and
    ``whole_episode_success``. ``dynamic_filter``: ``networks.build_q_networks``'s (notebook 05
    trains with a student's ``dynamic_conv3x3``).
    """
    from leo_tutorial import planner
    from leo_tutorial.agent import ReplayBuffer, make_agent
    from leo_tutorial.env import get_task, make_env
    from leo_tutorial.training.config import DEMO_SEED_OFFSET

    for name, value in (("updates", updates), ("heldout", heldout), ("target_update", target_update)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name}={value!r} must be a positive int")
    spec = get_task(task)
    p = probe_preset(preset, overrides)
    if threads:
        p = dataclasses.replace(p, torch_threads=int(threads))
    p.apply_threads()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    agent = make_agent("leo-sdqfd", spec.name, p, demos, abstractor="true", dynamic_filter=dynamic_filter)
    sizes = {"heightmap_size": p.heightmap_size, "in_hand_size": p.in_hand_size}
    train_eps = planner.generate(spec.name, agent.demos, seed=seed + DEMO_SEED_OFFSET, progress=False, **sizes)
    test_eps = planner.generate(spec.name, heldout, seed=seed + HELDOUT_SEED_OFFSET, progress=False, **sizes)
    buffer = ReplayBuffer(p.heightmap_size, p.in_hand_size, capacity=16)
    buffer.add_expert(agent.expert_transitions(train_eps))

    started = time.perf_counter()
    losses = []
    for step in tqdm(range(1, updates + 1), desc=f"probe {spec.name} {p.name}", disable=not progress):
        losses.append(agent.update(buffer.sample(p.batch_size, rng))["loss"])
        if step % target_update == 0:
            agent.sync_target()
    train_seconds = time.perf_counter() - started

    train_states, test_states = _states(train_eps), _states(test_eps)
    train_actions, test_actions = greedy_actions(agent, train_states), greedy_actions(agent, test_states)
    env = make_env(spec.name, n_rotations=p.n_rotations, **sizes)
    try:
        reached = one_step_goal_success(env, test_eps, test_states, test_actions)
        episodes_ok = whole_episodes(agent, env, test_eps)
    finally:
        env.close()
    goal_success = {int(g): float(reached[test_states["goal"] == g].mean())
                    for g in sorted(set(test_states["goal"].tolist()))}
    worst = min(goal_success, key=goal_success.get)
    overridden = {k: (list(v) if isinstance(v, tuple) else v) for k, v in (overrides or {}).items()}
    return {
        "task": spec.name, "preset": p.name, "overrides": overridden,
        "preset_fields": {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(p).items()},
        "updates": updates, "demos": int(agent.demos), "heldout_episodes": heldout, "seed": seed,
        "target_update": target_update, "seconds_per_update": round(train_seconds / updates, 4),
        "final_loss": float(np.mean(losses[-50:])),
        "train": action_agreement(train_actions, train_states["action"]),
        "heldout": {**action_agreement(test_actions, test_states["action"]),
                    "one_step_goal_success": float(reached.mean()), "goal_success": goal_success,
                    "worst_goal": {"goal": worst, "success": goal_success[worst]},
                    "whole_episode_success": float(episodes_ok)},
    }




