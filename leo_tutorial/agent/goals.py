"""Abstract goals: which goal to pursue, the goal reward, goal vectors, abstract-state sources.

LEO's rule (per environment, per step; ``s_bar`` = abstract state = optimal steps left):

* goal ``g = max(s_bar - 1, 0)`` (:func:`next_goal`): one step closer to done;
* after the action, with ``s_bar'`` the next abstract state and ``r`` the environment reward
  (:func:`goal_reward`):

  - ``g == 0``: achieved = ``r > 0`` (the structure is finished);
  - ``g > 0``: achieved = ``s_bar' == g``;
  - a goal reached on the last allowed step (the episode is truncated) counts as missed,
    unless the structure is finished (``r > 0``);
  - achieved: reward ``r + 0``; missed: reward ``r - 1``. Either way the transition is
    terminal for the goal (the Q-value of a goal is not bootstrapped past it); after a miss
    LEO resets the environment, after a success it continues with the next goal.

That is the paper's ``R_g(s, a, s', g) = r`` if achieved, ``r - 1`` otherwise.
:func:`leo_step` puts the rules of one env step together (goal, reward, done, reset, the
transition's LEO fields); the training loop calls it, or a student's copy (notebook 07).
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from numpy.typing import ArrayLike

from leo_tutorial.names import ABSTRACTOR_KINDS  # the torch-free list, re-exported

if TYPE_CHECKING:
    from leo_tutorial.networks.presets import Preset


def next_goal(abstract_states: ArrayLike) -> np.ndarray:
    """LEO's fixed top level: ``g = max(s_bar - 1, 0)`` for each abstract state (B,) int."""
    return np.maximum(np.asarray(abstract_states, dtype=np.int64) - 1, 0)


def goal_reward(goal: int, next_abstract_state: int, env_reward: float, truncated: bool = False) -> tuple[float, bool]:
    """``(reward, achieved)`` of one step taken for ``goal`` (see the module docstring).

    goal, next_abstract_state: ints (abstract states). env_reward: the env's 0/1 reward.
    truncated: True when this step was the last one the episode allows.
    """
    goal, next_abstract_state = int(goal), int(next_abstract_state)
    if goal < 0:
        raise ValueError(f"goal={goal} must be >= 0 (an abstract state)")
    finished = float(env_reward) > 0
    if goal == 0:
        achieved = finished
    else:
        achieved = next_abstract_state == goal and not truncated
    return (float(env_reward) if achieved else float(env_reward) - 1.0), bool(achieved)


#: what a LEO step returns (see :func:`leo_step`)
LEO_STEP_KEYS = ("abstract_state", "goal", "next_abstract_state", "reward", "done", "achieved", "reset")


def leo_step(abstract_state: int, next_abstract_state: int, env_reward: float, terminated: bool,
             truncated: bool) -> dict:
    """LEO's rules for one env step, from the abstract states before and after the action.

    abstract_state, next_abstract_state: ints s_bar = C(s) and s_bar' = C(s'); env_reward: the
    env's 0.0 / 1.0; terminated / truncated: the env's flags for this step.
    Returns a dict: ``abstract_state``, ``goal`` (``max(s_bar - 1, 0)``), ``next_abstract_state``
    (ints), ``reward`` (:func:`goal_reward`, float), ``done`` (1.0: terminal for its goal,
    always), ``achieved`` and ``reset`` (bools; reset after a miss, and when the episode is
    over). The first five are what the replay buffer stores with (s, a, s').
    """
    for name, value in (("abstract_state", abstract_state), ("next_abstract_state", next_abstract_state)):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ValueError(f"{name}={value!r} must be an int >= 0 (an abstract state)")
    goal = max(int(abstract_state) - 1, 0)
    reward, achieved = goal_reward(goal, next_abstract_state, env_reward, truncated)
    return {"abstract_state": int(abstract_state), "goal": goal, "next_abstract_state": int(next_abstract_state),
            "reward": reward, "done": 1.0, "achieved": achieved,
            "reset": bool(not achieved or terminated or truncated)}


