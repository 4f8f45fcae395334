"""Checks for notebook 08 (h-DQN / h-SDQfD: the learned top level and its two reward schemes)."""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from leo_tutorial.checks._core import (call, check, compare_on_table, expect, expect_close, fail, type_name,
                                      value_problem)


# expected values of fixed cases, from the grader-only references in solutions/judges.py (which
# judge on fresh inputs); tests/test_grading_course.py keeps them in step
TOP = [((0.0, True, "original"), 0.0), ((0.0, False, "original"), 0.0), ((1.0, True, "original"), 1.0),
       ((1.0, False, "original"), 1.0), ((0.0, True, "modified"), 0.0), ((0.0, False, "modified"), -1.0),
       ((1.0, True, "modified"), 1.0), ((1.0, False, "modified"), 0.0), ((0, False, "modified"), -1.0),
       ((1, True, "original"), 1.0), ((np.float32(1.0), np.bool_(False), "modified"), 0.0),
       ((0.5, True, "modified"), 0.5)]
# (q, state, goal, reward, next_state, episode_over[, lr, gamma]) -> the new value of q[state, goal]
# (every other entry stays as it was)
Q_STEP = [
    (([[0.0, 0.0], [0.0, 0.0]], 1, 0, 0.0, 0, False), 0.0),
    (([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], 2, 1, -1.0, 2, False), -0.1),
    (([[0.0, 0.5], [-1.0, 2.0]], 0, 1, 0.0, 1, False), 0.64),   # the best next goal is goal 1: its index is not its value
    (([[0.0, 1.0], [2.0, -1.0]], 0, 1, 0.0, 1, False), 1.09),
    (([[0.0, 1.0], [2.0, -1.0]], 0, 1, 1.0, 1, True), 1.0),
    (([[0.5, 0.0], [0.0, 0.0]], 1, 1, -1.0, 0, False), -0.0525),
    (([[0.16, -1.251, 0.074], [0.663, -0.307, -0.621], [-0.62, 0.941, -1.535]], 1, 1, 1.0, 2, True), -0.1763),
    (([[-0.07, -1.108, 2.04], [0.178, -1.342, -0.891], [0.098, 0.613, -1.342]], 0, 2, 1.0, 2, False), 1.994235),
    (([[1.701, -0.085, -0.31], [1.268, -1.072, 0.278], [0.233, 1.009, 0.299]], 2, 1, -1.0, 0, False), 0.969695),
    (([[0.0, 1.0], [2.0, -1.0]], 0, 1, 0.0, 1, False, 0.5, 0.9), 1.4),
]


def q_cases() -> list[tuple[dict, float]]:
    """The stored cases ``Q_STEP`` as ``(keyword arguments of q_learning_step, the value after the step)``."""
    names = ("q", "state", "goal", "reward", "next_state", "episode_over", "lr", "gamma")
    return [(dict(zip(names, (np.array(c[0]), *c[1:]))), value) for c, value in Q_STEP]


#: schemes that are neither "original" nor "modified" (the exercise: "Any other scheme: raise ValueError")
UNKNOWN_SCHEMES = ("best", "Original", "")


def _reward_type(got) -> str | None:
    """None when ``got`` is a Python float (the course's value rule); else what the student returned, in words."""
    return value_problem(got, "float", "the reward")


def _reward_why(got: float, case: tuple, expected: float) -> str | None:
    """None when the reward ``got`` is right for ``case``; else which rule of the schemes it breaks."""
    r, achieved, scheme = float(case[0]), bool(case[1]), case[2]
    got = float(got)
    if abs(got - expected) <= 1e-12:
        return None
    if scheme == "original":
        if not achieved and abs(got - (r - 1.0)) <= 1e-12:
            return ("the original scheme is the environment reward only: your reward pays −1 for a missed goal "
                    "(that is the modified scheme)")
        if r != 0.0 and abs(got) <= 1e-12:
            return f"your reward ignores env_reward: the original scheme returns env_reward itself ({r:g})"
        return f"the original scheme returns env_reward itself, {expected:g}"
    if not achieved and abs(got - r) <= 1e-12:
        return ("the modified scheme pays −1 for a missed goal: your reward ignores achieved (or reads it the "
                "wrong way round)")
    if achieved and abs(got - (r - 1.0)) <= 1e-12:
        return ("the modified scheme adds 0 when the goal is achieved and −1 only when it is missed: yours "
                "subtracts 1 for an achieved goal")
    if r != 0.0 and abs(got - (expected - r)) <= 1e-12:
        return ("your reward ignores env_reward: the modified scheme is env_reward + (0 if achieved else −1) = "
                f"{expected:g}")
    return f"the modified scheme is env_reward + (0 if achieved else −1) = {expected:g}"


