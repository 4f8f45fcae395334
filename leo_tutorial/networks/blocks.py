"""Building blocks shared by ``Q_xy`` and ``Q_theta``.

Both networks are written once against a small *layer factory*:

* :class:`EquivariantLayers` builds escnn ``R2Conv`` layers over **regular fields** of a
  gspace (D4 for ``Q_xy``, C_{2R} for ``Q_theta``); a regular field of a group with |G|
  elements is |G| ordinary channels that the group permutes.
* :class:`PlainLayers` builds ordinary ``torch.nn.Conv2d`` layers with the same channel
  counts (``fields * |G|``), which makes the non-equivariant twins cost about the same.

Every layer maps a plain ``torch.Tensor`` to a plain ``torch.Tensor``: the escnn
``GeometricTensor`` wrapper lives inside :class:`EquivariantConv` only. That keeps the
network code readable and lets :func:`leo_tutorial.networks.acting.export_for_acting`
swap every ``R2Conv`` for the plain ``Conv2d`` that escnn's ``export()`` returns.

Pointwise operations (ReLU, 2x2 max pooling, nearest upsampling, channel concatenation)
are already equivariant for regular and trivial fields, so they are plain torch here.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from escnn import gspaces
from escnn import nn as enn
from torch import nn


class EquivariantConv(nn.Module):
    """An escnn ``R2Conv`` that takes and returns plain tensors (B, C, H, W).

    ``in_type`` / ``out_type`` are escnn ``FieldType`` objects; C is their ``size``.
    After :meth:`export_conv` the layer holds the plain ``Conv2d`` escnn exports, with
    exactly the same outputs, and no longer needs escnn at call time.
    """

    def __init__(self, in_type: enn.FieldType, out_type: enn.FieldType, kernel_size: int):
        super().__init__()
        self.in_type = in_type
        self.out_type = out_type
        self.conv: nn.Module = enn.R2Conv(
            in_type, out_type, kernel_size=kernel_size, padding=kernel_size // 2
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if isinstance(self.conv, enn.R2Conv):
            return self.conv(enn.GeometricTensor(x, self.in_type)).tensor
        return self.conv(x)

    def export_conv(self) -> None:
        """Replace the escnn layer by its ``export()``: a plain ``torch.nn.Conv2d``."""
        if isinstance(self.conv, enn.R2Conv):
            self.conv.eval()
            self.conv = self.conv.export()


class EquivariantLayers:
    """Factory of equivariant layers over one gspace.

    A feature layout is ``(regular, trivial)``: that many regular fields followed by that
    many trivial (invariant scalar) fields, i.e. ``regular * group_order + trivial``
    channels in that order.
    """

    equivariant = True

    def __init__(self, gspace: gspaces.GSpace):
        self.gspace = gspace
        self.group_order = gspace.fibergroup.order()

    def field_type(self, regular: int, trivial: int = 0) -> enn.FieldType:
        reps = [self.gspace.regular_repr] * regular + [self.gspace.trivial_repr] * trivial
        return enn.FieldType(self.gspace, reps)

    def conv(self, in_layout: tuple[int, int], out_layout: tuple[int, int], kernel_size: int) -> nn.Module:
        return EquivariantConv(self.field_type(*in_layout), self.field_type(*out_layout), kernel_size)


class PlainLayers:
    """Factory of ordinary convolutions with the same channel counts as
    :class:`EquivariantLayers` for a group of ``group_order`` elements (no symmetry)."""

    equivariant = False

    def __init__(self, group_order: int):
        self.group_order = group_order

    def channels(self, layout: tuple[int, int]) -> int:
        regular, trivial = layout
        return regular * self.group_order + trivial

    def conv(self, in_layout: tuple[int, int], out_layout: tuple[int, int], kernel_size: int) -> nn.Module:
        return nn.Conv2d(
            self.channels(in_layout), self.channels(out_layout), kernel_size, padding=kernel_size // 2
        )


def group_pool(x: torch.Tensor, n_fields: int, group_order: int) -> torch.Tensor:
    """Max over the |G| channels of each regular field: (B, n*|G|, H, W) -> (B, n, H, W).

    For regular fields the group only permutes those channels, so the max is invariant
    (escnn's ``GroupPooling`` computes the same thing)."""
    batch, channels, height, width = x.shape
    if channels != n_fields * group_order:
        raise ValueError(f"expected {n_fields} x {group_order} channels, got {channels}")
    return x.reshape(batch, n_fields, group_order, height, width).amax(dim=2)


class ResidualBlock(nn.Module):
    """``relu(conv3x3(relu(conv3x3(x))) + skip(x))`` over regular fields.

    ``skip`` is the identity when the widths match and a 1x1 convolution otherwise.
    Widths count regular fields (see the layer factories)."""

    def __init__(self, layers, in_fields: int, out_fields: int):
        super().__init__()
        self.conv1 = layers.conv((in_fields, 0), (out_fields, 0), 3)
        self.conv2 = layers.conv((out_fields, 0), (out_fields, 0), 3)
        self.skip = None if in_fields == out_fields else layers.conv((in_fields, 0), (out_fields, 0), 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        residual = x if self.skip is None else self.skip(x)
        return F.relu(self.conv2(F.relu(self.conv1(x))) + residual)


# Which of the 3 free numbers of a D4-symmetric 3x3 kernel sits at each tap:
# 0 = centre, 1 = the 4 edge neighbours, 2 = the 4 corners.
_SYMMETRIC_TAPS = torch.tensor([[2, 1, 2], [1, 0, 1], [2, 1, 2]])
_FREE_TAPS = torch.arange(9).reshape(3, 3)


def dynamic_conv3x3(features: torch.Tensor, filters: torch.Tensor) -> torch.Tensor:
    """Convolve each sample's feature maps with its own 3x3 filters, made D4-symmetric first.

    features: (B, C_in, H, W) scalar (trivial) feature maps, any float dtype.
    filters: (B, C_out, C_in, 3, 3), one bank of 3x3 kernels per sample (e.g. predicted from
    the goal vector); not changed.
    Returns (B, C_out, H, W) in the dtype of ``features``: sample b's maps cross-correlated
    (zero padding 1, the size kept) with the mean of its kernels over the 8 elements of D4
    (the 4 quarter turns of the 3 x 3 taps, each with and without a mirror). A kernel that
    every rotation and flip leaves unchanged commutes with rotating and flipping the maps, so
    the layer is D4-equivariant whatever the filters are.
    """
    if not isinstance(features, torch.Tensor) or not isinstance(filters, torch.Tensor):
        raise TypeError(f"features and filters must be torch tensors; got {type(features).__name__} and "
                        f"{type(filters).__name__}")
    if features.dim() != 4 or filters.dim() != 5 or filters.shape[-2:] != (3, 3):
        raise ValueError(f"need features (B, C_in, H, W) and filters (B, C_out, C_in, 3, 3); got "
                         f"{tuple(features.shape)} and {tuple(filters.shape)}")
    batch, c_in, height, width = features.shape
    if filters.shape[0] != batch or filters.shape[2] != c_in:
        raise ValueError(f"filters {tuple(filters.shape)} do not fit features {tuple(features.shape)}: "
                         f"need ({batch}, C_out, {c_in}, 3, 3)")
    c_out = filters.shape[1]
    turns = [torch.rot90(filters, k, dims=(-2, -1)) for k in range(4)]
    symmetric = torch.stack(turns + [t.flip(-1) for t in turns]).mean(dim=0)
    out = F.conv2d(features.reshape(1, batch * c_in, height, width),
                   symmetric.reshape(batch * c_out, c_in, 3, 3).to(features.dtype), padding=1, groups=batch)
    return out.reshape(batch, c_out, height, width)


class DynamicFilter(nn.Module):
    """A 3x3 convolution whose weights are predicted per sample from a condition vector.

    This is how inputs that do *not* rotate with the heightmap (the in-hand image H, the
    abstract state/goal) enter an equivariant network ("dynamic filter", Wang et al. 2022).

    x: (B, C, H, W) scalar (trivial) feature maps; condition: (B, D).
    Returns (B, C, H, W): ``conv3x3(x; static_kernel + kernel(condition)) + bias(condition)``.

    With ``symmetric=True`` each predicted 3x3 kernel has one number for the centre, one
    for the 4 edge taps and one for the 4 corner taps, so it is unchanged by every D4
    element; convolving scalar maps with it commutes with quarter turns and flips, which
    keeps ``Q_xy`` D4-equivariant whatever the condition is. ``symmetric=False`` (the
    plain twin) predicts all 9 taps. The per-sample convolution is one grouped conv with
    ``groups=B``.

    ``conv``: a function ``conv(features (B, C, H, W), filters (B, C, C, 3, 3)) -> (B, C, H, W)``
    that symmetrises the filters and applies them (:func:`dynamic_conv3x3`, or a student's copy
    of it, notebook 05). The layer then predicts all 9 taps of every kernel and leaves the
    symmetry to ``conv`` (only with ``symmetric=True``); the bias is added after it. None (the
    default) is the 3-number parametrisation above, which gives the same family of kernels
    with a third of the outputs.
    """

    def __init__(self, channels: int, condition_dim: int, symmetric: bool, conv=None):
        super().__init__()
        if conv is not None and not callable(conv):
            raise TypeError(f"conv={conv!r} must be a function conv(features, filters) -> features, or None")
        if conv is not None and not symmetric:
            raise ValueError("conv= makes the filters D4-symmetric, which only an equivariant network needs: "
                             "use it with symmetric=True (equivariant=True), or leave it None")
        self.channels = channels
        self.conv = conv
        taps = _SYMMETRIC_TAPS if symmetric and conv is None else _FREE_TAPS
        self.register_buffer("tap_index", taps.clone(), persistent=False)
        n_taps = int(taps.max()) + 1
        self.n_taps = n_taps
        self.to_kernel = nn.Linear(condition_dim, channels * channels * n_taps + channels)
        fan_in_std = math.sqrt(2.0 / (channels * 9))
        with torch.no_grad():
            self.to_kernel.weight.normal_(0.0, fan_in_std / math.sqrt(max(condition_dim, 1)))
            self.to_kernel.bias.zero_()
        self.static_taps = nn.Parameter(torch.randn(channels, channels, n_taps) * fan_in_std)

    def forward(self, x: torch.Tensor, condition: torch.Tensor) -> torch.Tensor:
        batch, channels, height, width = x.shape
        if condition.shape[0] != batch:
            raise ValueError(f"condition batch {condition.shape[0]} != feature batch {batch}")
        predicted = self.to_kernel(condition)
        n_weights = channels * channels * self.n_taps
        taps = predicted[:, :n_weights].reshape(batch, channels, channels, self.n_taps)
        taps = taps + self.static_taps
        bias = predicted[:, n_weights:].reshape(batch * channels)
        kernel = taps[..., self.tap_index]  # (B, C_out, C_in, 3, 3)
        if self.conv is not None:
            out = self.conv(x, kernel)
            if not isinstance(out, torch.Tensor) or tuple(out.shape) != (batch, channels, height, width):
                shape = tuple(out.shape) if isinstance(out, torch.Tensor) else type(out).__name__
                raise ValueError(f"the dynamic filter's conv returned {shape}; it must return a tensor "
                                 f"{(batch, channels, height, width)} (B, C_out, H, W), the size of its input")
            return out + bias.reshape(batch, channels, 1, 1).to(out.dtype)
        out = F.conv2d(
            x.reshape(1, batch * channels, height, width),
            kernel.reshape(batch * channels, channels, 3, 3).to(x.dtype),
            bias.to(x.dtype),
            padding=1,
            groups=batch,
        )
        return out.reshape(batch, channels, height, width)


class FieldFiLM(nn.Module):
    """Feature-wise linear modulation of regular fields by a condition vector (FiLM).

    x: (B, F * |G|, H, W), F regular fields of a group with |G| elements (or the plain twin's
    channels in groups of |G|); condition: (B, D). Returns ``x * (1 + gamma) + beta`` where
    ``(gamma, beta) = Linear(condition)`` has one number per *field*, shared by the field's
    |G| channels and all pixels. The group permutes a regular field's channels among
    themselves and moves pixels, so one scale and shift per field commutes with every group
    element: the layer is exactly equivariant whatever the condition. The linear map starts
    at zero, so an untrained FiLM is the identity.
    """

    def __init__(self, n_fields: int, group_order: int, condition_dim: int):
        super().__init__()
        self.n_fields, self.group_order = int(n_fields), int(group_order)
        self.to_scale_shift = nn.Linear(condition_dim, 2 * self.n_fields)
        with torch.no_grad():
            self.to_scale_shift.weight.zero_()
            self.to_scale_shift.bias.zero_()

    def forward(self, x: torch.Tensor, condition: torch.Tensor) -> torch.Tensor:
        batch, channels, height, width = x.shape
        if channels != self.n_fields * self.group_order:
            raise ValueError(f"expected {self.n_fields} fields x {self.group_order} channels, got {channels}")
        gamma, beta = self.to_scale_shift(condition).to(x.dtype).chunk(2, dim=1)  # (B, F) each
        gamma = gamma.repeat_interleave(self.group_order, dim=1)[:, :, None, None]
        beta = beta.repeat_interleave(self.group_order, dim=1)[:, :, None, None]
        return x * (1 + gamma) + beta


class InHandEncoder(nn.Module):
    """Plain CNN on the in-hand image H (B, 1, h, h), metres -> (B, out_dim).

    H is *not* transformed by the heightmap symmetry (alpha s = (alpha I, H, k)), so an
    ordinary CNN is right here. Any h >= 4 works (global average pooling at the end)."""

    def __init__(self, out_dim: int, width: int = 16):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(1, width, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(width, 2 * width, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(2 * width, 2 * width, 3, padding=1), nn.ReLU(),
            nn.AdaptiveAvgPool2d(1), nn.Flatten(),
            nn.Linear(2 * width, out_dim), nn.ReLU(),
        )

    def forward(self, in_hand: torch.Tensor) -> torch.Tensor:
        return self.body(in_hand)


class GoalEncoder(nn.Module):
    """MLP on [one-hot abstract state, one-hot abstract goal] (B, 2 * n_classes) -> (B, out_dim)."""

    def __init__(self, n_classes: int, out_dim: int):
        super().__init__()
        self.n_classes = n_classes
        self.body = nn.Sequential(nn.Linear(2 * n_classes, 64), nn.ReLU(), nn.Linear(64, out_dim), nn.ReLU())

    def forward(self, goal: torch.Tensor) -> torch.Tensor:
        return self.body(goal)


def check_image(name: str, x: object, channels: int) -> None:
    """Raise TypeError/ValueError unless ``x`` is a float tensor (B, channels, H, W)."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor (B, {channels}, H, W); got {type(x).__name__}")
    if x.dim() != 4 or x.shape[1] != channels:
        raise ValueError(f"{name} must have shape (B, {channels}, H, W); got {tuple(x.shape)}")
    if not x.is_floating_point():
        raise TypeError(f"{name} must be floating point (metres); got {x.dtype}. Use .float()")


def check_goal(goal: object, batch: int, n_classes: int, goal_conditioned: bool) -> torch.Tensor | None:
    """Validate the goal vector; returns it, or None for a network without goal input."""
    if not goal_conditioned:
        return None
    if goal is None:
        raise ValueError(
            "this network was built with goal_conditioned=True: pass goal = "
            f"[one-hot state, one-hot goal] of shape ({batch}, {2 * n_classes})"
        )
    if not isinstance(goal, torch.Tensor) or goal.shape != (batch, 2 * n_classes):
        shape = tuple(goal.shape) if isinstance(goal, torch.Tensor) else type(goal).__name__
        raise ValueError(f"goal must have shape ({batch}, {2 * n_classes}); got {shape}")
    return goal.float()
