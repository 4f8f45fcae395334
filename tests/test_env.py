"""The block world: spaces, heights, seeding, physics outcomes, bad input."""
import math

import gymnasium as gym
import numpy as np
import pytest

import leo_tutorial  # noqa: F401  (registers the ids)
from leo_tutorial.env import TASK_NAMES, make_env
from leo_tutorial.env.scene import quaternion_from_yaw
from leo_tutorial.env.tasks import HALF_EXTENTS, get_task

CENTER = (0.5, 0.0)


def _ground(kind, x, y, yaw=0.0):
    return ((x, y, HALF_EXTENTS[kind][2] + 1e-4), quaternion_from_yaw(yaw))


def _far_poses(task, skip=()):
    """Ground poses spread on a grid, far apart, for every object of a task."""
    spots = [(0.42, -0.09), (0.42, 0.0), (0.42, 0.09), (0.58, -0.09), (0.58, 0.0), (0.58, 0.09)]
    return [_ground(k, *spots[i]) for i, k in enumerate(get_task(task).objects)]


@pytest.fixture(scope="module")
def hb4():
    env = make_env("HB4")
    yield env
    env.close()


@pytest.mark.parametrize("task", TASK_NAMES)
def test_registered_and_spaces(task):
    env = gym.make(f"leo_tutorial/{task}-v0", heightmap_size=64, in_hand_size=12)
    obs, info = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    assert obs["heightmap"].shape == (1, 64, 64) and obs["heightmap"].dtype == np.float32
    assert obs["in_hand"].shape == (1, 12, 12)
    assert info["abstract_state"] == get_task(task).optimal_steps
    assert not info["success"]
    assert tuple(env.action_space.nvec) == (64, 64, 16)
    env.close()


def test_gymnasium_env_checker():
    from gymnasium.utils.env_checker import check_env

    env = make_env("HB2", heightmap_size=32, in_hand_size=8)
    check_env(env, skip_render_check=True)
    env.close()


def test_heightmap_matches_object_heights(hb4):
    poses = _far_poses("HB4")
    poses[1] = ((0.42, -0.09, 0.045 + 1e-4), quaternion_from_yaw(0.0))  # cube 1 on cube 0
    obs, info = hb4.reset(options={"poses": poses})
    hm = obs["heightmap"][0]
    r, c = hb4.camera.world_to_pixel(0.42, -0.09)
    assert hm[r, c] == pytest.approx(0.06, abs=1e-3)  # two cubes
    r, c = hb4.camera.world_to_pixel(0.42, 0.09)
    assert hm[r, c] == pytest.approx(0.03, abs=1e-3)  # one cube
    r, c = hb4.camera.world_to_pixel(0.58, 0.0)  # brick, 0.03 high
    assert hm[r, c] == pytest.approx(0.03, abs=1e-3)
    r, c = hb4.camera.world_to_pixel(0.58, 0.09)  # roof ridge, 0.025 high
    assert hm[r, c] == pytest.approx(0.025, abs=1.5e-3)
    assert hm[2, 2] == pytest.approx(0.0, abs=1e-4)  # bare table
    # a cube covers 0.03 / (0.3 / 128) = 12.8 pixels per side
    assert 12 * 12 <= (hm > 0.045).sum() <= 14 * 14


def test_pixel_world_round_trip(hb4):
    for row, col in [(0, 0), (127, 127), (64, 3), (5, 100)]:
        x, y = hb4.camera.pixel_to_world(row, col)
        assert hb4.camera.world_to_pixel(x, y) == (row, col)
    x, y = hb4.camera.pixel_to_world(0, 0)
    assert x == pytest.approx(0.35 + 0.3 / 256) and y == pytest.approx(-0.15 + 0.3 / 256)


def test_same_seed_same_episode():
    a, b = make_env("HB1"), make_env("HB1")
    oa, ia = a.reset(seed=7)
    ob, ib = b.reset(seed=7)
    np.testing.assert_array_equal(oa["heightmap"], ob["heightmap"])
    rng = np.random.default_rng(0)
    for _ in range(6):
        act = rng.integers([0, 0, 0], [128, 128, 16])
        ra, rb = a.step(act), b.step(act)
        np.testing.assert_array_equal(ra[0]["heightmap"], rb[0]["heightmap"])
        assert ra[1:] == rb[1:]
    oc, _ = a.reset(seed=8)
    assert not np.array_equal(oc["heightmap"], oa["heightmap"])
    a.close(), b.close()


def test_pick_and_place_cube_stacks(hb4):
    obs, info = hb4.reset(options={"poses": _far_poses("HB4")})
    r, c = hb4.camera.world_to_pixel(0.42, -0.09)
    obs, reward, term, trunc, info = hb4.step(np.array([r, c, 0]))
    assert info["grasped"] and obs["holding"] == 1 and obs["in_hand"].max() == pytest.approx(0.03, abs=1e-3)
    r, c = hb4.camera.world_to_pixel(0.42, 0.0)
    obs, reward, term, trunc, info = hb4.step(np.array([r, c, 0]))
    assert obs["holding"] == 0 and obs["in_hand"].max() == 0.0
    assert obs["heightmap"][0, r, c] == pytest.approx(0.06, abs=1.5e-3)


