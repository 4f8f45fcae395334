"""Notebooks 01-03: every stated contract of every exercise, checked by the check and by the judge.

For each exercise: the solution's code (read from the solution notebook) and a few equivalent answers
pass the student-facing check strictly and the grader's hidden judge; each plausible wrong answer
(one per stated contract, per branch of each rule) fails the check with a message naming the
mistake, and the judge -- run as the grader runs it (its cases drawn with a seeded generator, the
answers through the probe's codec, :func:`leo_tutorial.course.judge.verdict`) -- scores it 0 with
a reason that names the mistake too.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from judging import Answer
from judging import verdicts as hidden
from leo_tutorial.checks import nb01, nb02, nb03
from solution_code import solution_function

SEEDS = (0, 1, 2)


def assert_wrong(check, key, fn, check_words, judge_words):
    result = check(fn)
    assert not result.passed, result.message
    assert check_words in result.message, result.message
    for seed in SEEDS:
        passed, reason, reasons = hidden(key, fn, seed)
        assert not passed and reason.startswith("hidden test: "), (seed, reason)
        assert any(judge_words in r for r in reasons), (seed, judge_words, reasons)


def assert_right(check, key, fn):
    assert check(fn, strict=True).passed
    for seed in SEEDS:
        passed, reason, _ = hidden(key, fn, seed)
        assert passed, (seed, reason)


# ------------------------------------------------------------------------------ 01 pixel_to_world
pixel_to_world = solution_function("01_block_world", "pixel_to_world")  # the solution cell's own code


def _p2w(row, col, size=128, workspace_size=0.3, center=(0.5, 0.0), *, half=0.5, side=None, origin=True):
    pixel = side(workspace_size, size) if side else workspace_size / size
    start = -workspace_size / 2 if origin else 0.0
    return (center[0] + start + (row + half) * pixel, center[1] + start + (col + half) * pixel)


P2W_KEY = "01_block_world:check_pixel_to_world"
P2W_WRONG = {  # name -> (function, words of the check's message, words of the judge's reason)
    "x and y swapped": (lambda row, col, size=128, workspace_size=0.3, center=(0.5, 0.0):
                        pixel_to_world(col, row, size, workspace_size, center), "you swapped x and y",
                        "you swapped x and y"),
    "the corner, not the centre": (lambda row, col, size=128, workspace_size=0.3, center=(0.5, 0.0):
                                   _p2w(row, col, size, workspace_size, center, half=0.0), "the pixel's corner",
                                   "corner, not its centre"),
    "from the workspace's centre": (lambda row, col, size=128, workspace_size=0.3, center=(0.5, 0.0):
                                    _p2w(row, col, size, workspace_size, center, origin=False),
                                    "next to the workspace's centre", "start from center - workspace_size / 2"),
    "side / (size - 1)": (lambda row, col, size=128, workspace_size=0.3, center=(0.5, 0.0):
                          _p2w(row, col, size, workspace_size, center, side=lambda w, s: w / (s - 1)),
                          "workspace_size / (size - 1)", "not workspace_size / (size - 1)"),
    "size ignored": (lambda row, col, size=128, workspace_size=0.3, center=(0.5, 0.0):
                     pixel_to_world(row, col, 128, workspace_size, center), "ignores its size argument", "ignores size"),
    "workspace_size ignored": (lambda row, col, size=128, workspace_size=0.3, center=(0.5, 0.0):
                               pixel_to_world(row, col, size, 0.3, center), "ignores its workspace_size argument",
                               "ignores workspace_size"),
    "center ignored": (lambda row, col, size=128, workspace_size=0.3, center=(0.5, 0.0):
                       pixel_to_world(row, col, size, workspace_size), "ignores its center argument", "ignores center"),
    "center's x and y swapped": (lambda row, col, size=128, workspace_size=0.3, center=(0.5, 0.0):
                                 pixel_to_world(row, col, size, workspace_size, center[::-1]),
                                 "center = (x, y)", "swapped center[0] and center[1]"),
    "x only": (lambda row, col, size=128, workspace_size=0.3, center=(0.5, 0.0):
               pixel_to_world(row, col, size, workspace_size, center)[0],
               "the pixel centre (x, y) should be 2 floats", "the pixel centre (x, y) should be 2 floats"),
    "0-d tensors": (lambda row, col, size=128, workspace_size=0.3, center=(0.5, 0.0):
                    tuple(torch.tensor(v) for v in pixel_to_world(row, col, size, workspace_size, center)),
                    "entry 0 of the pixel centre (x, y) should be a float, a Python float: you returned a 0-d",
                    "entry 0 of the pixel centre (x, y) should be a float, a Python float: you returned a"),
    "numpy float32s": (lambda row, col, size=128, workspace_size=0.3, center=(0.5, 0.0):
                       tuple(np.float32(v) for v in pixel_to_world(row, col, size, workspace_size, center)),
                       "should be a float, a Python float: you returned a numpy.float32",
                       "should be a float, a Python float: you returned a numpy.float32"),
}


# ------------------------------------------------------------------------------ 01 world_to_pixel
world_to_pixel = solution_function("01_block_world", "world_to_pixel")  # the solution cell's own code


def _w2p(x, y, size=128, workspace_size=0.3, center=(0.5, 0.0), *, to_int=lambda u: int(np.floor(u))):
    pixel = workspace_size / size
    return (to_int((x - center[0] + workspace_size / 2) / pixel), to_int((y - center[1] + workspace_size / 2) / pixel))


W2P_KEY = "01_block_world:check_world_to_pixel"
W2P_WRONG = {
    "np.floor's floats": (lambda x, y, size=128, workspace_size=0.3, center=(0.5, 0.0):
                          _w2p(x, y, size, workspace_size, center, to_int=np.floor),
                          "floats, but pixel indices are integers", "floats, but pixel indices are integers"),
    "np.floor's float array": (lambda x, y, size=128, workspace_size=0.3, center=(0.5, 0.0):
                               np.floor(np.array(_w2p(x, y, size, workspace_size, center, to_int=float))),
                               "floats, but pixel indices are integers", "floats, but pixel indices are integers"),
    "numpy ints": (lambda x, y, size=128, workspace_size=0.3, center=(0.5, 0.0):
                   _w2p(x, y, size, workspace_size, center, to_int=lambda u: np.floor(u).astype(int)),
                   "should be an int, a Python int: you returned a numpy.int64",
                   "should be an int, a Python int: you returned a numpy.int64"),
    "round()": (lambda x, y, size=128, workspace_size=0.3, center=(0.5, 0.0):
                _w2p(x, y, size, workspace_size, center, to_int=round), "round() sends it to 11", "round()"),
    "int() truncation": (lambda x, y, size=128, workspace_size=0.3, center=(0.5, 0.0):
                         _w2p(x, y, size, workspace_size, center, to_int=int), "int() rounds them towards 0",
                         "int() rounds them towards 0"),
    "row and col swapped": (lambda x, y, size=128, workspace_size=0.3, center=(0.5, 0.0):
                            world_to_pixel(x, y, size, workspace_size, center)[::-1], "you swapped them",
                            "swapped row and col"),
    "size ignored": (lambda x, y, size=128, workspace_size=0.3, center=(0.5, 0.0):
                     world_to_pixel(x, y, 128, workspace_size, center), "ignores its size argument", "ignores size"),
    "workspace_size ignored": (lambda x, y, size=128, workspace_size=0.3, center=(0.5, 0.0):
                               world_to_pixel(x, y, size, 0.3, center), "ignores its workspace_size argument",
                               "ignores workspace_size"),
    "center ignored": (lambda x, y, size=128, workspace_size=0.3, center=(0.5, 0.0):
                       world_to_pixel(x, y, size, workspace_size), "ignores its center argument", "ignores center"),
    "center's x and y swapped": (lambda x, y, size=128, workspace_size=0.3, center=(0.5, 0.0):
                                 world_to_pixel(x, y, size, workspace_size, center[::-1]), "center = (x, y)",
                                 "swapped center[0] and center[1]"),
    "row only": (lambda x, y, size=128, workspace_size=0.3, center=(0.5, 0.0):
                 world_to_pixel(x, y, size, workspace_size, center)[0], "the pixel (row, col) should be 2 ints",
                 "the pixel (row, col) should be 2 ints"),
}


# ------------------------------------------------------------------------------ 02 construction_transitions
construction_transitions = solution_function("02_expert_observations", "construction_transitions")  # the solution cell's own code


def _changed(**how):
    """The solution with each transition's fields replaced: ``how[key](t, k, T, deconstruction)``."""
    def wrong(deconstruction):
        out = construction_transitions(deconstruction)
        for k, t in enumerate(out):
            new = {key: f(t, k, len(out), deconstruction) for key, f in how.items()}
            t.update(new)
        return out
    return wrong


