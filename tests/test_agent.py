"""Agents: the margin loss, LEO's goal reward, the replay buffer, the TD update, make_agent."""
import dataclasses

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from leo_tutorial.agent import (
    AGENT_NAMES,
    ReplayBuffer,
    TabularTopLevel,
    goal_reward,
    goal_vectors,
    make_agent,
    next_goal,
    strict_margin_loss,
    td_target,
    top_reward,
)
from leo_tutorial.networks import crop_patch, get_preset

TINY = dataclasses.replace(get_preset("cpu"), name="tiny", heightmap_size=32, patch_size=8, in_hand_size=8)


# ------------------------------------------------------------------ strict margin loss
def test_strict_margin_hand_computed():
    q = torch.tensor([[1.0, 0.95, 0.5]])
    assert strict_margin_loss(q, torch.tensor([0])).item() == pytest.approx(0.05)  # violators {1}
    q = torch.tensor([[0.0, 0.3, 0.2]])
    assert strict_margin_loss(q, torch.tensor([0])).item() == pytest.approx(0.35)  # mean(0.4, 0.3)
    q = torch.tensor([[1.0, 0.5, 0.2]])
    assert strict_margin_loss(q, torch.tensor([0])).item() == 0.0  # no violator
    # expert not the first action; the expert's own term (l > 0) never counts
    q = torch.tensor([[0.2, 0.0, 0.25]])
    assert strict_margin_loss(q, torch.tensor([1])).item() == pytest.approx(np.mean([0.3, 0.35]))


def test_strict_margin_batch_mean_counts_clean_samples_as_zero():
    q = torch.tensor([[1.0, 0.95, 0.5], [1.0, 0.5, 0.2]])
    assert strict_margin_loss(q, torch.tensor([0, 0])).item() == pytest.approx(0.025)
    assert strict_margin_loss(q, torch.tensor([0, 0]), margin=0.0).item() == 0.0


def test_strict_margin_gradient_and_errors():
    q = torch.tensor([[0.0, 0.3, 0.2]], requires_grad=True)
    strict_margin_loss(q, torch.tensor([0])).backward()
    assert q.grad[0].tolist() == pytest.approx([-1.0, 0.5, 0.5])
    with pytest.raises(ValueError, match="expert_index"):
        strict_margin_loss(torch.zeros(2, 3), torch.tensor([0, 3]))
    with pytest.raises(ValueError, match=r"\(B, A\)"):
        strict_margin_loss(torch.zeros(3), torch.tensor([0]))


def test_td_target():
    target = td_target(torch.tensor([1.0, 0.0]), torch.tensor([1.0, 0.0]), torch.tensor([5.0, 2.0]), 0.95)
    assert target.tolist() == pytest.approx([1.0, 1.9])
    with pytest.raises(ValueError, match="gamma"):
        td_target(torch.zeros(1), torch.zeros(1), torch.zeros(1), 1.5)


# ------------------------------------------------------------------ goals
def test_next_goal_and_goal_reward():
    assert next_goal([6, 1, 0]).tolist() == [5, 0, 0]
    assert goal_reward(0, 0, 1.0) == (1.0, True)  # the structure is finished
    assert goal_reward(0, 0, 0.0) == (-1.0, False)  # g = 0 counts only the env reward
    assert goal_reward(3, 3, 0.0) == (0.0, True)
    assert goal_reward(3, 4, 0.0) == (-1.0, False)
    assert goal_reward(3, 3, 0.0, truncated=True) == (-1.0, False)  # reached on the last step: failure


def test_goal_vectors():
    v = goal_vectors([2, 0], [1, 0], 3)
    assert v.tolist() == [[0, 0, 1, 0, 1, 0], [1, 0, 0, 1, 0, 0]]
    with pytest.raises(ValueError, match="goals"):
        goal_vectors([2], [3], 3)


def test_top_level():
    assert top_reward(0.0, True, "original") == 0.0
    assert top_reward(0.0, False, "modified") == -1.0
    assert top_reward(1.0, True, "modified") == 1.0
    top = TabularTopLevel(3, "modified", lr=0.5, gamma=0.9)
    top.learn(2, 1, 0.0, False, 2, episode_over=False)
    assert top.q[2, 1] == pytest.approx(-0.5)
    assert top.choose([2], 0.0, None).tolist() == [0]  # 0 and 2 tie above -0.5
    with pytest.raises(ValueError, match="hdqn_reward"):
        TabularTopLevel(3, "best")


