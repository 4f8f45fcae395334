"""Checks for notebook 02, expert observations."""
from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np

from leo_tutorial.checks._core import _fmt, check, expect, fail, sequence_problem, value_problem

KEYS = ("state", "steps_left", "action", "reward", "next_state", "next_steps_left", "done")


def deconstruction_case(n_actions: int) -> dict:
    """A deconstruction of ``n_actions`` steps whose states are named o0 .. oT and whose actions
    (row, col, rotation) are all different, so a mistake shows which index was used."""
    return {"observations": [f"o{t}" for t in range(n_actions + 1)],
            "actions": [(10 * t + 3, 100 - 7 * t, t % 16) for t in range(n_actions)]}


def _transition(state, steps_left, action, reward, next_state, next_steps_left, done) -> dict:
    return dict(zip(KEYS, (state, steps_left, action, reward, next_state, next_steps_left, done)))


# Expected values of fixed cases, written out (the reference implementation lives in the
# grader-only solutions/judges.py, tests/test_grading_course.py checks that the two agree; the
# grader judges on fresh deconstructions it draws at grading time). T = 4 comes first: there a
# list left in the deconstruction's order is told apart from a swapped (state, next_state) pair.
TRANSITIONS = [
    (4, [_transition("o4", 4, (33, 79, 3), 0.0, "o3", 3, False),
         _transition("o3", 3, (23, 86, 2), 0.0, "o2", 2, False),
         _transition("o2", 2, (13, 93, 1), 0.0, "o1", 1, False),
         _transition("o1", 1, (3, 100, 0), 1.0, "o0", 0, True)]),
    (2, [_transition("o2", 2, (13, 93, 1), 0.0, "o1", 1, False),
         _transition("o1", 1, (3, 100, 0), 1.0, "o0", 0, True)]),
    (6, [_transition("o6", 6, (53, 65, 5), 0.0, "o5", 5, False),
         _transition("o5", 5, (43, 72, 4), 0.0, "o4", 4, False),
         _transition("o4", 4, (33, 79, 3), 0.0, "o3", 3, False),
         _transition("o3", 3, (23, 86, 2), 0.0, "o2", 2, False),
         _transition("o2", 2, (13, 93, 1), 0.0, "o1", 1, False),
         _transition("o1", 1, (3, 100, 0), 1.0, "o0", 0, True)]),
    (1, [_transition("o1", 1, (3, 100, 0), 1.0, "o0", 0, True)]),
]


def _mutation_message(before: dict, after: dict, lists: dict | None = None) -> str | None:
    """What the student's function did to the deconstruction it was given, in words; None if nothing.

    ``lists``: the list objects the dict held when it was given, to tell a list changed in place from a
    new list assigned into the dict."""
    if not isinstance(after, dict) or set(after) != set(before):
        return (f"construction_transitions changed the deconstruction dict it was given: its keys are now "
                f"{sorted(after) if isinstance(after, dict) else _fmt(after)} (were {sorted(before)}). "
                "Read from it, do not assign into it or pop from it")
    for key in ("observations", "actions"):
        was, now = before[key], after[key]
        if now == was:
            continue
        rebound = lists is not None and after[key] is not lists.get(key)
        if rebound and now == was[::-1] and len(was) > 1:
            how = (f"is now in reverse order: you assigned a new list into the dict you were given "
                   f"(deconstruction[{key!r}] = ...), which the caller sees")
        elif now == was[::-1] and len(was) > 1:
            how = ("is now in reverse order: it was reversed in place (list.reverse() or "
                   f"{key}[:] = {key}[::-1] works on the caller's own list)")
        else:
            how = f"is now {_fmt(now)} (was {_fmt(was)})"
        return (f"construction_transitions changed the deconstruction it was given: deconstruction[{key!r}] {how}. "
                "The caller still needs the deconstruction in its own order (the notebook draws it, the library "
                f"compares with it): build new lists instead, e.g. {key}[::-1] or list(reversed({key}))")
    return None


