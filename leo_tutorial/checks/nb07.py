"""Checks for notebook 07, LEO: one step of LEO's fixed top level (goal, reward, done, reset)."""
from __future__ import annotations

from collections.abc import Callable

from leo_tutorial.checks._core import call, check, compare_on_table, expect, fail, value_problem

KEYS = ("abstract_state", "goal", "next_abstract_state", "reward", "done", "achieved", "reset")

# (abstract_state, next_abstract_state, env_reward, terminated, truncated) -> (goal, reward, achieved, reset),
# from the grader-only reference (solutions/judges.py: the library's agent.goals.leo_step), which judges
# on fresh inputs; tests/test_grading_course.py keeps them in step. The env pays 1 only for the
# finished structure (label 0) and then terminates.
LEO_STEP = [
    ((6, 5, 0.0, False, False), (5, 0.0, True, False)), ((6, 6, 0.0, False, False), (5, -1.0, False, True)),
    ((6, 4, 0.0, False, False), (5, -1.0, False, True)), ((5, 4, 0.0, False, False), (4, 0.0, True, False)),
    ((5, 4, 0.0, False, True), (4, -1.0, False, True)), ((3, 2, 0.0, False, False), (2, 0.0, True, False)),
    ((3, 6, 0.0, False, False), (2, -1.0, False, True)), ((2, 1, 0.0, False, False), (1, 0.0, True, False)),
    ((2, 1, 0.0, False, True), (1, -1.0, False, True)), ((1, 0, 1.0, True, False), (0, 1.0, True, True)),
    ((1, 0, 1.0, True, True), (0, 1.0, True, True)), ((1, 0, 0.0, False, False), (0, -1.0, False, True)),
    ((1, 2, 0.0, False, False), (0, -1.0, False, True)), ((0, 0, 0.0, False, False), (0, -1.0, False, True)),
    ((0, 0, 1.0, True, False), (0, 1.0, True, True)), ((0, 0, 0.0, False, True), (0, -1.0, False, True)),
    ((8, 7, 0.0, False, False), (7, 0.0, True, False)), ((12, 11, 0.0, False, False), (11, 0.0, True, False)),
    ((12, 12, 0.0, False, True), (11, -1.0, False, True)), ((18, 17, 0.0, False, False), (17, 0.0, True, False)),
    ((4, 3, 0.0, True, False), (3, 0.0, True, True)),
]


#: each value's kind under the course's value rule (leo_tutorial.checks._core)
KINDS = {"abstract_state": "int", "goal": "int", "next_abstract_state": "int", "reward": "float", "done": "float",
         "achieved": "bool", "reset": "bool"}


def _wrong_type(got: dict) -> str | None:
    """None when every value of the student's dict has the stated Python type; else which one does not."""
    for key in KEYS:
        why = value_problem(got[key], KINDS[key], repr(key))
        if why:
            return why
    return None


# More branches of the rules, checked one by one but not counted in the praise (the table above is):
# a missed goal on the step that finished the structure (reward env_reward − 1 = 0), goal 0 reached by the
# env's reward whatever the label, an achieved goal on the truncating step (reset), terminated on a reached goal.
LEO_STEP_MORE = [
    ((3, 0, 1.0, True, False), (2, 0.0, False, True)), ((2, 0, 1.0, True, False), (1, 0.0, False, True)),
    ((1, 2, 1.0, True, False), (0, 1.0, True, True)), ((1, 0, 1.0, False, True), (0, 1.0, True, True)),
    ((0, 3, 1.0, False, False), (0, 1.0, True, False)), ((3, 2, 0.0, True, False), (2, 0.0, True, True)),
]