def goal_vectors(abstract_states: ArrayLike, goals: ArrayLike, n_classes: int,
                 device: str | torch.device | None = None) -> torch.Tensor:
    """The Q-networks' goal input ``[one-hot(s_bar), one-hot(g)]``: (B, 2 * n_classes) float."""
    states = torch.as_tensor(np.asarray(abstract_states, dtype=np.int64), device=device).reshape(-1)
    goals = torch.as_tensor(np.asarray(goals, dtype=np.int64), device=device).reshape(-1)
    if states.shape != goals.shape:
        raise ValueError(f"abstract_states {tuple(states.shape)} and goals {tuple(goals.shape)} must match")
    for name, values in (("abstract_states", states), ("goals", goals)):
        if len(values) and (values.min() < 0 or values.max() >= n_classes):
            raise ValueError(f"{name} must lie in [0, {n_classes}); got {values.tolist()}")
    vector = torch.zeros(len(states), 2 * n_classes, device=device)
    rows = torch.arange(len(states), device=device)
    vector[rows, states] = 1.0
    vector[rows, n_classes + goals] = 1.0
    return vector


class TrueAbstractState:
    """The perfect classifier: the env's hand-coded ``info["abstract_state"]`` (ablation)."""

    kind = "true"

    def __call__(self, heightmaps, in_hands, infos) -> np.ndarray:
        return np.array([int(info["abstract_state"]) for info in infos], dtype=np.int64)


class LearnedAbstractState:
    """A frozen state abstractor ``C(s)``: ``model.predict(heightmaps, in_hands) -> (B,) int``.

    With ``detector`` (a calibrated :class:`~leo_tutorial.abstractor.detector.MahalanobisDetector`), a
    scene it flags as unlike every expert state gets the outlier class 2N - 2 ("nothing built"):
    no goal is ever reached by entering it, so LEO resets the environment (the paper's proposed
    remedy for outliers)."""

    def __init__(self, model, kind: str, path: str, detector=None):
        self.model, self.kind, self.path, self.detector = model, kind, str(path), detector

    def __call__(self, heightmaps, in_hands, infos) -> np.ndarray:
        heightmaps = np.asarray(heightmaps, dtype=np.float32)
        in_hands = np.asarray(in_hands, dtype=np.float32)
        if self.detector is not None:
            from leo_tutorial.abstractor.detector import predict_with_detector

            return predict_with_detector(self.model, self.detector, heightmaps, in_hands)
        return np.asarray(self.model.predict(heightmaps, in_hands), dtype=np.int64).reshape(-1)


class CommitteeAbstractState:
    """Several frozen abstractors that must agree (a course extension; the paper uses one).

    Each member labels the scene (``model.predict``, the softmax rule included); where all
    members give the same label, that is the answer; where any two differ, the scene gets the
    outlier class 2N - 2 ("nothing built"), so no goal is reached by entering it and LEO resets
    there, as for a flagged scene. Why: an agent is an optimiser and finds the scenes one
    classifier misreads (on HB4 a cube stacked on a brick lying on the ground, read as "two
    cubes side by side"); abstractors trained on different scenes rarely share such an error.

    members: :class:`LearnedAbstractState` objects (no detector), at least two, of one task.
    """

    def __init__(self, members):
        members = list(members)
        if len(members) < 2:
            raise ValueError(f"a committee needs at least 2 abstractors; got {len(members)}")
        classes = {m.model.n_classes for m in members}
        if len(classes) != 1:
            raise ValueError(f"the committee's abstractors disagree on the number of classes: {sorted(classes)}")
        self.members = members
        self.kind = members[0].kind
        self.path = ",".join(m.path for m in members)
        self.outlier_class = members[0].model.outlier_class

    def __call__(self, heightmaps, in_hands, infos) -> np.ndarray:
        heightmaps = np.asarray(heightmaps, dtype=np.float32)
        in_hands = np.asarray(in_hands, dtype=np.float32)
        votes = np.stack([member(heightmaps, in_hands, infos) for member in self.members])  # (M, B)
        agreed = (votes == votes[0]).all(axis=0)
        return np.where(agreed, votes[0], self.outlier_class).astype(np.int64)




