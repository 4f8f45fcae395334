"""Checks for notebook 08 (h-DQN / h-SDQfD: the learned top level and its two reward schemes)."""
from __future__ import annotations

import numpy as np

from leo_tutorial.checks._core import call, check, compare_on_cases, expect, expect_close, fail

_SCHEMES = ("original", "modified")


def _top_level_reward(env_reward, achieved, scheme):
    if scheme == "original":
        return float(env_reward)
    return float(env_reward) + (0.0 if achieved else -1.0)


def _q_learning_step(q, state, goal, reward, next_state, episode_over, lr=0.1, gamma=0.95):
    q = np.array(q, dtype=np.float64)
    target = float(reward) + (0.0 if episode_over else gamma * q[int(next_state)].max())
    q[int(state), int(goal)] += lr * (target - q[int(state), int(goal)])
    return q


@check(points=2)
def check_top_level_reward(top_level_reward):
    """top_level_reward(env_reward, achieved, scheme) -> float, as the library's top_reward."""
    cases = [(r, a, s) for s in _SCHEMES for r in (0.0, 1.0) for a in (True, False)]
    cases += [(0, False, "modified"), (1, True, "original"), (np.float32(1.0), np.bool_(False), "modified"),
              (0.5, True, "modified")]
    n = compare_on_cases(top_level_reward, _top_level_reward, cases, atol=1e-12)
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
    from leo_tutorial.agent import top_reward

    for case in cases[:8]:
        expect(call(top_level_reward, *case) == top_reward(*case),
               f"top_level_reward{case} differs from the library's top_reward{case}")
    return f"{n} cases right, the unknown scheme is refused, and it agrees with leo_tutorial.agent.top_reward"


def _q_cases():
    rng = np.random.default_rng(8)
    cases = [
        (np.zeros((2, 2)), 1, 0, 0.0, 0, False),
        (np.zeros((3, 3)), 2, 1, -1.0, 2, False),
        (np.array([[0.0, 1.0], [2.0, -1.0]]), 0, 1, 0.0, 1, False),
        (np.array([[0.0, 1.0], [2.0, -1.0]]), 0, 1, 1.0, 1, True),
        (np.array([[0.5, 0.0], [0.0, 0.0]]), 1, 1, -1.0, 0, False),
    ]
    for _ in range(6):
        n = int(rng.integers(2, 8))
        cases.append((rng.normal(size=(n, n)).round(3), int(rng.integers(n)), int(rng.integers(n)),
                      float(rng.choice([-1.0, 0.0, 1.0])), int(rng.integers(n)), bool(rng.random() < 0.3)))
    full = [dict(q=c[0], state=c[1], goal=c[2], reward=c[3], next_state=c[4], episode_over=c[5]) for c in cases]
    full += [dict(q=cases[2][0], state=0, goal=1, reward=0.0, next_state=1, episode_over=False, lr=0.5, gamma=0.9),
             dict(q=cases[6][0], state=1, goal=0, reward=-1.0, next_state=0, episode_over=False, lr=1.0, gamma=0.5)]
    return full


@check(points=2)
def check_q_learning_step(q_learning_step):
    """q_learning_step(q, state, goal, reward, next_state, episode_over, lr, gamma) -> updated table."""
    n = compare_on_cases(q_learning_step, _q_learning_step, _q_cases(), atol=1e-9)
    q = np.array([[0.0, 1.0], [2.0, -1.0]])
    got = np.asarray(call(q_learning_step, q, 0, 1, 0.0, 1, False))
    expect(got.shape == q.shape, f"returns the whole table, shape {q.shape}; got shape {got.shape}")
    from leo_tutorial.agent import TabularTopLevel

    rng = np.random.default_rng(0)
    for scheme in _SCHEMES:
        top = TabularTopLevel(5, scheme, lr=0.3, gamma=0.9)
        top.q = rng.normal(size=(5, 5))
        mine = top.q.copy()
        for _ in range(20):
            s, g, s2 = (int(v) for v in rng.integers(0, 5, 3))
            r, achieved, over = float(rng.random() < 0.1), bool(rng.random() < 0.4), bool(rng.random() < 0.2)
            top.learn(s, g, r, achieved, s2, over)
            mine = np.asarray(call(q_learning_step, mine, s, g, _top_level_reward(r, achieved, scheme), s2, over,
                                   lr=0.3, gamma=0.9))
        expect_close(mine, top.q, f"after 20 steps with the {scheme} reward, your table vs TabularTopLevel.learn",
                     atol=1e-9)
    return f"{n} cases right, and 20 steps in a row match the library's TabularTopLevel.learn"
