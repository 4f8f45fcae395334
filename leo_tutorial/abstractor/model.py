"""The network C(s): the two-branch state abstractor, its inference API and its constants.

Architecture (two branches, as in the paper):

* heightmap encoder: five [3x3 conv + ReLU + 2x2 max pool] stages. With ``invariant=True``
  the convolutions are D4-steerable escnn ``R2Conv`` layers over regular fields of
  ``gspaces.flipRot2dOnR2(4)``; ReLU and max pooling act on each channel, which commutes with
  the group because D4 only *permutes* the |G| = 8 channels of a regular field. Then **group
  pooling** (max over each field's 8 channels: invariant scalars) and a global max over space
  give features that do not change when I is turned by quarter turns or mirrored:
  ``C(gI, H) = C(I, H)`` for all 8 elements g, exactly up to float rounding.
  Exactness on the pixel grid needs every stage's side to be even: a 2x2 pooling window grid
  over an even side maps to itself under quarter turns and flips about the image centre (on an
  odd side the dropped last row/column would break it). Hence sides divisible by 2 ** 5 = 32.
* in-hand encoder: three plain [conv + ReLU + max pool] stages and a global max. The in-hand
  image H does not turn with the scene (α s = (αI, H, k)), so an ordinary CNN is right.
* concatenate, three fully connected layers, logits over the 2N - 1 classes.

``invariant=False`` builds the plain-CNN twin: same stages, same channel counts (fields x 8),
same pooling, ordinary ``Conv2d``, hence about the same cost and no symmetry.

Outliers. The paper notes its classifier "cannot currently handle outliers" (scenes that look
like no expert state: a toppled house, a block off the table). :meth:`StateAbstractor.predict`
uses the simplest remedy: when the largest softmax probability is below ``outlier_threshold``
(:data:`OUTLIER_THRESHOLD` = 0.5: no class has a clear majority) the scene is mapped to the
furthest class 2N - 2 ("nothing built"), so a scene the abstractor does not recognise never
counts as progress towards a goal. It is a weak detector: a trained network can be confidently
wrong on scenes it never saw (the notebook-04 HB2 abstractor gives 0.56-0.88 to uniform-noise
heightmaps), so it catches ambiguous scenes, not every outlier.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

#: A batch of images in metres: a float tensor or ndarray (B, 1, size, size).
Images = torch.Tensor | np.ndarray

#: Regular-field widths of the five heightmap stages and channels of the three in-hand stages,
#: per preset. ``cpu``: about 0.1 s per batch-32 training step on one CPU thread, and >= 98 %
#: held-out accuracy on every class of every task (``results/abstractors/README.md``); no other
#: widths were compared. ``paper``: larger, for a GPU; not measured.
ABSTRACTOR_WIDTHS = {
    "cpu": {"heightmap": (2, 4, 8, 8, 8), "in_hand": (8, 16, 16), "fc": (128, 64)},
    "paper": {"heightmap": (4, 8, 16, 16, 16), "in_hand": (16, 32, 32), "fc": (256, 128)},
}

#: Default confidence below which ``predict`` calls a scene an outlier (class 2N - 2).
OUTLIER_THRESHOLD = 0.5

#: Heights are divided by this (metres, one cube side) so inputs are in "blocks", about 0..4.
HEIGHT_UNIT = 0.03

#: Stages of the heightmap encoder (sides must be divisible by 2 ** N_STAGES) and |D4|.
N_STAGES = 5
GROUP_ORDER = 8


def _check_widths(name: str, widths: Sequence[int], n: int) -> tuple[int, ...]:
    try:
        widths = tuple(int(w) for w in widths)
    except TypeError:
        raise TypeError(f"{name} widths must be a sequence of {n} positive ints; got {widths!r}") from None
    if len(widths) != n or min(widths) < 1:
        raise ValueError(f"{name} widths={widths!r}: need exactly {n} positive ints")
    return widths


class HeightmapEncoder(nn.Module):
    """Heightmap I (B, 1, S, S) in metres -> features (B, widths[-1]).

    Five [3x3 conv + ReLU + 2x2 max pool] stages (S -> S / 32), group pooling, global max.
    ``invariant=True``: escnn D4 convolutions over ``widths[i]`` regular fields (8 channels
    each), so the features are D4-invariant. ``invariant=False``: plain convolutions with the
    same channel counts (the twin). S must be divisible by 32 (even at every stage).
    """

    def __init__(self, widths: Sequence[int] = (2, 4, 8, 8, 8), invariant: bool = True) -> None:
        super().__init__()
        from leo_tutorial.networks.blocks import EquivariantLayers, PlainLayers

        self.widths = _check_widths("heightmap", widths, N_STAGES)
        self.invariant = bool(invariant)
        if self.invariant:
            from escnn import gspaces

            layers = EquivariantLayers(gspaces.flipRot2dOnR2(N=4))
        else:
            layers = PlainLayers(group_order=GROUP_ORDER)
        self.group_order = layers.group_order
        layouts = [(0, 1)] + [(w, 0) for w in self.widths]
        self.convs = nn.ModuleList([layers.conv(layouts[i], layouts[i + 1], 3) for i in range(N_STAGES)])
        self.feature_dim = self.widths[-1]
        # None: the library's group pooling; notebook 04 trains with the student's group_pool
        # (x (B, F * |G|, s, s), n_fields F) -> (B, F, s, s) instead (train_abstractor(pool_fn=...)); not saved
        self.pool_fn = None

    def forward(self, heightmap: torch.Tensor) -> torch.Tensor:
        """Heightmap (B, 1, S, S), in blocks (metres / HEIGHT_UNIT) -> features (B, widths[-1])."""
        from leo_tutorial.networks.blocks import group_pool

        h = heightmap
        for conv in self.convs:
            h = F.max_pool2d(F.relu(conv(h)), 2)
        if self.pool_fn is None:
            h = group_pool(h, self.widths[-1], self.group_order)  # (B, F, s, s): invariant scalars
        else:
            pooled = self.pool_fn(h, self.widths[-1])
            pooled = getattr(pooled, "tensor", pooled)  # an escnn GeometricTensor counts as its tensor
            want = (h.shape[0], self.widths[-1], *h.shape[2:])
            if not isinstance(pooled, torch.Tensor) or tuple(pooled.shape) != want:
                raise TypeError(f"the abstractor's pool_fn (your group_pool) should return a tensor of shape {want} "
                                f"for input {tuple(h.shape)} and n_fields={self.widths[-1]}; got "
                                f"{type(pooled).__name__}{tuple(pooled.shape) if hasattr(pooled, 'shape') else ''}")
            h = pooled
        return h.amax(dim=(-2, -1))  # global max over space


class InHandEncoder(nn.Module):
    """In-hand image H (B, 1, h, h) in metres -> features (B, widths[-1]): three plain
    [3x3 conv + ReLU + 2x2 max pool] stages and a global max (any h >= 8)."""

    def __init__(self, widths: Sequence[int] = (8, 16, 16)) -> None:
        super().__init__()
        self.widths = _check_widths("in_hand", widths, 3)
        chans = (1,) + self.widths
        self.convs = nn.ModuleList([nn.Conv2d(chans[i], chans[i + 1], 3, padding=1) for i in range(3)])
        self.feature_dim = self.widths[-1]

    def forward(self, in_hand: torch.Tensor) -> torch.Tensor:
        """In-hand image (B, 1, h, h), in blocks (metres / HEIGHT_UNIT) -> features (B, widths[-1])."""
        h = in_hand
        for conv in self.convs:
            h = F.max_pool2d(F.relu(conv(h)), 2, ceil_mode=True)
        return h.amax(dim=(-2, -1))


def as_image_tensor(name: str, x: Images, size: int) -> torch.Tensor:
    """(B, 1, size, size) float32 tensor from a tensor or ndarray; errors name the fix."""
    if isinstance(x, np.ndarray):
        x = torch.from_numpy(np.ascontiguousarray(x))
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor or numpy array (B, 1, {size}, {size}); "
                        f"got {type(x).__name__}")
    if x.dim() == 3:
        raise ValueError(f"{name} has shape {tuple(x.shape)}: add the batch axis, e.g. {name}[None]")
    if x.dim() != 4 or x.shape[1] != 1 or x.shape[2] != size or x.shape[3] != size:
        raise ValueError(f"{name} must have shape (B, 1, {size}, {size}); got {tuple(x.shape)}")
    if not (x.is_floating_point()):
        raise TypeError(f"{name} must hold heights in metres (floating point); got {x.dtype}")
    return x.float()


class StateAbstractor(nn.Module):
    """C(s): heightmap (B, 1, S, S) + in-hand image (B, 1, h, h), metres -> logits (B, n_classes).

    Args:
        n_classes: number of abstract states, 2N - 1 (``get_task(task).n_classes``).
        heightmap_size: S, divisible by 32 (64 for the cpu preset, 128 for the paper's).
        in_hand_size: h >= 8 (12 cpu, 24 paper).
        invariant: D4-invariant heightmap branch (escnn) or the plain-CNN twin.
        widths: dict with keys ``heightmap`` (5 regular-field widths), ``in_hand`` (3 channel
            counts), ``fc`` (2 hidden sizes of the three fully connected layers); missing keys
            default to the cpu preset's (:data:`ABSTRACTOR_WIDTHS`).

    ``forward`` returns logits; :meth:`predict_proba` and :meth:`predict` are the inference API.
    """

    def __init__(self, n_classes: int, heightmap_size: int = 64, in_hand_size: int = 12,
                 invariant: bool = True, widths: dict | None = None) -> None:
        super().__init__()
        if isinstance(n_classes, bool) or not isinstance(n_classes, int) or n_classes < 2:
            raise ValueError(f"n_classes={n_classes!r}: use the task's 2N - 1 (an int >= 2)")
        for name, value, lo, mult in (("heightmap_size", heightmap_size, 32, 2 ** N_STAGES),
                                      ("in_hand_size", in_hand_size, 8, 1)):
            if isinstance(value, bool) or not isinstance(value, int) or value < lo or value % mult:
                raise ValueError(f"{name}={value!r}: need an int >= {lo}" + (
                    f" divisible by {mult} (five 2x2 poolings that keep D4 exact)" if mult > 1 else ""))
        if widths is not None and not isinstance(widths, dict):
            raise TypeError(f"widths must be a dict with keys heightmap/in_hand/fc; got {type(widths).__name__}")
        unknown = set(widths or {}) - {"heightmap", "in_hand", "fc"}
        if unknown:
            raise ValueError(f"widths has unknown keys {sorted(unknown)}; use heightmap, in_hand, fc")
        full = {**ABSTRACTOR_WIDTHS["cpu"], **(widths or {})}
        self.widths = {"heightmap": _check_widths("heightmap", full["heightmap"], N_STAGES),
                       "in_hand": _check_widths("in_hand", full["in_hand"], 3),
                       "fc": _check_widths("fc", full["fc"], 2)}
        self.n_classes = n_classes
        self.heightmap_size = heightmap_size
        self.in_hand_size = in_hand_size
        self.invariant = bool(invariant)
        self.heightmap_encoder = HeightmapEncoder(self.widths["heightmap"], invariant)
        self.in_hand_encoder = InHandEncoder(self.widths["in_hand"])
        d = self.heightmap_encoder.feature_dim + self.in_hand_encoder.feature_dim
        h1, h2 = self.widths["fc"]
        self.head = nn.Sequential(nn.Linear(d, h1), nn.ReLU(), nn.Linear(h1, h2), nn.ReLU(),
                                  nn.Linear(h2, n_classes))

    @property
    def outlier_class(self) -> int:
        """2N - 2: the furthest abstract state, where unrecognised scenes go."""
        return self.n_classes - 1

    def forward(self, heightmap: torch.Tensor, in_hand: torch.Tensor) -> torch.Tensor:
        """Logits (B, n_classes) of heightmaps (B, 1, S, S) and in-hand images (B, 1, h, h) in metres."""
        heightmap = as_image_tensor("heightmap", heightmap, self.heightmap_size)
        in_hand = as_image_tensor("in_hand", in_hand, self.in_hand_size)
        if heightmap.shape[0] != in_hand.shape[0]:
            raise ValueError(f"heightmap batch {heightmap.shape[0]} != in_hand batch {in_hand.shape[0]}")
        features = torch.cat([self.heightmap_encoder(heightmap / HEIGHT_UNIT),
                              self.in_hand_encoder(in_hand / HEIGHT_UNIT)], dim=1)
        return self.head(features)

    def predict_proba(self, heightmaps: Images, in_hands: Images, batch_size: int = 256) -> np.ndarray:
        """Softmax probabilities (B, n_classes) float32, eval mode, no gradients.

        heightmaps (B, 1, S, S), in_hands (B, 1, h, h): tensors or arrays, metres."""
        heightmaps = as_image_tensor("heightmaps", heightmaps, self.heightmap_size)
        in_hands = as_image_tensor("in_hands", in_hands, self.in_hand_size)
        if heightmaps.shape[0] != in_hands.shape[0]:
            raise ValueError(f"heightmaps batch {heightmaps.shape[0]} != in_hands batch {in_hands.shape[0]}")
        was_training = self.training
        self.eval()
        device = next(self.parameters()).device
        try:
            with torch.no_grad():
                out = [F.softmax(self(heightmaps[i:i + batch_size].to(device),
                                      in_hands[i:i + batch_size].to(device)), dim=1).cpu()
                       for i in range(0, heightmaps.shape[0], batch_size)]
        finally:
            self.train(was_training)
        if not out:
            return np.zeros((0, self.n_classes), np.float32)
        return torch.cat(out).numpy()

    def predict(self, heightmaps: Images, in_hands: Images,
                outlier_threshold: float | None = OUTLIER_THRESHOLD) -> np.ndarray:
        """Abstract states (B,) int64 of a batch of scenes.

        The most probable class, except that a scene whose largest probability is below
        ``outlier_threshold`` (default 0.5) is an outlier and gets 2N - 2, the furthest class.
        ``outlier_threshold=None`` (or 0) returns the plain argmax.
        """
        return self.labels_from_proba(self.predict_proba(heightmaps, in_hands), outlier_threshold)

    def labels_from_proba(self, proba: np.ndarray,
                          outlier_threshold: float | None = OUTLIER_THRESHOLD) -> np.ndarray:
        """The rule of :meth:`predict` on softmax probabilities (B, n_classes): argmax, and the
        outlier class 2N - 2 where the largest probability is below ``outlier_threshold``."""
        if outlier_threshold is not None and not (0.0 <= float(outlier_threshold) <= 1.0):
            raise ValueError(f"outlier_threshold={outlier_threshold!r}: use a probability in [0, 1] or None")
        pred = proba.argmax(axis=1).astype(np.int64)
        if outlier_threshold:
            pred[proba.max(axis=1) < float(outlier_threshold)] = self.outlier_class
        return pred

    def metadata(self) -> dict:
        """What :func:`load_abstractor` needs to rebuild this network."""
        return {"n_classes": self.n_classes, "heightmap_size": self.heightmap_size,
                "in_hand_size": self.in_hand_size, "invariant": self.invariant,
                "widths": {k: list(v) for k, v in self.widths.items()}}


def build_abstractor(task: str, preset: str = "cpu", invariant: bool = True, widths: dict | None = None,
                     seed: int | None = 0) -> StateAbstractor:
    """A fresh (seeded) abstractor for ``task`` at a network preset's image sizes and widths."""
    from leo_tutorial.env import get_task
    from leo_tutorial.networks import get_preset

    p = get_preset(preset)
    if seed is not None:
        torch.manual_seed(seed)
    w = {**ABSTRACTOR_WIDTHS.get(preset, ABSTRACTOR_WIDTHS["cpu"]), **(widths or {})}
    return StateAbstractor(get_task(task).n_classes, p.heightmap_size, p.in_hand_size, invariant, w)

