"""The state abstractor C(s): which abstract state is this scene in?

LEO's agent never sees the expert's labels at run time: a classifier ``C(s)`` turns each scene
``s = (I, H, k)`` into an abstract state ``s̄ in {0, ..., 2N - 2}`` (optimal steps still needed)
and the goal is achieved when ``C(s') == ḡ``. It is trained by supervised learning on the
expert's labelled states (cross-entropy, Adam lr 1e-3, batch 32, 12,000 steps in the paper;
samples per class in :data:`PAPER_SAMPLES_PER_CLASS`), the best checkpoint kept by validation loss.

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

import json
import math
import os
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from leo_tutorial.atomic import atomic_write
#: Samples per class of the LEO paper (each expert episode gives one sample of every class);
#: one table for the whole library, kept with the expert that makes the samples.
from leo_tutorial.planner import PAPER_SAMPLES_PER_CLASS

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

#: Where generated class datasets are cached (git-ignored).
DATA_DIR = Path("data") / "abstractor"

#: Seed offset of the held-out test set: never the seed of a training set.
HELD_OUT_SEED_OFFSET = 10_000

N_STAGES = 5
GROUP_ORDER = 8


# --------------------------------------------------------------------------- network
def _check_widths(name, widths, n):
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

    def __init__(self, widths=(2, 4, 8, 8, 8), invariant: bool = True):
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

    def __init__(self, widths=(8, 16, 16)):
        super().__init__()
        self.widths = _check_widths("in_hand", widths, 3)
        chans = (1,) + self.widths
        self.convs = nn.ModuleList([nn.Conv2d(chans[i], chans[i + 1], 3, padding=1) for i in range(3)])
        self.feature_dim = self.widths[-1]

    def forward(self, in_hand: torch.Tensor) -> torch.Tensor:
        h = in_hand
        for conv in self.convs:
            h = F.max_pool2d(F.relu(conv(h)), 2, ceil_mode=True)
        return h.amax(dim=(-2, -1))


def as_image_tensor(name: str, x, size: int) -> torch.Tensor:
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
                 invariant: bool = True, widths: dict | None = None):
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
        heightmap = as_image_tensor("heightmap", heightmap, self.heightmap_size)
        in_hand = as_image_tensor("in_hand", in_hand, self.in_hand_size)
        if heightmap.shape[0] != in_hand.shape[0]:
            raise ValueError(f"heightmap batch {heightmap.shape[0]} != in_hand batch {in_hand.shape[0]}")
        features = torch.cat([self.heightmap_encoder(heightmap / HEIGHT_UNIT),
                              self.in_hand_encoder(in_hand / HEIGHT_UNIT)], dim=1)
        return self.head(features)

    def predict_proba(self, heightmaps, in_hands, batch_size: int = 256) -> np.ndarray:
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

    def predict(self, heightmaps, in_hands, outlier_threshold: float | None = OUTLIER_THRESHOLD) -> np.ndarray:
        """Abstract states (B,) int64 of a batch of scenes.

        The most probable class, except that a scene whose largest probability is below
        ``outlier_threshold`` (default 0.5) is an outlier and gets 2N - 2, the furthest class.
        ``outlier_threshold=None`` (or 0) returns the plain argmax.
        """
        return self.labels_from_proba(self.predict_proba(heightmaps, in_hands), outlier_threshold)

    def labels_from_proba(self, proba: np.ndarray, outlier_threshold: float | None = OUTLIER_THRESHOLD) -> np.ndarray:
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


# --------------------------------------------------------------------------- data
def dataset_path(task, samples_per_class, seed, heightmap_size, in_hand_size, cache_dir=None) -> Path:
    """Cache file of one class dataset: ``<cache_dir>/<TASK>_hm<H>_ih<h>_n<n>_seed<s>.npz``."""
    cache_dir = Path(cache_dir) if cache_dir is not None else DATA_DIR
    return cache_dir / f"{task.upper()}_hm{heightmap_size}_ih{in_hand_size}_n{samples_per_class}_seed{seed}.npz"


def class_dataset(task, samples_per_class, seed=0, heightmap_size=64, in_hand_size=12, cache_dir=None,
                  progress=True, cache=True) -> dict:
    """Class samples of ``task`` from ``samples_per_class`` expert episodes (cached as .npz).

    Returns dict heightmaps (M, 1, S, S) float16 m, in_hands (M, 1, h, h) float16 m, holding (M,),
    labels (M,), episode (M,) int (the expert episode each sample came from, for splits),
    M = samples_per_class * (2N - 1). The same arguments give the same data (in a fresh
    process: ``planner.generate`` is seeded). With ``cache``, a cached run of the same task,
    sizes and seed with more episodes is reused: its first n episodes are what a fresh run of
    n gives. The cache key holds no simulator version: delete ``data/abstractor/`` after the
    physics changes.
    """
    from leo_tutorial import planner
    from leo_tutorial.env import get_task

    n_classes = get_task(task).n_classes
    path = dataset_path(task, samples_per_class, seed, heightmap_size, in_hand_size, cache_dir)
    if cache and path.exists():
        with np.load(path) as f:
            return {k: f[k] for k in f.files}
    if cache:
        # ``planner.generate`` draws episodes one after another from one seeded generator, so
        # the first n episodes of a larger cached run with the same seed are this dataset.
        larger = _larger_cached(path, samples_per_class)
        if larger is not None:
            with np.load(larger) as f:
                keep = f["episode"] < samples_per_class
                return {k: f[k][keep] for k in f.files}
    episodes = planner.generate(task, samples_per_class, seed=seed, progress=progress,
                                heightmap_size=heightmap_size, in_hand_size=in_hand_size)
    data = planner.class_samples(episodes, samples_per_class)
    data["episode"] = np.repeat(np.arange(samples_per_class), n_classes)
    if cache:
        atomic_write(path, lambda tmp: np.savez_compressed(tmp, **data), ".tmp.npz")
    return data


def _larger_cached(path: Path, samples_per_class: int):
    """The cached dataset of the same task, sizes and seed with the fewest episodes >= n, or None."""
    prefix, _, rest = path.name.partition(f"_n{samples_per_class}_")
    best = None
    for other in path.parent.glob(f"{prefix}_n*_{rest}"):
        try:
            n = int(other.name[len(prefix) + 2:].split("_", 1)[0])
        except ValueError:
            continue
        if n > samples_per_class and (best is None or n < best[0]):
            best = (n, other)
    return None if best is None else best[1]


def load_dataset(data, n_classes: int) -> dict:
    """A class dataset from a dict or an .npz path (``planner.write_dataset``'s ``*_classes.npz``
    or :func:`class_dataset`'s cache), validated; adds ``episode`` when missing (samples come
    in blocks of n_classes per expert episode)."""
    if isinstance(data, (str, os.PathLike)):
        if not Path(data).exists():
            raise FileNotFoundError(f"dataset {str(data)!r} does not exist; write one with "
                                    "`leo expert --samples-per-class N` or abstractor.class_dataset")
        with np.load(data) as f:
            data = {k: f[k] for k in f.files}
    if not isinstance(data, dict):
        raise TypeError(f"data must be a dict or an .npz path; got {type(data).__name__}")
    missing = {"heightmaps", "in_hands", "labels"} - set(data)
    if missing:
        raise ValueError(f"dataset lacks {sorted(missing)}; it needs heightmaps, in_hands, labels")
    labels = np.asarray(data["labels"]).astype(np.int64)
    m = len(labels)
    if m == 0 or len(data["heightmaps"]) != m or len(data["in_hands"]) != m:
        raise ValueError(f"dataset arrays disagree: {len(data['heightmaps'])} heightmaps, "
                         f"{len(data['in_hands'])} in-hand images, {m} labels (need equal and > 0)")
    if labels.min() < 0 or labels.max() >= n_classes:
        raise ValueError(f"labels span {labels.min()}..{labels.max()}, outside 0..{n_classes - 1}: "
                         "is this dataset from another task?")
    if "episode" in data:
        episode = np.asarray(data["episode"]).astype(np.int64)
    elif m % n_classes == 0:
        episode = np.arange(m) // n_classes
    else:
        raise ValueError(f"dataset has {m} samples, not a multiple of {n_classes} classes, and no "
                         "'episode' array to split by")
    return {"heightmaps": np.asarray(data["heightmaps"]), "in_hands": np.asarray(data["in_hands"]),
            "labels": labels, "episode": episode}


def split_by_episode(data: dict, val_fraction: float, seed: int = 0) -> tuple[dict, dict]:
    """(train, val): a random ``val_fraction`` of the expert episodes (at least one) goes to
    validation, so no scene of a validation episode is seen in training."""
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction={val_fraction!r}: use a number in (0, 1), e.g. 0.1")
    episodes = np.unique(data["episode"])
    if len(episodes) < 2:
        raise ValueError("need at least 2 expert episodes to split train/validation by episode")
    rng = np.random.default_rng(seed)
    n_val = min(max(1, int(round(val_fraction * len(episodes)))), len(episodes) - 1)
    val_eps = rng.choice(episodes, n_val, replace=False)
    is_val = np.isin(data["episode"], val_eps)
    pick = lambda mask: {k: v[mask] for k, v in data.items()}  # noqa: E731
    return pick(~is_val), pick(is_val)


# --------------------------------------------------------------------------- metrics
def confusion_matrix(labels, predictions, n_classes: int) -> np.ndarray:
    """(n_classes, n_classes) int64 counts: row = true abstract state, column = predicted."""
    labels = np.asarray(labels, dtype=np.int64).ravel()
    predictions = np.asarray(predictions, dtype=np.int64).ravel()
    if labels.shape != predictions.shape:
        raise ValueError(f"{labels.size} labels but {predictions.size} predictions")
    for name, arr in (("labels", labels), ("predictions", predictions)):
        if arr.size and (arr.min() < 0 or arr.max() >= n_classes):
            raise ValueError(f"{name} outside 0..{n_classes - 1}")
    m = np.zeros((n_classes, n_classes), np.int64)
    np.add.at(m, (labels, predictions), 1)
    return m


def per_class_accuracy(matrix) -> np.ndarray:
    """Recall of each class (n_classes,) float from a confusion matrix; NaN for absent classes."""
    matrix = np.asarray(matrix, dtype=np.float64)
    totals = matrix.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(totals > 0, np.diag(matrix) / np.maximum(totals, 1), np.nan)


def plot_confusion(matrix, ax=None, title: str | None = None, normalize: bool = True):
    """Draw a confusion matrix (rows true s̄, columns predicted); returns the Figure."""
    import matplotlib.pyplot as plt

    matrix = np.asarray(matrix)
    if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1]:
        raise ValueError(f"matrix must be square (n_classes, n_classes); got shape {matrix.shape}")
    if ax is None:
        _, ax = plt.subplots(figsize=(0.45 * len(matrix) + 2, 0.45 * len(matrix) + 1.6))
    shown = matrix / np.maximum(matrix.sum(axis=1, keepdims=True), 1) if normalize else matrix
    ax.imshow(shown, cmap="Blues", vmin=0, vmax=1 if normalize else None)
    n = len(matrix)
    for i in range(n):
        for j in range(n):
            if matrix[i, j]:
                ax.text(j, i, str(int(matrix[i, j])), ha="center", va="center", fontsize=7,
                        color="white" if shown[i, j] > 0.5 * (shown.max() or 1) else "black")
    ax.set_xticks(range(n)), ax.set_yticks(range(n))
    ax.set_xlabel("predicted abstract state"), ax.set_ylabel("true abstract state")
    if title:
        ax.set_title(title, fontsize=10)
    return ax.figure


def evaluate(abstractor: StateAbstractor, data: dict, outlier_threshold: float | None = None) -> dict:
    """Accuracy of ``abstractor`` on a class dataset: dict accuracy, per_class (list),
    confusion (list of lists), loss (mean cross-entropy), n. Plain argmax unless
    ``outlier_threshold`` is given."""
    data = load_dataset(data, abstractor.n_classes)
    proba = abstractor.predict_proba(data["heightmaps"].astype(np.float32), data["in_hands"].astype(np.float32))
    labels = data["labels"]
    pred = proba.argmax(axis=1)
    if outlier_threshold:
        pred[proba.max(axis=1) < outlier_threshold] = abstractor.outlier_class
    m = confusion_matrix(labels, pred, abstractor.n_classes)
    loss = float(-np.log(np.maximum(proba[np.arange(len(labels)), labels], 1e-12)).mean())
    return {"accuracy": float((pred == labels).mean()), "per_class": per_class_accuracy(m).tolist(),
            "confusion": m.tolist(), "loss": loss, "n": int(len(labels))}


# --------------------------------------------------------------------------- checkpoints
def _train_mode_state(model: nn.Module) -> dict:
    """A copy of the state_dict as in train mode: without the filters escnn expands (and
    caches as buffers) in eval mode, which a train-mode network does not expect."""
    was_training = model.training
    model.train()
    try:
        return {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    finally:
        model.train(was_training)


def save_abstractor(abstractor: StateAbstractor, path, **meta) -> Path:
    """Write ``{"state_dict", "meta"}`` atomically (temp file + os.replace); meta holds the
    network's :meth:`~StateAbstractor.metadata` plus ``meta`` (task, preset, accuracies)."""
    path = Path(path)
    payload = {"state_dict": _train_mode_state(abstractor), "meta": {**abstractor.metadata(), **meta}}
    atomic_write(path, lambda tmp: torch.save(payload, tmp), ".tmp.pt")
    return path