# ------------------------------------------------------------------ replay
def _transitions(n, size=8, hand=4, value=0.0):
    return {
        "heightmap": np.full((n, 1, size, size), value, np.float32),
        "in_hand": np.zeros((n, 1, hand, hand), np.float32),
        "holding": np.zeros(n, int), "action": np.zeros((n, 3), int), "reward": np.full(n, value),
        "next_heightmap": np.zeros((n, 1, size, size), np.float32),
        "next_in_hand": np.zeros((n, 1, hand, hand), np.float32), "next_holding": np.ones(n, int),
        "done": np.zeros(n), "abstract_state": np.full(n, 2), "next_abstract_state": np.full(n, 1),
        "goal": np.full(n, 1),
    }


def test_replay_half_expert_and_permanent(tmp_path):
    buffer = ReplayBuffer(8, 4, capacity=5)
    buffer.add_expert(_transitions(3, value=1.0))
    assert buffer.sample(4, np.random.default_rng(0))["is_expert"].all()  # no online data yet
    for _ in range(4):
        buffer.add(_transitions(2, value=0.5))  # 8 online transitions overflow the ring of 5
    assert (buffer.n_online, buffer.n_expert) == (5, 3)
    batch = buffer.sample(16, np.random.default_rng(0))
    assert batch["is_expert"].sum() == 8 and (batch["reward"][batch["is_expert"]] == 1.0).all()
    assert (batch["reward"][~batch["is_expert"]] == 0.5).all()
    assert batch["heightmap"].dtype == np.float16
    buffer.save(tmp_path / "replay.npz")
    loaded = ReplayBuffer.load(tmp_path / "replay.npz")
    assert (loaded.n_online, loaded.n_expert, loaded.online.next) == (5, 3, buffer.online.next)
    for key in buffer.fields:
        np.testing.assert_array_equal(loaded.online.arrays[key], buffer.online.arrays[key])


def test_replay_errors():
    buffer = ReplayBuffer(8, 4)
    with pytest.raises(ValueError, match="empty"):
        buffer.sample(2, np.random.default_rng(0))
    bad = _transitions(2)
    bad["heightmap"] = np.zeros((2, 1, 16, 16))
    with pytest.raises(ValueError, match="heightmap"):
        buffer.add(bad)
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(8, 4, capacity=0)


# ------------------------------------------------------------------ agents
def test_make_agent_names_and_options():
    with pytest.raises(ValueError, match="leo-sdqfd"):
        make_agent("leo", "HB1", TINY)
    with pytest.raises(ValueError, match="demos"):
        make_agent("sdqfd", "HB1", TINY, demos=0)
    with pytest.raises(ValueError, match="abstractor_path"):
        make_agent("leo-dqn", "HB1", TINY, abstractor="invariant")
    with pytest.raises(ValueError, match="hdqn_reward"):
        make_agent("hdqn", "HB1", TINY, hdqn_reward="best")
    assert set(AGENT_NAMES) == {"dqn", "sdqfd", "leo-dqn", "leo-sdqfd", "hdqn", "hsdqfd"}
    leo0 = make_agent("leo-dqn", "HB1", TINY, demos=0)  # LEO-DQN-0
    assert leo0.demos == 0 and leo0.uses_goals and leo0.resets_on_miss
    assert make_agent("leo-sdqfd", "HB3", TINY).demos == 15 and make_agent("dqn", "HB1", TINY).demos == 100


@pytest.fixture(scope="module")
def expert_episodes():
    from leo_tutorial import planner

    return planner.generate("HB1", 1, seed=0, progress=False, heightmap_size=32, in_hand_size=8)


def test_expert_transitions(expert_episodes):
    leo = make_agent("leo-sdqfd", "HB1", TINY, demos=1)
    t = leo.expert_transitions(expert_episodes)
    assert t["abstract_state"].tolist() == [6, 5, 4, 3, 2, 1] and t["goal"].tolist() == [5, 4, 3, 2, 1, 0]
    assert t["reward"].tolist() == [0, 0, 0, 0, 0, 1] and t["done"].tolist() == [1] * 6
    flat = make_agent("dqn", "HB1", TINY, demos=1)
    t = flat.expert_transitions(expert_episodes)
    assert t["reward"].tolist() == [0, 0, 0, 0, 0, 1] and t["done"].tolist() == [0, 0, 0, 0, 0, 1]
    assert flat.learning_reward(0, 3, 0.0, terminated=False, truncated=True) == (0.0, 0.0, False)


