"""Greedy evaluation of an agent: success rate, episode length, success per abstract goal.

Episode i of an evaluation starts from ``env.reset(seed=seed + i)``, so the same seed gives
the same scenes for every agent (and never the training scenes: training seeds come from
``numpy.random.SeedSequence``, see ``leo_tutorial.training.envpool``). Episodes run in lockstep on
``n_envs`` environments so the networks act on batches.

Evaluation never resets on a missed goal: every agent plays the real task until success, an
invalid scene or the step limit. LEO agents still choose their goal ``max(s_bar - 1, 0)``
from their own abstractor at every step; h-DQN agents ask their top level (greedily).

``abstractor_agreement``: on every state the greedy agent visits, how often the agent's abstract
state (its abstractor's label, outliers flagged as 2N - 2) equals the env's true one: the
abstractor's accuracy *on the agent's own state distribution*, which can be far below its
accuracy on expert states (``results/outliers/``). 1.0 for the perfect abstractor.

Goal statistics use the env's **true** abstract state: at each step the goal is
``g = max(s_bar_true - 1, 0)`` and it is reached if ``goal_reward`` says so. Per goal g the
rate is (steps that reached g) / (steps that wanted g): which step of the construction fails.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from leo_tutorial.agent.goals import goal_reward, next_goal

if TYPE_CHECKING:
    from leo_tutorial.agent import Agent
    from leo_tutorial.networks.presets import Preset


def make_envs(task: str, n_envs: int, preset: Preset, max_steps: int | None = None) -> list:
    """``n_envs`` block-world envs sized for ``preset`` (heightmap, in-hand, rotations)."""
    from leo_tutorial.env import make_env

    if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
        raise ValueError(f"n_envs={n_envs!r} must be a positive int")
    return [make_env(task, heightmap_size=preset.heightmap_size, in_hand_size=preset.in_hand_size,
                     n_rotations=preset.n_rotations, max_steps=max_steps) for _ in range(n_envs)]


def evaluate(agent: Agent, task: str | None = None, episodes: int = 100, seed: int = 1_000_000, n_envs: int = 5,
             envs: list | None = None, max_steps: int | None = None, on_step: Callable[[dict], None] | None = None,
             starts: list[dict] | None = None) -> dict:
    """Run ``episodes`` greedy episodes of ``agent`` (an :class:`~leo_tutorial.agent.Agent`).

    task: defaults to ``agent.task``. envs: reuse these envs (then ``n_envs`` and
    ``max_steps`` are ignored); otherwise ``n_envs`` are made and closed again. on_step: None, or
    a callable given one dict per env step (for pictures, ``leo_tutorial.pictures``): ``episode``
    (index), ``step`` (0-based), ``obs`` and ``info`` before the action, the agent's
    ``abstract_state`` and ``goal``, ``action`` (row, col, rotation), ``reward``, ``next_obs``,
    ``next_info``, ``terminated``, ``truncated``. starts: None, or one dict of ``env.reset``
    keywords per episode (``{"options": {"poses": ...}}``: an expert episode's first scene),
    used instead of ``seed=seed + i``; then ``episodes`` must be ``len(starts)``.

    Returns a JSON-ready dict: ``success_rate`` (fraction of episodes that built the
    structure), ``mean_steps`` (mean actions per episode, all episodes),
    ``mean_steps_success`` (successful ones only; None if none), ``goal_success``
    ``{g: rate or None}`` for g = 0 .. n_classes - 2, ``abstractor_agreement`` (module
    docstring), ``episodes``, ``seed``.
    """
    task = agent.task if task is None else task
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} must be a positive int")
    if on_step is not None and not callable(on_step):
        raise TypeError(f"on_step={on_step!r} should be a callable taking one dict per step, or None")
    if starts is not None and (not isinstance(starts, (list, tuple)) or len(starts) != episodes
                               or not all(isinstance(start, dict) for start in starts)):
        raise ValueError(f"starts: give one dict of env.reset keywords per episode ({episodes}), not {starts!r:.80}")
    own_envs = envs is None
    if own_envs:
        envs = make_envs(task, min(n_envs, episodes), agent.preset, max_steps)
    tally = _Tally(agent.n_classes - 1)
    try:
        schedule = _Schedule(envs, episodes, seed, starts)
        while schedule.active():
            _greedy_step(agent, schedule, tally, on_step)
    finally:
        if own_envs:
            for env in envs:
                env.close()
    return tally.result(episodes, seed)


class _Schedule:
    """Episodes ``seed + 0 .. seed + episodes - 1`` (or the resets ``starts``) dealt out to the envs,
    the next one to an env as soon as its episode ends. ``current[k]``: env k's running episode,
    ``{"obs", "info", "steps", "episode"}``, or None when no episode is left for it."""

    def __init__(self, envs: list, episodes: int, seed: int, starts: list[dict] | None = None):
        self.envs, self.episodes, self.seed, self.starts = envs, episodes, seed, starts
        self.next_episode = 0
        self.current = [None] * len(envs)
        for k in range(len(envs)):
            self.start(k)

    def start(self, k: int) -> None:
        """Reset env ``k`` on the next episode's seed (or leave it idle when none is left)."""
        self.current[k] = None
        if self.next_episode < self.episodes:
            i = self.next_episode
            obs, info = self.envs[k].reset(**self.starts[i]) if self.starts else self.envs[k].reset(seed=self.seed + i)
            self.current[k] = {"obs": obs, "info": info, "steps": 0, "episode": self.next_episode}
            self.next_episode += 1

    def active(self) -> list[int]:
        """The envs with a running episode."""
        return [k for k, c in enumerate(self.current) if c is not None]


class _Tally:
    """What an evaluation counts: successes, lengths, goal tries and hits, abstractor agreement."""

    def __init__(self, n_goals: int):
        self.n_goals = n_goals
        self.goal_tries, self.goal_hits = np.zeros(n_goals, int), np.zeros(n_goals, int)
        self.labels_seen, self.labels_right = 0, 0
        self.successes, self.lengths = [], []

    def result(self, episodes: int, seed: int) -> dict:
        """The JSON-ready record :func:`evaluate` returns."""
        successes, lengths = np.array(self.successes), np.array(self.lengths)
        return {
            "success_rate": float(successes.mean()),
            "mean_steps": float(lengths.mean()),
            "mean_steps_success": float(lengths[successes].mean()) if successes.any() else None,
            "goal_success": {int(g): (float(self.goal_hits[g] / self.goal_tries[g]) if self.goal_tries[g] else None)
                             for g in range(self.n_goals)},
            "abstractor_agreement": float(self.labels_right / self.labels_seen),
            "episodes": int(episodes),
            "seed": int(seed),
        }


def _greedy_step(agent, schedule: _Schedule, tally: _Tally, on_step) -> None:
    """One greedy action in every env with a running episode (one batch through the networks)."""
    current = schedule.current
    active = schedule.active()
    heightmaps = np.stack([current[k]["obs"]["heightmap"] for k in active])
    in_hands = np.stack([current[k]["obs"]["in_hand"] for k in active])
    holding = np.array([current[k]["obs"]["holding"] for k in active])
    abstract = agent.abstract_state(heightmaps, in_hands, [current[k]["info"] for k in active])
    true_states = np.array([int(current[k]["info"]["abstract_state"]) for k in active])
    tally.labels_seen += len(active)
    tally.labels_right += int((np.asarray(abstract) == true_states).sum())
    goals = agent.choose_goals(abstract, epsilon=0.0)
    actions = agent.act(heightmaps, in_hands, holding, abstract, goals, epsilon=0.0)
    for i, (k, action) in enumerate(zip(active, actions)):
        state = current[k]
        true_goal = int(next_goal(state["info"]["abstract_state"]))
        obs, reward, terminated, truncated, info = schedule.envs[k].step(action)
        if on_step is not None:
            on_step({"episode": state["episode"], "step": state["steps"], "obs": state["obs"],
                     "info": state["info"], "abstract_state": int(abstract[i]), "goal": int(goals[i]),
                     "action": tuple(int(v) for v in action), "reward": float(reward), "next_obs": obs,
                     "next_info": info, "terminated": bool(terminated), "truncated": bool(truncated)})
        state["steps"] += 1
        _, reached = goal_reward(true_goal, info["abstract_state"], reward, truncated)
        if true_goal < tally.n_goals:
            tally.goal_tries[true_goal] += 1
            tally.goal_hits[true_goal] += int(reached)
        state["obs"], state["info"] = obs, info
        if terminated or truncated:
            tally.successes.append(bool(info["success"]))
            tally.lengths.append(state["steps"])
            schedule.start(k)
