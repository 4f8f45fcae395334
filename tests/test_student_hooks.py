"""The library runs students' functions where a notebook hands them in (notebooks 06 and 08):
SDQfD's update with the student's margin loss, the h-DQN top level with the student's reward and
Q-learning step. A right function gives the library's result; a wrong one changes what is learned,
and a function of the wrong kind is refused with a message that names it."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from leo_tutorial.agent import TabularTopLevel, top_reward
from leo_tutorial.agent.losses import strict_margin_loss


@pytest.fixture(scope="module")
def expert_episodes():
    from leo_tutorial import planner

    return planner.generate("HB1", 1, seed=0, progress=False, heightmap_size=32, in_hand_size=8)


def _q_step(q, state, goal, reward, next_state, episode_over, lr=0.1, gamma=0.95):
    q = np.array(q, dtype=np.float64)
    target = reward + (0.0 if episode_over else gamma * q[next_state].max())
    q[state, goal] += lr * (target - q[state, goal])
    return q


def _transitions(n, k, seed):
    rng = np.random.default_rng(seed)
    return [(int(s), int(g), float(ns == 0), bool(rng.random() < 0.5), int(ns), bool(rng.random() < 0.1))
            for s, g, ns in rng.integers(0, n, (k, 3))]


def test_top_level_learns_with_the_students_functions():
    for scheme in ("original", "modified"):
        library, student = TabularTopLevel(7, scheme), TabularTopLevel(7, scheme, reward_fn=top_reward,
                                                                       update_fn=_q_step)
        for t in _transitions(7, 300, 1):
            assert library.learn(*t) == pytest.approx(student.learn(*t))
        assert np.allclose(library.q, student.q)
    wrong = TabularTopLevel(7, "modified", reward_fn=lambda r, achieved, scheme: float(r))  # ignores the goal
    for t in _transitions(7, 300, 1):
        wrong.learn(*t)
    assert not np.allclose(wrong.q, library.q)
    with pytest.raises(TypeError, match="reward_fn returned None"):
        TabularTopLevel(7, reward_fn=lambda *a: None).learn(1, 0, 0.0, True, 0, False)
    with pytest.raises(TypeError, match=r"update_fn should return the updated table.*shape \(7, 7\)"):
        TabularTopLevel(7, update_fn=lambda q, *a: None).learn(1, 0, 0.0, True, 0, False)
    with pytest.raises(TypeError, match="update_fn=3"):
        TabularTopLevel(7, update_fn=3)
    table = TabularTopLevel(3, update_fn=lambda q, *a: q + 1)  # in place on the input? the table is a copy
    table.learn(0, 0, 0.0, False, 1, False)
    assert np.allclose(table.q, 1.0)


def test_sdqfd_update_trains_with_the_students_margin_loss(expert_episodes):
    import dataclasses

    from leo_tutorial.agent import ReplayBuffer, make_agent
    from leo_tutorial.agent.asr import ASRAgent
    from leo_tutorial.networks import get_preset

    tiny = dataclasses.replace(get_preset("cpu"), name="tiny", heightmap_size=32, patch_size=8, in_hand_size=8)
    buffer = ReplayBuffer(32, 8)
    buffer.add_expert(make_agent("sdqfd", "HB1", tiny, demos=1).expert_transitions(expert_episodes))
    batch = buffer.expert.take(np.arange(6))

    def make(fn=None):
        torch.manual_seed(0)
        return ASRAgent(tiny, 7, goal_conditioned=False, margin_weight=0.1, margin_loss_fn=fn)

    calls = []

    def mine(q_values, expert_index, margin):
        calls.append(tuple(q_values.shape))
        return strict_margin_loss(q_values, expert_index, margin)

    a, b = make().update(batch), make(mine).update(batch)
    assert a == pytest.approx(b) and len(calls) == 2  # Q_xy's map and Q_theta, on the expert rows
    assert calls[0] == (6, 32 * 32) and calls[1] == (6, tiny.n_rotations)
    doubled = make(lambda q, e, m: 2 * strict_margin_loss(q, e, m))
    assert doubled.update(batch)["margin_loss"] == pytest.approx(2 * a["margin_loss"], rel=1e-4)
    with pytest.raises(TypeError, match="scalar float torch tensor.*returned float"):
        make(lambda q, e, m: float(strict_margin_loss(q, e, m))).update(batch)
    with pytest.raises(ValueError, match="detached"):
        make(lambda q, e, m: strict_margin_loss(q, e, m).detach()).update(batch)
    with pytest.raises(TypeError, match="margin_loss_fn='x'"):
        make("x")


@pytest.mark.slow
def test_train_hands_the_top_level_the_students_functions(tmp_path):
    """train(config, top_reward_fn=, top_update_fn=) runs an h-SDQfD whose top level learns with them
    (the same run as the library's when they are right); a non-hierarchical agent refuses them."""
    from leo_tutorial.agent import TabularTopLevel  # noqa: F401
    from leo_tutorial.training import TrainConfig, load_agent, train

    tiny = dict(heightmap_size=32, patch_size=8, in_hand_size=8, n_envs=2, max_steps=4, demos=1, updates=4,
                pretrain_updates=2, eval_every=2, eval_episodes=1, checkpoint_every=4, target_update=2, threads=1,
                progress=False)
    tables = {}
    for name, fns in {"library": {}, "student": dict(top_reward_fn=top_reward, top_update_fn=_q_step),
                      "wrong": dict(top_update_fn=lambda q, *a: np.full_like(q, 0.5))}.items():
        config = TrainConfig(task="HB1", agent="hsdqfd", preset="cpu", seed=0, out=str(tmp_path / name), **tiny)
        train(config, **fns)
        tables[name] = load_agent(tmp_path / name)[0].top.q
    assert np.allclose(tables["library"], tables["student"])
    assert np.allclose(tables["wrong"], 0.5)
    with pytest.raises(ValueError, match="has none"):
        train(TrainConfig(task="HB1", agent="sdqfd", preset="cpu", seed=0, out=str(tmp_path / "x"), **tiny),
              top_update_fn=_q_step)


def test_the_camera_converts_with_the_students_functions_inside_the_block():
    """Notebook 01: an expert episode replayed through the student's conversions builds the house when
    they are right and not when x and y are swapped; the camera's own are back after the block."""
    from leo_tutorial import planner
    from leo_tutorial.env import make_env

    def pixel_to_world(row, col, size=128, workspace_size=0.3, center=(0.5, 0.0)):
        pixel = workspace_size / size
        return (center[0] - workspace_size / 2 + (row + 0.5) * pixel,
                center[1] - workspace_size / 2 + (col + 0.5) * pixel)

    def world_to_pixel(x, y, size=128, workspace_size=0.3, center=(0.5, 0.0)):
        pixel = workspace_size / size
        return (int(np.floor((x - center[0] + workspace_size / 2) / pixel)),
                int(np.floor((y - center[1] + workspace_size / 2) / pixel)))

    env = make_env("HB1")
    demo = planner.generate("HB1", 1, seed=3, progress=False)[0]
    own = env.camera.pixel_to_world(10, 20)
    with env.camera.conversions(pixel_to_world, world_to_pixel):
        assert env.camera.pixel_to_world(10, 20) == pytest.approx(own)
        assert planner.replay(env, demo)["success"]
    with env.camera.conversions(lambda r, c, **k: pixel_to_world(c, r, **k), world_to_pixel):
        assert not planner.replay(env, demo)["success"]
    with pytest.raises(TypeError, match="your world_to_pixel returned 3"):
        with env.camera.conversions(world_to_pixel=lambda x, y, **k: 3):
            planner.replay(env, demo)
    assert env.camera.pixel_to_world(10, 20) == own and planner.replay(env, demo)["success"]
    with pytest.raises(TypeError, match="pixel_to_world=1"):
        env.camera.conversions(pixel_to_world=1)
    env.close()


def test_the_abstractor_trains_with_the_students_group_pool(tmp_path):
    """Notebook 04: train_abstractor(pool_fn=...) pools the heightmap encoder with the given function:
    the library's own gives the same model, one that keeps the wrong channels a different one, and a
    result of the wrong shape is refused with a message that names it."""
    from leo_tutorial import abstractor, planner

    from leo_tutorial.networks import get_preset

    preset = get_preset("cpu")
    data = abstractor.class_dataset("HB1", 6, 0, preset.heightmap_size, preset.in_hand_size, cache_dir=tmp_path,
                                    progress=False)
    kwargs = dict(steps=4, seed=0, progress=False, data=data, eval_every=2)
    del planner

    def mine(x, n_fields):
        b, _, h, w = x.shape
        return x.reshape(b, n_fields, 8, h, w).amax(dim=2)

    runs = {}
    for name, fn in (("library", None), ("student", mine), ("first channel", lambda x, n: x[:, ::8])):
        model, report = abstractor.train_abstractor("HB1", invariant=True, pool_fn=fn, **kwargs)
        runs[name] = report["history"][-1]["train_loss"]
        assert model.heightmap_encoder.pool_fn is fn
    assert runs["library"] == pytest.approx(runs["student"])
    assert runs["first channel"] != pytest.approx(runs["library"])
    with pytest.raises(TypeError, match=r"your group_pool\) should return a tensor of shape"):
        abstractor.train_abstractor("HB1", invariant=True, pool_fn=lambda x, n: x, **kwargs)
    with pytest.raises(TypeError, match="pool_fn=5"):
        abstractor.train_abstractor("HB1", pool_fn=5, **kwargs)
