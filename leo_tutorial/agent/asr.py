"""The learner under every agent: equivariant ASR (Q_xy + Q_theta) trained by DQN, with
SDQfD's strict margin loss switched on by ``margin_weight > 0``.

One update on a batch (B transitions, see :mod:`leo_tutorial.agent.replay`):

1. TD target from the *target* networks (:func:`asr_td_target`): at the next state pick the map of the next
   holding flag (pick map if ``next_holding == 0`` else place map), take its argmax pixel,
   crop the patch there, ``next_value = max_theta Q_theta'(patch)``, and
   ``y = r + gamma * (1 - done) * next_value`` (:func:`~leo_tutorial.agent.losses.td_target`).
2. Online values: ``Q_xy`` at the taken pixel on the map of the current holding flag, and
   ``Q_theta`` at the taken rotation on the patch around the taken pixel.
3. ``loss = smooth_l1(Q_xy, y) + smooth_l1(Q_theta, y)
   + margin_weight * (strict_margin(Q_xy map) + strict_margin(Q_theta))``, the margin terms
   on expert samples only (SDQfD; l = 0.1, weight 0.1 in the paper).

Goal-conditioned (LEO) networks receive ``[one-hot s_bar, one-hot g]``: the current state's
abstract state for the online values, the next state's for the target (same goal g).
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from leo_tutorial.agent.goals import goal_vectors
from leo_tutorial.agent.goals import next_goal as next_goal_of
from leo_tutorial.agent.losses import strict_margin_loss, td_target
from leo_tutorial.networks import build_q_networks, copy_to_target, crop_patch, get_preset, greedy_action, make_target
from leo_tutorial.networks.presets import Preset


def asr_td_target(nets: ASRAgent, batch: dict, gamma: float, patch_size: int) -> torch.Tensor:
    """The ASR TD target y (B,) float32 of a batch, from the *target* networks, one level after the other.

    ``nets`` holds the target networks ``nets.target_xy`` and ``nets.target_theta`` (an
    :class:`ASRAgent`; its online ``q_xy`` / ``q_theta`` are not used here). ``batch`` holds
    tensors: ``reward`` (B,) float, ``done`` (B,) float 0/1, ``next_heightmap`` (B, 1, H, W) and
    ``next_in_hand`` (B, 1, h, h) float (metres), ``next_holding`` (B,) long 0/1, ``next_goal``
    (B, 2 n_classes) float or None (goal-conditioned networks). At s':

    1. ``maps, features = target_xy(next_heightmap, next_in_hand, next_goal)``, maps (B, 2, H, W);
       the map of the next primitive, ``maps[i, next_holding[i]]`` (pick map if 0, place map if 1);
    2. its argmax pixel (row, col) = (flat // W, flat % W);
    3. the patch of s' around that pixel (:func:`~leo_tutorial.networks.crop_patch`, ``patch_size``);
    4. ``next_value = max_theta target_theta(patch, next_in_hand, features, next_goal)``;
    5. ``y = reward + gamma * (1 - done) * next_value`` (:func:`~leo_tutorial.agent.losses.td_target`).

    Call it under ``torch.no_grad()`` (``ASRAgent.update`` does). The default ``td_target_fn``
    of :class:`ASRAgent`; notebook 06 passes the student's own.
    """
    next_heightmap, next_in_hand = batch["next_heightmap"], batch["next_in_hand"]
    next_goal = batch.get("next_goal")
    next_maps, next_features = nets.target_xy(next_heightmap, next_in_hand, next_goal)
    width = next_maps.shape[-1]
    index = torch.arange(next_maps.shape[0], device=next_maps.device)
    next_flat = next_maps[index, batch["next_holding"].long()].flatten(1).float().argmax(dim=1)
    next_pixel = torch.stack([next_flat // width, next_flat % width], dim=1)
    next_patch = crop_patch(next_heightmap, next_pixel, patch_size)
    next_value = nets.target_theta(next_patch, next_in_hand, next_features, next_goal)
    return td_target(batch["reward"], batch["done"], next_value.float().amax(dim=1), gamma)


def _checked_target(target, batch_size: int) -> torch.Tensor:
    """A ``td_target_fn``'s output as a detached float32 (B,) tensor, or a clear error."""
    if not isinstance(target, torch.Tensor):
        raise TypeError(f"td_target_fn must return a torch tensor y of shape ({batch_size},); "
                        f"got {type(target).__name__}")
    if tuple(target.shape) != (batch_size,):
        raise ValueError(f"td_target_fn must return one target per sample, shape ({batch_size},); got "
                         f"{tuple(target.shape)} (take the max over the angles, dim=1, of Q_theta's (B, R) values)")
    if not target.is_floating_point() or not bool(torch.isfinite(target).all()):
        raise ValueError(f"td_target_fn must return finite float targets; got dtype {target.dtype}, "
                         f"values {target.tolist()[:8]}")
    return target.detach().float()


class ASRAgent:
    """Q_xy + Q_theta, their targets and one Adam optimiser.

    Args:
        preset: a :class:`~leo_tutorial.networks.Preset` or its name (sizes, lr, gamma, batch).
        n_classes: abstract states of the task (2N - 1); sizes the goal vector.
        goal_conditioned: LEO / h-DQN bottom (True) or plain DQN / SDQfD (False).
        margin_weight: weight of the strict margin loss (0 = DQN, 0.1 = SDQfD).
        margin: the margin l (0.1).
        equivariant: D4 / C_{2R} networks (True) or their plain twins.
        dynamic_filter: None, or ``conv(features, filters)`` for Q_xy's dynamic filters
            (``networks.build_q_networks``; notebook 05 trains with a student's).
        td_target_fn: ``(nets, batch, gamma, patch_size) -> (B,) targets`` used by :meth:`update`
            (None: :func:`asr_td_target`; notebook 06 passes the student's own).
        margin_loss_fn: ``(q_values (N, A), expert_index (N,), margin) -> scalar tensor``, the strict
            margin loss :meth:`update` applies to Q_xy's map and to Q_theta on the expert samples
            (None: :func:`~leo_tutorial.agent.losses.strict_margin_loss`; notebook 06 trains with the
            student's own). It must keep the graph: the update back-propagates through it.
    """

    def __init__(self, preset: Preset | str, n_classes: int, goal_conditioned: bool, margin_weight: float = 0.0,
                 margin: float = 0.1, equivariant: bool = True, dynamic_filter=None,
                 td_target_fn=None, margin_loss_fn=None):
        self.preset = get_preset(preset) if isinstance(preset, str) else preset
        if margin_weight < 0 or margin < 0:
            raise ValueError(f"margin_weight={margin_weight!r} and margin={margin!r} must be >= 0")
        self.n_classes = int(n_classes)
        self.goal_conditioned = bool(goal_conditioned)
        self.margin_weight, self.margin = float(margin_weight), float(margin)
        if td_target_fn is not None and not callable(td_target_fn):
            raise TypeError(f"td_target_fn={td_target_fn!r}: pass a function (nets, batch, gamma, patch_size) -> "
                            "(B,) targets, or None for asr_td_target")
        self.td_target_fn = asr_td_target if td_target_fn is None else td_target_fn
        if margin_loss_fn is not None and not callable(margin_loss_fn):
            raise TypeError(f"margin_loss_fn={margin_loss_fn!r}: pass a function (q_values, expert_index, margin) "
                            "-> scalar tensor, or None for strict_margin_loss")
        self.margin_loss_fn = strict_margin_loss if margin_loss_fn is None else margin_loss_fn
        #: which goal the TD target bootstraps with at s': "same" (the transition's goal; h-DQN's
        #: bottom) or "leo" (LEO's next goal of s', max(s_bar' - 1, 0)). Only rows with done = 0
        #: see it: LEO's terminal transitions (``TrainConfig.leo_miss="terminal"``) never bootstrap.
        self.next_goal_rule = "same"
        self.device = self.preset.torch_device()
        self.q_xy, self.q_theta = build_q_networks(self.preset, self.n_classes, goal_conditioned, equivariant,
                                                  dynamic_filter)
        self.q_xy.to(self.device), self.q_theta.to(self.device)
        self.target_xy, self.target_theta = make_target(self.q_xy), make_target(self.q_theta)
        if self.preset.margin_average not in ("expert", "batch"):
            raise ValueError(f"margin_average={self.preset.margin_average!r}: use 'expert' or 'batch'")
        if self.preset.grad_clamp is not None and not self.preset.grad_clamp > 0:
            raise ValueError(f"grad_clamp={self.preset.grad_clamp!r} must be > 0 or None")
        # One Adam over both networks. The authors keep one Adam per network; with Adam's
        # per-parameter statistics and no shared parameters that is the same update.
        self.trainable = list(self.q_xy.parameters()) + list(self.q_theta.parameters())
        self.optimizer = torch.optim.Adam(self.trainable, lr=self.preset.lr,
                                          weight_decay=self.preset.weight_decay)

    def set_learning_rate(self, lr: float) -> None:
        """Set Adam's learning rate for the next updates (``TrainConfig.learning_rate`` schedule)."""
        if isinstance(lr, bool) or not isinstance(lr, (int, float)) or not lr > 0:
            raise ValueError(f"lr={lr!r} must be a positive float")
        for group in self.optimizer.param_groups:
            group["lr"] = float(lr)

    # ------------------------------------------------------------------ helpers
    def _goal(self, abstract_states, goals):
        if not self.goal_conditioned:
            return None
        return goal_vectors(abstract_states, goals, self.n_classes, self.device)

    def _images(self, array) -> torch.Tensor:
        return torch.as_tensor(np.asarray(array), device=self.device).float()

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def act(self, heightmaps: np.ndarray, in_hands: np.ndarray, holding: np.ndarray,
            abstract_states: np.ndarray | None = None, goals: np.ndarray | None = None, epsilon: float = 0.0,
            rng: np.random.Generator | None = None) -> np.ndarray:
        """Epsilon-greedy actions (B, 3) int64 (row, col, rotation) for a batch of states.

        heightmaps (B, 1, H, W) m; in_hands (B, 1, h, h) m; holding (B,) 0/1; abstract_states,
        goals (B,) int (needed when goal-conditioned). With probability ``epsilon`` per state
        the action is uniform over pixels and rotations (drawn from ``rng``).
        """
        if epsilon > 0 and rng is None:
            raise ValueError("epsilon > 0 needs rng= (a numpy Generator) for reproducible exploration")
        heightmaps, in_hands = self._images(heightmaps), self._images(in_hands)
        with self.preset.autocast(self.device):
            row, col, rot = greedy_action(self.q_xy, self.q_theta, heightmaps, in_hands,
                                          torch.as_tensor(np.asarray(holding), device=self.device),
                                          self._goal(abstract_states, goals), patch_size=self.preset.patch_size)
        actions = torch.stack([row, col, rot], dim=1).cpu().numpy().astype(np.int64)
        if epsilon > 0:
            batch, _, height, width = heightmaps.shape
            explore = rng.random(batch) < epsilon
            random_actions = np.stack([rng.integers(0, height, batch), rng.integers(0, width, batch),
                                       rng.integers(0, self.preset.n_rotations, batch)], axis=1)
            actions[explore] = random_actions[explore]
        return actions

    # ------------------------------------------------------------------ learning
    def update(self, batch: dict) -> dict:
        """One gradient step on a replay batch; returns the float losses
        ``{"loss", "td_loss", "margin_loss"}``."""
        images = {k: self._images(batch[k]) for k in ("heightmap", "in_hand", "next_heightmap", "next_in_hand")}
        holding = torch.as_tensor(batch["holding"], device=self.device).long()
        next_holding = torch.as_tensor(batch["next_holding"], device=self.device).long()
        action = torch.as_tensor(batch["action"], device=self.device).long()
        reward = torch.as_tensor(batch["reward"], device=self.device).float()
        done = torch.as_tensor(batch["done"], device=self.device).float()
        is_expert = torch.as_tensor(batch["is_expert"], device=self.device).bool()
        goal = self._goal(batch["abstract_state"], batch["goal"])
        if self.next_goal_rule == "leo":  # LEO's goal for s': max(s_bar' - 1, 0) (matters where done = 0)
            next_goal = self._goal(batch["next_abstract_state"], next_goal_of(batch["next_abstract_state"]))
        else:  # h-DQN's bottom: the goal the top level set stays until it is reached
            next_goal = self._goal(batch["next_abstract_state"], batch["goal"])
        index = torch.arange(len(reward), device=self.device)
        patch_size, gamma = self.preset.patch_size, self.preset.gamma

        next_batch = {"reward": reward, "done": done, "next_heightmap": images["next_heightmap"],
                      "next_in_hand": images["next_in_hand"], "next_holding": next_holding, "next_goal": next_goal}
        with torch.no_grad(), self.preset.autocast(self.device):
            target = _checked_target(self.td_target_fn(self, next_batch, gamma, patch_size), len(reward))

        with self.preset.autocast(self.device):
            maps, features = self.q_xy(images["heightmap"], images["in_hand"], goal)
            xy_map = maps[index, holding].flatten(1).float()  # (B, H * W) map of the primitive used
            taken_flat = action[:, 0] * maps.shape[-1] + action[:, 1]
            patch = crop_patch(images["heightmap"], action[:, :2], patch_size)
            theta_values = self.q_theta(patch, images["in_hand"], features, goal).float()  # (B, R)
        xy_value = xy_map[index, taken_flat]
        theta_value = theta_values[index, action[:, 2]]
        td_loss = F.smooth_l1_loss(xy_value, target) + F.smooth_l1_loss(theta_value, target)
        margin_loss = torch.zeros((), device=self.device)
        if self.margin_weight > 0 and bool(is_expert.any()):
            margin_loss = (self._margin(xy_map[is_expert], taken_flat[is_expert], "Q_xy's map")
                           + self._margin(theta_values[is_expert], action[is_expert, 2], "Q_theta"))
            if self.preset.margin_average == "batch":  # the authors': online samples count as 0
                margin_loss = margin_loss * (float(is_expert.sum()) / len(reward))
        loss = td_loss + self.margin_weight * margin_loss
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.preset.grad_clamp is not None:
            for parameter in self.trainable:
                if parameter.grad is not None:
                    parameter.grad.clamp_(-self.preset.grad_clamp, self.preset.grad_clamp)
        self.optimizer.step()
        return {"loss": float(loss.detach()), "td_loss": float(td_loss.detach()),
                "margin_loss": float(margin_loss.detach())}

    def _margin(self, q_values: torch.Tensor, expert_index: torch.Tensor, what: str) -> torch.Tensor:
        """``margin_loss_fn`` on one head's expert rows, checked: a scalar float tensor in the graph."""
        out = self.margin_loss_fn(q_values, expert_index, self.margin)
        if not isinstance(out, torch.Tensor) or out.numel() != 1 or not out.dtype.is_floating_point:
            raise TypeError(f"margin_loss_fn must return a scalar float torch tensor (the mean over the batch); on "
                            f"{what} ({tuple(q_values.shape)}) it returned "
                            f"{type(out).__name__}{tuple(out.shape) if isinstance(out, torch.Tensor) else ''}")
        if not out.requires_grad:
            raise ValueError(f"margin_loss_fn's result on {what} is detached from q_values (no gradient would "
                             "reach the networks): compute it with torch operations, without .item(), .detach() "
                             "or numpy")
        if not bool(torch.isfinite(out.detach()).all()):
            raise ValueError(f"margin_loss_fn returned {float(out.detach().reshape(())):.4g} on {what}: not finite")
        return out.reshape(())

    def sync_target(self) -> None:
        """Hard target update (every ``target_update`` updates): copy online -> target."""
        copy_to_target(self.q_xy, self.target_xy)
        copy_to_target(self.q_theta, self.target_theta)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        """Online and target weights (read in train mode: see ``copy_to_target``) + optimiser."""
        def weights(net):
            was = net.training
            net.train()
            state = {k: v.detach().clone() for k, v in net.state_dict().items()}
            net.train(was)
            return state

        return {"q_xy": weights(self.q_xy), "q_theta": weights(self.q_theta),
                "target_xy": weights(self.target_xy), "target_theta": weights(self.target_theta),
                "optimizer": self.optimizer.state_dict()}

    def weights(self) -> dict:
        """The online networks' weights only (``q_xy``, ``q_theta``): all that acting needs,
        about a quarter of :meth:`state_dict` (no targets, no Adam moments)."""
        full = self.state_dict()
        return {"q_xy": full["q_xy"], "q_theta": full["q_theta"]}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` (or :meth:`weights`: the targets are then copies of the
        online networks and Adam starts afresh); targets are loaded in train mode, then set to
        eval (the escnn trap: loading into an eval-mode net leaves stale cached filters)."""
        names = ("q_xy", "q_theta", "target_xy", "target_theta") if "target_xy" in state else ("q_xy", "q_theta")
        for name in names:
            net = getattr(self, name)
            was = net.training
            net.train()
            net.load_state_dict(state[name])
            net.train(was)
        if "target_xy" not in state:
            self.sync_target()
        self.target_xy.eval(), self.target_theta.eval()
        if "optimizer" in state:
            self.optimizer.load_state_dict(state["optimizer"])
