"""How well an abstractor labels a class dataset: confusion matrix, per-class accuracy, a plot."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from leo_tutorial.abstractor.data import Dataset, load_dataset
from leo_tutorial.abstractor.model import StateAbstractor

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def confusion_matrix(labels: ArrayLike, predictions: ArrayLike, n_classes: int) -> np.ndarray:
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


def per_class_accuracy(matrix: ArrayLike) -> np.ndarray:
    """Recall of each class (n_classes,) float from a confusion matrix; NaN for absent classes."""
    matrix = np.asarray(matrix, dtype=np.float64)
    totals = matrix.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(totals > 0, np.diag(matrix) / np.maximum(totals, 1), np.nan)


def plot_confusion(matrix: ArrayLike, ax: Axes | None = None, title: str | None = None,
                   normalize: bool = True) -> Figure:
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


def evaluate(abstractor: StateAbstractor, data: Dataset, outlier_threshold: float | None = None) -> dict:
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