def abstractor_paths(path: str | Path | list[str | Path] | tuple[str | Path, ...] | None) -> list[str]:
    """The checkpoint paths in ``abstractor_path``: one path, a comma-separated string of
    several (a committee, as the CLI and config.json spell it), or a list of paths."""
    if path is None:
        return []
    parts = [str(p) for p in path] if isinstance(path, (list, tuple)) else str(path).split(",")
    parts = [p.strip() for p in parts]
    if any(not p for p in parts):
        raise ValueError(f"abstractor_path={path!r} has an empty entry; give checkpoint paths separated by commas")
    return parts


def make_abstract_state_source(kind: str, path: str | Path | list[str | Path] | tuple[str | Path, ...] | None = None,
                               task: str | None = None, preset: Preset | str | None = None,
                               detector_path: str | Path | None = None
                               ) -> TrueAbstractState | LearnedAbstractState | CommitteeAbstractState:
    """The abstract-state source of an agent: ``true`` (no checkpoint needed) or a frozen
    classifier loaded from ``path`` with ``leo_tutorial.abstractor.load_abstractor``, with an
    outlier detector loaded from ``detector_path`` (``leo_tutorial.abstractor.detector``) when given.
    Several paths (a list, or one string with commas: ``"a.pt,b.pt,c.pt"``) make a
    :class:`CommitteeAbstractState` of those classifiers (no detector then), each of the kind
    its checkpoint records (invariant or CNN twin)."""
    if kind not in ABSTRACTOR_KINDS:
        raise ValueError(f"abstractor={kind!r}: choose one of {list(ABSTRACTOR_KINDS)}")
    if kind == "true":
        if detector_path is not None:
            raise ValueError("outlier_detector= works with a learned abstractor, not abstractor='true'")
        return TrueAbstractState()
    if path is None:
        raise ValueError(f"abstractor={kind!r} needs abstractor_path= (a trained abstractor checkpoint); "
                         "or use abstractor='true' for the perfect-classifier ablation")
    paths = abstractor_paths(path)
    if len(paths) > 1:
        if detector_path is not None:
            raise ValueError("outlier_detector= works with one abstractor; a committee of "
                             f"{len(paths)} ({','.join(paths)}) answers 'nothing built' where its members disagree")
        # each member is of the kind its checkpoint records: a committee may mix the invariant
        # abstractor and its CNN twin (``kind`` is the run's, the first member's)
        return CommitteeAbstractState([_learned_source(kind, p, task, preset, kind_from_checkpoint=True)
                                       for p in paths])
    detector = None
    if detector_path is not None:
        from leo_tutorial.abstractor.detector import load_detector

        detector = load_detector(detector_path)
    return _learned_source(kind, paths[0], task, preset, detector)


def _learned_source(kind: str, path, task, preset, detector=None, kind_from_checkpoint: bool = False):
    """A :class:`LearnedAbstractState` of the checkpoint at ``path`` (loaded once). Its kind must be
    ``kind``, or, with ``kind_from_checkpoint``, is the one the checkpoint records."""
    from leo_tutorial.abstractor import load_abstractor  # written by the abstractor piece

    preset_name = getattr(preset, "name", preset)  # load_abstractor checks the preset by name
    model = load_abstractor(path, task=task, preset=preset_name)
    invariant = getattr(model, "meta", {}).get("invariant")
    if invariant is not None and kind_from_checkpoint:
        kind = "invariant" if invariant else "cnn"
    elif invariant is not None and bool(invariant) != (kind == "invariant"):
        raise ValueError(f"abstractor={kind!r} but {str(path)!r} holds an "
                         f"{'invariant' if invariant else 'cnn'} abstractor; pass the matching kind")
    return LearnedAbstractState(model, kind, path, detector)