def test_brick_grasp_angle_decides(hb4):
    """A brick grasped across its narrow side is held; along its 9 cm length it is not."""
    obs, _ = hb4.reset(options={"poses": _far_poses("HB4")})
    r, c = hb4.camera.world_to_pixel(0.58, 0.0)  # brick 4, long axis along x
    _, _, _, _, info = hb4.step(np.array([r, c, 8]))  # jaws along x: 9 cm > 6 cm opening
    assert not info["grasped"]
    _, _, _, _, info = hb4.step(np.array([r, c, 0]))  # jaws along y, across the 3 cm side
    assert info["grasped"] and hb4.scene.held_kind == "brick"


def test_bad_place_topples(hb4):
    hb4.reset(options={"poses": _far_poses("HB4")})
    r, c = hb4.camera.world_to_pixel(0.42, -0.09)
    hb4.step(np.array([r, c, 0]))
    # release 2.4 cm off the centre of another cube: the centre of mass overhangs, it falls
    r, c = hb4.camera.world_to_pixel(0.42 + 0.024, 0.0)
    hb4.step(np.array([r, c, 0]))
    heights = sorted(o.position[2] for o in hb4.scene.object_states() if o.kind == "cube")
    assert heights[-1] < 0.03, "the overhanging cube should have fallen to the table"


def test_roof_tipped_is_invalid():
    env = make_env("HB2")
    poses = _far_poses("HB2")
    tipped = tuple(np.array(__import__("pybullet").getQuaternionFromEuler([math.pi / 2, 0, 0])))
    poses[2] = ((0.58, -0.09, 0.02), tipped)
    _, info = env.reset(options={"poses": poses})
    assert info["invalid"]
    env.close()


def test_truncation_at_max_steps():
    env = make_env("HB2", heightmap_size=32, in_hand_size=8, max_steps=3)
    env.reset(seed=0)
    outs = [env.step(np.array([0, 0, 0])) for _ in range(3)]
    assert [o[3] for o in outs] == [False, False, True]
    env.close()


@pytest.mark.parametrize("kwargs, match", [
    ({"task": "HB9"}, "unknown task"),
    ({"heightmap_size": -4}, "heightmap_size"),
    ({"heightmap_size": 100000}, "heightmap_size"),
    ({"in_hand_size": 0}, "in_hand_size"),
    ({"n_rotations": 0}, "n_rotations"),
    ({"workspace_size": 7.0}, "workspace_size"),
    ({"max_steps": 0}, "max_steps"),
])
def test_bad_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_env(**{"task": "HB1", **kwargs})


def test_bad_config_type():
    with pytest.raises(TypeError, match="heightmap_size"):
        make_env("HB1", heightmap_size=64.5)


@pytest.mark.parametrize("action, match", [
    (np.array([1, 2]), "shape"),
    (np.array([1.0, 2.0, 3.0]), "dtype"),
    (np.array([128, 0, 0]), "row=128"),
    (np.array([0, -1, 0]), "col=-1"),
    (np.array([0, 0, 16]), "rotation=16"),
])
def test_bad_action(hb4, action, match):
    hb4.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        hb4.step(action)


def test_bad_reset_options(hb4):
    with pytest.raises(ValueError, match="poses"):
        hb4.reset(options={"poses": _far_poses("HB4")[:2]})
    with pytest.raises(ValueError, match="unknown reset options"):
        hb4.reset(options={"colour": "red"})


@pytest.mark.parametrize("size", [128, 64])
def test_each_pixel_shows_the_world_at_its_centre(size):
    """A box edge a quarter pixel before a pixel centre covers that pixel; three quarters
    past it does not (catches the rasteriser's half-pixel offset)."""
    import pybullet as pb

    from leo_tutorial.env.camera import HeightmapCamera

    client = pb.connect(pb.DIRECT)
    cam = HeightmapCamera(client, size, 0.3)
    ps, mid, h = cam.pixel_size, size // 2, 0.1
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[h, h, 0.01], physicsClientId=client)
    vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[h, h, 0.01], physicsClientId=client)
    try:
        for frac, covered in [(0.25, 1), (0.75, 0)]:
            body = pb.createMultiBody(0, col, vis, basePosition=[0.5 + frac * ps + h, frac * ps + h, 0.01],
                                      physicsClientId=client)
            hm = cam.render()
            assert int(hm[mid, size - 5] > 0.005) == covered, f"row {mid}, edge {frac} px"
            assert int(hm[size - 5, mid] > 0.005) == covered, f"col {mid}, edge {frac} px"
            pb.removeBody(body, physicsClientId=client)
    finally:
        pb.disconnect(client)