def _in_place(deconstruction):
    deconstruction["observations"].reverse()
    deconstruction["actions"].reverse()
    observations, actions = deconstruction["observations"], deconstruction["actions"]
    T = len(actions)
    return [{"state": observations[k], "steps_left": T - k, "action": actions[k], "reward": float(k == T - 1),
             "next_state": observations[k + 1], "next_steps_left": T - k - 1, "done": k == T - 1} for k in range(T)]


def _rebinding(deconstruction):
    deconstruction["observations"] = deconstruction["observations"][::-1]
    return construction_transitions({"observations": deconstruction["observations"][::-1],
                                     "actions": deconstruction["actions"]})


def _popping(deconstruction):
    actions = deconstruction.pop("actions")
    return construction_transitions({"observations": deconstruction["observations"], "actions": actions})


def _deconstruction_order(deconstruction):
    observations, actions = deconstruction["observations"], deconstruction["actions"]
    T = len(actions)
    return [{"state": observations[k], "steps_left": T - k, "action": tuple(actions[k]), "reward": float(k == T - 1),
             "next_state": observations[k + 1], "next_steps_left": T - k - 1, "done": k == T - 1} for k in range(T)]


def _no_done(deconstruction):
    return [{key: v for key, v in t.items() if key != "done"} for t in construction_transitions(deconstruction)]