def _call_keeping_a_copy(fn, deconstruction: dict, given: dict | None = None):
    """``fn(deconstruction)`` on a fresh copy (or on ``given``, an equal dict the caller keeps);
    (result, what it changed in its argument or None)."""
    given = copy.deepcopy(deconstruction) if given is None else given
    lists = dict(given)
    try:
        got = fn(given)
    except NotImplementedError:
        raise
    except Exception as exc:  # noqa: BLE001 - reported like call() does
        fail(f"construction_transitions({_fmt(deconstruction)}) raised {type(exc).__name__}: {exc}")
    return got, _mutation_message(deconstruction, given, lists)


#: each field's kind under the course's value rule (leo_tutorial.checks._core), and its name in messages
FIELDS = {"steps_left": ("int", "steps_left (a whole number, the abstract state)"),
          "next_steps_left": ("int", "next_steps_left (a whole number, the abstract state)"),
          "reward": ("float", "the reward (1.0 or 0.0)"), "done": ("bool", "done")}


def field_problem(key: str, value: object) -> str | None:
    """Why a transition's ``value`` for ``key`` is not of the kind the exercise states (the course's value
    rule); None when it is. The check and the grader's judge both ask this."""
    if key == "action":
        return sequence_problem(value, 3, "int", "the action (row, col, rotation)")
    if key == "reward" and isinstance(value, (bool, np.bool_)):
        return (f"the reward should be the number 1.0 or 0.0, got the bool {value} (that is done's job): give 1.0 "
                "on the finishing step, else 0.0")
    kind, what = FIELDS[key]
    return value_problem(value, kind, what)


def _as_action(value):
    try:
        out = tuple(int(v) for v in value)
    except (TypeError, ValueError):
        return None
    return out if len(out) == 3 else None


def _compare_transition(k: int, n: int, got: dict, want: dict, deconstruction: dict) -> None:
    """One transition against the expected one, with a message naming the mistake."""
    obs, acts = deconstruction["observations"], deconstruction["actions"]
    where = f"with T = {n} deconstruction steps, transition {k}"
    if got["state"] == want["next_state"] and got["next_state"] == want["state"]:
        fail(f"{where} goes from {got['state']!r} to {got['next_state']!r}: state and next_state are swapped. "
             f"In the construction the scene moves from {want['state']!r} to {want['next_state']!r} (towards o0, "
             "the built structure); the deconstruction went the other way")
    if got["state"] != want["state"]:
        if k == 0 and got["state"] == obs[0]:
            fail(f"{where} starts in {got['state']!r}, the built structure: the transitions are still in the "
                 f"deconstruction's order. The construction starts where the deconstruction ended, {obs[-1]!r} "
                 "(everything on the ground)")
        fail(f"{where} should start in {want['state']!r}, got {_fmt(got['state'])}")
    expect(got["next_state"] == want["next_state"],
           f"{where} starts in {want['state']!r}, so it should end in {want['next_state']!r}, got {_fmt(got['next_state'])}")
    action = _as_action(got["action"])
    expect(action is not None, f"{where}: the action should be the (row, col, rotation) triple, got {_fmt(got['action'])}")
    if action != want["action"]:
        used = [j for j, a in enumerate(acts) if tuple(a) == action]
        which = f" (that is deconstruction action {used[0]})" if used else ""
        right = acts.index(want["action"])
        fail(f"{where} goes {want['state']!r} -> {want['next_state']!r}; its action is the deconstruction action "
             f"taken between the same two scenes, deconstruction action {right} = {want['action']}; got {action}"
             f"{which}." + (" That is one off: states and actions do not share indices (a trajectory has one "
                            "state more than actions)" if used and abs(used[0] - right) == 1 else ""))
    why = field_problem("action", got["action"])
    expect(why is None, f"{where}: {why}")
    for key in ("steps_left", "next_steps_left"):
        why = field_problem(key, got[key])
        expect(why is None, f"{where}: {why}")
    if got["steps_left"] != want["steps_left"]:
        hint = (" (one off: the first construction state, everything on the ground, needs all T steps, "
                "the built structure needs 0)" if abs(got["steps_left"] - want["steps_left"]) == 1 else "")
        if got["steps_left"] == k and k != want["steps_left"]:
            hint = (f" (that is the number of steps done so far, k = {k}: the label counts the steps still "
                    "needed, T - k)")
        fail(f"{where} starts in {want['state']!r}, which needs {want['steps_left']} more steps; "
             f"steps_left is {got['steps_left']}{hint}")
    expect(got["next_steps_left"] == want["next_steps_left"],
           f"{where}: one step is done, so next_steps_left should be steps_left - 1 = {want['next_steps_left']}, "
           f"got {got['next_steps_left']}")
    why = field_problem("reward", got["reward"])
    expect(why is None, f"{where}: {why}")
    reward = float(got["reward"])
    if reward != want["reward"]:
        fail(f"{where}: the reward should be {want['reward']}, got {reward}. The task's reward is sparse: 1 on the "
             "transition that finishes the structure (the last one, into o0) and 0 on every other")
    why = field_problem("done", got["done"])
    expect(why is None, f"{where}: {why} (k == T - 1 is already a bool)")
    expect(bool(got["done"]) == want["done"],
           f"{where}: done should be {want['done']} (True only on the last transition, the one that finishes the "
           f"structure), got {_fmt(got['done'])}")


