"""Checks for notebook 02, expert observations."""
from __future__ import annotations

import numpy as np

from leo_tutorial.checks._core import check, compare_on_cases, expect


def _labels(n_actions):
    return list(range(n_actions, -1, -1))


def _reverse(states, actions):
    return list(states)[::-1], list(actions)[::-1]


@check(points=2)
def check_abstract_labels(abstract_labels):
    """abstract_labels(n_actions) -> labels of the n_actions + 1 states of a construction episode."""
    compare_on_cases(abstract_labels, lambda n: _labels(n), cases=[(0,), (1,), (2,), (6,), (10,)])
    return "the first state is furthest from the goal, the last is the goal (0)"


@check(points=3)
def check_reverse_trajectory(reverse_trajectory):
    """reverse_trajectory(states, actions) -> (construction states, construction actions)."""
    cases = [(["s0", "s1", "s2"], ["a0", "a1"]), (["s0", "s1"], ["a0"]),
             ([0, 1, 2, 3, 4], [(0, 0, 0), (1, 1, 1), (2, 2, 2), (3, 3, 3)])]
    for states, actions in cases:
        got = reverse_trajectory(list(states), list(actions))
        expect(isinstance(got, tuple) and len(got) == 2,
               "reverse_trajectory should return a pair (states, actions)")
    compare_on_cases(lambda s, a: tuple(map(list, reverse_trajectory(s, a))),
                     lambda s, a: tuple(map(list, _reverse(s, a))), cases=cases)
    states, actions = list(range(7)), [(k, k, k) for k in range(6)]
    rs, ra = reverse_trajectory(states, actions)
    expect(list(rs)[0] == states[-1] and list(ra)[0] == actions[-1],
           "the construction starts where the deconstruction ended, with its last action undone")
    expect(len(rs) == len(ra) + 1, "a trajectory has one more state than actions")
    expect(states == list(range(7)), "leave the lists you were given unchanged (return new ones)")
    return "deconstruction read backwards is a construction"