def _why_not(got, case, expected) -> str | None:
    """None when ``got`` (the student's dict) is right for ``case``; else what is wrong, in words."""
    s, s_next, r, terminated, truncated = case
    goal, reward, achieved, reset = expected
    if not isinstance(got, dict):
        return f"should return a dict with the keys {list(KEYS)}; got {type(got).__name__}"
    missing = [k for k in KEYS if k not in got]
    if missing:
        return f"the dict lacks the keys {missing} (it needs {list(KEYS)})"
    extra = sorted(map(str, set(got) - set(KEYS)))
    if extra:
        return f"the dict has the extra keys {extra}: return exactly the seven keys {list(KEYS)}"
    why = _wrong_type(got)
    if why:
        return why
    if (int(got["abstract_state"]), int(got["next_abstract_state"])) == (s_next, s) and s != s_next:
        return ("'abstract_state' and 'next_abstract_state' are swapped: the buffer needs s̄ (before the action, "
                "for Q(s, a, ḡ)) and s̄' (after it, for the target's goal vector) in that order")
    if (int(got["abstract_state"]), int(got["next_abstract_state"])) != (s, s_next):
        return "'abstract_state' and 'next_abstract_state' should be the two abstract states you were given"
    if int(got["goal"]) != goal:
        if int(got["goal"]) == s:
            return f"the goal of s̄ = {s} is {goal}: one step closer to done, max(s̄ − 1, 0), not s̄ itself"
        if int(got["goal"]) < 0:
            return f"the goal of s̄ = {s} came out {got['goal']}: goals never go below 0, max(s̄ − 1, 0)"
        return f"the goal of s̄ = {s} should be max(s̄ − 1, 0) = {goal}; got {got['goal']}"
    if float(got["done"]) != 1.0:
        return ("'done' should be 1.0 for every LEO transition, reached or missed: the transition is terminal for "
                "its goal (the value of a goal is not bootstrapped past it)")
    if bool(got["achieved"]) != achieved:
        if truncated and not r > 0 and goal > 0 and s_next == goal:
            return ("the goal was reached on the step that truncates the episode: that counts as missed (there is "
                    "no next step to pursue the next goal), unless the structure is finished (env_reward > 0)")
        if goal == 0:
            return ("goal 0 (the finished structure) is achieved exactly when the env pays its reward "
                    f"(env_reward > 0), whatever the label says; here env_reward = {r}")
        return f"goal {goal} is achieved when s̄' == {goal} (and the step did not truncate); s̄' = {s_next}"
    if float(got["reward"]) != reward:
        if not achieved and float(got["reward"]) == r:
            return f"a missed goal pays env_reward − 1 = {reward:g}, not env_reward ({r:g}): the −1 is missing"
        if not achieved and r != 0 and float(got["reward"]) == -1.0:
            return (f"your reward ignores env_reward on a missed goal: it pays env_reward − 1 = {reward:g} here "
                    f"(env_reward = {r:g}), not a flat −1")
        if achieved and r != 0 and float(got["reward"]) == 0.0:
            return (f"your reward ignores env_reward on a reached goal: it pays env_reward = {r:g} here "
                    "(the finished structure's reward), not 0")
        if float(got["reward"]) == -reward:
            return f"the reward has the wrong sign: expected {reward:g}, got {got['reward']:g}"
        return f"the reward should be env_reward ({r:g}) if achieved, env_reward − 1 if not: {reward:g}"
    if bool(got["reset"]) != reset:
        if not achieved and not (terminated or truncated):
            return "LEO resets the environment after a missed goal: 'reset' should be True when the goal is missed"
        if truncated and not terminated:
            return ("truncated=True: this was the last step the episode allows, so the episode is over and 'reset' "
                    "should be True, even though the goal was achieved")
        if terminated or truncated:
            return "the episode is over (terminated or truncated): 'reset' should be True"
        return "after a reached goal LEO continues with the next goal in the same episode: 'reset' should be False"
    return None


@check(points=4)
def check_leo_step(leo_step: Callable[[int, int, float, bool, bool], dict]) -> str:
    """leo_step(abstract_state, next_abstract_state, env_reward, terminated, truncated) -> dict."""
    got = call(leo_step, 6, 5, 0.0, False, False)
    expect(isinstance(got, dict), f"leo_step should return a dict with the keys {list(KEYS)}; "
                                  f"leo_step(6, 5, 0.0, False, False) returned {got!r}")
    # the targeted tests first, in the order a student would meet the rules
    for case, expected in [*LEO_STEP, *LEO_STEP_MORE]:
        why = _why_not(call(leo_step, *case), case, expected)
        if why:
            s, s_next, r, terminated, truncated = case
            fail(f"leo_step(abstract_state={s}, next_abstract_state={s_next}, env_reward={r}, "
                 f"terminated={terminated}, truncated={truncated}): {why}")
    table = [(case, {"abstract_state": case[0], "goal": e[0], "next_abstract_state": case[1], "reward": e[1],
                     "done": 1.0, "achieved": e[2], "reset": e[3]}) for case, e in LEO_STEP]
    n = compare_on_table(leo_step, table, compare=lambda got, exp: None if isinstance(got, dict) and all(
        got.get(k) == v for k, v in exp.items()) else "wrong step")
    return f"{n} steps right: goal, reward, done, reset and the stored labels"