def test_td_update_matches_hand_computation(expert_episodes):
    torch.manual_seed(0)
    agent = make_agent("leo-sdqfd", "HB1", TINY, demos=1)
    learner = agent.learner
    buffer = ReplayBuffer(32, 8)
    batch_arrays = agent.expert_transitions(expert_episodes)
    batch_arrays["done"] = np.array([0, 1, 0, 1, 0, 1], np.float32)  # exercise the bootstrap too
    buffer.add_expert(batch_arrays)
    batch = buffer.expert.take(np.arange(6))

    def t(key):
        return torch.as_tensor(batch[key]).float()

    n = 6
    goal = goal_vectors(batch["abstract_state"], batch["goal"], agent.n_classes)
    next_goal_vec = goal_vectors(batch["next_abstract_state"], batch["goal"], agent.n_classes)
    with torch.no_grad(), TINY.autocast("cpu"):
        next_maps, next_features = learner.target_xy(t("next_heightmap"), t("next_in_hand"), next_goal_vec)
        values = []
        for i in range(n):
            chosen = next_maps[i, int(batch["next_holding"][i])].float()
            row, col = divmod(int(chosen.argmax()), chosen.shape[1])
            patch = crop_patch(t("next_heightmap")[i : i + 1], torch.tensor([[row, col]]), 8)
            values.append(learner.target_theta(patch, t("next_in_hand")[i : i + 1], next_features[i : i + 1],
                                               next_goal_vec[i : i + 1]).float().max())
        target = t("reward") + 0.95 * (1 - t("done")) * torch.stack(values)
        maps, features = learner.q_xy(t("heightmap"), t("in_hand"), goal)
        action = torch.as_tensor(batch["action"])
        xy = torch.stack([maps[i, int(batch["holding"][i]), action[i, 0], action[i, 1]] for i in range(n)]).float()
        patch = crop_patch(t("heightmap"), action[:, :2], 8)
        theta = learner.q_theta(patch, t("in_hand"), features, goal).float()[torch.arange(n), action[:, 2]]
    expected = F.smooth_l1_loss(xy, target) + F.smooth_l1_loss(theta, target)
    before = [p.detach().clone() for p in learner.q_xy.parameters()]
    losses = learner.update(batch)
    assert losses["td_loss"] == pytest.approx(float(expected), rel=2e-2, abs=1e-3)
    assert losses["margin_loss"] > 0 and losses["loss"] == pytest.approx(losses["td_loss"] + 0.1 * losses["margin_loss"])
    assert any(not torch.equal(a, b) for a, b in zip(before, learner.q_xy.parameters()))


def test_act_shapes_and_seeded_exploration(expert_episodes):
    agent = make_agent("leo-dqn", "HB1", TINY, demos=1)
    ep = expert_episodes[0]
    args = (ep.heightmaps[:3], ep.in_hands[:3], ep.holding[:3], ep.abstract_states[:3], next_goal(ep.abstract_states[:3]))
    a = agent.act(*args, epsilon=1.0, rng=np.random.default_rng(1))
    b = agent.act(*args, epsilon=1.0, rng=np.random.default_rng(1))
    assert a.shape == (3, 3) and a.dtype == np.int64 and (a == b).all()
    assert (a[:, :2] < 32).all() and (a[:, 2] < TINY.n_rotations).all()
    with pytest.raises(ValueError, match="rng"):
        agent.act(*args, epsilon=0.5)


def test_state_dict_roundtrip_keeps_target_outputs(expert_episodes):
    a = make_agent("leo-dqn", "HB1", TINY, demos=1)
    b = make_agent("leo-dqn", "HB1", TINY, demos=1)
    b.load_state_dict(a.state_dict())
    ep = expert_episodes[0]
    hm, ih = torch.as_tensor(ep.heightmaps[:2]), torch.as_tensor(ep.in_hands[:2])
    goal = goal_vectors(ep.abstract_states[:2], next_goal(ep.abstract_states[:2]), 7)
    with torch.no_grad():
        out_a = a.learner.target_xy(hm, ih, goal)[0]
        out_b = b.learner.target_xy(hm, ih, goal)[0]
    assert out_b.abs().max() > 0  # not the escnn "zeros after eval-mode load" trap
    torch.testing.assert_close(out_a, out_b)


