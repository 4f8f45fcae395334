"""Network size presets, device choice, and the one place that builds both Q-networks.

* ``paper``: the sizes of the LEO paper / equivariant ASR (128 x 128 heightmap, 24 x 24
  patch and in-hand image, R = 16, D4 widths 16-32-64-128 regular fields). Meant for a GPU;
  on a 2-core CPU one training step takes many seconds (see ``benchmarks/models_speed.py``).
* ``cpu``: chosen by measurement on a 2-core CPU (numbers in the docstring of ``PRESETS``
  and in ``benchmarks/models_speed.py``): 64 x 64 heightmap (patch and in-hand 12), few
  regular fields, bf16 autocast and channels_last inputs.
"""
from __future__ import annotations

import contextlib
import dataclasses
import functools
import os
from collections.abc import Callable

import torch

from leo_tutorial.networks.q_theta import QTheta
from leo_tutorial.networks.q_xy import QXY


@functools.lru_cache(maxsize=1)
def cpu_has_fast_bf16() -> bool:
    """True when this CPU has native bf16 kernels for torch (oneDNN: AVX-512 bf16 or AMX), so
    bf16 autocast speeds training up; False on CPUs that would emulate it (AVX2 only).
    ``LEO_CPU_BF16=1`` / ``0`` overrides the detection."""
    forced = os.environ.get("LEO_CPU_BF16")
    if forced is not None:
        if forced not in ("0", "1"):
            raise ValueError(f"LEO_CPU_BF16={forced!r}: use 1 (bf16 autocast on the CPU) or 0 (fp32)")
        return forced == "1"
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # a torch without the query: be safe, fp32 is never slow
        return False


@dataclasses.dataclass(frozen=True)
class Preset:
    """Everything that fixes the Q-networks' size and numerics.

    Sizes are in pixels; ``lr`` is Adam's learning rate; ``gamma`` the discount.
    ``autocast_dtype`` is ``"bfloat16"`` or ``None`` (fp32); on a CPU without native bf16
    kernels (:func:`cpu_has_fast_bf16`: no AVX-512 / AMX bf16, e.g. an AVX2-only AMD EPYC or
    many laptops) bf16 autocast is emulated and was measured 11.6x *slower* than fp32 for a
    cpu-film-wide forward + backward (``benchmarks/bf16_vs_fp32.py``), so there
    :meth:`autocast` runs fp32. ``torch_threads`` of 0 leaves torch's default.

    Network design and optimiser options (each names the authors' value, ``hmhuy2000/LEO``):

    * ``goal_pathway``: ``"filter"`` | ``"film"``, how the goal reaches Q_xy's maps (see
      :mod:`leo_tutorial.networks.q_xy`; authors: an equivariant dynamic filter over 16
      regular fields before both heads).
    * ``head_kernel``: 1 | 3, Q_xy's regular-to-head convolution (authors: 3).
    * ``theta_goal``: does Q_theta see the goal vector (authors: no).
    * ``weight_decay``: Adam's L2 weight decay (authors: 1e-5).
    * ``grad_clamp``: clamp every gradient element to [-c, c] before the step, or None
      (authors: 1, ``param.grad.data.clamp_(-1, 1)``).
    * ``margin_average``: ``"expert"``: the strict margin loss is the mean over the expert
      samples of the batch; ``"batch"``: the sum over expert samples divided by the whole
      batch size, i.e. online samples count as 0 (authors: ``"batch"``; with half-expert
      batches this halves the margin term).
    """

    name: str
    heightmap_size: int
    patch_size: int
    in_hand_size: int
    n_rotations: int
    q_xy_widths: tuple
    q_xy_head_channels: int
    q_theta_widths: tuple
    condition_dim: int
    batch_size: int = 16
    lr: float = 1e-4
    gamma: float = 0.95
    autocast_dtype: str | None = None
    channels_last: bool = False
    device: str = "auto"
    torch_threads: int = 0
    goal_pathway: str = "filter"
    head_kernel: int = 1
    theta_goal: bool = True
    weight_decay: float = 0.0
    grad_clamp: float | None = None
    margin_average: str = "expert"

    def torch_device(self) -> torch.device:
        """The device to train on: ``pick_device()`` when ``device == "auto"``."""
        return pick_device() if self.device == "auto" else torch.device(self.device)

    def autocast(self, device: str | torch.device | None = None) -> contextlib.AbstractContextManager[None]:
        """Context manager for forward passes: bf16 autocast when the preset asks for it and
        the device runs bf16 natively (on a CPU without bf16 kernels: fp32, see the class doc)."""
        if self.autocast_dtype is None:
            return contextlib.nullcontext()
        device = torch.device(device) if device is not None else self.torch_device()
        if device.type == "cpu" and self.autocast_dtype == "bfloat16" and not cpu_has_fast_bf16():
            return contextlib.nullcontext()
        return torch.autocast(device.type, dtype=getattr(torch, self.autocast_dtype))

    def apply_threads(self) -> None:
        """Set torch's intra-op thread count when the preset fixes one."""
        if self.torch_threads:
            torch.set_num_threads(self.torch_threads)


