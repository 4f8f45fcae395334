"""Checks for notebook 07, LEO: the goal update and the goal reward."""
from __future__ import annotations

import numpy as np

from leo_tutorial.checks._core import call, check, compare_on_table, expect, for_all


# expected values of fixed cases, from the grader-only reference (solutions/judges.py: the
# library's goals), which judges on fresh inputs; tests/test_grading_course.py keeps them in step
NEXT_GOAL = [((0,), 0), ((1,), 0), ((2,), 1), ((3,), 2), ((6,), 5), ((8,), 7), ((12,), 11), ((18,), 17),
             ((np.int64(5),), 4)]
# (goal, next_abstract_state, env_reward, truncated) -> (reward, achieved); the env pays 1 only
# for the finished structure (label 0)
GOAL_REWARD = [
    ((0, 0, 0.0, False), (-1.0, False)), ((0, 0, 0.0, True), (-1.0, False)), ((0, 0, 1.0, False), (1.0, True)),
    ((0, 0, 1.0, True), (1.0, True)), ((0, 1, 0.0, False), (-1.0, False)), ((0, 6, 0.0, True), (-1.0, False)),
    ((1, 0, 0.0, False), (-1.0, False)), ((1, 0, 1.0, False), (0.0, False)), ((1, 0, 1.0, True), (0.0, False)),
    ((1, 1, 0.0, False), (0.0, True)), ((1, 1, 0.0, True), (-1.0, False)), ((1, 2, 0.0, False), (-1.0, False)),
    ((3, 0, 1.0, False), (0.0, False)), ((3, 2, 0.0, False), (-1.0, False)), ((3, 3, 0.0, False), (0.0, True)),
    ((3, 3, 0.0, True), (-1.0, False)), ((3, 4, 0.0, False), (-1.0, False)), ((3, 6, 0.0, True), (-1.0, False)),
    ((5, 0, 1.0, True), (0.0, False)), ((5, 4, 0.0, False), (-1.0, False)), ((5, 5, 0.0, False), (0.0, True)),
    ((5, 5, 0.0, True), (-1.0, False)), ((5, 6, 0.0, False), (-1.0, False)), ((0, 2, 0.0, False), (-1.0, False)),
]


@check(points=1)
def check_next_goal(next_goal):
    """next_goal(abstract_state) -> int."""
    expect(call(next_goal, 0) == 0, f"next_goal(0) should be 0: the finished structure's goal stays 0 "
                                    f"(max(0 - 1, 0)); got {call(next_goal, 0)!r}")
    for_all(next_goal, [case for case, _ in NEXT_GOAL],
            lambda args, out: isinstance(out, (int, np.integer)) and not isinstance(out, bool), "return an int")
    n = compare_on_table(next_goal, NEXT_GOAL)
    return f"{n} states right: one step closer to done, never below 0"


def _compare(got, expected):
    if not isinstance(got, tuple) or len(got) != 2:
        return "should be a pair (reward, achieved)"
    reward, achieved = got
    if not isinstance(achieved, (bool, np.bool_)):
        return f"achieved should be a bool, got {type(achieved).__name__}"
    try:
        reward = float(reward)
    except (TypeError, ValueError):
        return f"reward should be a number, got {type(got[0]).__name__}"
    if bool(achieved) != expected[1]:
        return "achieved is wrong"
    if abs(reward - expected[0]) > 1e-9:
        return "reward is wrong"
    return None


@check(points=3)
def check_goal_reward(goal_reward):
    """goal_reward(goal, next_abstract_state, env_reward, truncated=False) -> (reward, achieved)."""
    got = call(goal_reward, 3, 3, 0.0, False)
    expect(isinstance(got, tuple) and len(got) == 2,
           f"goal_reward should return a pair (reward, achieved); goal_reward(3, 3, 0.0, False) returned {got!r}")
    expect(_compare(got, (0.0, True)) is None,
           f"goal 3 reached (next abstract state 3) should give (0.0, True); got {got!r}")
    got = call(goal_reward, 3, 4, 0.0, False)
    expect(_compare(got, (-1.0, False)) is None,
           f"goal 3 missed (next abstract state 4) should give (-1.0, False): reward env_reward - 1; got {got!r}")
    got = call(goal_reward, 0, 0, 0.0, False)
    expect(_compare(got, (-1.0, False)) is None,
           f"goal_reward(0, 0, 0.0) should be (-1.0, False): goal 0 (the finished structure) is achieved only "
           f"when the env pays its reward (env_reward > 0), not because the label says 0; got {got!r}")
    got = call(goal_reward, 3, 3, 0.0, True)
    expect(_compare(got, (-1.0, False)) is None,
           f"goal_reward(3, 3, 0.0, truncated=True) should be (-1.0, False): a goal reached on the last allowed "
           f"step counts as missed; got {got!r}")
    got = call(goal_reward, 0, 0, 1.0, True)
    expect(_compare(got, (1.0, True)) is None,
           f"goal_reward(0, 0, 1.0, truncated=True) should be (1.0, True): finishing the structure on the last "
           f"step is a success; got {got!r}")
    got = call(goal_reward, 2, 2, 0.0)
    expect(_compare(got, (0.0, True)) is None,
           f"goal_reward(2, 2, 0.0) with truncated left out should be (0.0, True): truncated defaults to False; "
           f"got {got!r}")
    n = compare_on_table(goal_reward, GOAL_REWARD, compare=_compare)
    return f"{n} cases right, last-step and finished-structure rules included"