def _copies(deconstruction):
    return [{**t, "state": copy.deepcopy(t["state"]), "next_state": copy.deepcopy(t["next_state"])}
            for t in construction_transitions(deconstruction)]


CT_KEY = "02_expert_observations:check_construction_transitions"
CT_WRONG = {
    "state and next_state swapped": (_changed(state=lambda t, *_: t["next_state"], next_state=lambda t, *_: t["state"]),
                                     "state and next_state are swapped", "state and next_state are swapped"),
    "the deconstruction's order": (_deconstruction_order, "still in the deconstruction's order",
                                   "still in the deconstruction's order"),
    "actions not reversed": (_changed(action=lambda t, k, T, d: tuple(d["actions"][k])),
                             "taken between the same two scenes", "between the same two scenes"),
    "labels one off": (_changed(steps_left=lambda t, *_: t["steps_left"] - 1,
                                next_steps_left=lambda t, *_: t["next_steps_left"] - 1), "one off", "one off"),
    "labels count the steps done": (_changed(steps_left=lambda t, k, *_: k, next_steps_left=lambda t, k, *_: k + 1),
                                    "the number of steps done so far", "counts the steps done so far"),
    "next_steps_left not decremented": (_changed(next_steps_left=lambda t, *_: t["steps_left"]),
                                        "next_steps_left should be steps_left - 1", "steps_left - 1"),
    "reward on the first step": (_changed(reward=lambda t, k, *_: float(k == 0)), "The task's reward is sparse",
                                 "only on the step that finishes"),
    "reward as a bool": (_changed(reward=lambda t, *_: t["done"]), "that is done's job", "that is done's job"),
    "reward as an int": (_changed(reward=lambda t, *_: int(t["reward"])),
                         "the reward (1.0 or 0.0) should be a float, a Python float: you returned the int",
                         "the reward (1.0 or 0.0) should be a float, a Python float: you returned the int"),
    "labels numpy ints": (_changed(steps_left=lambda t, *_: np.int64(t["steps_left"])),
                          "should be an int, a Python int: you returned a numpy.int64",
                          "should be an int, a Python int: you returned a numpy.int64"),
    "done a numpy bool": (_changed(done=lambda t, *_: np.bool_(t["done"])),
                          "done should be a bool, a Python bool: you returned a numpy.bool",
                          "done should be a bool, a Python bool: you returned a numpy.bool"),
    "action of floats": (_changed(action=lambda t, *_: tuple(float(v) for v in t["action"])),
                         "entry 0 of the action (row, col, rotation) should be an int",
                         "entry 0 of the action (row, col, rotation) should be an int"),
    "done as an int": (_changed(done=lambda t, *_: int(t["done"])), "done should be a bool", "done should be a bool"),
    "done on every step": (_changed(done=lambda t, *_: True), "done should be False", "done is True only"),
    "float labels": (_changed(steps_left=lambda t, *_: float(t["steps_left"])), "whole number", "whole number"),
    "a key missing": (_no_done, "exactly the keys", "exactly the keys"),
    "reversed in place": (_in_place, "it was reversed in place", "changed the arguments it was given"),
    "a new list assigned into the dict": (_rebinding, "you assigned a new list into the dict",
                                          "changed the arguments it was given"),
    "a key popped": (_popping, "its keys are now", "changed the arguments it was given"),
    # the judge's kernel side hands the function observation objects and tells them from copies
    "copies of the observations": (_copies, "the observation objects themselves", "the observation objects themselves"),
}


