"""Q_xy: where to pick or place, as two value maps over the heightmap.

A residual U-Net over the top-down heightmap I (B, 1, H, W), heights in metres. With
``equivariant=True`` every convolution is a D4-steerable escnn ``R2Conv`` over regular
fields of ``flipRot2dOnR2(4)``, so turning or mirroring I turns or mirrors both maps:
``Q_xy(g I) = g Q_xy(I)`` for all 8 elements g (tested in ``tests/test_networks.py``).

Inputs that do not move with I enter through dynamic filters on invariant (trivial)
channels, with D4-symmetric 3x3 kernels (see :class:`~leo_tutorial.networks.blocks.DynamicFilter`):

* the in-hand image H, only on the *place* branch (what you hold decides where to put it);
* the goal vector [one-hot abstract state, one-hot abstract goal], on both branches
  (removed with ``goal_conditioned=False`` for plain DQN / SDQfD).

How the goal reaches the maps (``goal_pathway``):

* ``"filter"`` (the first course version): one D4-symmetric 3x3 dynamic filter on the few
  invariant head channels of each branch. Cheap, but the goal can only re-weight what the
  U-Net already computed for every goal at once, through isotropic 3x3 kernels.
* ``"film"`` (this course's default since the HB4 study, ``results/probe/``): the goal
  vector scales and shifts every regular field of the bottleneck and of every decoder level
  (FiLM, Perez et al. 2018): ``h * (1 + gamma_f(goal)) + beta_f(goal)`` with one
  (gamma, beta) per field, the same for all |G| channels of a field. The group only permutes
  a regular field's channels, so this is exactly D4-equivariant, and the goal now shapes the
  features at every resolution.
* The authors (``hmhuy2000/LEO``, ``EquResUDFReg``) instead predict, from
  ``Linear(2C, 256) -> Linear(256, 32)`` tiled over a 24 x 24 image and a CNN, the weights of
  an *equivariant* dynamic-filter convolution over the 16 regular fields that feed both heads.
  It is as expressive as FiLM at the top level but costs a per-sample 3x3 convolution over
  128 channels; on a 2-core CPU we use FiLM instead.

The heads (``head_kernel``): a 1 x 1 (first course version) or 3 x 3 (authors': their
heads start with a 3 x 3 regular-to-trivial convolution) equivariant convolution from the top
level's regular fields to the invariant head channels. A 1 x 1 map from a regular field to a
trivial one can only sum the field's channels, which throws away its orientation; a 3 x 3
kernel can still read orientation from the neighbourhood.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from escnn import gspaces
from torch import nn

from leo_tutorial.networks.blocks import (
    DynamicFilter,
    EquivariantLayers,
    FieldFiLM,
    GoalEncoder,
    InHandEncoder,
    PlainLayers,
    ResidualBlock,
    check_goal,
    check_image,
    group_pool,
)

PICK, PLACE = 0, 1  #: channel indices of the two output maps
GOAL_PATHWAYS = ("filter", "film")  #: how the goal vector reaches the maps (module docstring)


class QXY(nn.Module):
    """Position Q-network: heightmap (+ in-hand, + goal) -> pick and place value maps.

    Args:
        widths: regular fields per U-Net level, e.g. (16, 32, 64, 128); level i runs at
            resolution H / 2**i, so H and W must be divisible by 2**(len(widths) - 1).
        n_classes: number of abstract states (goal vector has 2 * n_classes entries).
        goal_conditioned: add the goal dynamic filters (LEO); False for DQN / SDQfD.
        equivariant: D4 escnn layers (True) or the plain CNN twin of similar cost (False).
        head_channels: invariant channels per head where the dynamic filters act.
        condition_dim: size of the in-hand and goal embeddings.
        channels_last: convert inputs to channels_last (pays with bf16 autocast on CPU).
        goal_pathway: ``"filter"`` or ``"film"`` (see the module docstring).
        head_kernel: 1 or 3, the kernel of the regular-to-head convolution.
        dynamic_filter: None, or ``conv(features, filters)`` for every dynamic filter of the
            network (:func:`~leo_tutorial.networks.blocks.dynamic_conv3x3` or a student's copy,
            notebook 05; see :class:`~leo_tutorial.networks.blocks.DynamicFilter`). Needs
            ``equivariant=True``.

    forward(heightmap, in_hand, goal=None) -> (maps, features):
        maps (B, 2, H, W): channel 0 = pick values, channel 1 = place values.
        features (B, widths[-1]): bottleneck features, group-pooled (D4-invariant) then
        averaged over space, handed to ``Q_theta``.
    """

    def __init__(
        self,
        widths=(16, 32, 64, 128),
        n_classes: int = 1,
        goal_conditioned: bool = False,
        equivariant: bool = True,
        head_channels: int = 16,
        condition_dim: int = 32,
        channels_last: bool = False,
        goal_pathway: str = "filter",
        head_kernel: int = 1,
        dynamic_filter=None,
    ):
        super().__init__()
        widths = tuple(int(w) for w in widths)
        if goal_pathway not in GOAL_PATHWAYS:
            raise ValueError(f"goal_pathway={goal_pathway!r}: choose one of {list(GOAL_PATHWAYS)}")
        if dynamic_filter is not None and not equivariant:
            raise ValueError("dynamic_filter= symmetrises the filters of an equivariant Q_xy; the plain twin "
                             "(equivariant=False) has none to symmetrise: leave dynamic_filter None")
        if head_kernel not in (1, 3):
            raise ValueError(f"head_kernel={head_kernel!r}: use 1 or 3 (pixels)")
        self.goal_pathway = goal_pathway
        if len(widths) < 2 or min(widths) < 1:
            raise ValueError(f"widths={widths!r}: need at least two positive level widths")
        if goal_conditioned and n_classes < 1:
            raise ValueError(f"n_classes={n_classes!r} must be >= 1 for a goal-conditioned net")
        self.widths = widths
        self.n_classes = n_classes
        self.goal_conditioned = goal_conditioned
        self.equivariant = equivariant
        self.channels_last = channels_last
        self.head_channels = head_channels
        if equivariant:
            layers = EquivariantLayers(gspaces.flipRot2dOnR2(N=4))
        else:
            layers = PlainLayers(group_order=8)
        self.group_order = layers.group_order
        self.feature_dim = widths[-1]

        self.stem = layers.conv((0, 1), (widths[0], 0), 3)
        self.encoder = nn.ModuleList(
            [ResidualBlock(layers, widths[0], widths[0])]
            + [ResidualBlock(layers, widths[i - 1], widths[i]) for i in range(1, len(widths))]
        )
        self.decoder = nn.ModuleList(
            [ResidualBlock(layers, widths[i] + widths[i - 1], widths[i - 1]) for i in range(len(widths) - 1, 0, -1)]
        )
        # 1x1 equivariant projection from regular fields to invariant head channels.
        self.to_heads = layers.conv((widths[0], 0), (0, 2 * head_channels), head_kernel)
        symmetric = equivariant
        self.in_hand_encoder = InHandEncoder(condition_dim)
        self.in_hand_filter = DynamicFilter(head_channels, condition_dim, symmetric, dynamic_filter)
        if goal_conditioned:
            self.goal_encoder = GoalEncoder(n_classes, condition_dim)
            if goal_pathway == "filter":
                self.goal_filter_pick = DynamicFilter(head_channels, condition_dim, symmetric, dynamic_filter)
                self.goal_filter_place = DynamicFilter(head_channels, condition_dim, symmetric, dynamic_filter)
            else:  # one FiLM per level the goal modulates: the bottleneck, then each decoder level
                film_fields = [widths[-1]] + [widths[i - 1] for i in range(len(widths) - 1, 0, -1)]
                self.goal_films = nn.ModuleList(
                    [FieldFiLM(fields, self.group_order, condition_dim) for fields in film_fields])
        self.pick_out = nn.Conv2d(head_channels, 1, 1)
        self.place_out = nn.Conv2d(head_channels, 1, 1)

    @property
    def size_multiple(self) -> int:
        """H and W must be multiples of this (one 2x2 pooling per level below the top)."""
        return 2 ** (len(self.widths) - 1)

    def forward(self, heightmap: torch.Tensor, in_hand: torch.Tensor,
                goal: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        check_image("heightmap", heightmap, 1)
        check_image("in_hand", in_hand, 1)
        batch, _, height, width = heightmap.shape
        if height % self.size_multiple or width % self.size_multiple:
            raise ValueError(
                f"heightmap is {height} x {width}; this Q_xy needs sides divisible by "
                f"{self.size_multiple} (2 ** (levels - 1)); resize or change widths"
            )
        if in_hand.shape[0] != batch:
            raise ValueError(f"in_hand batch {in_hand.shape[0]} != heightmap batch {batch}")
        goal = check_goal(goal, batch, self.n_classes, self.goal_conditioned)
        if self.channels_last:
            # .to() (not .contiguous()) really changes the strides of a 1-channel tensor.
            heightmap = heightmap.to(memory_format=torch.channels_last)
            in_hand = in_hand.to(memory_format=torch.channels_last)

        h = F.relu(self.stem(heightmap))
        skips = []
        for level, block in enumerate(self.encoder):
            if level > 0:
                h = F.max_pool2d(h, 2)
            h = block(h)
            skips.append(h)
        pooled = group_pool(h, self.widths[-1], self.group_order)  # (B, F, h, w), invariant
        features = pooled.mean(dim=(-2, -1))  # before the goal: Q_theta's features stay goal-free
        films = self.goal_films if goal is not None and self.goal_pathway == "film" else None
        if films is not None:
            goal_vector = self.goal_encoder(goal)
            h = films[0](h, goal_vector)
        for level, (block, skip) in enumerate(zip(self.decoder, reversed(skips[:-1]))):
            h = F.interpolate(h, scale_factor=2, mode="nearest")
            h = block(torch.cat([h, skip], dim=1))
            if films is not None:
                h = films[level + 1](h, goal_vector)

        heads = self.to_heads(h)
        pick, place = heads[:, : self.head_channels], heads[:, self.head_channels :]
        place = F.relu(self.in_hand_filter(F.relu(place), self.in_hand_encoder(in_hand)))
        pick = F.relu(pick)
        if goal is not None and self.goal_pathway == "filter":
            goal_vector = self.goal_encoder(goal)
            pick = F.relu(self.goal_filter_pick(pick, goal_vector))
            place = F.relu(self.goal_filter_place(place, goal_vector))
        maps = torch.cat([self.pick_out(pick), self.place_out(place)], dim=1)
        return maps, features
