"""Notebook 05's dynamic filter and notebook 07's LEO step: checks, judges and library hooks.

* every wrong answer of the issue's kinds (not symmetrised, wrong rotation axes, off by one,
  swapped axes, in-place mutation, missing term, wrong dtype; no reset on a miss, done = 0, the
  reward without its -1, truncation counted as success) fails its check with a message that
  points at the mistake, and the grader's judge rejects it on its own fresh inputs;
* the library takes the student's functions: ``build_q_networks(dynamic_filter=)`` puts the
  layer in every dynamic filter of Q_xy, ``train(config, leo_step_fn=)`` and
  ``Agent.expert_transitions(leo_step_fn=)`` use the step, and with the library's own copies the
  results are the library's.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from leo_tutorial.agent import leo_step, make_agent
from leo_tutorial.checks import nb05, nb07
from leo_tutorial.course.judge import grader_module
from leo_tutorial.networks import build_q_networks, d4_transform_image, dynamic_conv3x3, get_preset

REPO = Path(__file__).resolve().parents[1]


def _judges():
    return grader_module(REPO / "solutions" / "judges.py")


# --------------------------------------------------------------------------- 05: wrong filters
def _group(w):
    turns = [torch.rot90(w, k, dims=(-2, -1)) for k in range(4)]
    return turns + [t.flip(-1) for t in turns]


def _apply(x, w):
    batch, c_in, height, width = x.shape
    c_out = w.shape[1]
    return F.conv2d(x.reshape(1, batch * c_in, height, width), w.reshape(batch * c_out, c_in, 3, 3).to(x.dtype),
                    padding=1, groups=batch).reshape(batch, c_out, height, width)


def _in_place(x, w):
    w.copy_(torch.stack(_group(w)).mean(0))
    return _apply(x, w)


WRONG_FILTERS = {  # name -> (function, words the check's message must contain)
    "not symmetrised": (lambda x, w: _apply(x, w), "not symmetrised"),
    "rotation over the channel axes": (
        lambda x, w: _apply(x, torch.stack([torch.rot90(w, k, dims=(1, 2)) for k in range(4)]).mean(0)),
        "dims=(-2, -1)"),
    "summed, not averaged": (lambda x, w: _apply(x, torch.stack(_group(w)).sum(0)), "8 times too large"),
    "no padding (off by one)": (
        lambda x, w: F.conv2d(x.reshape(1, -1, *x.shape[2:]), torch.stack(_group(w)).mean(0).reshape(
            -1, w.shape[2], 3, 3), groups=x.shape[0]).reshape(x.shape[0], w.shape[1], x.shape[2] - 2, x.shape[3] - 2),
        "padding=1"),
    "output and input channels swapped": (
        lambda x, w: _apply(x, torch.stack(_group(w)).mean(0).transpose(1, 2)), "axis 1 is the output channel"),
    "in place": (_in_place, "in place"),
    "float32 whatever the input": (lambda x, w: dynamic_conv3x3(x, w).float(), "dtype of the features"),
    "one filter bank for the whole batch": (
        lambda x, w: F.conv2d(x, torch.stack(_group(w)).mean(0)[0].to(x.dtype), padding=1), "its own filters"),
    "through numpy": (lambda x, w: torch.from_numpy(dynamic_conv3x3(x, w).detach().numpy()), "autograd"),
}


def test_the_dynamic_filter_check_passes_right_answers():
    assert nb05.check_dynamic_conv3x3(dynamic_conv3x3, strict=True)
    # averaging over the 4 quarter turns alone is right too: on 3 x 3 taps it is already mirror-symmetric
    assert nb05.check_dynamic_conv3x3(lambda x, w: _apply(x, torch.stack(_group(w)[:4]).mean(0)), strict=True)


def test_the_dynamic_filter_judge_rejects_wrong_answers():
    judge = _judges().JUDGES["05_asr_q_networks:check_dynamic_conv3x3"]
    cases = judge.draw(np.random.default_rng(3))
    for x, w in cases:
        got = dynamic_conv3x3(torch.tensor(x), torch.tensor(w)).numpy()
        assert judge.compare(got, judge.reference(x, w)) is None
    for name in ("not symmetrised", "summed, not averaged", "float32 whatever the input"):
        wrong, _ = WRONG_FILTERS[name]
        verdicts = [judge.compare(wrong(torch.tensor(x), torch.tensor(w)).detach().numpy(),
                                  judge.reference(x, w)) for x, w in cases]
        assert any(v is not None for v in verdicts), name


# --------------------------------------------------------------------------- 05: the library hook
def _maps_error(q_xy, seed=0):
    g = torch.Generator().manual_seed(seed)
    heightmap = torch.rand(2, 1, 32, 32, generator=g) * 0.03
    in_hand = torch.rand(2, 1, 8, 8, generator=g) * 0.03
    goal = torch.zeros(2, 14)
    goal[:, 3], goal[:, 9] = 1, 1
    with torch.no_grad():
        base, _ = q_xy(heightmap, in_hand, goal)
        turned, _ = q_xy(d4_transform_image(heightmap, 1), in_hand, goal)
    return float((turned - d4_transform_image(base, 1)).abs().max() / base.abs().max())


def test_build_q_networks_puts_the_students_layer_in_every_dynamic_filter():
    preset = get_preset("cpu")
    calls = []

    def counting(features, filters):
        calls.append(tuple(filters.shape))
        return dynamic_conv3x3(features, filters)

    torch.manual_seed(0)
    q_xy, _ = build_q_networks(preset, 7, dynamic_filter=counting)
    q_xy.eval()
    assert _maps_error(q_xy) < 1e-5
    assert len(calls) == 2 * 3  # the in-hand filter and both goal filters, in each of the two calls
    torch.manual_seed(0)
    q_xy, _ = build_q_networks(preset, 7, dynamic_filter=_apply)  # the same layer, not symmetrised
    q_xy.eval()
    assert _maps_error(q_xy) > 1e-3


def test_the_dynamic_filter_hook_refuses_what_cannot_work():
    with pytest.raises(ValueError, match="equivariant"):
        build_q_networks("cpu", 7, equivariant=False, dynamic_filter=dynamic_conv3x3)
    with pytest.raises(TypeError, match="conv"):
        build_q_networks("cpu", 7, dynamic_filter="dynamic_conv3x3")
    q_xy, _ = build_q_networks("cpu", 7, dynamic_filter=lambda x, w: x[:, :1])
    with pytest.raises(ValueError, match=r"\(B, C_out, H, W\)"):
        q_xy(torch.zeros(1, 1, 32, 32), torch.zeros(1, 1, 8, 8), torch.eye(14)[:1])


# --------------------------------------------------------------------------- 07: wrong LEO steps
def _step(goal=lambda s: max(s - 1, 0), miss=-1.0, done=1.0, reset_on_miss=True, truncation_rule=True,
          goal_0_by_reward=True, swap=False, goal_type=int, sign=1.0):
    def step(s, s_next, r, terminated, truncated):
        g = goal(s)
        if g == 0 and goal_0_by_reward:
            achieved = r > 0
        else:
            achieved = s_next == g and (not truncated if truncation_rule else True)
        reward = sign * (float(r) if achieved else float(r) + miss)
        reset = (not achieved if reset_on_miss else False) or terminated or truncated
        first, second = (s_next, s) if swap else (s, s_next)
        return {"abstract_state": first, "goal": goal_type(g), "next_abstract_state": second, "reward": reward,
                "done": done, "achieved": bool(achieved), "reset": bool(reset)}
    return step


WRONG_STEPS = {  # name -> (function, words the check's message must contain)
    "goal off by one": (_step(goal=lambda s: s), "max(s̄ − 1, 0), not s̄ itself"),
    "goal below 0": (_step(goal=lambda s: s - 1), "never go below 0"),
    "reward without the -1": (_step(miss=0.0), "the −1 is missing"),
    "reward of the wrong sign": (_step(sign=-1.0), "wrong sign"),
    "done = 0": (_step(done=0.0), "'done' should be 1.0"),
    "no reset on a miss": (_step(reset_on_miss=False), "resets the environment after a missed goal"),
    "truncation counted as success": (_step(truncation_rule=False), "truncates the episode"),
    "goal 0 by the label": (_step(goal_0_by_reward=False), "env pays its reward"),
    "states swapped": (_step(swap=True), "swapped"),
    "goal as a float": (_step(goal_type=float), "'goal' should be an int"),
    "done as an int": (_step(done=1), "'done' should be a float"),
}


def test_the_leo_step_check_passes_the_library_step():
    assert nb07.check_leo_step(leo_step, strict=True)
    assert nb07.check_leo_step(_step(), strict=True)


@pytest.mark.parametrize("exercise, name", [("dynamic_conv3x3", n) for n in WRONG_FILTERS]
                         + [("leo_step", n) for n in WRONG_STEPS])
def test_each_wrong_answer_is_caught_with_its_message(exercise, name):
    check, table = {"dynamic_conv3x3": (nb05.check_dynamic_conv3x3, WRONG_FILTERS),
                    "leo_step": (nb07.check_leo_step, WRONG_STEPS)}[exercise]
    wrong, words = table[name]
    result = check(wrong)
    assert not result.passed, name
    assert words in result.message, (name, result.message)


def test_the_leo_step_judge_rejects_wrong_answers():
    judge = _judges().JUDGES["07_leo:check_leo_step"]
    cases = judge.draw(np.random.default_rng(5))
    assert all(judge.compare(_step()(*c), judge.reference(*c)) is None for c in cases)
    for name, (wrong, _) in WRONG_STEPS.items():
        if name in ("goal 0 by the label", "goal below 0"):  # need states the fresh draw may not hold
            continue
        assert any(judge.compare(wrong(*c), judge.reference(*c)) for c in cases), name


# --------------------------------------------------------------------------- 07: the library hooks
def _episode():
    from leo_tutorial import planner

    (episode,) = planner.generate("HB1", 1, seed=0, progress=False, heightmap_size=32, in_hand_size=8)
    return episode


def test_expert_transitions_take_the_students_step():
    agent = make_agent("leo-sdqfd", "HB1", "cpu", demos=1)
    episode = _episode()
    library = agent.expert_transitions([episode])
    same = agent.expert_transitions([episode], leo_step_fn=_step())
    assert all(np.array_equal(library[k], same[k]) and library[k].dtype == same[k].dtype for k in library)
    wrong = agent.expert_transitions([episode], leo_step_fn=_step(done=0.0))
    assert wrong["done"].tolist() == [0.0] * len(episode.actions)
    with pytest.raises(ValueError, match="not a LEO agent"):
        make_agent("sdqfd", "HB1", "cpu", demos=1).expert_transitions([episode], leo_step_fn=leo_step)
    with pytest.raises(ValueError, match="keys"):
        agent.expert_transitions([episode], leo_step_fn=lambda *a: (0, 0.0))


TINY = dict(task="HB1", preset="cpu", heightmap_size=32, patch_size=8, in_hand_size=8, n_envs=2, max_steps=4,
            eval_episodes=1, progress=False, agent="leo-sdqfd", demos=1, updates=3, eval_every=3,
            checkpoint_every=3, target_update=2, threads=1)


def test_train_uses_the_students_step_and_the_library_step_changes_nothing(tmp_path):
    from leo_tutorial.training import TrainConfig, read_log, train

    calls = []

    def recording(*args):
        calls.append(args)
        return leo_step(*args)

    plain = read_log(train(TrainConfig(**TINY, out=str(tmp_path / "plain"))))
    hooked = read_log(train(TrainConfig(**TINY, out=str(tmp_path / "hooked")), leo_step_fn=recording))
    expert_steps = len(_episode().actions)  # demos=1: one HB1 episode, 6 steps
    assert len(calls) == expert_steps + TINY["updates"] * TINY["n_envs"]
    drop = ("wall_time",)
    assert [{k: v for k, v in r.items() if k not in drop} for r in plain] == \
           [{k: v for k, v in r.items() if k not in drop} for r in hooked]
    with pytest.raises(ValueError, match="not a LEO agent"):
        train(TrainConfig(**dict(TINY, agent="sdqfd"), out=str(tmp_path / "flat")), leo_step_fn=leo_step)