def load_abstractor(path, task: str | None = None, preset: str | None = None) -> StateAbstractor:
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


# --------------------------------------------------------------------------- training
def supervised_step(model: nn.Module, optimizer: torch.optim.Optimizer, heightmaps: torch.Tensor,
                    in_hands: torch.Tensor, labels: torch.Tensor) -> float:
    """One supervised step of C(s) on a batch; returns the batch's loss *before* the step (float).

    heightmaps (B, 1, H, W) float32, metres; in_hands (B, 1, h, h) float32, metres; labels (B,)
    int64 abstract states in [0, n_classes). The step: ``model.train()`` (evaluation leaves the
    model in eval mode, where escnn's layers cache their filters and a second backward fails),
    logits (B, n_classes) ``= model(heightmaps, in_hands)``, the mean cross-entropy of the
    logits against the labels, gradients zeroed, backward, ``optimizer.step()``. The inputs are
    not modified. The default ``training_step`` of :func:`train_abstractor`.
    """
    model.train()
    loss = F.cross_entropy(model(heightmaps, in_hands), labels)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(loss.detach())


def _step_loss(value, step: int) -> float:
    """The float loss a ``training_step`` returned at ``step``, or a TypeError / ValueError naming it."""
    if isinstance(value, torch.Tensor) and value.numel() == 1:
        value = float(value.detach())
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
        raise TypeError(f"training_step must return the batch loss as a float; at step {step} it returned "
                        f"{type(value).__name__}: end it with `return float(loss.detach())`")
    if not math.isfinite(float(value)):
        raise ValueError(f"training_step returned the loss {value!r} at step {step}: the training diverged "
                         "(check the learning rate and that the loss is the cross-entropy of the logits)")
    return float(value)


