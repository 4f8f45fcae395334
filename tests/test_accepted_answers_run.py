"""What a check accepts, the system accepts: every right-but-different answer runs through the library's own call.

The right answers of the contract tests' sets (``ANSWERS`` of tests/test_contracts_*.py: the solution and the
answers that are right but return another accepted kind of value -- a list or an int array where the solution
returns a tuple, a NumPy float64 where it returns a float, ...) each go through what the lesson does with them
next: the camera's conversions replaying an expert episode (01), the notebook's plots and comparisons (02),
an environment step (03), the abstractor's training (04), the agent's update (06), the expert's transitions
labelled by LEO's step (07), the tabular top level's learning (08), a validated TrainConfig (09). And what the check refuses
for its type, the camera refuses with the check's words.
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import test_contracts_nb01_03 as nb01_03  # noqa: E402
import test_contracts_nb04_06 as nb04_06  # noqa: E402
import test_contracts_nb07_09 as nb07_09  # noqa: E402
from leo_tutorial import planner  # noqa: E402
from leo_tutorial.env import make_env  # noqa: E402

TINY = {"heightmap": (1, 2, 2, 4, 4), "in_hand": (4, 8, 8), "fc": (32, 32)}  # the abstractor's smallest widths


def _right(key: str) -> list:
    answers = [*nb01_03.ANSWERS, *nb04_06.ANSWERS, *nb07_09.ANSWERS]
    return [pytest.param(a, id=a.name) for a in answers if a.key == key and a.right]


@pytest.fixture(scope="module")
def hb1():
    env = make_env("HB1")
    yield env
    env.close()


@pytest.fixture(scope="module")
def demo():
    return planner.generate("HB1", 1, seed=3, progress=False)[0]


# ------------------------------------------------------------------ 01: the camera converts with the student's functions
@pytest.mark.parametrize("answer", _right(nb01_03.P2W_KEY) + _right(nb01_03.W2P_KEY))
def test_accepted_conversions_drive_the_gripper(answer, hb1, demo):
    p2w, w2p = nb01_03.pixel_to_world, nb01_03.world_to_pixel
    pair = (answer.fn, w2p) if answer.key == nb01_03.P2W_KEY else (p2w, answer.fn)
    with hb1.camera.conversions(*pair):  # notebook 01's cell: the expert's episode through them
        replayed = planner.replay(hb1, demo)
        grid = hb1.camera.pixel_to_world(np.arange(3)[:, None], np.arange(2)[None, :])
        pixel = hb1.camera.world_to_pixel(np.float64(0.42), np.float64(0.07))
    assert replayed["success"] and all(replayed["agree"])
    assert np.allclose(grid[0], hb1.camera.pixel_to_world(np.arange(3)[:, None], np.arange(2)[None, :])[0])
    assert pixel == hb1.camera.world_to_pixel(0.42, 0.07) and all(type(v) is int for v in pixel)


@pytest.mark.parametrize("name", ["numpy ints", "np.floor's floats", "row only"])
def test_the_camera_refuses_what_the_check_refuses_with_its_words(name, hb1):
    wrong, check_words, _ = nb01_03.W2P_WRONG[name]
    with hb1.camera.conversions(world_to_pixel=wrong), pytest.raises(TypeError) as raised:
        hb1.camera.world_to_pixel(0.42, 0.07)
    assert check_words in str(raised.value)
    assert check_words in nb01_03.nb01.check_world_to_pixel(wrong).message


def test_the_camera_takes_the_pairs_the_check_takes():
    """The camera's own copy of the value rule (the environment may not import the checks) decides as the
    checks' rule does, on every kind of pair a conversion may return."""
    import torch

    from leo_tutorial.checks.nb01 import pair_problem
    from leo_tutorial.env.camera import conversion_problem

    values = [3, 3.0, True, np.int64(3), np.int32(3), np.float64(3.0), np.float32(3.0), np.bool_(True),
              np.array(3), torch.tensor(3), torch.tensor(3.0), None, "3"]
    pairs = [(a, b) for a in values for b in values[:8]] + [
        [3, 4], [3.0, 4.0], np.array([3, 4]), np.array([3.0, 4.0]), np.array([3, 4], dtype=np.uint8),
        np.array([True, False]), np.array([[3, 4]]), np.array([3, 4, 5]), (3,), (3, 4, 5), 3, torch.tensor([3, 4])]
    for kind in ("int", "float"):
        for out in pairs:
            mine, theirs = conversion_problem(out, kind), pair_problem(out, kind)
            assert (mine is None) == (theirs is None), (kind, out, mine, theirs)
            if mine and "entry" in theirs:
                assert mine.split(", a Python")[0] == theirs.split(", a Python")[0], (mine, theirs)


