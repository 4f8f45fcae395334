"""The training protocol's options (the authors' code, ``results/fidelity/README.md``): the
optimiser overrides reaching the agent, the exploration floor and the episode schedule, LEO's
missed-goal rule (terminal, or bootstrapping from the reset observation with LEO's next goal),
old run folders reading with the values they were trained with, and the wrong-pick scenes with
their construction labels.

Tiny configs: 32 x 32 heightmaps, 8 x 8 patches and in-hand images, 4-step episodes."""
import dataclasses
import json

import numpy as np
import pytest
import torch

from leo_tutorial.training import TrainConfig, train
from leo_tutorial.training.checkpoints import load_checkpoint
from leo_tutorial.training.config import LEGACY_DEFAULTS, load_config

TINY = dict(task="HB1", preset="cpu", heightmap_size=32, patch_size=8, in_hand_size=8, n_envs=2, max_steps=4,
            eval_episodes=1, progress=False, threads=1)


def test_optimiser_overrides_reach_the_preset_and_the_agent():
    from leo_tutorial.training.config import agent_from_config

    config = TrainConfig(**TINY, agent="leo-sdqfd", demos=1, abstractor="true", lr=2e-4, weight_decay=1e-5,
                         grad_clamp=1.0, margin_average="batch")
    preset = config.network_preset()
    assert (preset.lr, preset.weight_decay, preset.grad_clamp, preset.margin_average) == (2e-4, 1e-5, 1.0, "batch")
    assert config.learning_rate(0) == 2e-4
    agent = agent_from_config(config)
    assert agent.learner.optimizer.param_groups[0]["weight_decay"] == 1e-5
    assert agent.learner.optimizer.param_groups[0]["lr"] == 2e-4
    # 0 switches the preset's clamp off; None keeps the preset's
    assert dataclasses.replace(config, grad_clamp=0.0).network_preset().grad_clamp is None
    from leo_tutorial.networks import get_preset

    # the defaults are the authors' optimiser; None gives the preset's own values
    base, cpu = TrainConfig(**TINY).network_preset(), get_preset("cpu")
    assert (base.lr, base.weight_decay, base.grad_clamp, base.margin_average) == (cpu.lr, 1e-5, 1.0, "batch")
    plain = TrainConfig(**TINY, weight_decay=None, grad_clamp=None, margin_average=None).network_preset()
    assert (plain.weight_decay, plain.grad_clamp, plain.margin_average) == (
        cpu.weight_decay, cpu.grad_clamp, cpu.margin_average) == (0.0, None, "expert")
    assert TrainConfig().leo_miss == "bootstrap"


@pytest.mark.parametrize("agent, demos, expected", [
    ("leo-sdqfd", None, (0.0, 0.0, None)), ("leo-sdqfd", 5, (0.0, 0.0, None)),
    ("sdqfd", 5, (0.01, 0.01, None)), ("sdqfd", None, (0.0, 0.0, None)), ("sdqfd", 100, (0.0, 0.0, None)),
    ("hsdqfd", 5, (0.01, 0.01, None)), ("dqn", 0, (0.5, 0.01, 3000)), ("leo-dqn", 0, (0.5, 0.01, 3000)),
    ("hdqn", 0, (0.5, 0.01, 3000)),
])
def test_each_agent_explores_as_the_authors(agent, demos, expected):
    from leo_tutorial.training.config import protocol_exploration

    assert protocol_exploration(agent, demos) == expected
    config = TrainConfig(agent=agent, demos=demos, updates=3000)
    start, end, episodes = expected
    assert config.exploration() == (start, end, None, episodes)
    assert config.epsilon(0) == start
    if episodes:  # the floor: 0.01 once 3,000 episodes have ended, and it stays there
        assert config.epsilon(0, episodes=1500) == pytest.approx((start + end) / 2)
        assert config.epsilon(2999, episodes=50_000) == pytest.approx(0.01)
    else:
        assert config.epsilon(2999, episodes=50_000) == start


