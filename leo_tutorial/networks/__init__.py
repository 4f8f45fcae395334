"""Q-networks of LEO's agents: equivariant ASR (Q_xy over D4, Q_theta over C_{2R}),
their plain twins, presets, acting and target-network helpers."""
from __future__ import annotations

from leo_tutorial.networks.acting import copy_to_target, export_for_acting, greedy_action, make_target
from leo_tutorial.networks.blocks import dynamic_conv3x3
from leo_tutorial.networks.presets import DEFAULT_PRESET, PRESETS, Preset, build_q_networks, get_preset, pick_device
from leo_tutorial.networks.q_theta import QTheta
from leo_tutorial.networks.q_xy import PICK, PLACE, QXY
from leo_tutorial.networks.symmetry import (
    crop_patch,
    d4_transform_image,
    d4_transform_pixel,
    rotate_patch_quarter_turns,
    rotate_rotation_index,
)

Q_xy = QXY  #: the course's name for the position network
Q_theta = QTheta  #: the course's name for the rotation network

__all__ = [
    "DEFAULT_PRESET", "PICK", "PLACE", "PRESETS", "Preset", "QTheta", "QXY", "Q_theta", "Q_xy",
    "build_q_networks", "copy_to_target", "crop_patch", "d4_transform_image",
    "d4_transform_pixel", "dynamic_conv3x3", "export_for_acting", "get_preset", "greedy_action",
    "make_target", "pick_device", "rotate_patch_quarter_turns", "rotate_rotation_index",
]
