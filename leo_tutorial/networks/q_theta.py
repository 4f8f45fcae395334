"""Q_theta: which gripper rotation to use at the chosen pixel.

Input: the P x P heightmap patch around the pixel chosen by ``Q_xy`` (metres), the
in-hand image H, ``Q_xy``'s pooled bottleneck features and (optionally) the goal vector.
Output: (B, R) values, one per gripper angle ``i * pi / R`` radians, i = 0..R-1.

With ``equivariant=True`` the patch goes through escnn ``R2Conv`` layers over regular
fields of the rotation group C_{2R} (``rot2dOnR2(2 * R)``, C32 for R = 16). The last
layer outputs one regular field: 2R numbers, one per angle ``j * pi / R`` in [0, 2 pi).
A parallel-jaw gripper is symmetric, so angles theta and theta + pi are the same grasp;
we **fold by the mean**, ``value[i] = (v[i] + v[i + R]) / 2``. The mean is linear, so
gradients reach both halves and the fold commutes with the cyclic shift. (Max would also
commute with the shift but sends the gradient to one half only.)

Symmetry: rotating the patch by ``k * pi / R`` shifts the regular field by k modulo 2R and
hence the folded values by k modulo R: ``Q_theta(g_k P)[i] = Q_theta(P)[(i - k) mod R]``,
i.e. the best index i becomes ``rotate_rotation_index(i, k, R)``. On a pixel grid this is
exact for quarter turns (k a multiple of R / 2); other k hold only approximately.

H, the Q_xy features and the goal do not rotate with the patch: they are encoded by plain
networks into a vector that enters as *trivial* (invariant) fields next to the pooled
regular fields, which an equivariant 1x1 convolution then mixes.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from escnn import gspaces
from torch import nn

from leo_tutorial.networks.blocks import (
    EquivariantLayers,
    GoalEncoder,
    InHandEncoder,
    PlainLayers,
    check_goal,
    check_image,
)


class QTheta(nn.Module):
    """Rotation Q-network: patch (+ in-hand, Q_xy features, goal) -> (B, R) values.

    Args:
        widths: regular C_{2R} fields per conv layer, e.g. (16, 32, 32); a 2x2 max pool sits
            between layers, so P must be divisible by 2 ** (len(widths) - 1).
        n_rotations: R, the number of gripper angles over [0, pi) (16 in the paper).
        xy_feature_dim: size of ``Q_xy``'s pooled features (its ``feature_dim``).
        n_classes, goal_conditioned, equivariant, condition_dim: as for ``QXY``.
        channels_last: convert inputs to channels_last.
        patch_size: the patch side (pixels) the agent crops; recorded for ``greedy_action``.
        goal_input: give Q_theta the goal vector too (the first course version). The authors'
            Q_theta (``hmhuy2000/LEO``) has no goal input: the rotation follows from the
            patch, the in-hand image and Q_xy's bottleneck. ``False`` follows them.

    forward(patch, in_hand, xy_features, goal=None) -> (B, R) rotation values.
    full_circle_values(...) -> (B, 2R) values before the fold (angles j * pi / R).
    """

    def __init__(
        self,
        widths=(16, 32, 32),
        n_rotations: int = 16,
        xy_feature_dim: int = 128,
        n_classes: int = 1,
        goal_conditioned: bool = False,
        equivariant: bool = True,
        condition_dim: int = 32,
        channels_last: bool = False,
        patch_size: int | None = None,
        goal_input: bool = True,
    ):
        super().__init__()
        widths = tuple(int(w) for w in widths)
        self.patch_size = patch_size  # the side greedy_action crops; any multiple works
        if not widths or min(widths) < 1:
            raise ValueError(f"widths={widths!r}: need at least one positive layer width")
        if isinstance(n_rotations, bool) or not isinstance(n_rotations, int) or n_rotations < 2 or n_rotations % 2:
            raise ValueError(
                f"n_rotations={n_rotations!r} must be an even int >= 2 (quarter turns are "
                "exact only when R / 2 is an integer)"
            )
        self.widths = widths
        self.n_rotations = n_rotations
        self.xy_feature_dim = xy_feature_dim
        self.n_classes = n_classes
        self.goal_conditioned = goal_conditioned
        self.goal_input = bool(goal_conditioned and goal_input)
        self.equivariant = equivariant
        self.channels_last = channels_last
        if equivariant:
            layers = EquivariantLayers(gspaces.rot2dOnR2(N=2 * n_rotations))
        else:
            layers = PlainLayers(group_order=2 * n_rotations)
        self.group_order = layers.group_order

        in_layouts = [(0, 1)] + [(w, 0) for w in widths[:-1]]
        self.convs = nn.ModuleList(
            [layers.conv(layout, (w, 0), 3) for layout, w in zip(in_layouts, widths)]
        )
        self.in_hand_encoder = InHandEncoder(condition_dim)
        condition_in = condition_dim + xy_feature_dim + (condition_dim if self.goal_input else 0)
        if self.goal_input:
            self.goal_encoder = GoalEncoder(n_classes, condition_dim)
        self.condition = nn.Sequential(nn.Linear(condition_in, condition_dim), nn.ReLU())
        self.mix = layers.conv((widths[-1], condition_dim), (widths[-1], 0), 1)
        self.out = layers.conv((widths[-1], 0), (1, 0), 1)

    @property
    def size_multiple(self) -> int:
        return 2 ** (len(self.widths) - 1)

    def forward(self, patch: torch.Tensor, in_hand: torch.Tensor, xy_features: torch.Tensor,
                goal: torch.Tensor | None = None) -> torch.Tensor:
        """(B, R) values for gripper angles i * pi / R: the full circle folded by the mean."""
        values = self.full_circle_values(patch, in_hand, xy_features, goal)
        return values.reshape(values.shape[0], 2, self.n_rotations).mean(dim=1)

    def full_circle_values(self, patch: torch.Tensor, in_hand: torch.Tensor, xy_features: torch.Tensor,
                           goal: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 2R) values for angles j * pi / R, j = 0..2R-1, before folding theta + pi."""
        check_image("patch", patch, 1)
        check_image("in_hand", in_hand, 1)
        batch, _, height, width = patch.shape
        if height != width or height % self.size_multiple:
            raise ValueError(
                f"patch is {height} x {width}; Q_theta needs a square patch with side "
                f"divisible by {self.size_multiple}"
            )
        if xy_features.shape != (batch, self.xy_feature_dim):
            raise ValueError(
                f"xy_features must be ({batch}, {self.xy_feature_dim}) (Q_xy's features); "
                f"got {tuple(xy_features.shape)}"
            )
        goal = check_goal(goal, batch, self.n_classes, self.goal_conditioned)
        if self.channels_last:
            patch = patch.to(memory_format=torch.channels_last)
            in_hand = in_hand.to(memory_format=torch.channels_last)

        h = patch
        for index, conv in enumerate(self.convs):
            if index > 0:
                h = F.max_pool2d(h, 2)
            h = F.relu(conv(h))
        # Global average over the patch: every rotation of the grid keeps the set of
        # positions, so pooled regular fields still rotate as regular fields.
        h = h.mean(dim=(-2, -1), keepdim=True)  # (B, widths[-1] * 2R, 1, 1)
        parts = [self.in_hand_encoder(in_hand), xy_features.to(h.dtype)]
        if goal is not None and self.goal_input:
            parts.append(self.goal_encoder(goal))
        condition = self.condition(torch.cat(parts, dim=1))[:, :, None, None]
        h = F.relu(self.mix(torch.cat([h, condition.to(h.dtype)], dim=1)))
        return self.out(h).reshape(batch, 2 * self.n_rotations)