PRESETS = {
    "paper": Preset(
        name="paper",
        heightmap_size=128,
        patch_size=24,
        in_hand_size=24,
        n_rotations=16,
        q_xy_widths=(16, 32, 64, 128),
        q_xy_head_channels=16,
        q_theta_widths=(16, 32, 32),
        condition_dim=32,
        batch_size=16,
    ),
    "cpu": Preset(
        name="cpu",
        heightmap_size=64,
        patch_size=12,
        in_hand_size=12,
        n_rotations=16,
        q_xy_widths=(2, 4, 8, 8),
        q_xy_head_channels=8,
        q_theta_widths=(4, 8),
        condition_dim=16,
        batch_size=16,
        autocast_dtype="bfloat16",
        channels_last=True,
        torch_threads=2,
    ),
}
# Two larger CPU presets for the preset study (results/preset_study/): does the cheap ``cpu``
# preset lose sample efficiency against a wider or a finer network of the same design?
PRESETS["cpu-wide"] = dataclasses.replace(  # twice the regular fields everywhere
    PRESETS["cpu"], name="cpu-wide", q_xy_widths=(4, 8, 16, 16), q_theta_widths=(8, 16))
PRESETS["cpu-128"] = dataclasses.replace(  # the paper's resolution: 128 x 128 heightmap, 24 x 24 patch
    PRESETS["cpu"], name="cpu-128", heightmap_size=128, patch_size=24, in_hand_size=24)
# The HB4 study (``leo probe imitation``, results/probe/README.md): the ``cpu`` networks with the goal
# as FiLM on every regular field of Q_xy's bottleneck and decoder, 3 x 3 heads and Q_theta without the
# goal (both as the authors'), and Adam at lr 1e-3. On 25 HB4 demos, 1000 updates, it completes 0.62
# of held-out expert episodes against 0.00 for ``cpu``. The paper's lr is 1e-4 (for networks about
# 250 times larger); at 1e-4 neither design fits even its own 25 demos in 1000 updates.
PRESETS["cpu-film"] = dataclasses.replace(
    PRESETS["cpu"], name="cpu-film", goal_pathway="film", head_kernel=3, theta_goal=False, lr=1e-3)
# ``cpu-film`` with twice the regular fields (the ``cpu-wide`` widths): on the same HB4 probe one-step
# goal success 0.97 against 0.94 (goal 8, the second cube beside the first: 0.80 against 0.65), at
# about 1.65 times the cost per update. The networks of the HB4 runs and of notebook 09.
PRESETS["cpu-film-wide"] = dataclasses.replace(
    PRESETS["cpu-film"], name="cpu-film-wide", q_xy_widths=(4, 8, 16, 16), q_theta_widths=(8, 16))
#: The preset every command and notebook uses unless told otherwise.
DEFAULT_PRESET = "cpu-film"


def get_preset(name: str) -> Preset:
    """The preset called ``name`` (one of ``PRESETS``); ValueError otherwise."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name]


def pick_device() -> torch.device:
    """CUDA when a GPU is visible, else the CPU."""
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def build_q_networks(preset: Preset | str, n_classes: int, goal_conditioned: bool = True, equivariant: bool = True,
                     dynamic_filter: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None
                     ) -> tuple[QXY, QTheta]:
    """Build ``(q_xy, q_theta)`` for a preset (or preset name), on the CPU, train mode.

    n_classes: number of abstract states (goal vectors have 2 * n_classes entries).
    dynamic_filter: None (the library's filters), or ``conv(features, filters)`` used by every
    dynamic filter of Q_xy (``networks.dynamic_conv3x3`` or a student's copy; QXY's docstring).
    Move them with ``.to(preset.torch_device())``.
    """
    if isinstance(preset, str):
        preset = get_preset(preset)
    if not isinstance(preset, Preset):
        raise TypeError(f"preset must be a Preset or a name in {sorted(PRESETS)}; got {type(preset).__name__}")
    if isinstance(n_classes, bool) or not isinstance(n_classes, int) or n_classes < 1:
        raise ValueError(f"n_classes={n_classes!r} must be a positive int (number of abstract states)")
    q_xy = QXY(
        widths=preset.q_xy_widths,
        n_classes=n_classes,
        goal_conditioned=goal_conditioned,
        equivariant=equivariant,
        head_channels=preset.q_xy_head_channels,
        condition_dim=preset.condition_dim,
        channels_last=preset.channels_last,
        goal_pathway=preset.goal_pathway,
        head_kernel=preset.head_kernel,
        dynamic_filter=dynamic_filter,
    )
    q_theta = QTheta(
        widths=preset.q_theta_widths,
        n_rotations=preset.n_rotations,
        xy_feature_dim=q_xy.feature_dim,
        n_classes=n_classes,
        goal_conditioned=goal_conditioned,
        equivariant=equivariant,
        condition_dim=preset.condition_dim,
        channels_last=preset.channels_last,
        patch_size=preset.patch_size,
        goal_input=preset.theta_goal,
    )
    return q_xy, q_theta
