"""Abstractor checkpoints: ``{"state_dict", "meta"}`` written atomically, and read back by their meta.

A checkpoint is a plain ``torch.save`` dict (tensors, ints, strings, lists): no pickled class, so
files written by the old single-module ``leo_tutorial.abstractor`` load unchanged.
"""
from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import nn

from leo_tutorial.abstractor.model import StateAbstractor
from leo_tutorial.atomic import atomic_write


def train_mode_state(model: nn.Module) -> dict:
    """A copy of the state_dict as in train mode: without the filters escnn expands (and
    caches as buffers) in eval mode, which a train-mode network does not expect."""
    was_training = model.training
    model.train()
    try:
        return {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    finally:
        model.train(was_training)


def save_abstractor(abstractor: StateAbstractor, path: str | os.PathLike, **meta: object) -> Path:
    """Write ``{"state_dict", "meta"}`` atomically (temp file + os.replace); meta holds the
    network's :meth:`~StateAbstractor.metadata` plus ``meta`` (task, preset, accuracies)."""
    path = Path(path)
    payload = {"state_dict": train_mode_state(abstractor), "meta": {**abstractor.metadata(), **meta}}
    atomic_write(path, lambda tmp: torch.save(payload, tmp), ".tmp.pt")
    return path


def load_abstractor(path: str | os.PathLike, task: str | None = None,
                    preset: str | None = None) -> StateAbstractor:
    """The abstractor saved at ``path``, in eval mode; ``.meta`` holds its metadata.

    With ``task`` / ``preset`` given, raises ValueError when the checkpoint was trained for
    another task or preset (naming both): an HB2 abstractor has the wrong classes for HB4, and
    a cpu-preset one expects 64-pixel heightmaps.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no abstractor checkpoint at {str(path)!r}; train one with `leo abstractor train`")
    payload = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(payload, dict) or "state_dict" not in payload or "meta" not in payload:
        raise ValueError(f"{str(path)!r} is not an abstractor checkpoint (needs state_dict and meta)")
    meta = payload["meta"]
    if task is not None and str(meta.get("task", "")).upper() != str(task).upper():
        raise ValueError(f"checkpoint {str(path)!r} was trained for task {meta.get('task')!r}, not {task!r}; "
                         f"train one for {task!r} with `leo abstractor train --task {task}`")
    if preset is not None and meta.get("preset") != preset:
        # Another preset name is fine when its images have the same sizes (the Q-network
        # presets share the cpu preset's 64 / 12 px images and hence its abstractors).
        from leo_tutorial.networks import get_preset

        wanted = get_preset(preset)
        if (wanted.heightmap_size, wanted.in_hand_size) != (meta.get("heightmap_size"), meta.get("in_hand_size")):
            raise ValueError(f"checkpoint {str(path)!r} was trained with preset {meta.get('preset')!r} "
                             f"(heightmap {meta.get('heightmap_size')} px, in-hand {meta.get('in_hand_size')} px), "
                             f"not for {preset!r} ({wanted.heightmap_size} / {wanted.in_hand_size} px); use a "
                             "checkpoint trained at these image sizes")
    model = StateAbstractor(meta["n_classes"], meta["heightmap_size"], meta["in_hand_size"], meta["invariant"],
                            {k: tuple(v) for k, v in meta["widths"].items()})
    model.train()  # escnn: load in train mode, then eval() re-expands the filters
    expected = set(model.state_dict())
    state = {k: v for k, v in payload["state_dict"].items()
             if k in expected or not k.endswith((".filter", ".expanded_bias"))}
    model.load_state_dict(state)
    model.eval()
    model.meta = meta
    return model
