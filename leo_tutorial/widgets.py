"""ipywidgets for JupyterLab: a block-world player (choose a pixel and a rotation, press the
button, watch the scene) and a Q-map viewer (an agent's Q_xy map over the heightmap, its Q_theta
values at a chosen pixel). Widgets hold no state worth saving: notebooks are saved without it.
"""
from __future__ import annotations

import io
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure


#: The player's picture: a colormap dark at the table and bright at the top of a block, and
#: the least height its colour scale spans (metres; it grows with the tallest point in view).
PLAYER_CMAP = "inferno"
PLAYER_MIN_VMAX = 0.05


def _png(heightmap: np.ndarray, in_hand: np.ndarray, marker=None, title: str = "") -> bytes:
    """The player's picture: the heightmap with the chosen pixel and a colour bar in metres, and
    the in-hand image on the same colour scale."""
    import matplotlib.pyplot as plt

    hm, hand = np.asarray(heightmap, dtype=np.float32), np.asarray(in_hand, dtype=np.float32)
    hm, hand = (hm[0] if hm.ndim == 3 else hm), (hand[0] if hand.ndim == 3 else hand)
    vmax = max(PLAYER_MIN_VMAX, float(hm.max()), float(hand.max()))
    fig, axes = plt.subplots(1, 2, figsize=(6.6, 3.2), gridspec_kw={"width_ratios": [3, 1.3]})
    shown = axes[0].imshow(hm, cmap=PLAYER_CMAP, vmin=0.0, vmax=vmax)
    if marker is not None:
        axes[0].plot(marker[1], marker[0], "+", color="cyan", ms=14, mew=2.5)
    axes[1].imshow(hand, cmap=PLAYER_CMAP, vmin=0.0, vmax=vmax)
    for ax, name in zip(axes, (title, "in hand")):
        ax.set_xticks([]), ax.set_yticks([])
        ax.set_title(name, fontsize=9)
    bar = fig.colorbar(shown, ax=axes[0], fraction=0.046, pad=0.03)
    bar.set_label("height (m)", fontsize=8)
    bar.ax.tick_params(labelsize=7)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return buf.getvalue()


