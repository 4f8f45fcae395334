"""Checks for notebook 01, the block world."""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from leo_tutorial.checks._core import (CheckFailure, _fmt, call, check, compare_on_table, expect, fail,
                                      sequence_problem)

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


PIXEL = 0.3 / 128  #: a pixel's side with the defaults (size 128, workspace_size 0.3)
CORNER = (0.35, -0.15)  #: the workspace's corner with the smallest x and y, with the default center (0.5, 0.0)


#: what each conversion returns, as the course's value rule names it (leo_tutorial.checks._core): the camera's
#: conversion hook (leo_tutorial.env.camera) and the judges accept exactly these
CENTRE, PIXEL_PAIR = "the pixel centre (x, y)", "the pixel (row, col)"


def pair_problem(out: object, kind: str) -> str | None:
    """Why ``out`` is not what the conversion returns (2 floats for pixel_to_world, 2 ints for world_to_pixel)."""
    if kind == "int" and isinstance(out, (tuple, list, np.ndarray)) and len(out) == 2 \
            and all(isinstance(v, (float, np.floating)) for v in out):
        return ("floats, but pixel indices are integers (np.floor gives a float such as 64.0): return "
                "int(np.floor(...)) for each")
    return sequence_problem(out, 2, kind, PIXEL_PAIR if kind == "int" else CENTRE)


def _close(got: object, want: tuple, tol: float = 1e-9) -> bool:
    try:
        return bool(np.allclose(np.asarray(got, dtype=float), want, rtol=0.0, atol=tol))
    except (TypeError, ValueError):
        return False


def _p2w_steps(pixel_to_world: Callable) -> None:
    """One row / one column further: where the pixel centre moves (the axes and the pixel's side)."""
    origin = np.asarray(call(pixel_to_world, 0, 0), dtype=float)
    down = np.asarray(call(pixel_to_world, 1, 0), dtype=float) - origin
    right = np.asarray(call(pixel_to_world, 0, 1), dtype=float) - origin
    if _close(down, (0.0, PIXEL)) and _close(right, (PIXEL, 0.0)):
        fail("rows follow world x and columns world y, but your x moves with the column and your y with the row: "
             "you swapped x and y (pixel_to_world(1, 0) should be one pixel further in x than pixel_to_world(0, 0))")
    if _close(down, (0.3 / 127, 0.0)):
        fail("a pixel is a square of side workspace_size / size (0.3 / 128 by default), but your pixels are "
             "workspace_size / (size - 1) wide: size pixels of that side would not fit in the workspace")
    expect(_close(down, (PIXEL, 0.0)) and _close(right, (0.0, PIXEL)),
           f"one row further should move x by one pixel side, workspace_size / size = {PIXEL:.8f} m, and leave y; "
           f"one column further moves y the same way. Yours: one row moves (x, y) by {_fmt(tuple(down))}, one "
           f"column by {_fmt(tuple(right))}")


def _p2w_origin(pixel_to_world: Callable) -> None:
    """Pixel (0, 0): the centre of the corner pixel with the smallest x and y."""
    origin = np.asarray(call(pixel_to_world, 0, 0), dtype=float)
    centre = (CORNER[0] + PIXEL / 2, CORNER[1] + PIXEL / 2)
    if _close(origin, CORNER):
        fail(f"pixel_to_world(0, 0) is {_fmt(tuple(origin))}, the pixel's corner: return its centre, half a pixel "
             f"further in x and in y ((row + 0.5) * workspace_size / size), {_fmt(centre)}")
    if _close(origin, (0.5 + PIXEL / 2, PIXEL / 2)):
        fail(f"pixel_to_world(0, 0) is {_fmt(tuple(origin))}, next to the workspace's centre: pixel (0, 0) is the "
             "corner with the smallest x and y, so start from center - workspace_size / 2 (the corner "
             f"{CORNER}) and add (row + 0.5) pixels")
    expect(_close(origin, centre), f"pixel (0, 0) is the corner pixel with the smallest x and y: its centre is half "
                                   f"a pixel inside the corner {CORNER}, at {_fmt(centre)}; got {_fmt(tuple(origin))}")


def _p2w_parameters(pixel_to_world: Callable) -> None:
    """size, workspace_size and center change the answer; center is (x, y), in that order."""
    default = call(pixel_to_world, 10, 20)
    for name, value in (("size", 64), ("workspace_size", 0.4), ("center", (0.0, 1.0))):
        got = call(pixel_to_world, 10, 20, **{name: value})
        if _close(got, tuple(np.asarray(default, dtype=float))):
            fail(f"pixel_to_world(10, 20, {name}={value!r}) gave {_fmt(got)}, the same as with the default {name}: "
                 f"your function ignores its {name} argument (a fixed number where {name} belongs)")
    got = call(pixel_to_world, 0, 0, size=128, workspace_size=0.3, center=(0.0, 1.0))
    if _close(got, (1.0 - 0.15 + PIXEL / 2, -0.15 + PIXEL / 2)):
        fail(f"pixel_to_world(0, 0, center=(0.0, 1.0)) gave {_fmt(got)}: center = (x, y), so x starts from center[0] "
             "and y from center[1]; you swapped them")


