"""Checks for notebook 05, the ASR Q-networks."""
from __future__ import annotations

import numpy as np
import torch

from leo_tutorial.checks._core import call, check, compare_on_table, expect, for_all


class _ThetaAt:
    """A stand-in for Q_theta at a pixel: R values whose best index depends on (row, col)."""

    def __init__(self, n_rotations=16, tie=False):
        self.n_rotations, self.tie = n_rotations, tie

    def __call__(self, row, col):
        best = (3 * int(row) + int(col)) % self.n_rotations
        values = -np.abs(((np.arange(self.n_rotations) - best + self.n_rotations / 2) % self.n_rotations)
                         - self.n_rotations / 2).astype(np.float64)
        if self.tie:
            values[(best + 2) % self.n_rotations] = values[best]  # two best angles: the lower index wins
        return values

    def __repr__(self):
        return (f"q_theta_at (R={self.n_rotations}, best index (3*row + col) mod R"
                + (", tied with +2)" if self.tie else ")"))


def _maps(height, width, pick, place, seed, tie_pick=None):
    rng = np.random.default_rng(seed)
    maps = rng.uniform(-1.0, 0.0, size=(2, height, width))
    maps[0][pick] = 0.5
    maps[1][place] = 0.5
    if tie_pick is not None:
        maps[0][tie_pick] = 0.5
    return maps


def _cases():
    theta = _ThetaAt()
    return [
        (_maps(3, 4, (1, 2), (0, 3), 0), 0, theta),
        (_maps(3, 4, (1, 2), (0, 3), 0), 1, theta),
        (_maps(2, 5, (1, 4), (0, 1), 1), True, _ThetaAt(8)),
        (_maps(2, 5, (1, 4), (0, 1), 1), np.int64(0), _ThetaAt(8)),
        (_maps(5, 7, (4, 6), (2, 0), 2), 0, theta),
        (_maps(7, 3, (6, 0), (3, 2), 3), 1, _ThetaAt(16, tie=True)),
        (_maps(4, 4, (3, 1), (1, 1), 4, tie_pick=(0, 3)), 0, theta),   # a tie: the first in row-major order
        (_maps(4, 4, (2, 3), (1, 1), 5, tie_pick=(3, 0)), 0, theta),
        (_maps(16, 16, (9, 4), (12, 13), 6), 1, theta),
        (np.zeros((2, 3, 3)), 1, theta),                                  # all equal: pixel (0, 0)
    ]


# the greedy action of each case of _cases(), from the grader-only reference in solutions/judges.py
# (tests/test_grading_course.py keeps them in step); the grader judges on fresh inputs
GREEDY = [(1, 2, 5), (0, 3, 3), (0, 1, 1), (1, 4, 7), (4, 6, 2), (3, 2, 11), (0, 3, 3), (2, 3, 9), (12, 13, 1), (0, 0, 0)]


def _random_states(q_xy, batch, seed):
    """Random block-like heightmaps (metres), in-hand images, holding flags and goals."""
    g = torch.Generator().manual_seed(seed)
    size = 64
    heightmap = torch.zeros(batch, 1, size, size)
    for b in range(batch):
        for _ in range(3):
            r, c = (int(v) for v in torch.randint(4, size - 12, (2,), generator=g))
            heightmap[b, 0, r:r + 8, c:c + 8] += 0.03
    in_hand = torch.rand(batch, 1, 12, 12, generator=g) * 0.03
    holding = torch.tensor([b % 2 for b in range(batch)])
    goal = None
    if getattr(q_xy, "goal_conditioned", False):
        n = q_xy.n_classes
        goal = torch.zeros(batch, 2 * n)
        goal[torch.arange(batch), torch.randint(0, n, (batch,), generator=g)] = 1
        goal[torch.arange(batch), n + torch.randint(0, n, (batch,), generator=g)] = 1
    return heightmap, in_hand, holding, goal


@check(points=3)
def check_greedy_action_from_maps(greedy_action_from_maps, q_xy=None, q_theta=None):
    """greedy_action_from_maps(maps (2, H, W), holding, q_theta_at) -> (row, col, rot) ints.

    With ``q_xy`` and ``q_theta`` (the notebook's networks), the answer is also compared with
    the library's ``greedy_action`` on random states.
    """
    cases = _cases()
    maps = _maps(3, 4, (1, 2), (0, 3), 0)
    got = call(greedy_action_from_maps, maps, 0, _ThetaAt())
    expect(isinstance(got, (tuple, list)) and len(got) == 3,
           f"greedy_action_from_maps should return (row, col, rot), three numbers; got {got!r}")
    expect(tuple(int(v) for v in got[:2]) != (0, 3),
           "with holding=0 the gripper is empty, so it picks: take the argmax of maps[0] (the pick map), "
           "not maps[1] (the place map)")
    for_all(greedy_action_from_maps, cases[:2], lambda args, out: all(isinstance(v, (int, np.integer)) for v in out),
            "return three integers (row, col, rot)")
    got = call(greedy_action_from_maps, _maps(2, 5, (1, 4), (0, 1), 1), 0, _ThetaAt(8))
    expect(tuple(int(v) for v in got[:2]) == (1, 4),
           f"on a 2 x 5 pick map whose best pixel is (row 1, col 4) you returned {tuple(int(v) for v in got[:2])}: "
           "a flat index of an H x W map is row * W + col (np.unravel_index does it for you)")
    n = compare_on_table(greedy_action_from_maps, list(zip(cases, GREEDY)),
                         compare=lambda got, exp: None if tuple(int(v) for v in got) == exp else "wrong action")
    extra = ""
    if q_xy is not None and q_theta is not None:
        from leo_tutorial.networks import crop_patch, greedy_action

        heightmap, in_hand, holding, goal = _random_states(q_xy, 4, seed=7)
        for b in range(heightmap.shape[0]):
            # one state at a time, so that Q_theta sees exactly the batch greedy_action gives it
            hm, ih, g_b = heightmap[b:b + 1], in_hand[b:b + 1], None if goal is None else goal[b:b + 1]
            with torch.no_grad():
                maps, features = q_xy(hm, ih, g_b)
                expected = tuple(int(v) for v in greedy_action(q_xy, q_theta, hm, ih, holding[b:b + 1], g_b))

            def q_theta_at(r, c, hm=hm, ih=ih, features=features, g_b=g_b):
                patch = crop_patch(hm, torch.tensor([[int(r), int(c)]]), q_theta.patch_size)
                with torch.no_grad():
                    return q_theta(patch, ih, features, g_b)[0].float().numpy()

            got = call(greedy_action_from_maps, maps[0].float().numpy(), int(holding[b]), q_theta_at)
            expect(tuple(int(v) for v in got) == expected,
                   f"on the networks' maps for a random state with holding={int(holding[b])}, the library's "
                   f"greedy_action chooses {expected}, you chose {tuple(int(v) for v in got)}")
        extra = ", and on the real networks it chooses what greedy_action chooses"
    return f"{n} cases right{extra}"
