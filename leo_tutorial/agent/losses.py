"""The two losses of the agents: the TD target of DQN and SDQfD's strict large-margin loss."""
from __future__ import annotations

import torch


def td_target(reward: torch.Tensor, done: torch.Tensor, next_value: torch.Tensor, gamma: float) -> torch.Tensor:
    """DQN's target ``r + gamma * (1 - done) * max_a' Q'(s', a')``, all (B,) float.

    ``next_value`` is the target networks' value of the next state: for ASR,
    ``max_theta Q_theta'(next patch at argmax Q_xy')``. ``done`` is 1 where the transition
    ends what is being learned (a finished episode, or a goal reached or missed in LEO).
    """
    if not 0.0 <= float(gamma) <= 1.0:
        raise ValueError(f"gamma={gamma!r} must lie in [0, 1] (the discount factor)")
    return reward.float() + float(gamma) * (1.0 - done.float()) * next_value.float()


def strict_margin_loss(q_values: torch.Tensor, expert_index: torch.Tensor, margin: float = 0.1) -> torch.Tensor:
    """SDQfD's strict large-margin loss: push the expert's action above every other by ``margin``.

    For sample i with expert action a_E = ``expert_index[i]`` and values Q = ``q_values[i]``
    (A actions), the *violators* are the actions a != a_E with ``Q(a) + margin > Q(a_E)``.
    The sample's loss is the mean over the violators of ``Q(a) + margin - Q(a_E)`` (0 when
    there is none); the returned loss is the mean of the sample losses over the batch
    (samples without violators count as 0).

    Example (margin 0.1): Q = [1.0, 0.95, 0.5], a_E = 0 -> violators {1} -> 0.05;
    Q = [0.0, 0.3, 0.2], a_E = 0 -> violators {1, 2} -> mean(0.4, 0.3) = 0.35.

    q_values: (B, A) float (for Q_xy: the flattened map of the primitive used, A = H * W;
    for Q_theta: A = R rotations). expert_index: (B,) long in [0, A). Returns a scalar.
    """
    if q_values.dim() != 2:
        raise ValueError(f"q_values must be (B, A); got shape {tuple(q_values.shape)}")
    if expert_index.shape != (q_values.shape[0],):
        raise ValueError(f"expert_index must be (B,) = ({q_values.shape[0]},); got {tuple(expert_index.shape)}")
    if q_values.shape[0] == 0:
        return q_values.sum() * 0.0
    if expert_index.min() < 0 or expert_index.max() >= q_values.shape[1]:
        raise ValueError(f"expert_index must lie in [0, {q_values.shape[1]}); got {expert_index.tolist()}")
    q_values = q_values.float()
    expert_value = q_values.gather(1, expert_index.long()[:, None])  # (B, 1)
    excess = q_values + float(margin) - expert_value  # (B, A)
    is_other = torch.ones_like(excess, dtype=torch.bool)
    is_other.scatter_(1, expert_index.long()[:, None], False)
    violates = (excess > 0) & is_other
    count = violates.sum(dim=1)
    per_sample = torch.where(violates, excess, torch.zeros_like(excess)).sum(dim=1) / count.clamp(min=1)
    return per_sample.mean()
