"""The LEO system as one picture: boxes for what is computed, arrows for what flows.

    from leo_tutorial.diagram import system_diagram
    fig = system_diagram()            # a new Figure
    fig = system_diagram(ax=my_axes)  # or drawn into axes you own (their Figure is returned)

The diagram reads left to right, top row then bottom row:

* **state s** = (heightmap I in metres, (128, 128) in the paper; in-hand image H, (24, 24) in
  the paper; holding flag k in {0, 1}) goes to the **state abstractor C(s)** (notebook 04), which outputs the **abstract
  state s̄** (steps still needed, 0 = built);
* the **goal** is g = max(s̄ - 1, 0): reach the next expert step (notebook 07);
* **Q_xy** (a D4-equivariant U-Net, notebook 05) maps (I, H, k, g) to a pick map or a place map
  (one Q value per pixel, which one depends on k); its **argmax pixel** (x, y) is where to act;
* a **patch** of I around (x, y) goes to **Q_θ** (C_N-equivariant, N rotations), whose argmax
  is the angle θ;
* the **action** is (pick or place by k, x, y, θ); the environment returns the next state.

Matplotlib only (no graphviz); nothing is trained or loaded. Every box is a matplotlib text
artist whose ``gid`` is its name (``"state"``, ``"abstractor"``, ...), so tests and callers can
find them: ``[t.get_gid() for t in fig.axes[0].texts]``.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import matplotlib

matplotlib.use(matplotlib.get_backend() if matplotlib.get_backend().lower() != "agg" else "agg")
import matplotlib.pyplot as plt  # noqa: E402

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

# name -> (x, y centre in axes units 0..1, label, face colour). Top row: perception and goal;
# bottom row: the ASR Q-networks and the action.
BOXES = {
    "state": (0.09, 0.74, "state s\nheightmap I\nin-hand image H\nholding k ∈ {0, 1}", "#dde8f7"),
    "abstractor": (0.33, 0.74, "state abstractor\nC(s)\n(notebook 04)", "#fde7c8"),
    "abstract_state": (0.56, 0.74, "abstract state s̄\n(steps still needed,\n0 = built)", "#fde7c8"),
    "goal": (0.82, 0.74, "goal\ng = max(s̄ − 1, 0)\n(notebook 07)", "#f8d3d3"),
    "q_xy": (0.82, 0.28, "Q_xy: D4 U-Net\n(I, H, k, g) → pick or\nplace map, a Q per pixel\n(notebook 05)", "#d9f0d9"),
    "argmax": (0.625, 0.28, "argmax pixel\n(x, y)", "#d9f0d9"),
    "patch": (0.465, 0.28, "patch of I\naround (x, y)", "#d9f0d9"),
    "q_theta": (0.285, 0.28, "Q_θ: C_N network\npatch, H, k, g → N angles\nargmax θ", "#d9f0d9"),
    "action": (0.07, 0.28, "action\n(pick / place by k,\nx, y, θ)", "#e6dcf5"),
}
# (from, to, label on the arrow)
ARROWS = [
    ("state", "abstractor", ""),
    ("abstractor", "abstract_state", "classify"),
    ("abstract_state", "goal", "next step"),
    ("goal", "q_xy", "g"),
    ("q_xy", "argmax", "max"),
    ("argmax", "patch", "crop"),
    ("patch", "q_theta", ""),
    ("q_theta", "action", "θ"),
]


def system_diagram(ax: Axes | None = None) -> Figure:
    """Draw the LEO system (state -> C(s) -> s̄ -> goal -> Q_xy -> argmax -> patch -> Q_θ ->
    action, and the environment closing the loop) and return its matplotlib Figure.

    ``ax``: matplotlib Axes to draw into (its axis is switched off); None makes a new
    (11 × 3.8 inch) figure. Each box is a text artist with ``gid`` = its key in ``BOXES``.
    """
    if ax is None:
        fig, ax = plt.subplots(figsize=(11, 3.8))
    else:
        if not hasattr(ax, "annotate"):
            raise TypeError(f"ax should be a matplotlib Axes, got {type(ax).__name__}; leave it out for a new figure")
        fig = ax.figure
    ax.set_xlim(0, 1), ax.set_ylim(0.1, 0.92), ax.axis("off")
    texts = {}
    for name, (x, y, label, colour) in BOXES.items():
        texts[name] = ax.text(x, y, label, ha="center", va="center", fontsize=8.5, gid=name,
                              bbox=dict(boxstyle="round,pad=0.5", fc=colour, ec="#444444", lw=1.0))
    for src, dst, label in ARROWS:
        ax.annotate("", xy=(0.5, 0.5), xycoords=texts[dst], xytext=(0.5, 0.5), textcoords=texts[src],
                    arrowprops=dict(arrowstyle="-|>", color="#333333", lw=1.3, shrinkA=0, shrinkB=0,
                                    patchA=texts[src].get_bbox_patch(), patchB=texts[dst].get_bbox_patch()))
        if label:
            (x0, y0), (x1, y1) = BOXES[src][:2], BOXES[dst][:2]
            ax.text((x0 + x1) / 2, (y0 + y1) / 2 + (0.035 if y0 == y1 else 0), label, ha="center",
                    va="bottom" if y0 == y1 else "center", fontsize=7.5, style="italic", color="#333333",
                    bbox=None if y0 == y1 else dict(fc="white", ec="none", pad=0.5))
    # the environment closes the loop: the action changes the scene, a new state comes back
    ax.annotate("", xy=(0.5, 0.5), xycoords=texts["state"], xytext=(0.5, 0.5), textcoords=texts["action"],
                arrowprops=dict(arrowstyle="-|>", color="#7a4fb5", lw=1.3, ls="--", shrinkA=0, shrinkB=0,
                                patchA=texts["action"].get_bbox_patch(), patchB=texts["state"].get_bbox_patch()))
    ax.text(0.075, 0.51, "environment:\nnext state s′", ha="center", va="center", fontsize=7.5,
            style="italic", color="#7a4fb5", bbox=dict(fc="white", ec="none", pad=0.5))
    ax.set_title("LEO: from pixels to one action (the goal tells Q_xy and Q_θ which expert step to reach next)",
                 fontsize=10)
    return fig