@check(points=2)
def check_pixel_to_world(pixel_to_world: Callable[..., tuple[float, float]]) -> str:
    """pixel_to_world(row, col, size, workspace_size, center) -> (x, y) metres of the pixel centre."""
    for args in ((0, 0), (10, 100)):
        why = pair_problem(call(pixel_to_world, *args), "float")
        if why:
            fail(f"pixel_to_world{args}: {why}")
    _p2w_steps(pixel_to_world)
    _p2w_parameters(pixel_to_world)
    _p2w_origin(pixel_to_world)
    compare_on_table(pixel_to_world, P2W, atol=1e-9)
    return "every pixel centre lands where the camera sees it"


TRUNCATION_HINT = ("\n  Outside the workspace indices are negative, and int() rounds them towards 0 "
                   "(int(-0.4) == 0): use np.floor, which rounds down (np.floor(-0.4) == -1).")


def _w2p_types(world_to_pixel: Callable) -> None:
    """A pair (row, col) of integers: not np.floor's floats."""
    for args in ((0.5, 0.0), (0.2, -0.3)):
        out = call(world_to_pixel, *args)
        why = pair_problem(out, "int")
        if why:
            fail(f"world_to_pixel{args} returned {_fmt(out)}: {why}")


def _w2p_probes(world_to_pixel: Callable) -> None:
    """Points whose pixels are obvious: the axes, the floor inside and outside, each parameter."""
    got = tuple(int(v) for v in call(world_to_pixel, 0.0, 1.0, center=(0.0, 1.0)))
    if got == (int(np.floor((0.0 - 1.0 + 0.15) / PIXEL)), int(np.floor((1.0 - 0.0 + 0.15) / PIXEL))):
        fail(f"world_to_pixel(0.0, 1.0, center=(0.0, 1.0)), the workspace's centre, should be (64, 64), got {got}: "
             "center = (x, y), so x is measured from center[0] and y from center[1]; you swapped them")
    inside = (CORNER[0] + 10.8 * PIXEL, CORNER[1] + 20.3 * PIXEL)  # pixel (10, 20), right half of its row
    got = tuple(int(v) for v in call(world_to_pixel, *inside))
    where = f"world_to_pixel({inside[0]:.6f}, {inside[1]:.6f})"
    if got == (20, 10):
        fail(f"{where} should be (10, 20), got (20, 10): rows follow world x and columns world y; you swapped them")
    if got == (11, 20):
        fail(f"{where} should be (10, 20), got (11, 20): the point lies in the right half of row 10's square (10.8 "
             "pixels from the corner), and round() sends it to 11. A point belongs to the pixel whose square holds "
             "it: use np.floor")
    expect(got == (10, 20), f"{where} is 10.8 pixels from the corner in x and 20.3 in y, so in pixel (10, 20); got "
                            f"{got}")
    outside = (CORNER[0] - 2.3 * PIXEL, CORNER[1] - 0.6 * PIXEL)  # outside the workspace: pixel (-3, -1)
    got = tuple(int(v) for v in call(world_to_pixel, *outside))
    where = f"world_to_pixel({outside[0]:.6f}, {outside[1]:.6f})"
    if got == (-2, 0):
        fail(f"{where}, a point outside the workspace, should be (-3, -1), got (-2, 0).{TRUNCATION_HINT}")
    expect(got == (-3, -1), f"{where} lies 2.3 pixels before the corner in x and 0.6 in y, outside the workspace: "
                            f"its pixel is (-3, -1) (np.floor rounds down), got {got}")
    default = call(world_to_pixel, *inside)
    for name, value in (("size", 64), ("workspace_size", 0.4), ("center", (0.0, 1.0))):
        got = call(world_to_pixel, *inside, **{name: value})
        if tuple(int(v) for v in got) == tuple(int(v) for v in default):
            fail(f"world_to_pixel({inside[0]:.6f}, {inside[1]:.6f}) gives {tuple(int(v) for v in default)} with {name}={value!r} as with the default "
                 f"{name}: your function ignores its {name} argument (a fixed number where {name} belongs)")


def _truncation_hint(world_to_pixel) -> str:
    """A hint when the student's answers outside the workspace are the floor + 1: int() truncation."""
    for case, expected in W2P:
        if isinstance(case, tuple) and min(expected) < 0:
            try:
                got = tuple(int(v) for v in call(world_to_pixel, *case))
            except (CheckFailure, TypeError, ValueError):
                continue
            if got == tuple(e + 1 if e < 0 else e for e in expected):
                return TRUNCATION_HINT
    return ""


@check(points=2)
def check_world_to_pixel(world_to_pixel: Callable[..., tuple[int, int]]) -> str:
    """world_to_pixel(x, y, size, workspace_size, center) -> (row, col) integers."""
    _w2p_types(world_to_pixel)
    _w2p_probes(world_to_pixel)
    try:
        compare_on_table(world_to_pixel, W2P)
    except CheckFailure as exc:
        raise CheckFailure(f"{exc}{_truncation_hint(world_to_pixel)}") from None
    # round trip: the centre of every pixel maps back to the same pixel
    for (x, y), pixel in ROUND_TRIP:
        got = tuple(int(v) for v in call(world_to_pixel, x, y))
        expect(got == pixel, f"world_to_pixel({x:.5f}, {y:.5f}) should be {pixel} "
                             f"(the centre of that pixel), got {got}")
    return "pixel -> world -> pixel is a round trip"
