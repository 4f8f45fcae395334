"""ipywidgets for JupyterLab: a block-world player (choose a pixel and a rotation, press the
button, watch the scene). Widgets hold no state worth saving: notebooks are saved without it.
"""
from __future__ import annotations

import io

import numpy as np


def _png(heightmap: np.ndarray, in_hand: np.ndarray, marker=None, title: str = "") -> bytes:
    import matplotlib.pyplot as plt

    from leo_tutorial.plots import show_heightmap

    fig, axes = plt.subplots(1, 2, figsize=(6.2, 3.2), gridspec_kw={"width_ratios": [3, 1.3]})
    show_heightmap(heightmap, ax=axes[0], action=marker, title=title)
    show_heightmap(in_hand, ax=axes[1], title="in hand")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return buf.getvalue()


class BlockWorldPlayer:
    """Play a task by hand: row/column sliders pick the pixel (the red cross), a slider the
    gripper angle, the button picks (gripper empty) or places (holding). ``display(player)``
    or put ``player.widget`` in a layout.
    """

    def __init__(self, env, seed: int = 0):
        import ipywidgets as w

        self.env = env
        self.obs, self.info = env.reset(seed=seed)
        H, R = env.heightmap_size, env.n_rotations
        self.row = w.IntSlider(value=H // 2, min=0, max=H - 1, description="row (x)")
        self.col = w.IntSlider(value=H // 2, min=0, max=H - 1, description="col (y)")
        self.rot = w.IntSlider(value=0, min=0, max=R - 1, description="rotation")
        self.button = w.Button(description="pick", button_style="primary")
        self.reset_button = w.Button(description="reset")
        self.image = w.Image(format="png")
        self.status = w.HTML()
        self.button.on_click(lambda _: self.step())
        self.reset_button.on_click(lambda _: self.reset())
        for s in (self.row, self.col, self.rot):
            s.observe(lambda _change: self.redraw(), names="value")
        self.widget = w.VBox([w.HBox([self.image]), w.HBox([self.row, self.col]),
                              w.HBox([self.rot, self.button, self.reset_button]), self.status])
        self.redraw()

    @property
    def action(self) -> np.ndarray:
        return np.array([self.row.value, self.col.value, self.rot.value], dtype=np.int64)

    def redraw(self) -> None:
        angle = np.degrees(self.env.rotation_angle(self.rot.value))
        self.image.value = _png(self.obs["heightmap"], self.obs["in_hand"], self.action[:2],
                                title=f"abstract state {self.info['abstract_state']}, angle {angle:.1f}°")
        self.button.description = "place" if self.obs["holding"] else "pick"

    def step(self):
        """Do the chosen action; returns (obs, reward, terminated, truncated, info)."""
        out = self.env.step(self.action)
        self.obs, reward, term, trunc, self.info = out
        verb = "grasped" if self.info.get("grasped") else ("placed" if not self.obs["holding"] else "")
        self.status.value = (f"step {self.info['steps']}: reward {reward}, {verb} "
                             f"{'— episode over, press reset' if term or trunc else ''}")
        self.redraw()
        return out

    def reset(self, seed: int | None = None) -> None:
        self.obs, self.info = self.env.reset(seed=seed)
        self.status.value = "new episode"
        self.redraw()

    def _ipython_display_(self):
        from IPython.display import display

        display(self.widget)