def _refusal_why(raised: str | None, returned, scheme) -> str | None:
    """None when an unknown ``scheme`` raised ValueError; else what happened instead, in words."""
    if raised == "ValueError":
        return None
    if raised is not None:
        hint = {"KeyError": " (a dict lookup's error): raise ValueError yourself",
                "NotImplementedError": " (the error of a function not written yet, as the exercise's stub): an "
                                       "unknown scheme is a wrong value, raise ValueError"}.get(raised, "")
        return f"should raise ValueError for the unknown scheme {scheme!r}, it raised {raised}{hint}"
    return (f"should raise ValueError for the unknown scheme {scheme!r}, it returned a value "
            f"({returned!r}): only 'original' and 'modified' are schemes")


def _raised(fn: Callable, *args) -> tuple[str | None, object]:
    """(the name of the exception ``fn(*args)`` raised or None, what it returned). Called once the known schemes
    worked: a NotImplementedError here is the answer to an unknown scheme, not a function still to write."""
    try:
        return None, fn(*args)
    except Exception as exc:  # noqa: BLE001 - any error is reported by its type
        return type(exc).__name__, None


@check(points=2)
def check_top_level_reward(top_level_reward: Callable[[float, bool, str], float]) -> str:
    """top_level_reward(env_reward, achieved, scheme) -> float, as the library's top_reward."""
    for case, expected in TOP:  # the rules one by one, with what is wrong in words
        got = call(top_level_reward, *case)
        why = _reward_type(got) or _reward_why(got, case, expected)
        if why:
            fail(f"top_level_reward(env_reward={case[0]!r}, achieved={case[1]!r}, scheme={case[2]!r}): {why}")
    n = compare_on_table(top_level_reward, TOP, atol=1e-12)
    why = _reward_type(call(top_level_reward, 0, True, "original"))
    expect(why is None, f"top_level_reward(0, True, 'original'): {why}")
    for scheme in ("best", *UNKNOWN_SCHEMES[1:]):
        raised, returned = _raised(top_level_reward, 0.0, True, scheme)
        why = _refusal_why(raised, returned, scheme)
        if why:
            fail(f"top_level_reward(0.0, True, {scheme!r}) {why}")
    return f"{n} cases right, and the unknown scheme is refused"


def _q_value_why(new: float, case: dict) -> str:
    """Which rule of the update a wrong new value of q[state, goal] breaks, in words (wrong variants only)."""
    q, s, g, s2 = np.asarray(case["q"], dtype=np.float64), case["state"], case["goal"], case["next_state"]
    r, lr, gamma, over = float(case["reward"]), case.get("lr", 0.1), case.get("gamma", 0.95), case["episode_over"]
    old, best, index = q[s, g], q[s2].max(), int(q[s2].argmax())
    step = (lambda target, rate=lr: old + rate * (target - old))
    boot = 0.0 if over else gamma * best
    mistakes = [
        (not over and index not in (0, best), step(r + gamma * index),
         f"the bootstrap term is the best next value, max(q[next_state]) = {best:g}, not the index of the best next "
         f"goal, argmax(q[next_state]) = {index}"),
        (over and best != 0, step(r + gamma * best),
         "episode_over=True: there is no bootstrap term, the target is just reward; you added "
         "gamma * max(q[next_state])"),
        (not over and best != 0, step(r),
         "episode_over=False: the target is reward + gamma * max(q[next_state]); your update left out the "
         "bootstrap term" + (" (or used argmax(q[next_state]), the index of the best next goal, here 0, where its "
                             "value max(q[next_state]) belongs)" if index == 0 else "")),
        (not over and q[s2, g] != best, step(r + gamma * q[s2, g]),
         "the bootstrap term is the best next value, max(q[next_state]) over every goal, not q[next_state, goal]"),
        (not over and q[s].max() != best, step(r + gamma * q[s].max()),
         "the bootstrap term is max(q[next_state]), the row of the next state, not max(q[state])"),
        (not over and gamma != 1 and best != 0, step(r + best),
         "the bootstrap term is discounted: gamma * max(q[next_state])"),
        (lr != 1, r + boot,
         "you moved q[state, goal] all the way to the target: the step is lr times the TD error, "
         "q[state, goal] + lr * (target − q[state, goal])"),
        (old != 0, old + lr * (r + boot),
         "the TD error is target − q[state, goal]: you added lr * target without subtracting q[state, goal]"),
    ]
    for applies, value, why in mistakes:
        if applies and abs(new - value) <= 1e-9:
            return why
    return "the new q[state, goal] is wrong: q[state, goal] + lr * (target − q[state, goal])"