# ------------------------------------------------------------------ 02: the lesson's plots and comparisons
@pytest.mark.parametrize("answer", _right(nb01_03.CT_KEY))
def test_accepted_transitions_draw_and_compare_as_the_lesson_does(answer):
    import matplotlib.pyplot as plt

    from leo_tutorial import plots

    env = make_env("HB2")
    try:
        observations, actions, _ = planner.deconstruct(env, np.random.default_rng(0))
    finally:
        env.close()
    transitions = answer.fn({"observations": observations, "actions": actions})
    fig, axes = plt.subplots(1, len(transitions) + 1)
    for ax, t in zip(axes, transitions):  # notebook 02's cell
        verb = "place" if t["state"]["holding"] else "pick"
        plots.show_heightmap(t["state"]["heightmap"], ax=ax, action=t["action"],
                             title=f"s̄ = {t['steps_left']}: {verb}, r = {t['reward']:.0f}")
    plt.close(fig)
    mine = [list(t["action"]) for t in transitions]
    assert mine == [list(a) for a in actions[::-1]]
    assert [t["steps_left"] for t in transitions] + [transitions[-1]["next_steps_left"]] \
        == list(range(len(actions), -1, -1))


# ------------------------------------------------------------------ 03: an environment step, a printed error
@pytest.mark.parametrize("answer", _right(nb01_03.RSA_KEY))
def test_accepted_turned_actions_step_the_environment(answer, hb1):
    obs, _ = hb1.reset(seed=0)
    cube = hb1.scene.object_states()[0]
    pick = (*hb1.camera.world_to_pixel(cube.position[0], cube.position[1]), hb1.angle_to_rotation(cube.yaw % (np.pi / 2)))
    for k in range(4):
        turned_heightmap, turned_pick = answer.fn(obs["heightmap"][0], pick, k, 16)
        hb1.reset(seed=0)
        _, _, _, _, info = hb1.step(np.array(turned_pick))  # notebook 03's cell
        assert np.asarray(turned_heightmap).shape == obs["heightmap"][0].shape
        assert isinstance(info["grasped"], bool)


@pytest.mark.parametrize("answer", _right(nb01_03.EE_KEY))
def test_accepted_errors_print_as_the_lesson_prints_them(answer):
    import torch

    x = torch.rand(1, 1, 8, 8)
    err = answer.fn(lambda t: t, x, lambda t: torch.rot90(t, 1, (-2, -1)), lambda t: torch.rot90(t, 1, (-2, -1)))
    assert f"{err:9.2e}".strip() == "0.00e+00"


# ------------------------------------------------------------------ 04: the abstractor trains with the student's pooling and step
@pytest.fixture(scope="module")
def hb1_data(tmp_path_factory):
    from leo_tutorial import abstractor

    return abstractor.class_dataset("HB1", 3, 0, 64, 12, cache_dir=tmp_path_factory.mktemp("data"), progress=False)


