"""Checks for notebook 08 (h-DQN / h-SDQfD: the learned top level and its two reward schemes)."""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from leo_tutorial.checks._core import call, check, compare_on_table, expect, expect_close, fail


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


@check(points=2)
def check_top_level_reward(top_level_reward: Callable[[float, bool, str], float]) -> str:
    """top_level_reward(env_reward, achieved, scheme) -> float, as the library's top_reward."""
    n = compare_on_table(top_level_reward, TOP, atol=1e-12)
    got = call(top_level_reward, 0, True, "original")
    expect(isinstance(got, float), f"returns a Python float (use float(...)), got {type(got).__name__} "
           "for top_level_reward(0, True, 'original')")
    try:
        top_level_reward(0.0, True, "best")
    except ValueError:
        pass
    except NotImplementedError:
        raise
    except Exception as exc:  # noqa: BLE001 - any other error is reported
        fail(f"top_level_reward(0.0, True, 'best') should raise ValueError, it raised {type(exc).__name__}")
    else:
        fail("top_level_reward(0.0, True, 'best') should raise ValueError (unknown scheme), it returned a value")
    return f"{n} cases right, and the unknown scheme is refused"


@check(points=2)
def check_q_learning_step(q_learning_step: Callable[..., np.ndarray]) -> str:
    """q_learning_step(q, state, goal, reward, next_state, episode_over, lr, gamma) -> updated table."""
    n = 0
    for case, value in q_cases():
        before = case["q"].copy()
        got = np.asarray(call(q_learning_step, **case), dtype=np.float64)
        expect(got.shape == before.shape, f"returns the whole table, shape {before.shape}; got shape {got.shape}")
        s, g = case["state"], case["goal"]
        shown = ", ".join(f"{k}={v!r}" for k, v in case.items() if k != "q")
        expect_close(got[s, g], value, f"q_learning_step(q={before.tolist()}, {shown}): the new q[{s}, {g}]",
                     atol=1e-9)
        others = np.ones(before.shape, bool)
        others[s, g] = False
        expect(np.array_equal(got[others], before[others]),
               f"q_learning_step(q={before.tolist()}, {shown}) changed entries other than q[{s}, {g}]: "
               "one step updates only the (state, goal) it took")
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
