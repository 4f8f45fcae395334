"""The Q-map viewer widget, headless: small random ``cpu`` nets, a random state. It must show
the greedy agent's choice, follow the chosen pixel, refuse bad input, display in a real kernel,
and leave nothing of itself in a saved notebook."""
import sys
from pathlib import Path

import nbformat
import numpy as np
import pytest
import torch
from nbclient import NotebookClient

from leo_tutorial.networks import PICK, PLACE, build_q_networks, crop_patch, get_preset, greedy_action
from leo_tutorial.widgets import QMapViewer

ROOT = Path(__file__).resolve().parents[1]
N_CLASSES = 5


def _goal(state=3, goal=2):
    vec = np.zeros(2 * N_CLASSES, dtype=np.float32)
    vec[state], vec[N_CLASSES + goal] = 1.0, 1.0
    return vec


@pytest.fixture(scope="module")
def nets():
    torch.manual_seed(0)
    return build_q_networks(get_preset("cpu"), n_classes=N_CLASSES)


@pytest.fixture(scope="module")
def obs():
    rng = np.random.default_rng(0)
    preset = get_preset("cpu")
    return {"heightmap": rng.uniform(0, 0.05, (1, preset.heightmap_size, preset.heightmap_size)).astype(np.float32),
            "in_hand": rng.uniform(0, 0.03, (1, preset.in_hand_size, preset.in_hand_size)).astype(np.float32),
            "holding": 1}


def _tensors(obs, goal):
    return (torch.from_numpy(obs["heightmap"])[None], torch.from_numpy(obs["in_hand"])[None],
            torch.tensor([obs["holding"]]), torch.from_numpy(goal)[None])


def test_starts_at_the_greedy_action(nets, obs):
    q_xy, q_theta = nets
    viewer = QMapViewer(q_xy, q_theta, obs, goal=_goal())
    row, col, rot = greedy_action(q_xy, q_theta, *_tensors(obs, _goal()))
    assert viewer.map_choice.value == PLACE  # holding: the place map
    assert viewer.pixel == (int(row), int(col)) == viewer.best_pixel()
    assert viewer.best_rotation == int(rot)
    assert viewer.q_theta_values.shape == (get_preset("cpu").n_rotations,)
    assert bytes(viewer.image.value).startswith(b"\x89PNG")
    assert f"best rotation {int(rot)}" in viewer.status.value


def test_choosing_a_pixel_updates_values_and_picture(nets, obs):
    q_xy, q_theta = nets
    goal = _goal()
    viewer = QMapViewer(q_xy, q_theta, obs, goal=goal)
    before_png, before_values = bytes(viewer.image.value), viewer.q_theta_values.copy()
    viewer.select(3, 60)
    assert viewer.pixel == (3, 60)
    assert bytes(viewer.image.value) != before_png
    assert not np.allclose(viewer.q_theta_values, before_values)
    # The values are Q_theta's on the patch around the chosen pixel.
    hm, ih, _, g = _tensors(obs, goal)
    with torch.no_grad():
        _, features = q_xy(hm, ih, g)
        patch = crop_patch(hm, torch.tensor([[3, 60]]), get_preset("cpu").patch_size)
        expected = q_theta(patch, ih, features, g)[0].numpy()
    np.testing.assert_allclose(viewer.q_theta_values, expected, rtol=1e-5, atol=1e-6)
    # A slider does the same as select().
    viewer.col.value = 10
    assert viewer.pixel == (3, 10) and "(3, 10)" in viewer.status.value
    # The toggle shows the other map; "best pixel" goes to its argmax.
    viewer.map_choice.value = PICK
    np.testing.assert_array_equal(viewer.q_map, viewer.q_maps[PICK])
    viewer.best_button.click()
    flat = int(np.argmax(viewer.q_maps[PICK]))
    assert viewer.pixel == divmod(flat, viewer.q_maps.shape[-1])


def test_plain_nets_without_goal_and_torch_input(obs):
    q_xy, q_theta = build_q_networks("cpu", n_classes=N_CLASSES, goal_conditioned=False, equivariant=False)
    torch_obs = {"heightmap": torch.from_numpy(obs["heightmap"][0]), "in_hand": torch.from_numpy(obs["in_hand"]),
                 "holding": 0}
    viewer = QMapViewer(q_xy, q_theta, torch_obs)
    assert viewer.map_choice.value == PICK and viewer.q_maps.shape == (2, 64, 64)


