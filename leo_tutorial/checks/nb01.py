"""Checks for notebook 01, the block world."""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from leo_tutorial.checks._core import CheckFailure, call, check, compare_on_table, expect, for_all

# Expected values of fixed cases. They were computed with the grader's reference implementation,
# which lives in the grader-only solutions/judges.py and does not ship in this package (a student
# could import it otherwise); tests/test_grading_course.py checks that the two agree. The grader
# itself judges on fresh inputs it draws at grading time.
P2W = [
    ((0, 0), (0.35117187499999997, -0.148828125)),
    ((127, 127), (0.648828125, 0.148828125)),
    ((64, 0), (0.5011718749999999, -0.148828125)),
    ((0, 64), (0.35117187499999997, 0.001171874999999989)),
    ((10, 100), (0.37460937499999997, 0.085546875)),
    ({"row": 0, "col": 0, "size": 64}, (0.35234374999999996, -0.14765625)),
    ({"row": 31, "col": 5, "size": 64, "workspace_size": 0.4}, (0.496875, -0.16562500000000002)),
    ({"row": 3, "col": 2, "size": 8, "workspace_size": 0.3, "center": (0.0, 1.0)}, (-0.01874999999999999, 0.94375)),
]
# inside the workspace, outside it (negative indices: int() truncates towards 0, floor does not)
# and just either side of pixel borders
W2P = [
    ((0.35001, -0.14999), (0, 0)),
    ((0.5, 0.0), (64, 64)),
    ((0.6499, 0.1499), (127, 127)),
    ((0.42, 0.07), (29, 93)),
    ({"x": 0.5, "y": 0.0, "size": 64}, (32, 32)),
    ({"x": 0.3, "y": -0.2, "size": 32, "workspace_size": 0.4}, (0, 0)),
    ((0.34, -0.16), (-5, -5)),
    ((0.2, 0.0), (-64, 64)),
    ((0.5, -0.3), (64, -64)),
    ((0.349999, 0.0), (-1, 64)),
    ((0.5, -0.150001), (64, -1)),
    ((0.7, 0.2), (149, 149)),
    ((0.3734374, 0.0), (9, 64)),
    ((0.3734376, -0.14296885), (10, 2)),
]
# pixel centres (from the reference pixel_to_world) and their pixels
ROUND_TRIP = [((0.604296875, 0.041015625), (108, 81)), ((0.503515625, -0.069140625), (65, 34)),
              ((0.442578125, -0.137109375), (39, 5)), ((0.372265625, -0.144140625), (9, 2)),
              ((0.402734375, 0.094921875), (22, 104)), ((0.545703125, 0.123046875), (83, 116)),
              ((0.501171875, 0.031640625), (64, 77)), ((0.641796875, 0.069140625), (124, 93)),
              ((0.538671875, 0.012890625), (80, 69)), ((0.517578125, 0.130078125), (71, 119)),
              ((0.433203125, 0.094921875), (35, 104)), ((0.550390625, -0.148828125), (85, 0)),
              ((0.468359375, 0.106640625), (50, 109)), ((0.515234375, -0.139453125), (70, 4)),
              ((0.578515625, 0.069140625), (97, 93)), ((0.604296875, -0.097265625), (108, 22)),
              ((0.376953125, 0.108984375), (11, 110)), ((0.355859375, 0.012890625), (2, 69)),
              ((0.374609375, -0.059765625), (10, 38)), ((0.494140625, -0.022265625), (61, 54))]


@check(points=2)
def check_pixel_to_world(pixel_to_world: Callable[..., tuple[float, float]]) -> str:
    """pixel_to_world(row, col, size, workspace_size, center) -> (x, y) metres of the pixel centre."""
    compare_on_table(pixel_to_world, P2W, atol=1e-9)
    return "every pixel centre lands where the camera sees it"


def _truncation_hint(world_to_pixel) -> str:
    """A hint when the student's answers outside the workspace are the floor + 1: int() truncation."""
    for case, expected in W2P:
        if isinstance(case, tuple) and min(expected) < 0:
            try:
                got = tuple(int(v) for v in call(world_to_pixel, *case))
            except (CheckFailure, TypeError, ValueError):
                continue
            if got == tuple(e + 1 if e < 0 else e for e in expected):
                return ("\n  Outside the workspace indices are negative, and int() rounds them towards 0 "
                        "(int(-0.4) == 0): use np.floor, which rounds down (np.floor(-0.4) == -1).")
    return ""


@check(points=2)
def check_world_to_pixel(world_to_pixel: Callable[..., tuple[int, int]]) -> str:
    """world_to_pixel(x, y, size, workspace_size, center) -> (row, col) integers."""
    for_all(world_to_pixel, [(0.5, 0.0), (0.2, -0.3)],
            lambda args, out: all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in out),
            "return integer pixel indices")
    try:
        compare_on_table(world_to_pixel, W2P)
    except CheckFailure as exc:
        raise CheckFailure(f"{exc}{_truncation_hint(world_to_pixel)}") from None
    # round trip: the centre of every pixel maps back to the same pixel
    for (x, y), pixel in ROUND_TRIP:
        got = tuple(int(v) for v in world_to_pixel(x, y))
        expect(got == pixel, f"world_to_pixel({x:.5f}, {y:.5f}) should be {pixel} "
                             f"(the centre of that pixel), got {got}")
    return "pixel -> world -> pixel is a round trip"