def _check_the_states_are_the_observations(construction_transitions: Callable[[dict], list[dict]]) -> None:
    """state / next_state are the observation objects themselves, not copies (dict observations, as the env's)."""
    given = {"observations": [{"heightmap": f"o{t}"} for t in range(3)], "actions": [(3, 100, 0), (13, 93, 1)]}
    observations = list(given["observations"])
    got, _ = _call_keeping_a_copy(construction_transitions, copy.deepcopy(given), given)
    expect(isinstance(got, (list, tuple)) and all(isinstance(t, dict) and set(t) == set(KEYS) for t in got),
           f"construction_transitions should return a list of dicts with the keys {list(KEYS)}, got {_fmt(got)}")
    for k, transition in enumerate(got):
        for key in ("state", "next_state"):
            expect(any(transition[key] is o for o in observations),
                   f"with dict observations (as the environment's), transition {k}'s {key} is {_fmt(transition[key])}, "
                   "a new object: state and next_state should be the observation objects themselves "
                   "(deconstruction['observations'][j]), not copies or conversions")


@check(points=4)
def check_construction_transitions(construction_transitions: Callable[[dict], list[dict]]) -> str:
    """construction_transitions(deconstruction) -> list of T dicts, in construction order."""
    for n, expected in TRANSITIONS:
        deconstruction = deconstruction_case(n)
        got, mutation = _call_keeping_a_copy(construction_transitions, deconstruction)
        if mutation:
            fail(mutation)
        expect(isinstance(got, (list, tuple)) and len(got) == n,
               f"construction_transitions should return a list of T = {n} transitions (one per action), got "
               f"{_fmt(got)}" + (f" of length {len(got)}" if hasattr(got, "__len__") else ""))
        for k, transition in enumerate(got):
            expect(isinstance(transition, dict) and set(transition) == set(KEYS),
                   f"transition {k} should be a dict with exactly the keys {list(KEYS)}, got "
                   f"{sorted(transition) if isinstance(transition, dict) else _fmt(transition)}")
        for k, (transition, want) in enumerate(zip(got, expected)):
            _compare_transition(k, n, transition, want, deconstruction)
    _check_the_states_are_the_observations(construction_transitions)
    return "the deconstruction read backwards is a construction, each step labelled with what is left"