def test_a_given_schedule_wins_over_the_protocol_and_config_json_spells_it_out(tmp_path):
    given = TrainConfig(agent="leo-dqn", demos=0, epsilon_start=0.3)
    assert given.exploration() == (0.3, 0.01, None, None)  # a schedule of its own decays over updates
    with pytest.raises(ValueError, match="epsilon_start=True"):
        TrainConfig(epsilon_start=True).validate()
    with pytest.raises(ValueError, match="epsilon_end"):
        TrainConfig(agent="leo-sdqfd", epsilon_end=0.5).validate()  # above the protocol's start 0
    with pytest.raises(ValueError, match="unknown agent 'dqm'"):
        from leo_tutorial.training.config import protocol_exploration

        protocol_exploration("dqm", 0)
    config = TrainConfig(**TINY, agent="sdqfd", demos=1, updates=2, eval_every=2, checkpoint_every=2,
                         out=str(tmp_path / "run"))
    train(config)
    written = json.loads((tmp_path / "run" / "config.json").read_text())
    assert (written["epsilon_start"], written["epsilon_end"], written["epsilon_decay_episodes"]) == (0.01, 0.01, None)
    assert written["lr"] is None  # an agent that learns from demonstrations keeps the preset's rate
    assert load_config(tmp_path / "run").exploration() == config.exploration()


def test_agents_without_demonstrations_train_at_the_authors_rate():
    from leo_tutorial.training import protocol_lr

    assert [protocol_lr(a) for a in ("dqn", "leo-dqn", "hdqn")] == [1e-4] * 3
    assert [protocol_lr(a) for a in ("sdqfd", "leo-sdqfd", "hsdqfd")] == [None] * 3
    resolved = TrainConfig(agent="leo-dqn", demos=0).resolved()
    assert resolved.lr == 1e-4 and resolved.network_preset().lr == 1e-4
    assert resolved.exploration() == (0.5, 0.01, None, 3000)
    assert TrainConfig(agent="leo-dqn", demos=0, lr=3e-4).resolved().lr == 3e-4  # a given rate wins
    # a config.json's lr None means the preset's, as it did when the run trained
    assert dataclasses.replace(resolved, lr=None).network_preset().lr == 1e-3


@pytest.mark.parametrize("options, words", [
    (dict(lr=0.0), "lr=0.0"), (dict(lr=True), "lr=True"), (dict(weight_decay=-1e-5), "weight_decay=-1e-05"),
    (dict(grad_clamp=-1.0), "grad_clamp=-1.0"), (dict(margin_average="sum"), "margin_average='sum'"),
    (dict(leo_miss="reset"), "leo_miss='reset'"), (dict(epsilon_decay_episodes=0), "epsilon_decay_episodes=0"),
])
def test_bad_protocol_options_are_named(options, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(".", r"\.")):
        TrainConfig(**options).validate()


def test_exploration_floor_and_the_episode_schedule():
    config = TrainConfig(updates=3000, epsilon_start=0.5, epsilon_end=0.01, epsilon_decay_updates=600)
    assert config.epsilon(0) == 0.5
    assert config.epsilon(600) == pytest.approx(0.01) and config.epsilon(2999) == pytest.approx(0.01)
    by_episodes = dataclasses.replace(config, epsilon_decay_episodes=3000)
    assert by_episodes.epsilon(2999, episodes=0) == 0.5  # the update count no longer decides
    assert by_episodes.epsilon(0, episodes=1500) == pytest.approx(0.255)
    assert by_episodes.epsilon(0, episodes=10_000) == pytest.approx(0.01)


def test_an_old_config_json_reads_with_the_values_it_was_trained_with(tmp_path):
    config = dataclasses.asdict(TrainConfig(**TINY))
    for key in LEGACY_DEFAULTS:
        config.pop(key)
    (tmp_path / "config.json").write_text(json.dumps(config))
    loaded = load_config(tmp_path)
    assert {k: getattr(loaded, k) for k in LEGACY_DEFAULTS} == LEGACY_DEFAULTS
    assert loaded.leo_miss == "terminal"


def _online_rows(run_dir):
    _, _, buffer = load_checkpoint(run_dir)
    n = buffer.online.size
    return {k: v[:n] for k, v in buffer.online.arrays.items()}