# ------------------------------------------------------------------------------ 03 rotate_state_action
rotate_state_action = solution_function("03_symmetry", "rotate_state_action")  # the solution cell's own code


def _rsa(heightmap, action, quarter_turns, n_rotations=16, *, image=None, pixel=None, angle=None, turns=None):
    """The solution with one of its rules replaced (each a function of the solution's own values)."""
    turned, (row, col, rot) = rotate_state_action(heightmap, action, quarter_turns, n_rotations)
    k, r0, c0, a0 = quarter_turns % 4, *(int(v) for v in action)
    if image:
        turned = image(heightmap, k)
    if pixel:
        row, col = pixel(r0, c0, k, *heightmap.shape)
    if angle:
        rot = angle(a0, k, n_rotations)
    return turned, (row, col, rot)


def _turn_pixel(row, col, k, height, width, *, use_height=False, swap=True):
    for _ in range(k):
        row, col = (height if use_height else width) - 1 - col, row
        if swap:
            height, width = width, height
    return row, col


def _negative_k(heightmap, action, quarter_turns, n_rotations=16):
    turned, (_, _, rot) = rotate_state_action(heightmap, action, quarter_turns, n_rotations)
    row, col = _turn_pixel(int(action[0]), int(action[1]), max(quarter_turns, 0), *heightmap.shape)  # range(k)
    return turned, (row, col, rot)


def _turned_in_place(heightmap, action, quarter_turns, n_rotations=16):
    turned, turned_action = rotate_state_action(heightmap, action, quarter_turns, n_rotations)
    if heightmap.shape[0] == heightmap.shape[1]:  # only a square map fits its own turn
        heightmap[...] = turned.copy()
        turned = heightmap
    return turned, turned_action