def test_bad_input_is_a_clear_value_error(nets, obs):
    q_xy, q_theta = nets
    viewer = QMapViewer(q_xy, q_theta, obs, goal=_goal())
    with pytest.raises(ValueError, match="outside the 64 x 64"):
        viewer.select(64, 0)
    with pytest.raises(ValueError, match="must be a dict"):
        QMapViewer(q_xy, q_theta, obs["heightmap"], goal=_goal())
    with pytest.raises(ValueError, match="holding"):
        QMapViewer(q_xy, q_theta, {**obs, "holding": 2}, goal=_goal())
    with pytest.raises(ValueError, match="heightmap"):
        QMapViewer(q_xy, q_theta, {**obs, "heightmap": obs["heightmap"][None]}, goal=_goal())
    with pytest.raises(ValueError, match="goal_conditioned=True: pass goal"):
        QMapViewer(q_xy, q_theta, obs)
    with pytest.raises(ValueError, match="goal must have shape"):
        QMapViewer(q_xy, q_theta, obs, goal=np.zeros(3))
    with pytest.raises(ValueError, match="patch_size"):
        QMapViewer(q_xy, q_theta, obs, goal=_goal(), patch_size=0)


def test_displays_in_a_kernel_and_saves_without_widget_state(tmp_path):
    """In a real kernel the viewer displays as a widget; the notebook as the course saves it
    (``book/lessons.py``'s ``strip_widgets``) keeps its picture and no widget state."""
    sys.path.insert(0, str(ROOT / "book"))
    import lessons

    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(
        "import numpy as np\n"
        "from leo_tutorial.networks import build_q_networks\n"
        "from leo_tutorial.widgets import QMapViewer\n"
        "q_xy, q_theta = build_q_networks('cpu', n_classes=5, goal_conditioned=False)\n"
        "obs = {'heightmap': np.random.rand(1, 64, 64) * 0.05, 'in_hand': np.zeros((1, 12, 12)), 'holding': 0}\n"
        "viewer = QMapViewer(q_xy, q_theta, obs)\n"
        "viewer.select(5, 7)\n"
        "viewer")])
    NotebookClient(nb, timeout=300, kernel_name="python3", store_widget_state=True,
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    (out,) = nb.cells[0].outputs
    assert lessons.WIDGET_MIME in out["data"], out
    assert "widgets" in nb.metadata  # nbclient keeps the state ...
    lessons.strip_widgets(nb)
    assert "widgets" not in nb.metadata  # ... the course's saved copy does not
    kinds = [list(o["data"]) for o in nb.cells[0].outputs]
    assert any("image/png" in k for k in kinds) and not any(lessons.WIDGET_MIME in k for k in kinds)
    path = tmp_path / "saved.ipynb"
    nbformat.write(nb, path)
    assert "widget-state" not in path.read_text()


def test_player_button_is_named_for_its_action_and_the_picture_has_a_height_scale():
    """The block-world player: "pick" while the gripper is empty, "place" while it holds a
    block; its picture shows the heightmap (with its colour bar) and the in-hand image."""
    import io

    from PIL import Image

    from leo_tutorial.env import make_env
    from leo_tutorial.widgets import BlockWorldPlayer

    env = make_env("HB1")
    try:
        player = BlockWorldPlayer(env, seed=1)
        assert player.button.description == "pick" and "picks" in player.button.tooltip
        assert "hand empty" in player.status.value
        assert Image.open(io.BytesIO(bytes(player.image.value))).size[0] > 400  # heightmap, bar, in-hand
        raw = env.unwrapped
        cube = raw.scene.object_states()[0]
        player.row.value, player.col.value = map(int, raw.camera.world_to_pixel(*cube.position[:2]))
        player.rot.value = int(raw.angle_to_rotation(cube.yaw % (np.pi / 2)))
        player.button.click()
        assert player.obs["holding"] == 1, player.status.value
        assert player.button.description == "place" and "places" in player.button.tooltip
        assert "grasped" in player.status.value
        other = raw.scene.object_states()[0]
        player.row.value, player.col.value = map(int, raw.camera.world_to_pixel(*other.position[:2]))
        player.button.click()
        assert player.obs["holding"] == 0 and player.button.description == "pick"
        assert "placed" in player.status.value
        player.reset(seed=1)
        assert player.button.description == "pick" and "new episode" in player.status.value
    finally:
        env.close()
