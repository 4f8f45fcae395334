"""Acting with the Q-networks, exporting them, and safe target-network copies."""
from __future__ import annotations

import copy

import torch
from numpy.typing import ArrayLike
from torch import nn

from leo_tutorial.networks.blocks import EquivariantConv
from leo_tutorial.networks.symmetry import crop_patch


def _copy_module(net: nn.Module) -> nn.Module:
    """``copy.deepcopy`` that also works for escnn nets in eval mode (their cached
    expanded filters are non-leaf tensors, which deepcopy refuses): copy in train mode."""
    was_training = net.training
    net.train()
    try:
        return copy.deepcopy(net)
    finally:
        net.train(was_training)


@torch.no_grad()
def greedy_action(q_xy: nn.Module, q_theta: nn.Module, heightmap: torch.Tensor, in_hand: torch.Tensor,
                  holding: torch.Tensor | ArrayLike, goal: torch.Tensor | None = None, patch_size: int | None = None
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The greedy action of ASR for a batch of states.

    heightmap (B, 1, H, W) metres; in_hand (B, 1, h, h) metres; holding (B,) 0/1 (k, is the
    gripper holding a block); goal (B, 2 * n_classes) or None. The pick map is used where
    holding == 0 and the place map where holding == 1; the pixel is its argmax, then
    ``Q_theta`` on the patch around that pixel picks the rotation index.
    ``patch_size`` defaults to the side ``q_theta`` needs (24 in ``paper``, 12 in ``cpu``)
    and must be given when the network does not record it.

    Returns (row, col, rot): three long tensors (B,); rot means angle rot * pi / R radians.
    """
    holding = torch.as_tensor(holding, device=heightmap.device).long().reshape(-1)
    if holding.shape[0] != heightmap.shape[0] or ((holding != 0) & (holding != 1)).any():
        raise ValueError(f"holding must be (B,) = ({heightmap.shape[0]},) of 0/1; got {holding.tolist()}")
    if patch_size is None:
        patch_size = getattr(q_theta, "patch_size", None)
        if patch_size is None:
            raise ValueError("pass patch_size= (the Q_theta patch side in pixels, e.g. preset.patch_size)")
    maps, features = q_xy(heightmap, in_hand, goal)
    batch, _, height, width = maps.shape
    chosen = maps[torch.arange(batch, device=maps.device), holding].reshape(batch, -1)
    flat = chosen.float().argmax(dim=1)
    row, col = flat // width, flat % width
    patch = crop_patch(heightmap, torch.stack([row, col], dim=1), patch_size)
    rot = q_theta(patch, in_hand, features, goal).float().argmax(dim=1)
    return row, col, rot


def export_for_acting(net: nn.Module) -> nn.Module:
    """A copy of ``net`` in eval mode where every escnn ``R2Conv`` is replaced by the plain
    ``torch.nn.Conv2d`` from escnn's ``export()``. Same outputs (tested), no escnn
    bookkeeping at call time; the original ``net`` is left untouched."""
    exported = _copy_module(net).eval()
    for module in exported.modules():
        if isinstance(module, EquivariantConv):
            module.export_conv()
    for parameter in exported.parameters():
        parameter.requires_grad_(False)
    return exported.eval()


def copy_to_target(online: nn.Module, target: nn.Module) -> None:
    """Hard target update: copy ``online``'s weights into ``target`` safely.

    escnn trap: an escnn layer in eval mode caches its expanded filter, and loading a
    state_dict in eval mode does not refresh that cache (a fresh eval-mode net then outputs
    zeros). So: read ``online``'s weights in train mode (no cached filter buffers), load
    them into ``target`` in train mode, then switch ``target`` to eval (which re-expands).
    ``online`` is returned to the mode it was in."""
    was_training = online.training
    online.train()
    try:
        weights = online.state_dict()
        target.train()
        target.load_state_dict(weights)
    finally:
        online.train(was_training)
    target.eval()
    for parameter in target.parameters():
        parameter.requires_grad_(False)


def make_target(online: nn.Module) -> nn.Module:
    """A frozen eval-mode deep copy of ``online`` to use as its target network."""
    target = _copy_module(online)
    target.eval()  # re-expands the escnn filters from the copied weights
    for parameter in target.parameters():
        parameter.requires_grad_(False)
    return target