def _batch(data: dict, idx: np.ndarray):
    return (torch.from_numpy(data["heightmaps"][idx].astype(np.float32)),
            torch.from_numpy(data["in_hands"][idx].astype(np.float32)),
            torch.from_numpy(data["labels"][idx]))


def train_abstractor(task: str, preset: str = "cpu", invariant: bool = True, samples_per_class: int | None = None,
                     steps: int = 12000, batch_size: int = 32, lr: float = 1e-3, val_fraction: float = 0.1,
                     seed: int = 0, out=None, progress: bool = True, data=None, test_data=None,
                     widths: dict | None = None, eval_every: int | None = None, cache_dir=None,
                     near_miss: int = 0, perturbed: int = 0, training_step=None, visited=None,
                     wrong_stacks: int = 0, pool_fn=None):
    """Train C(s) for ``task``; returns ``(abstractor, report)``, the abstractor at its best
    validation loss, in eval mode.

    Data: ``data`` (a dict or .npz path of class samples) or, when None, ``samples_per_class``
    expert episodes (None: the paper's, :data:`PAPER_SAMPLES_PER_CLASS`) generated at the
    preset's image sizes with ``seed`` and cached under ``data/abstractor/``. ``val_fraction`` of
    the episodes is held back for validation. ``test_data`` (dict, path, or an int n: n fresh
    episodes with seed + :data:`HELD_OUT_SEED_OFFSET`) is a held-out test set scored at the end.

    ``near_miss`` (default 0: the paper's expert states only): add the near-miss scenes of
    ``near_miss`` more expert episodes (:func:`leo_tutorial.scenes.near_miss_scenes`, seed
    + 2 x HELD_OUT_SEED_OFFSET, labelled by the task's success checks), split by episode with
    the rest; with a held-out ``test_data`` of n episodes, n near-miss episodes of another seed
    are scored too (``report["test_near_miss"]``). **Not in the paper**: its classifier sees
    expert states only; these scenes teach the task's tolerance (``results/hb4/README.md``).
    ``perturbed`` (default 0): likewise, the scenes :func:`leo_tutorial.scenes.perturbed_scenes`
    makes from that many more expert episodes (random picks and places, the wild states of an
    exploring agent), labelled by the task's checks; also not in the paper.
    ``visited`` (default None): paths of ``leo visited`` files (npz of the states a
    trained agent's greedy episodes visited, each with the env's true abstract state) added to
    the training data, split by episode with the rest: the abstractor learns the scenes its
    own agent runs into (a DAgger-style round for C(s)). Also not in the paper; the labels come
    from the simulator's task checks, which a real robot would not have.
    ``wrong_stacks`` (default 0): add the scenes :func:`leo_tutorial.scenes.wrong_stack_scenes`
    makes from that many more expert episodes (seed + 5 x HELD_OUT_SEED_OFFSET): objects stacked
    in relations the expert never builds, labelled "nothing built" from the expert's own first
    scene, by construction. Not in the paper either, but it needs no task check: the abstractor
    stays one trained from expert observations (issue #21).

    Training: Adam(lr), ``steps`` batches of ``batch_size`` drawn by shuffled epochs, each one
    ``training_step(model, optimizer, heightmaps, in_hands, labels) -> float loss`` (default
    :func:`supervised_step`, the cross-entropy step; notebook 04 passes the student's own). ``pool_fn``
    (default None: the library's ``group_pool``): the heightmap encoder's group pooling,
    ``(x (B, F * 8, s, s), n_fields F) -> (B, F, s, s)``, notebook 04 passes the student's own; it stays
    on the returned model and is not saved (a loaded abstractor pools with the library's); validation every ``eval_every`` steps (default steps // 40, at least 25); the best
    weights by validation loss are kept and, with ``out``, written atomically each time they
    improve. ``report`` (JSON-able): task, preset, invariant, steps, best_step, seconds,
    train/val sizes, val (and test) accuracy, per-class accuracy and confusion, checkpoint.
    """
    from tqdm.auto import tqdm

    from leo_tutorial.env import get_task
    from leo_tutorial.networks import get_preset

    spec = get_task(task)
    p = get_preset(preset)
    for name, value in (("steps", steps), ("batch_size", batch_size)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name}={value!r}: use a positive int")
    if not lr > 0:
        raise ValueError(f"lr={lr!r}: use a positive learning rate, e.g. 1e-3")
    if pool_fn is not None and not callable(pool_fn):
        raise TypeError(f"pool_fn={pool_fn!r}: pass a function (x, n_fields) -> pooled tensor, or None for "
                        "the library's group_pool")
    if training_step is None:
        training_step = supervised_step
    elif not callable(training_step):
        raise TypeError(f"training_step={training_step!r}: pass a function (model, optimizer, heightmaps, "
                        "in_hands, labels) -> float loss, or None for supervised_step")
    t0 = time.perf_counter()
    if data is None:
        n = samples_per_class if samples_per_class is not None else PAPER_SAMPLES_PER_CLASS[spec.name]
        data = class_dataset(spec.name, n, seed, p.heightmap_size, p.in_hand_size, cache_dir, progress)
    data = load_dataset(data, spec.n_classes)
    for name, value in (("near_miss", near_miss), ("perturbed", perturbed), ("wrong_stacks", wrong_stacks)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{name}={value!r}: use an int >= 0 (expert episodes to make such scenes from)")
    test_near_miss = None
    sizes = dict(heightmap_size=p.heightmap_size, in_hand_size=p.in_hand_size, n_rotations=p.n_rotations,
                 progress=progress)
    if perturbed:
        from leo_tutorial.scenes import perturbed_scenes

        wild = perturbed_scenes(spec.name, perturbed, seed + 4 * HELD_OUT_SEED_OFFSET, **sizes)
        wild["labels"] = wild.pop("true_states")
        data = _with_scenes(data, load_dataset(wild, spec.n_classes))
    if wrong_stacks:
        from leo_tutorial.scenes import wrong_stack_scenes

        made = wrong_stack_scenes(spec.name, wrong_stacks, seed + 5 * HELD_OUT_SEED_OFFSET, **sizes)
        data = _with_scenes(data, load_dataset({k: made[k] for k in ("heightmaps", "in_hands", "holding", "labels",
                                                                     "episode")}, spec.n_classes))
    if near_miss:
        from leo_tutorial.scenes import near_miss_scenes

        data = _with_scenes(data, load_dataset(
            near_miss_scenes(spec.name, near_miss, seed + 2 * HELD_OUT_SEED_OFFSET, **sizes), spec.n_classes))
        if isinstance(test_data, int) and not isinstance(test_data, bool) and test_data > 0:
            test_near_miss = near_miss_scenes(spec.name, test_data, seed + 3 * HELD_OUT_SEED_OFFSET, **sizes)
    if isinstance(test_data, int) and not isinstance(test_data, bool):
        test_data = class_dataset(spec.name, test_data, seed + HELD_OUT_SEED_OFFSET, p.heightmap_size,
                                  p.in_hand_size, cache_dir, progress)
    visited_files = [str(v) for v in ([visited] if isinstance(visited, (str, Path)) else (visited or []))]
    visited_states = 0
    for path in visited_files:
        scenes = visited_scenes(path, p.heightmap_size, p.in_hand_size)
        visited_states += len(scenes["labels"])
        data = _with_scenes(data, load_dataset(scenes, spec.n_classes))
    train, val = split_by_episode(data, val_fraction, seed)
    data_s = time.perf_counter() - t0

    model = build_abstractor(spec.name, preset, invariant, widths, seed)
    model.heightmap_encoder.pool_fn = pool_fn
    if data["heightmaps"].shape[-1] != model.heightmap_size or data["in_hands"].shape[-1] != model.in_hand_size:
        raise ValueError(f"data has {data['heightmaps'].shape[-1]} px heightmaps / {data['in_hands'].shape[-1]} px "
                         f"in-hand images but preset {preset!r} needs {model.heightmap_size} / {model.in_hand_size}")
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    rng = np.random.default_rng(seed)
    eval_every = eval_every or max(25, steps // 40)
    meta = {"task": spec.name, "preset": preset, "near_miss_episodes": near_miss, "perturbed_episodes": perturbed,
            "visited_states": visited_states, "visited_files": visited_files, "wrong_stack_episodes": wrong_stacks}
    best = {"loss": math.inf, "step": 0, "state": None}
    history = []
    order, pos = rng.permutation(len(train["labels"])), 0
    t_train = time.perf_counter()
    bar = tqdm(range(1, steps + 1), desc=f"C(s) {spec.name} {'inv' if invariant else 'cnn'}", disable=not progress)
    for step in bar:
        if pos + batch_size > len(order):
            order, pos = rng.permutation(len(train["labels"])), 0
        idx = order[pos:pos + batch_size]
        pos += batch_size
        hm, ih, y = _batch(train, idx)
        loss = _step_loss(training_step(model, opt, hm, ih, y), step)
        if step % eval_every == 0 or step == steps:
            v = evaluate(model, val)
            history.append({"step": step, "train_loss": loss, "val_loss": v["loss"], "val_accuracy": v["accuracy"]})
            if v["loss"] < best["loss"]:
                best = {"loss": v["loss"], "step": step, "accuracy": v["accuracy"],
                        "state": _train_mode_state(model)}
                if out is not None:
                    save_abstractor(model, out, **meta, best_step=step, val_loss=v["loss"], val_accuracy=v["accuracy"])
            bar.set_postfix(val_loss=f"{v['loss']:.3f}", val_acc=f"{v['accuracy']:.3f}")
    train_s = time.perf_counter() - t_train
    model.train()
    model.load_state_dict(best["state"])
    model.eval()
    val_eval = evaluate(model, val)
    report = {"task": spec.name, "preset": preset, "invariant": bool(invariant), "steps": steps,
              "batch_size": batch_size, "lr": lr, "seed": seed, "best_step": best["step"],
              "n_train": int(len(train["labels"])), "n_val": int(len(val["labels"])),
              "train_episodes": int(len(np.unique(train["episode"]))),
              "widths": {k: list(v) for k, v in model.widths.items()},
              "data_seconds": round(data_s, 1), "train_seconds": round(train_s, 1),
              "val": val_eval, "history": history}
    if test_data is not None:
        report["test"] = evaluate(model, test_data)
        report["test_with_outliers"] = {
            k: evaluate(model, test_data, OUTLIER_THRESHOLD)[k] for k in ("accuracy", "per_class")}
    if test_near_miss is not None:
        report["test_near_miss"] = evaluate(model, test_near_miss)
    report["near_miss_episodes"], report["perturbed_episodes"] = near_miss, perturbed
    report["wrong_stack_episodes"] = wrong_stacks
    report["visited_states"], report["visited_files"] = visited_states, visited_files
    report["seconds"] = round(time.perf_counter() - t0, 1)
    if out is not None:
        extra = {"test_accuracy": report["test"]["accuracy"]} if "test" in report else {}
        save_abstractor(model, out, **meta, best_step=best["step"], val_loss=val_eval["loss"],
                        val_accuracy=val_eval["accuracy"], **extra)
        report["checkpoint"] = str(out)
    model.meta = {**model.metadata(), **meta, "best_step": best["step"], "val_accuracy": val_eval["accuracy"]}
    return model, report


def visited_scenes(path, heightmap_size: int, in_hand_size: int) -> dict:
    """The states of a ``visited.py`` npz as class samples: heightmaps (M, 1, S, S), in_hands
    (M, 1, h, h), labels (M,) = the env's true abstract state, episode (M,). Raises ValueError
    naming the file when a key is missing or the image sizes are not the preset's."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"visited={str(path)!r}: no such file; make it with `leo visited`")
    with np.load(path) as f:
        missing = {"heightmaps", "in_hands", "true_states", "episode"} - set(f.files)
        if missing:
            raise ValueError(f"visited={str(path)!r} lacks {sorted(missing)}: pass an npz written by "
                             "`leo visited`")
        out = {"heightmaps": f["heightmaps"], "in_hands": f["in_hands"], "labels": f["true_states"],
               "episode": f["episode"]}
    if out["heightmaps"].shape[-1] != heightmap_size or out["in_hands"].shape[-1] != in_hand_size:
        raise ValueError(f"visited={str(path)!r} has {out['heightmaps'].shape[-1]} px heightmaps / "
                         f"{out['in_hands'].shape[-1]} px in-hand images; this preset needs {heightmap_size} / "
                         f"{in_hand_size}")
    out["heightmaps"] = out["heightmaps"].reshape(len(out["labels"]), 1, heightmap_size, heightmap_size)
    out["in_hands"] = out["in_hands"].reshape(len(out["labels"]), 1, in_hand_size, in_hand_size)
    return out


def _with_scenes(data: dict, extra: dict) -> dict:
    """``data`` with ``extra``'s samples appended, their episodes numbered after data's."""
    extra = dict(extra, episode=extra["episode"] + int(data["episode"].max()) + 1)
    return {k: np.concatenate([data[k], extra[k].astype(data[k].dtype)]) for k in data}


# --------------------------------------------------------------------------- CLI
def cmd_abstractor(args) -> int:
    """``leo abstractor train``: train C(s), write the checkpoint, print a JSON report
    (val/held-out accuracy per class, best step, seconds, checkpoint path)."""
    if args.action != "train":  # pragma: no cover - argparse restricts the choices
        raise ValueError(f"unknown abstractor action {args.action!r}")
    if args.threads:
        torch.set_num_threads(args.threads)
    kind = "cnn" if args.cnn else "invariant"
    out = args.out or f"results/abstractors/{args.task.upper()}_{args.preset}_{kind}.pt"
    _, report = train_abstractor(
        args.task, preset=args.preset, invariant=not args.cnn, samples_per_class=args.samples_per_class,
        steps=args.steps, batch_size=args.batch_size, lr=args.lr, seed=args.seed, out=out,
        progress=not args.no_progress, test_data=args.held_out or None, near_miss=args.near_miss,
        perturbed=args.perturbed, visited=[v for v in (args.visited or "").split(",") if v],
        wrong_stacks=args.wrong_stacks)
    summary = {k: report[k] for k in ("task", "preset", "invariant", "steps", "best_step", "n_train", "n_val",
                                      "seconds", "train_seconds", "data_seconds", "checkpoint",
                                      "near_miss_episodes", "perturbed_episodes", "visited_states",
                                      "visited_files", "wrong_stack_episodes")}
    if "test_near_miss" in report:
        summary["held_out_near_miss_accuracy"] = report["test_near_miss"]["accuracy"]
        summary["held_out_near_miss_n"] = report["test_near_miss"]["n"]
        summary["held_out_near_miss_confusion"] = report["test_near_miss"]["confusion"]
    summary["command"] = _command_line(args)
    summary["torch_threads"] = torch.get_num_threads()
    summary["val_accuracy"] = report["val"]["accuracy"]
    summary["val_per_class"] = report["val"]["per_class"]
    if "test" in report:
        summary["held_out_accuracy"] = report["test"]["accuracy"]
        summary["held_out_per_class"] = report["test"]["per_class"]
        summary["held_out_n"] = report["test"]["n"]
        summary["held_out_confusion"] = report["test"]["confusion"]
        summary["held_out_with_outliers_accuracy"] = report["test_with_outliers"]["accuracy"]
    if args.report:
        atomic_write(Path(args.report), lambda tmp: Path(tmp).write_text(json.dumps(
            {**summary, "history": report["history"]}, indent=2, sort_keys=True)), ".tmp.json")
    print(json.dumps(summary, indent=2, sort_keys=True))
    return 0


def _command_line(args) -> str:
    """The ``leo abstractor train`` command that reproduces this run (all options spelled out)."""
    parts = ["leo abstractor train", f"--task {args.task}", f"--preset {args.preset}"]
    parts += ["--cnn"] if args.cnn else []
    if args.samples_per_class is not None:
        parts.append(f"--samples-per-class {args.samples_per_class}")
    parts += [f"--steps {args.steps}", f"--batch-size {args.batch_size}", f"--lr {args.lr:g}",
              f"--seed {args.seed}", f"--held-out {args.held_out}"]
    parts += [f"--near-miss {args.near_miss}"] if args.near_miss else []
    parts += [f"--perturbed {args.perturbed}"] if args.perturbed else []
    parts += [f"--visited {args.visited}"] if args.visited else []
    parts += [f"--wrong-stacks {args.wrong_stacks}"] if args.wrong_stacks else []
    parts += [f"--threads {args.threads}"] if args.threads else []
    parts += [f"--out {args.out}"] if args.out else []
    return " ".join(parts)


def add_abstractor_parser(sub) -> None:
    """Register ``leo abstractor train ...`` on an argparse subparsers object."""
    a = sub.add_parser("abstractor", help="train the state abstractor C(s)")
    a.add_argument("action", choices=["train"])
    a.add_argument("--task", required=True, help="BS, HB1, HB2, HB3 or HB4")
    a.add_argument("--preset", default="cpu", choices=["cpu", "paper"], help="image sizes and widths")
    a.add_argument("--cnn", action="store_true", help="train the plain-CNN twin instead of the invariant one")
    a.add_argument("--samples-per-class", type=int, default=None,
                   help="expert episodes (= samples per class); default the paper's 250/500/1000")
    a.add_argument("--steps", type=int, default=12000)
    a.add_argument("--batch-size", type=int, default=32)
    a.add_argument("--lr", type=float, default=1e-3)
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--held-out", type=int, default=200,
                   help="held-out test episodes (seed + 10000) scored at the end; 0 to skip")
    a.add_argument("--near-miss", type=int, default=0, metavar="EPISODES",
                   help="also train on near-miss scenes branched from this many more expert episodes, labelled "
                        "by the task's checks (not in the paper; leo_tutorial.scenes.near_miss_scenes); default 0")
    a.add_argument("--perturbed", type=int, default=0, metavar="EPISODES",
                   help="also train on perturbed scenes (random picks and places) from this many more expert "
                        "episodes, labelled by the task's checks (not in the paper); default 0")
    a.add_argument("--visited", default=None, metavar="A.npz,B.npz",
                   help="also train on the states trained agents visited (`leo visited` files, "
                        "labelled by the env's true abstract state; not in the paper); comma-separated")
    a.add_argument("--wrong-stacks", type=int, default=0, metavar="EPISODES",
                   help="also train on scenes stacked in relations the expert never builds, made from this many "
                        "more expert episodes and labelled 'nothing built' by construction, no task check (not in "
                        "the paper; leo_tutorial.scenes.wrong_stack_scenes); default 0")
    a.add_argument("--out", default=None, help="checkpoint (default results/abstractors/<TASK>_<preset>_<kind>.pt)")
    a.add_argument("--report", default=None, help="also write the JSON report (with history) here")
    a.add_argument("--threads", type=int, default=0,
                   help="torch CPU threads (0: torch's default); 1 is steadier on a busy 2-core machine")
    a.add_argument("--no-progress", action="store_true")
    a.set_defaults(func=cmd_abstractor)