@pytest.mark.parametrize("rule", ["terminal", "bootstrap"])
def test_leo_missed_goal_rule(tmp_path, rule):
    # epsilon 1: random actions miss almost every goal, so both kinds of rows appear
    config = TrainConfig(**TINY, agent="leo-dqn", demos=0, abstractor="true", updates=6, eval_every=6,
                         checkpoint_every=6, epsilon_start=1.0, epsilon_end=1.0, leo_miss=rule, seed=3,
                         out=str(tmp_path / rule))
    train(config)
    rows = _online_rows(tmp_path / rule)
    missed = rows["reward"] < 0
    assert missed.any()
    if rule == "terminal":
        assert (rows["done"] == 1.0).all()
        return
    assert (rows["done"][missed] == 0.0).all()  # a miss bootstraps ...
    assert (rows["done"][~missed] == 1.0).all()  # ... a reached goal stays terminal
    # ... from the reset observation: nothing built, the hand empty
    from leo_tutorial.env import get_task

    assert (rows["next_abstract_state"][missed] == get_task("HB1").n_classes - 1).all()
    assert (rows["next_holding"][missed] == 0).all()


def test_leo_bootstraps_with_its_next_goal_hdqn_with_the_top_levels():
    from leo_tutorial.agent import make_agent
    from leo_tutorial.networks import get_preset

    preset = dataclasses.replace(get_preset("cpu"), heightmap_size=32, patch_size=8, in_hand_size=8, torch_threads=1)
    seen = {}

    def capture(nets, batch, gamma, patch_size):
        seen["next_goal"] = batch["next_goal"].clone()
        return torch.zeros(len(batch["reward"]))

    for name in ("leo-dqn", "hdqn"):
        agent = make_agent(name, "HB1", preset, demos=0, abstractor="true")
        agent.learner.td_target_fn = capture
        n = agent.n_classes
        batch = {"heightmap": np.zeros((2, 1, 32, 32), np.float32), "in_hand": np.zeros((2, 1, 8, 8), np.float32),
                 "holding": np.zeros(2, np.int64), "action": np.zeros((2, 3), np.int64),
                 "reward": np.array([-1.0, 0.0], np.float32), "done": np.array([0.0, 1.0], np.float32),
                 "next_heightmap": np.zeros((2, 1, 32, 32), np.float32),
                 "next_in_hand": np.zeros((2, 1, 8, 8), np.float32), "next_holding": np.zeros(2, np.int64),
                 "abstract_state": np.array([3, 2]), "next_abstract_state": np.array([n - 1, 1]),
                 "goal": np.array([2, 1]), "is_expert": np.zeros(2, bool)}
        agent.update(batch)
        next_goal = seen["next_goal"][:, n:].argmax(dim=1).tolist()
        assert next_goal == ([n - 2, 0] if name == "leo-dqn" else [2, 1]), name


def test_wrong_pick_scenes_hold_what_the_expert_would_not_and_read_nothing_built():
    from leo_tutorial.abstractor.scenes import wrong_pick_scenes
    from leo_tutorial.env import get_task

    scenes = wrong_pick_scenes("HB2", episodes=3, seed=11)
    n_classes = get_task("HB2").n_classes
    assert len(scenes["labels"]) >= 3
    # HB2's expert first lifts a cube, and the base cube it builds beside is never a wrong pick
    assert set(scenes["held_kind"].tolist()) == {"roof"}
    assert (scenes["labels"] == n_classes - 1).all() and (scenes["holding"] == 1).all()
    assert (scenes["step"] == 0).all()
    assert float(np.abs(scenes["in_hands"].astype(np.float32)).max()) > 0.01  # the roof is in the hand image
    again = wrong_pick_scenes("HB2", episodes=3, seed=11)
    assert np.array_equal(again["heightmaps"], scenes["heightmaps"])
    with pytest.raises(ValueError, match="picks_per_episode=0"):
        wrong_pick_scenes("HB2", episodes=1, picks_per_episode=0)
