"""The agent: :class:`Agent` (one of the paper's agents: networks, goals, top level) and
:func:`make_agent`, which builds every one of them from a name.

==========  ===================================================================================
name        what it is
==========  ===================================================================================
dqn         DQN on equivariant ASR; expert transitions (``demos``) stored permanently
sdqfd       dqn + SDQfD's strict margin loss on expert samples (l = 0.1, weight 0.1)
leo-dqn     goal-conditioned dqn; goal ``g = max(s_bar - 1, 0)`` from the abstractor; LEO's goal
            reward; a missed goal resets the environment (``demos=0`` is LEO-DQN-0)
leo-sdqfd   leo-dqn + the strict margin loss
hdqn        h-DQN: a learned tabular top level picks g; the bottom is the goal-conditioned learner
hsdqfd      hdqn with the strict margin loss on the bottom
==========  ===================================================================================

Options: ``demos`` (expert episodes; default 5 / 15 / 25 for LEO by task, 100 for the
baselines as in the paper), ``abstractor`` (``invariant`` | ``cnn`` | ``true``; ``true`` is the
perfect classifier, the env's hand-coded label), ``hdqn_reward`` (``original`` | ``modified``),
``outlier_detector`` (a detector file of ``leo_tutorial.abstractor.detector``: flagged scenes count as no progress).
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from leo_tutorial.agent.asr import ASRAgent
from leo_tutorial.agent.goals import (
    LEO_STEP_KEYS,
    TrueAbstractState,
    goal_reward,
    leo_step,
    make_abstract_state_source,
    next_goal,
)
from leo_tutorial.agent.hierarchical import HDQN_REWARDS, TabularTopLevel
from leo_tutorial.agent.replay import transition_fields

if TYPE_CHECKING:
    import torch

    from leo_tutorial.networks.presets import Preset
    from leo_tutorial.planner import Episode

#: name -> (family, uses the margin loss); family: flat (no goals), leo (fixed top), hier (learned top)
AGENT_KINDS = {
    "dqn": ("flat", False),
    "sdqfd": ("flat", True),
    "leo-dqn": ("leo", False),
    "leo-sdqfd": ("leo", True),
    "hdqn": ("hier", False),
    "hsdqfd": ("hier", True),
}
AGENT_NAMES = tuple(AGENT_KINDS)

#: Expert episodes the paper gives LEO per task; every baseline gets 100.
LEO_DEMOS = {"BS": 5, "HB1": 5, "HB2": 5, "HB3": 15, "HB4": 25}
BASELINE_DEMOS = 100
MARGIN, MARGIN_WEIGHT = 0.1, 0.1


def default_demos(name: str, task: str) -> int:
    """The paper's number of demonstration episodes for agent ``name`` on ``task``."""
    family, _ = _kind(name)
    return LEO_DEMOS[task.upper()] if family == "leo" else BASELINE_DEMOS


def _kind(name: str):
    if name not in AGENT_KINDS:
        raise ValueError(f"unknown agent {name!r}; choose one of {list(AGENT_NAMES)}")
    return AGENT_KINDS[name]