def _q_why(got, case: dict, value: float) -> str | None:
    """None when the student's table ``got`` is right for ``case`` (new q[state, goal] = ``value``); else why not."""
    before = np.asarray(case["q"], dtype=np.float64)
    s, g = case["state"], case["goal"]
    if not isinstance(got, np.ndarray):
        return f"should return the updated table as a NumPy array (n, n); you returned {type_name(got)}"
    if got.shape != before.shape:
        return f"returns the whole table, shape {before.shape}; got shape {got.shape}"
    if got.dtype.kind != "f":
        return (f"the table should stay a float array (n, n): you returned dtype {got.dtype}, which cannot hold "
                "the update; copy it with np.array(q, dtype=np.float64)")
    others = np.ones(before.shape, bool)
    others[s, g] = False
    if not np.allclose(got[others], before[others], rtol=0, atol=1e-12):
        return f"changed entries other than q[{s}, {g}]: one step updates only the (state, goal) it took"
    if not abs(float(got[s, g]) - value) <= 1e-9:
        return f"q[{s}, {g}] came out {float(got[s, g]):.6g}, expected {value:.6g}: " + _q_value_why(float(got[s, g]), case)
    return None


@check(points=2)
def check_q_learning_step(q_learning_step: Callable[..., np.ndarray]) -> str:
    """q_learning_step(q, state, goal, reward, next_state, episode_over, lr, gamma) -> updated table."""
    n = 0
    for case, value in q_cases():
        before = case["q"].copy()
        got = call(q_learning_step, **case)
        shown = ", ".join(f"{k}={v!r}" for k, v in case.items() if k != "q")
        why = _q_why(got, case, value)
        if why and "lr" not in case \
                and _q_why(call(q_learning_step, **case, lr=0.1, gamma=0.95), case, value) is None:
            why = "called without lr and gamma it should use the defaults lr=0.1, gamma=0.95, as with them given"
        if why:
            fail(f"q_learning_step(q={before.tolist()}, {shown}): {why}")
        n += 1
    from leo_tutorial.agent import TabularTopLevel

    rng = np.random.default_rng(0)
    top = TabularTopLevel(5, "original", lr=0.3, gamma=0.9)  # the original scheme: its reward is env_reward
    top.q = rng.normal(size=(5, 5))
    mine = top.q.copy()
    for _ in range(20):
        s, g, s2 = (int(v) for v in rng.integers(0, 5, 3))
        r, achieved, over = float(rng.random() < 0.1), bool(rng.random() < 0.4), bool(rng.random() < 0.2)
        top.learn(s, g, r, achieved, s2, over)
        mine = np.asarray(call(q_learning_step, mine, s, g, r, s2, over, lr=0.3, gamma=0.9))
    expect_close(mine, top.q, "after 20 steps in a row, your table vs TabularTopLevel.learn", atol=1e-9)
    return f"{n} cases right, and 20 steps in a row match the library's TabularTopLevel.learn"