def test_learned_abstractor_source(monkeypatch):
    from leo_tutorial.agent import make_abstract_state_source

    class FakeAbstractor:
        meta = {"invariant": True}

        def predict(self, heightmaps, in_hands):
            return np.full(len(heightmaps), 3)

    seen = {}

    def fake_load(path, task=None, preset=None):
        seen.update(path=path, task=task, preset=preset)
        return FakeAbstractor()

    monkeypatch.setattr("leo_tutorial.abstractor.load_abstractor", fake_load)
    source = make_abstract_state_source("invariant", "c.pt", "HB1", TINY)
    assert source(np.zeros((2, 1, 32, 32)), np.zeros((2, 1, 8, 8)), None).tolist() == [3, 3]
    assert seen == {"path": "c.pt", "task": "HB1", "preset": "tiny"}
    with pytest.raises(ValueError, match="cnn"):
        make_abstract_state_source("cnn", "c.pt", "HB1", TINY)


def test_committee_abstractor_answers_only_where_all_agree(monkeypatch):
    """Several abstractors (a list or "a.pt,b.pt"): their common label, else "nothing built"."""
    from leo_tutorial.agent import make_abstract_state_source
    from leo_tutorial.agent.goals import CommitteeAbstractState, abstractor_paths

    answers = {"a.pt": [3, 4, 5, 6], "b.pt": [3, 4, 2, 6], "c.pt": [3, 1, 5, 6]}

    class FakeAbstractor:
        meta = {"invariant": True}
        n_classes, outlier_class = 7, 6

        def __init__(self, path):
            self.path = path

        def predict(self, heightmaps, in_hands):
            return np.array(answers[self.path][:len(heightmaps)])

    monkeypatch.setattr("leo_tutorial.abstractor.load_abstractor",
                        lambda path, task=None, preset=None: FakeAbstractor(path))
    scenes = (np.zeros((4, 1, 32, 32)), np.zeros((4, 1, 8, 8)), None)
    source = make_abstract_state_source("invariant", "a.pt,b.pt,c.pt", "HB1", TINY)
    assert isinstance(source, CommitteeAbstractState) and source.path == "a.pt,b.pt,c.pt"
    assert source(*scenes).tolist() == [3, 6, 6, 6]  # 6: the outlier class, so LEO resets there
    pair = make_abstract_state_source("invariant", ["a.pt", "b.pt"], "HB1", TINY)
    assert pair(*scenes).tolist() == [3, 4, 6, 6]
    single = make_abstract_state_source("invariant", "a.pt", "HB1", TINY)
    assert not isinstance(single, CommitteeAbstractState) and single(*scenes).tolist() == [3, 4, 5, 6]
    assert abstractor_paths(" a.pt , b.pt") == ["a.pt", "b.pt"] and abstractor_paths(None) == []
    with pytest.raises(ValueError, match="empty entry"):
        abstractor_paths("a.pt,,b.pt")
    with pytest.raises(ValueError, match="committee"):
        make_abstract_state_source("invariant", "a.pt,b.pt", "HB1", TINY, detector_path="d.npz")
    with pytest.raises(ValueError, match="at least 2"):
        CommitteeAbstractState([single])


def test_td_target_fn_hook_gives_the_same_update_and_refuses_bad_targets(expert_episodes):
    """ASRAgent(td_target_fn=...) computes y with the given function (notebook 06's); the default is
    asr_td_target, and passing it explicitly changes nothing."""
    from leo_tutorial.agent.asr import ASRAgent, asr_td_target

    buffer = ReplayBuffer(32, 8)
    buffer.add_expert(make_agent("sdqfd", "HB1", TINY, demos=1).expert_transitions(expert_episodes))
    batch = buffer.expert.take(np.arange(6))
    results, calls = [], []

    def counting(nets, b, gamma, patch_size):
        calls.append((gamma, patch_size, sorted(b)))
        return asr_td_target(nets, b, gamma, patch_size)

    for fn in (None, counting):
        torch.manual_seed(0)
        learner = ASRAgent(TINY, 7, goal_conditioned=False, margin_weight=0.1, td_target_fn=fn)
        results.append(learner.update(batch))
    assert results[0] == results[1]
    assert calls == [(0.95, 8, ["done", "next_goal", "next_heightmap", "next_holding", "next_in_hand", "reward"])]
    learner = ASRAgent(TINY, 7, goal_conditioned=False, td_target_fn=lambda nets, b, g, p: b["reward"][:, None])
    with pytest.raises(ValueError, match=r"one target per sample, shape \(6,\)"):
        learner.update(batch)
    with pytest.raises(TypeError, match="td_target_fn"):
        ASRAgent(TINY, 7, goal_conditioned=False, td_target_fn="asr")