class Agent:
    """One agent: the ASR learner, its abstract-state source and (h-DQN) its top level.

    Attributes: ``name``, ``task``, ``family`` ("flat" | "leo" | "hier"), ``demos``,
    ``learner`` (:class:`ASRAgent`), ``abstract_state`` (callable
    ``(heightmaps, in_hands, infos) -> (B,) int``), ``top`` (:class:`TabularTopLevel` or None),
    ``n_classes``, ``preset``.
    """

    def __init__(self, name: str, task: str, preset="cpu", demos: int | None = None, abstractor: str = "true",
                 abstractor_path=None, hdqn_reward: str = "modified", equivariant: bool = True,
                 outlier_detector=None, dynamic_filter=None):
        from leo_tutorial.env import get_task

        self.family, uses_margin = _kind(name)
        self.name, self.task = name, get_task(task).name
        self.n_classes = get_task(task).n_classes
        self.demos = default_demos(name, self.task) if demos is None else demos
        if isinstance(self.demos, bool) or not isinstance(self.demos, (int, np.integer)) or self.demos < 0:
            raise ValueError(f"demos={demos!r} must be an int >= 0 (expert episodes)")
        if uses_margin and self.demos == 0:
            raise ValueError(f"{name} needs expert actions for its margin loss: use demos >= 1 "
                             f"(or the {name.replace('sdqfd', 'dqn')} agent)")
        if hdqn_reward not in HDQN_REWARDS:
            raise ValueError(f"hdqn_reward={hdqn_reward!r}: choose one of {list(HDQN_REWARDS)}")
        self.hdqn_reward = hdqn_reward
        self.abstractor_kind = abstractor
        self.learner = ASRAgent(preset, self.n_classes, goal_conditioned=self.uses_goals,
                                margin_weight=MARGIN_WEIGHT if uses_margin else 0.0, margin=MARGIN,
                                equivariant=equivariant, dynamic_filter=dynamic_filter)
        self.preset = self.learner.preset
        if self.family == "leo":
            self.learner.next_goal_rule = "leo"
        if self.family == "flat":
            # No goals to check; the true labels only serve the per-goal statistics of the logs.
            self.abstract_state = TrueAbstractState()
        else:
            self.abstract_state = make_abstract_state_source(abstractor, abstractor_path, self.task, self.preset,
                                                             outlier_detector)
        self.top = TabularTopLevel(self.n_classes, hdqn_reward) if self.family == "hier" else None

    @property
    def uses_goals(self) -> bool:
        """Goal-conditioned networks and goal rewards (LEO and h-DQN)."""
        return self.family in ("leo", "hier")

    @property
    def resets_on_miss(self) -> bool:
        """LEO resets the environment when a goal is missed; h-DQN lets its top choose again."""
        return self.family == "leo"

    # ------------------------------------------------------------------ goals and rewards
    def choose_goals(self, abstract_states: ArrayLike, epsilon: float = 0.0, rng: np.random.Generator | None = None,
                     random_goals: bool = False) -> np.ndarray:
        """Goals (B,) for abstract states (B,): LEO's ``max(s - 1, 0)``; h-DQN's top level
        (uniform when ``random_goals``, the bottom's pre-training); flat agents: LEO's rule,
        used only for the per-goal statistics."""
        if self.family == "hier":
            if random_goals:
                return rng.integers(0, self.n_classes, len(np.atleast_1d(abstract_states))).astype(np.int64)
            return self.top.choose(abstract_states, epsilon, rng)
        return next_goal(abstract_states)

    def learning_reward(self, goal: int, next_abstract_state: int, env_reward: float, terminated: bool,
                        truncated: bool) -> tuple[float, float, bool]:
        """``(reward, done, achieved)`` of one step as the learner sees it.

        Flat agents: the env reward, done = terminated (a truncated episode bootstraps).
        Goal agents: :func:`goal_reward` and done = 1 (terminal for the goal)."""
        reward, achieved = goal_reward(goal, next_abstract_state, env_reward, truncated)
        if self.uses_goals:
            return reward, 1.0, achieved
        return float(env_reward), float(terminated), achieved

    def learning_step(self, abstract_state: int, goal: int, next_abstract_state: int, env_reward: float,
                      terminated: bool, truncated: bool,
                      leo_step_fn: Callable[[int, int, float, bool, bool], dict] | None = None) -> dict:
        """What the learner keeps of one env step taken for ``goal``: a dict with the transition's
        ``abstract_state``, ``goal``, ``next_abstract_state``, ``reward``, ``done``, plus
        ``achieved`` and ``reset`` (reset this env before its next step).

        LEO agents: :func:`~leo_tutorial.agent.goals.leo_step`, or ``leo_step_fn`` with the same
        signature and result (a student's, notebook 07); its goal is stored. Other agents: the
        ``goal`` given, :meth:`learning_reward`, and a reset only when the episode is over.
        """
        if leo_step_fn is not None and self.family != "leo":
            raise ValueError(f"leo_step_fn= replaces LEO's step; agent {self.name!r} is not a LEO agent "
                             "(use leo-dqn or leo-sdqfd, or leave leo_step_fn None)")
        episode_over = bool(terminated or truncated)
        if self.family != "leo":
            reward, done, achieved = self.learning_reward(goal, next_abstract_state, env_reward, terminated, truncated)
            return {"abstract_state": int(abstract_state), "goal": int(goal),
                    "next_abstract_state": int(next_abstract_state), "reward": reward, "done": done,
                    "achieved": achieved, "reset": episode_over}
        step = (leo_step_fn or leo_step)(int(abstract_state), int(next_abstract_state), float(env_reward),
                                         bool(terminated), bool(truncated))
        missing = [k for k in LEO_STEP_KEYS if not isinstance(step, dict) or k not in step]
        if missing:
            raise ValueError(f"the LEO step returned {step!r}: it must be a dict with the keys "
                             f"{list(LEO_STEP_KEYS)} (missing {missing})")
        if not 0 <= int(step["goal"]) < self.n_classes:
            raise ValueError(f"the LEO step chose goal {step['goal']!r} for abstract state {abstract_state}; "
                             f"goals of {self.task} lie in [0, {self.n_classes})")
        return {"abstract_state": int(step["abstract_state"]), "goal": int(step["goal"]),
                "next_abstract_state": int(step["next_abstract_state"]), "reward": float(step["reward"]),
                "done": float(step["done"]), "achieved": bool(step["achieved"]),
                "reset": bool(step["reset"]) or episode_over}

    def expert_transitions(self, episodes: Iterable[Episode],
                           leo_step_fn: Callable[[int, int, float, bool, bool], dict] | None = None) -> dict:
        """The demonstrations as replay transitions (dict of arrays, see ``replay``), labelled
        with the expert's abstract states; goal = label - 1 (so every expert step reaches it).
        ``leo_step_fn``: LEO agents only, as in :meth:`learning_step`."""
        rows = {k: [] for k in transition_fields(1, 1) if k != "is_expert"}
        for episode in episodes:
            labels = np.asarray(episode.abstract_states)
            for t in range(len(episode.actions)):
                last = t == len(episode.actions) - 1
                step = self.learning_step(int(labels[t]), int(next_goal(labels[t])), int(labels[t + 1]),
                                          float(episode.rewards[t]), terminated=last, truncated=False,
                                          leo_step_fn=leo_step_fn)
                values = {
                    "heightmap": episode.heightmaps[t], "in_hand": episode.in_hands[t],
                    "holding": episode.holding[t], "action": episode.actions[t], "reward": step["reward"],
                    "next_heightmap": episode.heightmaps[t + 1], "next_in_hand": episode.in_hands[t + 1],
                    "next_holding": episode.holding[t + 1], "done": step["done"],
                    "abstract_state": step["abstract_state"], "next_abstract_state": step["next_abstract_state"],
                    "goal": step["goal"],
                }
                for key, value in values.items():
                    rows[key].append(value)
        return {k: np.asarray(v) for k, v in rows.items()}

    # ------------------------------------------------------------------ learner
    def act(self, heightmaps: np.ndarray, in_hands: np.ndarray, holding: np.ndarray, abstract_states: np.ndarray | None,
            goals: np.ndarray | None, epsilon: float = 0.0, rng: np.random.Generator | None = None) -> np.ndarray:
        """Actions (B, 3) int64 (row, col, rotation); see :meth:`ASRAgent.act`."""
        return self.learner.act(heightmaps, in_hands, holding, abstract_states, goals, epsilon, rng)

    def update(self, batch: dict) -> dict:
        return self.learner.update(batch)

    def sync_target(self) -> None:
        self.learner.sync_target()

    def state_dict(self) -> dict:
        state = {"learner": self.learner.state_dict()}
        if self.top is not None:
            state["top"] = self.top.state_dict()
        return state

    def weights(self) -> dict:
        """What acting needs (online networks, top level): a snapshot for ``leo eval``."""
        state = {"learner": self.learner.weights()}
        if self.top is not None:
            state["top"] = self.top.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` or :meth:`weights`."""
        self.learner.load_state_dict(state["learner"])
        if self.top is not None:
            self.top.load_state_dict(state["top"])


def make_agent(name: str, task: str, preset: Preset | str = "cpu", demos: int | None = None, abstractor: str = "true",
               abstractor_path: str | Path | list[str | Path] | tuple[str | Path, ...] | None = None,
               hdqn_reward: str = "modified", equivariant: bool = True, outlier_detector: str | Path | None = None,
               dynamic_filter: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None) -> Agent:
    """Build the agent called ``name`` (one of ``AGENT_NAMES``) for ``task``; see the module
    docstring for the options (``dynamic_filter``: ``networks.build_q_networks``'s). Unknown
    names raise ValueError listing the names."""
    _kind(name)
    return Agent(name, task, preset, demos, abstractor, abstractor_path, hdqn_reward, equivariant, outlier_detector,
                 dynamic_filter)


__all__ = ["AGENT_KINDS", "AGENT_NAMES", "BASELINE_DEMOS", "LEO_DEMOS", "Agent", "default_demos", "make_agent"]