@pytest.mark.parametrize("answer", _right(nb04_06.POOL) + _right(nb04_06.STEP))
def test_accepted_pooling_and_steps_train_the_abstractor(answer, hb1_data):
    from leo_tutorial import abstractor

    pool, step = (answer.fn, nb04_06.supervised_step) if answer.key == nb04_06.POOL \
        else (nb04_06.group_pool, answer.fn)
    _, report = abstractor.train_abstractor("HB1", invariant=True, data=hb1_data, steps=3, seed=0, progress=False,
                                            eval_every=1, widths=TINY, training_step=step, pool_fn=pool)  # 04's cell
    assert all(np.isfinite(h["train_loss"]) for h in report["history"]), report["history"]


# ------------------------------------------------------------------ 06: the agent updates with the student's functions
@pytest.fixture(scope="module")
def agent_and_batch():
    import dataclasses

    from leo_tutorial.agent import ReplayBuffer, make_agent
    from leo_tutorial.networks import get_preset

    tiny = dataclasses.replace(get_preset("cpu"), name="tiny", heightmap_size=32, patch_size=8, in_hand_size=8)
    agent = make_agent("sdqfd", "HB1", tiny, demos=1)
    buffer = ReplayBuffer(32, 8)
    buffer.add_expert(agent.expert_transitions(planner.generate("HB1", 1, seed=0, progress=False, heightmap_size=32,
                                                                in_hand_size=8)))
    return agent, buffer.expert.take(np.arange(6))


@pytest.mark.parametrize("answer", _right(nb04_06.TD) + _right(nb04_06.MARGIN))
def test_accepted_targets_and_margin_losses_train_the_agent(answer, agent_and_batch):
    agent, batch = agent_and_batch
    hook = "td_target_fn" if answer.key == nb04_06.TD else "margin_loss_fn"
    own = getattr(agent.learner, hook)
    setattr(agent.learner, hook, answer.fn)  # notebook 06's cell
    try:
        out = agent.update(batch)
    finally:
        setattr(agent.learner, hook, own)
    assert all(np.isfinite(v) for v in out.values()), out


# ------------------------------------------------------------------ 07: the expert's episodes labelled with the student's step
@pytest.mark.parametrize("answer", _right(nb07_09.LEO_STEP))
def test_accepted_leo_steps_label_the_expert_transitions(answer, demo):
    from leo_tutorial.agent import make_agent

    agent = make_agent("leo-sdqfd", "HB1", "cpu", demos=1)
    yours = agent.expert_transitions([demo], leo_step_fn=answer.fn)  # notebook 07's cell
    library = agent.expert_transitions([demo])
    assert all(np.array_equal(yours[k], library[k]) for k in library)


# ------------------------------------------------------------------ 08: the top level learns with the student's functions
@pytest.mark.parametrize("answer", _right(nb07_09.TOP) + _right(nb07_09.Q))
def test_accepted_rewards_and_updates_teach_the_top_level(answer):
    from leo_tutorial.agent import TabularTopLevel

    reward, update = (answer.fn, nb07_09.q_learning_step) if answer.key == nb07_09.TOP \
        else (nb07_09.top_level_reward, answer.fn)
    top = TabularTopLevel(3, "modified", reward_fn=reward, update_fn=update)  # notebook 08's cell
    library = TabularTopLevel(3, "modified")
    for step in [(2, 1, 0.0, True, 1, False), (1, 0, 1.0, True, 0, True), (2, 0, 0.0, False, 2, False)]:
        assert top.learn(*step) == pytest.approx(library.learn(*step))
    assert np.allclose(top.q, library.q)


# ------------------------------------------------------------------ 09: the configs the check accepts are valid runs
@pytest.mark.parametrize("answer", _right(nb07_09.CONFIG))
def test_accepted_configs_are_valid_runs(answer):
    for config in answer.namespace["configs"]:
        config.validate()
        assert config.updates % config.eval_every == 0 and config.eval_every % config.checkpoint_every == 0
