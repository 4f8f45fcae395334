"""Figures: expert episode strips, heightmaps, learning curves.

Every function returns a matplotlib Figure and never calls ``plt.show()``, so the same code serves
notebooks (the figure displays itself) and scripts (``fig.savefig(path)``).
"""
from __future__ import annotations

import textwrap
from collections.abc import Sequence
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use(matplotlib.get_backend() if matplotlib.get_backend().lower() != "agg" else "agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.image import AxesImage

    from leo_tutorial.planner import Episode

HEIGHT_CMAP = "viridis"


def show_heightmap(heightmap: np.ndarray, ax: Axes | None = None, title: str | None = None, vmax: float = 0.15,
                   action: Sequence[int] | None = None) -> AxesImage:
    """Draw one heightmap (H, W) or (1, H, W) in metres; ``action`` (row, col, rot) is marked."""
    hm = np.asarray(heightmap, dtype=np.float32)
    hm = hm[0] if hm.ndim == 3 else hm
    if ax is None:
        _, ax = plt.subplots(figsize=(3, 3))
    im = ax.imshow(hm, cmap=HEIGHT_CMAP, vmin=0.0, vmax=vmax, origin="upper")
    if action is not None:
        ax.plot(action[1], action[0], "r+", ms=12, mew=2)
    ax.set_xticks([]), ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)
    return im


def episode_strip(episode: Episode, max_states: int | None = None, title: str | None = None) -> Figure:
    """An expert episode as a strip of heightmaps, each labelled with its abstract state, the
    next action marked with a red cross (pick when the gripper is empty, place when holding)."""
    n = len(episode.abstract_states) if max_states is None else min(max_states, len(episode.abstract_states))
    fig, axes = plt.subplots(2, n, figsize=(1.6 * n, 3.4), gridspec_kw={"height_ratios": [3, 1.2]})
    axes = np.atleast_2d(axes).reshape(2, n)
    for k in range(n):
        act = episode.actions[k] if k < len(episode.actions) else None
        verb = "" if act is None else (" place" if episode.holding[k] else " pick")
        show_heightmap(episode.heightmaps[k], ax=axes[0, k], action=act,
                       title=f"s̄={episode.abstract_states[k]}{verb}")
        axes[1, k].imshow(np.asarray(episode.in_hands[k])[0], cmap=HEIGHT_CMAP, vmin=0, vmax=0.15)
        axes[1, k].set_xticks([]), axes[1, k].set_yticks([])
    axes[1, 0].set_ylabel("in hand", fontsize=8)
    fig.suptitle(title or f"{episode.task}: an expert episode (abstract state = steps left)", fontsize=10)
    fig.tight_layout()
    return fig


LEGEND_WRAP = 60          # characters per legend line
LEGEND_INSIDE_MAX = 4     # curves that still fit a legend inside the axes
LEGEND_INSIDE_WIDTH = 40  # the longest label that does
LEGEND_FONTSIZE = 9       # points: a legend stays readable when a page shows the figure at its column width


def learning_curves(curves: dict, xlabel: str = "training steps (updates)", ylabel: str = "eval success rate",
                    title: str | None = None, ax: Axes | None = None, legend: bool = True,
                    legend_fontsize: float = LEGEND_FONTSIZE) -> Figure:
    """Mean over seeds with one standard error shaded, one curve per agent.

    ``curves`` maps a label to a list of (steps (n,), values (n,)) pairs, one per seed; seeds are
    aligned on the steps they share. Long labels (run labels with their networks and options)
    are wrapped, and with more than :data:`LEGEND_INSIDE_MAX` curves or a label longer than
    :data:`LEGEND_INSIDE_WIDTH` characters the legend goes below the axes, so it never hides
    the curves (save with ``bbox_inches="tight"`` to keep it in the picture). ``legend=False``
    draws no legend (a caller that composes its own, as ``figure.paper_figure`` does); the curves
    keep their labels.
    """
    own_figure = ax is None
    if own_figure:
        fig, ax = plt.subplots(figsize=(5, 3.2))
    else:
        fig = ax.figure
    for label, runs in curves.items():
        if not runs:
            continue
        common = sorted(set.intersection(*[set(np.asarray(s).tolist()) for s, _ in runs]))
        if not common:
            continue
        vals = np.array([[dict(zip(np.asarray(s).tolist(), np.asarray(v).tolist()))[x] for x in common]
                         for s, v in runs], dtype=float)
        mean = vals.mean(axis=0)
        se = vals.std(axis=0, ddof=1) / np.sqrt(len(runs)) if len(runs) > 1 else np.zeros_like(mean)
        line, = ax.plot(common, mean, label=textwrap.fill(f"{label} (n={len(runs)})", LEGEND_WRAP))
        ax.fill_between(common, mean - se, mean + se, color=line.get_color(), alpha=0.25)
    ax.set_xlabel(xlabel), ax.set_ylabel(ylabel)
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    labels = [str(k) for k, runs in curves.items() if runs]
    below = len(labels) > LEGEND_INSIDE_MAX or max(map(len, labels), default=0) > LEGEND_INSIDE_WIDTH
    if legend and below:
        handle = ax.legend(fontsize=legend_fontsize, loc="upper left", bbox_to_anchor=(0.0, -0.22), frameon=False)
        if own_figure:  # grow the figure by the legend's lines, so the axes keep their height
            lines = sum(t.get_text().count("\n") + 1 for t in handle.get_texts())
            fig.set_size_inches(fig.get_figwidth(), 3.2 + 1.4 * legend_fontsize / 72 * lines + 0.3)
    elif legend and labels:
        ax.legend(fontsize=legend_fontsize)
    if title:
        ax.set_title(title, fontsize=10)
    root = ax.get_figure(root=True)
    if root.get_layout_engine() is None:  # a caller's constrained layout stays
        root.tight_layout()
    return fig
