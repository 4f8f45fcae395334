"""Checks for notebook 01, the block world."""
from __future__ import annotations

import numpy as np

from leo_tutorial.checks._core import check, compare_on_cases, expect, for_all

_WS, _CENTER = 0.3, (0.5, 0.0)


def _pixel_to_world(row, col, size=128, workspace_size=_WS, center=_CENTER):
    ps = workspace_size / size
    return (center[0] - workspace_size / 2 + (row + 0.5) * ps, center[1] - workspace_size / 2 + (col + 0.5) * ps)


def _world_to_pixel(x, y, size=128, workspace_size=_WS, center=_CENTER):
    ps = workspace_size / size
    return (int(np.floor((x - center[0] + workspace_size / 2) / ps)),
            int(np.floor((y - center[1] + workspace_size / 2) / ps)))


@check(points=2)
def check_pixel_to_world(pixel_to_world):
    """pixel_to_world(row, col, size, workspace_size, center) -> (x, y) metres of the pixel centre."""
    cases = [(0, 0), (127, 127), (64, 0), (0, 64), (10, 100),
             {"row": 0, "col": 0, "size": 64}, {"row": 31, "col": 5, "size": 64, "workspace_size": 0.4},
             {"row": 3, "col": 2, "size": 8, "workspace_size": 0.3, "center": (0.0, 1.0)}]
    compare_on_cases(pixel_to_world, _pixel_to_world, cases=cases, atol=1e-9)
    return "every pixel centre lands where the camera sees it"


@check(points=2)
def check_world_to_pixel(world_to_pixel):
    """world_to_pixel(x, y, size, workspace_size, center) -> (row, col) integers."""
    cases = [(0.35001, -0.14999), (0.5, 0.0), (0.6499, 0.1499), (0.42, 0.07),
             {"x": 0.5, "y": 0.0, "size": 64}, {"x": 0.30, "y": -0.2, "size": 32, "workspace_size": 0.4}]
    compare_on_cases(world_to_pixel, _world_to_pixel, cases=cases)
    for_all(world_to_pixel, [(0.5, 0.0)], lambda args, out: all(isinstance(v, (int, np.integer)) for v in out),
            "returns integer pixel indices")
    # round trip: the centre of every pixel maps back to the same pixel
    rng = np.random.default_rng(0)
    for row, col in rng.integers(0, 128, size=(20, 2)):
        x, y = _pixel_to_world(row, col)
        got = tuple(int(v) for v in world_to_pixel(x, y))
        expect(got == (row, col), f"world_to_pixel({x:.5f}, {y:.5f}) should be ({row}, {col}) "
                                  f"(the centre of that pixel), got {got}")
    return "pixel -> world -> pixel is a round trip"
