"""Learning-curve figures: long run labels are wrapped and the legend moves below the axes."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from leo_tutorial.plots import LEGEND_INSIDE_WIDTH, LEGEND_WRAP, learning_curves  # noqa: E402


def _curve(seed):
    steps = np.array([0, 500, 1000])
    return steps, np.clip(np.array([0.0, 0.4, 0.8]) + 0.05 * seed, 0, 1)


def test_short_labels_keep_the_legend_inside_and_seeds_are_averaged():
    fig = learning_curves({"LEO-SDQfD-5": [_curve(0), _curve(1)], "SDQfD-5": [_curve(0)]})
    ax = fig.axes[0]
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts == ["LEO-SDQfD-5 (n=2)", "SDQfD-5 (n=1)"]
    assert ax.get_legend().get_bbox_to_anchor().y0 >= ax.bbox.y0  # inside the axes
    np.testing.assert_allclose(ax.lines[0].get_ydata(), [0.025, 0.425, 0.825])
    plt.close(fig)


def test_long_labels_are_wrapped_and_the_legend_sits_below_the_axes():
    long = "LEO-SDQfD-25 {cpu-film-wide, fp32, committee of 3 abstractors, lr 0.001 to 0.0001}"
    assert len(long) > LEGEND_INSIDE_WIDTH
    fig = learning_curves({long: [_curve(0)], "SDQfD-100": [_curve(1)]})
    ax = fig.axes[0]
    legend = ax.get_legend()
    first = legend.get_texts()[0].get_text()
    assert "\n" in first and max(len(line) for line in first.splitlines()) <= LEGEND_WRAP
    assert first.replace("\n", " ") == f"{long} (n=1)"
    fig.canvas.draw()
    assert legend.get_window_extent().y1 <= ax.get_window_extent().y0  # below the plot, not over the curves
    plt.close(fig)