RSA_KEY = "03_symmetry:check_rotate_state_action"
RSA_WRONG = {
    "turned clockwise": (lambda h, a, k, n=16: (np.rot90(h, -k), tuple(a)), "clockwise", "clockwise"),
    "the angle not turned": (lambda h, a, k, n=16: _rsa(h, a, k, n, angle=lambda r, q, R: r),
                             "gripper angle must turn", "did not turn with the scene"),
    "the angle by 1 per quarter turn": (lambda h, a, k, n=16: _rsa(h, a, k, n, angle=lambda r, q, R: (r + q) % R),
                                        "not by 1", "not by 1"),
    "the angle by a fixed 8": (lambda h, a, k, n=16: _rsa(h, a, k, n, angle=lambda r, q, R: (r + 8 * q) % R),
                               "use n_rotations, not a fixed 16", "use n_rotations"),
    "the angle not mod R": (lambda h, a, k, n=16: _rsa(h, a, k, n, angle=lambda r, q, R: r + q * (R // 2)),
                            "take the result mod R", "mod R"),
    "the angle a float (R / 2)": (lambda h, a, k, n=16: _rsa(h, a, k, n, angle=lambda r, q, R: (r + q * (R / 2)) % R),
                                  "R / 2 is a float", "R / 2 is a float"),
    "numpy ints": (lambda h, a, k, n=16: (lambda t, act: (t, tuple(np.int64(v) for v in act)))(
        *rotate_state_action(h, a, k, n)), "should be an int, a Python int: you returned a numpy.int64",
        "should be an int, a Python int: you returned a numpy.int64"),
    "a float array action": (lambda h, a, k, n=16: (lambda t, act: (t, np.array(act, dtype=float)))(
        *rotate_state_action(h, a, k, n)), "R / 2 is a float", "R / 2 is a float"),
    "the height where the width belongs": (
        lambda h, a, k, n=16: _rsa(h, a, k, n, pixel=lambda r, c, q, H, W: _turn_pixel(r, c, q, H, W, use_height=True)),
        "you used the height H", "you used H"),
    "the sides not swapped": (
        lambda h, a, k, n=16: _rsa(h, a, k, n, pixel=lambda r, c, q, H, W: _turn_pixel(r, c, q, H, W, swap=False)),
        "the map's sides swap", "sides swap"),
    "negative quarter_turns not reduced": (_negative_k, "use quarter_turns % 4", "can be negative"),
    "the pixel not moved": (lambda h, a, k, n=16: _rsa(h, a, k, n, pixel=lambda r, c, *_: (r, c)),
                            "move the pixel with the heightmap", "did not move with the heightmap"),
    "the heightmap turned in place": (_turned_in_place, "changed the heightmap it was given",
                                      "changed the arguments it was given"),
}


# ------------------------------------------------------------------------------ 03 equivariance_error
equivariance_error = solution_function("03_symmetry", "equivariance_error")  # the solution cell's own code


def _ee(f, x, t_in, t_out, *, top=lambda d, y: d.abs().max() / y.abs().max().clamp_min(1e-12), out=None):
    with torch.no_grad():
        y = f(x)
        return float(top(f(t_in(x)) - (out or t_out)(y), y))


EE_KEY = "03_symmetry:check_equivariance_error"
FLOAT_RULE = "the error should be a float, a Python float: you returned a"
EE_WRONG = {
    "a 0-d tensor": (lambda f, x, ti, to: torch.tensor(equivariance_error(f, x, ti, to)),
                     f"{FLOAT_RULE} 0-d torch.Tensor", FLOAT_RULE),
    "a NumPy array": (lambda f, x, ti, to: np.array(equivariance_error(f, x, ti, to)),
                      f"{FLOAT_RULE} 0-d numpy.ndarray", FLOAT_RULE),  # it crosses to the grader as an array (1,)
    "a numpy float32": (lambda f, x, ti, to: np.float32(equivariance_error(f, x, ti, to)),
                        f"{FLOAT_RULE} numpy.float32", f"{FLOAT_RULE} numpy.float32"),
    "an int": (lambda f, x, ti, to: round(equivariance_error(f, x, ti, to)),
               "the error should be a float, a Python float: you returned the int",
               "the error should be a float, a Python float: you returned the int"),
    "0.0 when f(x) = 0": (lambda f, x, ti, to: 0.0 if float(f(x).abs().max()) == 0 else equivariance_error(f, x, ti, to),
                          "yet you returned 0.0", "do not return 0 when f(x) is zero"),
    "not relative": (lambda f, x, ti, to: _ee(f, x, ti, to, top=lambda d, y: d.abs().max()),
                     "the error should be relative", "the error should be relative"),
    "transform_in on the output": (lambda f, x, ti, to: _ee(f, x, ti, to, out=ti), "not with transform_in",
                                   "not with transform_in"),
    "no |.| on the difference": (lambda f, x, ti, to: _ee(f, x, ti, to, top=lambda d, y: d.max() / y.abs().max()),
                                 "absolute value |…| before the max", "take |…| of the difference"),
    "no |.| on f(x)": (lambda f, x, ti, to: _ee(f, x, ti, to, top=lambda d, y: d.abs().max() / y.max().clamp_min(1e-12)),
                       "divide by the largest absolute value", "not by max f(x)"),
    "the mean, not the max": (lambda f, x, ti, to: _ee(f, x, ti, to, top=lambda d, y: d.abs().mean() / y.abs().mean()),
                              "not the mean", "not the mean"),
    "0 / 0 for a zero f": (lambda f, x, ti, to: _ee(f, x, ti, to, top=lambda d, y: d.abs().max() / y.abs().max()),
                           "divide by 1e-12 instead of 0", "divide by 1e-12"),
}

EXERCISES = {  # name -> (check, judge key, solution, equivalent right answers, wrong answers)
    "pixel_to_world": (nb01.check_pixel_to_world, P2W_KEY, pixel_to_world,
                       [lambda *a, **k: np.array(pixel_to_world(*a, **k)), lambda *a, **k: list(pixel_to_world(*a, **k))],
                       P2W_WRONG),
    "world_to_pixel": (nb01.check_world_to_pixel, W2P_KEY, world_to_pixel,
                       [lambda *a, **k: list(world_to_pixel(*a, **k)),
                        lambda x, y, size=128, workspace_size=0.3, center=(0.5, 0.0):  # an int array
                        np.floor((np.array([x, y]) - center + workspace_size / 2) / (workspace_size / size)).astype(int)],
                       W2P_WRONG),
    "construction_transitions": (nb02.check_construction_transitions, CT_KEY, construction_transitions,
                                 [lambda d: tuple(construction_transitions(d)),
                                  _changed(action=lambda t, *_: list(t["action"])),
                                  _changed(action=lambda t, *_: np.array(t["action"]), reward=lambda t, *_: np.float64(
                                      t["reward"]))],
                                 CT_WRONG),
    "rotate_state_action": (nb03.check_rotate_state_action, RSA_KEY, rotate_state_action,
                            [lambda h, a, k, n=16: list(rotate_state_action(h, a, k, n)),
                             lambda h, a, k, n=16: (lambda t, act: (t, np.array(act)))(*rotate_state_action(h, a, k, n))],
                            RSA_WRONG),
    "equivariance_error": (nb03.check_equivariance_error, EE_KEY, equivariance_error,
                           [lambda f, x, ti, to: np.float64(equivariance_error(f, x, ti, to)),
                            lambda f, x, ti, to: (f(ti(x)) - to(f(x))).abs().max().item()
                            / f(x).abs().max().clamp_min(1e-12).item()], EE_WRONG),
}


@pytest.mark.parametrize("exercise", sorted(EXERCISES))
def test_the_solution_and_its_equivalents_pass_the_check_and_the_judge(exercise):
    check, key, solution, equivalents, _ = EXERCISES[exercise]
    for i, right in enumerate([solution, *equivalents]):
        assert_right(check, key, right), i


@pytest.mark.parametrize("exercise,name", [(e, n) for e in sorted(EXERCISES) for n in EXERCISES[e][4]])
def test_each_wrong_answer_fails_the_check_and_the_judge_naming_the_mistake(exercise, name, capsys):
    check, key, _, _, wrong_answers = EXERCISES[exercise]
    wrong, check_words, judge_words = wrong_answers[name]
    assert_wrong(check, key, wrong, check_words, judge_words)


def test_a_wrong_answer_fails_strictly():
    with pytest.raises(AssertionError, match="you swapped x and y"):
        nb01.check_pixel_to_world(P2W_WRONG["x and y swapped"][0], strict=True)


ANSWERS = [Answer(f"{exercise}: {'the solution' if i == 0 else f'right answer {i}'}", key, check, fn, True)
           for exercise, (check, key, solution, equivalents, _) in EXERCISES.items()
           for i, fn in enumerate([solution, *equivalents])] + [
    Answer(f"{exercise}: {name}", key, check, fn, False)
    for exercise, (check, key, _, _, wrong) in EXERCISES.items() for name, (fn, _, _) in wrong.items()]
