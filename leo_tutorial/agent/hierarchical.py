"""The learned top level of the h-DQN / h-SDQfD baselines: which abstract goal to ask for.

We use a **table** ``Q_top[s_bar, g]`` (n_classes x n_classes) learned by one-step
Q-learning. The top level sees only the abstract state, and there are at most 11 of them
(HB4), so a table is exactly "a small Q-network over one-hot(s_bar)" without the function
approximation: the same fixed point, nothing to tune but the step size.

One top-level step = one bottom-level step (each abstract goal is one action away in
these tasks, so the bottom gets one action per goal):

* the top picks ``g`` (epsilon-greedy on ``Q_top[s_bar]``), the bottom acts for ``g``;
* the top's reward: **original**: the environment reward r only; **modified**: r plus
  0 when the bottom reached g and -1 when it missed (``top_reward``);
* target ``R + gamma * (1 - episode_over) * max_g' Q_top[s_bar', g']``.

A missed goal does not reset the environment here (the top simply chooses again); the
episode ends on success, an invalid scene or the step limit. Before the top learns, the
bottom is pre-trained with uniformly random abstract goals (``pretrain_updates`` in the
training config), as h-DQN does.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from leo_tutorial.names import HDQN_REWARDS  # the torch-free list, re-exported


def top_reward(env_reward: float, achieved: bool, scheme: str) -> float:
    """The top level's reward: ``r`` (original) or ``r + (0 if achieved else -1)`` (modified)."""
    if scheme not in HDQN_REWARDS:
        raise ValueError(f"hdqn_reward={scheme!r}: choose one of {list(HDQN_REWARDS)}")
    if scheme == "original":
        return float(env_reward)
    return float(env_reward) + (0.0 if achieved else -1.0)


class TabularTopLevel:
    """``Q_top`` (n_classes, n_classes) float64: value of asking for goal g in abstract state s.

    Args:
        n_classes: abstract states (= goals) of the task.
        reward_scheme: "original" or "modified" (see :func:`top_reward`).
        lr: Q-learning step size; gamma: the top level's discount.
        reward_fn: ``(env_reward, achieved, scheme) -> float``, the top's reward (None:
            :func:`top_reward`; notebook 08 passes the student's ``top_level_reward``).
        update_fn: ``(q, state, goal, reward, next_state, episode_over, lr, gamma) -> new q``,
            one Q-learning step on the table (None: the library's, in :meth:`learn`; notebook
            08 passes the student's ``q_learning_step``). Neither is saved with the table.
    """

    def __init__(self, n_classes: int, reward_scheme: str = "modified", lr: float = 0.1, gamma: float = 0.95,
                 reward_fn=None, update_fn=None):
        if reward_scheme not in HDQN_REWARDS:
            raise ValueError(f"hdqn_reward={reward_scheme!r}: choose one of {list(HDQN_REWARDS)}")
        for name, fn in (("reward_fn", reward_fn), ("update_fn", update_fn)):
            if fn is not None and not callable(fn):
                raise TypeError(f"{name}={fn!r}: pass a function, or None for the library's")
        self.n_classes, self.reward_scheme = int(n_classes), reward_scheme
        self.lr, self.gamma = float(lr), float(gamma)
        self.reward_fn, self.update_fn = reward_fn, update_fn
        self.q = np.zeros((self.n_classes, self.n_classes))

    def choose(self, abstract_states: ArrayLike, epsilon: float, rng: np.random.Generator | None) -> np.ndarray:
        """Goals (B,) int: argmax of ``Q_top[s]`` (lowest index on ties), uniform with
        probability ``epsilon``."""
        states = np.asarray(abstract_states, dtype=np.int64).reshape(-1)
        goals = self.q[states].argmax(axis=1)
        if epsilon > 0:
            explore = rng.random(len(states)) < epsilon
            goals = np.where(explore, rng.integers(0, self.n_classes, len(states)), goals)
        return goals.astype(np.int64)

    def learn(self, state: int, goal: int, env_reward: float, achieved: bool, next_state: int,
              episode_over: bool) -> float:
        """One Q-learning step on a top-level transition; returns the TD error (before the step)."""
        state, goal, next_state = int(state), int(goal), int(next_state)
        reward = (self.reward_fn or top_reward)(float(env_reward), bool(achieved), self.reward_scheme)
        if isinstance(reward, bool) or not isinstance(reward, (int, float, np.floating, np.integer)) \
                or not np.isfinite(reward):
            raise TypeError(f"the top level's reward_fn returned {reward!r} for env_reward={env_reward}, "
                            f"achieved={achieved}, scheme={self.reward_scheme!r}: it should return a float")
        target = reward + (0.0 if episode_over else self.gamma * self.q[next_state].max())
        error = target - self.q[state, goal]
        if self.update_fn is None:
            self.q[state, goal] += self.lr * error
            return float(error)
        before = self.q.copy()
        new = self.update_fn(before.copy(), state, goal, float(reward), next_state, bool(episode_over),
                             self.lr, self.gamma)
        new = np.asarray(new, dtype=np.float64) if isinstance(new, (np.ndarray, list)) else None
        if new is None or new.shape != before.shape or not np.all(np.isfinite(new)):
            raise TypeError(f"the top level's update_fn should return the updated table, a finite array of "
                            f"shape {before.shape}; got {type(new).__name__ if new is None else new.shape}")
        self.q = new
        return float(error)

    def state_dict(self) -> dict:
        return {"q": self.q.copy(), "reward_scheme": self.reward_scheme, "lr": self.lr, "gamma": self.gamma}

    def load_state_dict(self, state: dict) -> None:
        self.q = np.array(state["q"], dtype=np.float64)
        self.reward_scheme, self.lr, self.gamma = state["reward_scheme"], state["lr"], state["gamma"]
