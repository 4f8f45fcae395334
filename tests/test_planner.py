"""The deconstruction expert: reversal, labels, determinism, replay, datasets."""
import json
import subprocess
import sys

import numpy as np
import pytest

from leo_tutorial import planner
from leo_tutorial.env import TASK_NAMES, get_task


def test_reverse_episode_flips_order_and_labels():
    obs = [{"heightmap": np.full((1, 2, 2), i, np.float32), "in_hand": np.zeros((1, 1, 1), np.float32),
            "holding": i % 2} for i in range(5)]
    acts = [(i, i, i) for i in range(4)]
    ep = planner.reverse_episode(obs, acts, start_poses=["p"])
    assert ep["heightmaps"][:, 0, 0, 0].tolist() == [4, 3, 2, 1, 0]
    assert ep["abstract_states"].tolist() == [4, 3, 2, 1, 0]
    assert ep["actions"][:, 0].tolist() == [3, 2, 1, 0]
    assert ep["rewards"].tolist() == [0, 0, 0, 1]
    with pytest.raises(ValueError, match="len"):
        planner.reverse_episode(obs[:3], acts, [])


@pytest.mark.parametrize("task", TASK_NAMES)
def test_expert_episode_shape_and_labels(task):
    (ep,) = planner.generate(task, 1, seed=3, progress=False, heightmap_size=64, in_hand_size=12)
    T = get_task(task).optimal_steps
    assert len(ep) == T and ep.heightmaps.shape == (T + 1, 1, 64, 64)
    assert ep.abstract_states.tolist() == list(range(T, -1, -1))
    assert ep.holding.tolist() == [k % 2 for k in range(T + 1)]  # pick, place, pick, ...
    assert all(ep.in_hands[k].max() > 0.01 for k in range(1, T + 1, 2))  # something in hand
    assert all(ep.in_hands[k].max() == 0 for k in range(0, T + 1, 2))


def test_same_seed_same_episodes():
    a = planner.generate("HB2", 2, seed=5, progress=False, heightmap_size=48, in_hand_size=10)
    b = planner.generate("HB2", 2, seed=5, progress=False, heightmap_size=48, in_hand_size=10)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.heightmaps, y.heightmaps)
        np.testing.assert_array_equal(x.actions, y.actions)


@pytest.mark.parametrize("task", TASK_NAMES)
def test_replay_of_reversed_episodes_succeeds(task):
    res = planner.verify(task, episodes=6, seed=11, progress=False)
    assert res["replay_success"] >= 5 / 6, res
    assert res["label_agreement"] >= 0.95, res


def test_save_load_round_trip(tmp_path):
    eps = planner.generate("HB1", 3, seed=0, progress=False, heightmap_size=32, in_hand_size=8)
    path = planner.save_episodes(eps, tmp_path / "d.npz")
    back = planner.load_episodes(path)
    assert len(back) == 3
    np.testing.assert_allclose(back[1].heightmaps, eps[1].heightmaps, atol=1e-4)
    np.testing.assert_array_equal(back[2].actions, eps[2].actions)
    np.testing.assert_allclose(np.array(back[0].start_poses[0][0]), np.array(eps[0].start_poses[0][0]))


def test_class_samples_balanced():
    eps = planner.generate("HB2", 4, seed=0, progress=False, heightmap_size=32, in_hand_size=8)
    data = planner.class_samples(eps, 3)
    assert np.bincount(data["labels"]).tolist() == [3] * 5
    with pytest.raises(ValueError, match="samples per class"):
        planner.class_samples(eps, 10)


def test_cli_expert_writes_dataset_and_verifies(tmp_path):
    out = tmp_path / "hb2.npz"
    cmd = [sys.executable, "-m", "leo_tutorial.cli", "expert", "--task", "HB2", "--episodes", "2",
           "--samples-per-class", "3", "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    assert out.exists() and (tmp_path / "hb2_classes.npz").exists() and info["samples_per_class"] == 3
    res = subprocess.run([sys.executable, "-m", "leo_tutorial.cli", "expert", "--verify", "--task", "HB2",
                          "--episodes", "3"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    assert set(report) >= {"replay_success", "label_agreement"}


def test_bad_episode_count():
    with pytest.raises(ValueError, match="episodes"):
        planner.generate("HB1", 0)
