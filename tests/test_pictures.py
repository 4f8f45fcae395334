"""The system diagram (leo_tutorial.diagram) and the greedy agent's strip (leo_tutorial.pictures)."""
from __future__ import annotations

import matplotlib

matplotlib.use("agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from leo_tutorial.diagram import BOXES, system_diagram  # noqa: E402

NAMES = ["state", "abstractor", "abstract_state", "goal", "q_xy", "argmax", "patch", "q_theta", "action"]


def test_system_diagram_draws_every_box_and_arrow():
    fig = system_diagram()
    ax = fig.axes[0]
    boxes = {t.get_gid(): t.get_text() for t in ax.texts if t.get_gid()}
    assert list(boxes) == NAMES == list(BOXES)
    assert "C(s)" in boxes["abstractor"] and "max(s̄ − 1, 0)" in boxes["goal"]
    assert "D4" in boxes["q_xy"] and "C_N" in boxes["q_theta"]
    arrows = [t for t in ax.texts if getattr(t, "arrow_patch", None) is not None]
    assert len(arrows) == len(NAMES)  # eight along the chain, one for the environment's loop back
    fig.canvas.draw()  # layout runs without error
    plt.close(fig)


def test_system_diagram_draws_into_given_axes_and_rejects_non_axes():
    fig, (left, right) = plt.subplots(1, 2)
    assert system_diagram(ax=right) is fig
    assert not right.axison and len(right.texts) > len(NAMES) and not left.texts
    plt.close(fig)
    with pytest.raises(TypeError, match="matplotlib Axes"):
        system_diagram(ax="axes")