class BlockWorldPlayer:
    """Play a task by hand: row/column sliders choose the pixel (the cross), a slider the
    gripper angle; the action button is named for what it does, **pick** while the gripper is
    empty and **place** while it holds something. ``display(player)`` or put ``player.widget``
    in a layout.
    """

    def __init__(self, env, seed: int = 0):
        import ipywidgets as w

        self.env = env
        self.obs, self.info = env.reset(seed=seed)
        H, R = env.heightmap_size, env.n_rotations
        self.row = w.IntSlider(value=H // 2, min=0, max=H - 1, description="row (x)")
        self.col = w.IntSlider(value=H // 2, min=0, max=H - 1, description="col (y)")
        self.rot = w.IntSlider(value=0, min=0, max=R - 1, description="rotation")
        self.button = w.Button(description=self.verb, button_style="primary")
        self.reset_button = w.Button(description="reset")
        self.image = w.Image(format="png")
        self.status = w.HTML(self._hand())
        self.button.on_click(lambda _: self.step())
        self.reset_button.on_click(lambda _: self.reset())
        for s in (self.row, self.col, self.rot):
            s.observe(lambda _change: self.redraw(), names="value")
        self.widget = w.VBox([w.HBox([self.image]), w.HBox([self.row, self.col]),
                              w.HBox([self.rot, self.button, self.reset_button]), self.status])
        self.redraw()

    @property
    def verb(self) -> str:
        """What the action button does now: ``"place"`` while holding, else ``"pick"``."""
        return "place" if self.obs["holding"] else "pick"

    def _hand(self) -> str:
        return ("holding: the button places at the cross" if self.obs["holding"]
                else "hand empty: the button picks at the cross")

    @property
    def action(self) -> np.ndarray:
        return np.array([self.row.value, self.col.value, self.rot.value], dtype=np.int64)

    def redraw(self) -> None:
        angle = np.degrees(self.env.rotation_angle(self.rot.value))
        self.image.value = _png(self.obs["heightmap"], self.obs["in_hand"], self.action[:2],
                                title=f"abstract state {self.info['abstract_state']}, angle {angle:.1f}°")
        self.button.description = self.verb
        self.button.tooltip = self._hand()

    def step(self) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """Do the chosen action; returns (obs, reward, terminated, truncated, info)."""
        was_holding = bool(self.obs["holding"])
        out = self.env.step(self.action)
        self.obs, reward, term, trunc, self.info = out
        verb = "placed" if was_holding else ("grasped" if self.info.get("grasped") else "missed: nothing grasped")
        self.status.value = (f"step {self.info['steps']}: reward {reward}, {verb}; "
                             + ("episode over, press reset" if term or trunc else self._hand()))
        self.redraw()
        return out

    def reset(self, seed: int | None = None) -> None:
        self.obs, self.info = self.env.reset(seed=seed)
        self.status.value = f"new episode; {self._hand()}"
        self.redraw()

    def _ipython_display_(self):
        from IPython.display import display

        display(self.widget)


def _as_image(name: str, value, min_side: int = 1) -> "np.ndarray":
    """A (1, H, W) float32 copy of a (H, W) or (1, H, W) array; ValueError otherwise."""
    arr = np.asarray(value.detach().cpu() if hasattr(value, "detach") else value, dtype=np.float32)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[0] != 1 or min(arr.shape[1:]) < min_side:
        raise ValueError(f"obs[{name!r}] must be an (H, W) or (1, H, W) image; got shape {arr.shape}")
    return arr


class QMapViewer:
    """Look inside a trained (or untrained) ASR agent at one state.

    Left: the ``Q_xy`` value map (pick map when the gripper is empty, place map when holding;
    the toggle shows the other) drawn over the heightmap, with the chosen pixel (red cross) and
    the map's best pixel (white circle). Right: the ``Q_theta`` values of the patch around the
    chosen pixel, one bar per gripper angle ``i * 180 / R`` degrees, the best one highlighted:
    what the greedy agent would do at that pixel. Choose the pixel with the row/column sliders
    (an ``Image`` widget cannot report clicks without extra packages), or press "best pixel".

    ``q_xy``, ``q_theta``: the networks of ``networks.build_q_networks`` (any mode; they are
    only called under ``torch.no_grad``). ``obs``: an observation of the block world (a dict
    with ``heightmap`` (1, H, W), ``in_hand`` (1, h, h), ``holding`` 0/1; numpy or torch).
    ``goal``: the goal vector ``[one-hot state, one-hot goal]`` (2 * n_classes,) for
    goal-conditioned networks, else None. ``patch_size`` defaults to ``q_theta.patch_size``.

    ``display(viewer)`` or put ``viewer.widget`` in a layout; ``viewer.select(row, col)`` does
    from code what the sliders do. Like the player, it holds no state worth saving.
    """

    def __init__(self, q_xy, q_theta, obs, goal=None, patch_size: int | None = None):
        import ipywidgets as w
        import torch

        if not isinstance(obs, dict) or not {"heightmap", "in_hand"} <= set(obs):
            raise ValueError("obs must be a dict with 'heightmap', 'in_hand' (and 'holding'), "
                             f"as env.reset() returns; got {type(obs).__name__}")
        holding = int(obs.get("holding", 0))
        if holding not in (0, 1):
            raise ValueError(f"obs['holding'] must be 0 or 1; got {obs.get('holding')!r}")
        self.patch_size = patch_size if patch_size is not None else getattr(q_theta, "patch_size", None)
        if isinstance(self.patch_size, bool) or not isinstance(self.patch_size, int) or self.patch_size < 1:
            raise ValueError(f"patch_size={self.patch_size!r}: pass patch_size= (the Q_theta patch side in "
                             "pixels, e.g. preset.patch_size)")
        self.q_xy, self.q_theta = q_xy, q_theta
        self.heightmap = _as_image("heightmap", obs["heightmap"])
        self.in_hand = _as_image("in_hand", obs["in_hand"])
        self.holding = holding
        params = next(iter(q_xy.parameters()), None)
        self._device = params.device if params is not None else torch.device("cpu")
        if goal is not None:
            goal = torch.as_tensor(np.asarray(goal.detach().cpu() if hasattr(goal, "detach") else goal,
                                              dtype=np.float32)).reshape(1, -1)
        self.goal = goal
        self._hm = torch.from_numpy(self.heightmap)[None].to(self._device)
        self._ih = torch.from_numpy(self.in_hand)[None].to(self._device)
        self._goal = None if goal is None else goal.to(self._device)
        with torch.no_grad():
            maps, self._features = q_xy(self._hm, self._ih, self._goal)
        #: (2, H, W): the pick (0) and place (1) value maps of Q_xy at this state
        self.q_maps = maps[0].float().cpu().numpy()
        _, H, W = self.heightmap.shape
        if self.q_maps.shape != (2, H, W):
            raise ValueError(f"q_xy returned maps of shape {self.q_maps.shape[1:]}, expected (2, {H}, {W})")
        self.q_theta_values = np.zeros(0, dtype=np.float32)  #: (R,) Q_theta at the chosen pixel

        self.map_choice = w.ToggleButtons(options=[("pick map", 0), ("place map", 1)], value=holding,
                                          description="Q_xy")
        best = self.best_pixel()
        self.row = w.IntSlider(value=int(best[0]), min=0, max=H - 1, description="row")
        self.col = w.IntSlider(value=int(best[1]), min=0, max=W - 1, description="col")
        self.best_button = w.Button(description="best pixel", tooltip="the argmax of the shown Q_xy map")
        self.image = w.Image(format="png")
        self.status = w.HTML()
        self._quiet = False
        for control in (self.row, self.col, self.map_choice):
            control.observe(self._on_change, names="value")
        self.best_button.on_click(lambda _: self.select(*self.best_pixel()))
        self.widget = w.VBox([self.image, w.HBox([self.map_choice, self.best_button]),
                              w.HBox([self.row, self.col]), self.status])
        self.update()

    @property
    def pixel(self) -> tuple[int, int]:
        """The chosen (row, col)."""
        return int(self.row.value), int(self.col.value)

    @property
    def q_map(self) -> np.ndarray:
        """(H, W): the Q_xy map being shown (pick or place)."""
        return self.q_maps[self.map_choice.value]

    def best_pixel(self) -> tuple[int, int]:
        """(row, col) of the largest value of the shown map: the greedy agent's pixel."""
        flat = int(np.argmax(self.q_map))
        return divmod(flat, self.q_maps.shape[-1])

    @property
    def best_rotation(self) -> int:
        """Index of the largest Q_theta value at the chosen pixel (angle index * 180 / R deg)."""
        return int(np.argmax(self.q_theta_values))

    def select(self, row: int, col: int) -> None:
        """Choose a pixel (as the sliders do) and redraw once."""
        _, H, W = self.heightmap.shape
        if not (0 <= int(row) < H and 0 <= int(col) < W):
            raise ValueError(f"pixel ({row}, {col}) is outside the {H} x {W} heightmap")
        self._quiet = True
        try:
            self.row.value, self.col.value = int(row), int(col)
        finally:
            self._quiet = False
        self.update()

    def _on_change(self, _change) -> None:
        if not self._quiet:
            self.update()

    def update(self) -> None:
        """Run Q_theta on the patch around the chosen pixel and redraw."""
        import torch

        from leo_tutorial.networks.symmetry import crop_patch

        pixel = torch.tensor([self.pixel], dtype=torch.long, device=self._device)
        with torch.no_grad():
            patch = crop_patch(self._hm, pixel, self.patch_size)
            values = self.q_theta(patch, self._ih, self._features, self._goal)
        self.q_theta_values = values[0].float().cpu().numpy()
        self.image.value = self._png()
        r, c = self.pixel
        n_rot = len(self.q_theta_values)
        self.status.value = (f"Q_xy({r}, {c}) = {self.q_map[r, c]:.4f} &nbsp; best rotation "
                             f"{self.best_rotation} ({self.best_rotation * 180 / n_rot:.1f}°), "
                             f"Q_theta = {self.q_theta_values[self.best_rotation]:.4f}")

    def figure(self) -> Figure:
        """The picture the widget shows, as a matplotlib Figure (the caller closes or shows it):
        a static copy for pages and headless runs, where a widget does not render."""
        import matplotlib.pyplot as plt

        from leo_tutorial.plots import HEIGHT_CMAP

        fig, (ax_map, ax_rot) = plt.subplots(1, 2, figsize=(7.6, 3.3), gridspec_kw={"width_ratios": [1.15, 1]})
        ax_map.imshow(self.heightmap[0], cmap="gray", vmin=0.0, vmax=max(float(self.heightmap.max()), 1e-6))
        shown = ax_map.imshow(self.q_map, cmap="magma", alpha=0.65)
        fig.colorbar(shown, ax=ax_map, fraction=0.046, pad=0.03)
        br, bc = self.best_pixel()
        ax_map.plot(bc, br, "o", mfc="none", mec="white", ms=10, mew=1.5)
        ax_map.plot(self.pixel[1], self.pixel[0], "r+", ms=12, mew=2)
        ax_map.set_xticks([]), ax_map.set_yticks([])
        ax_map.set_title(f"Q_xy {'place' if self.map_choice.value else 'pick'} map over the heightmap", fontsize=9)
        n_rot = len(self.q_theta_values)
        angles = np.arange(n_rot) * 180.0 / n_rot
        colors = [plt.get_cmap(HEIGHT_CMAP)(0.35)] * n_rot
        colors[self.best_rotation] = "crimson"
        # Bars rise from just below the smallest value, so the best angle is the tallest bar
        # whatever the sign of the values.
        low, high = float(self.q_theta_values.min()), float(self.q_theta_values.max())
        base = low - 0.1 * max(high - low, 1e-6)
        ax_rot.bar(angles, self.q_theta_values - base, bottom=base, width=0.8 * 180.0 / n_rot, color=colors)
        ax_rot.set_xlabel("gripper angle (degrees)", fontsize=8)
        ax_rot.set_ylabel("Q_theta", fontsize=8)
        ax_rot.set_xticks(angles[:: max(1, n_rot // 4)])
        ax_rot.tick_params(labelsize=7)
        ax_rot.set_title(f"Q_theta at pixel {self.pixel}", fontsize=9)
        ax_rot.grid(alpha=0.3, axis="y")
        fig.tight_layout()
        return fig

    def _png(self) -> bytes:
        import matplotlib.pyplot as plt

        fig = self.figure()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=80)
        plt.close(fig)
        return buf.getvalue()

    def _ipython_display_(self):
        from IPython.display import display

        display(self.widget)
