"""Checks for notebook 03, symmetry."""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from leo_tutorial.checks._core import (call, check, compare_on_table, expect, fail, for_all, sequence_problem,
                                      value_problem)


# ------------------------------------------------------------------ exercise 1
def _grid(height, width):
    """A heightmap whose every pixel is different, so any wrong turn shows."""
    return (np.arange(height * width, dtype=np.float64).reshape(height, width) + 1.0) / 1000.0


# ((heightmap shape, action, quarter_turns, n_rotations), turned action) of fixed cases (heightmap
# = _grid(shape)), computed with the grader-only reference in solutions/judges.py, which composes
# the library's d4_transform_image / d4_transform_pixel / rotate_rotation_index; the grader itself
# judges on fresh inputs. tests/test_grading_course.py keeps the two in step.
RSA = [(((3, 3), (0, 0, 0), 0, 16), (0, 0, 0)), (((3, 3), (0, 2, 3), 1, 16), (0, 0, 11)),
       (((3, 3), (1, 2, 15), 2, 16), (1, 0, 15)), (((4, 4), (0, 1, 5), 3, 16), (1, 3, 13)),
       (((2, 3), (0, 2, 1), 1, 16), (0, 0, 9)), (((4, 6), (1, 5, 7), 1, 8), (0, 1, 3)),
       (((4, 6), (3, 0, 2), 3, 8), (0, 0, 6)), (((5, 2), (4, 1, 0), 2, 4), (0, 0, 0)),
       (((4, 4), (2, 1, 12), -1, 16), (1, 1, 4)), (((4, 4), (2, 1, 12), 5, 16), (2, 2, 4)),
       (((3, 5), (2, 4, 9), -6, 16), (0, 0, 9))]


def rsa_cases() -> list[tuple]:
    """The inputs of the stored cases ``RSA``: (state, action, k, n) with a numbered grid for the state."""
    return [(_grid(*shape), action, k, n) for (shape, action, k, n), _ in RSA]


def _as_result(out):
    """(array, (row, col, rot)) from whatever the student returned, or raise CheckFailure."""
    expect(isinstance(out, (tuple, list)) and len(out) == 2,
           "rotate_state_action should return a pair (turned_heightmap, (row, col, rot)); "
           f"got {type(out).__name__}" + (f" of length {len(out)}" if hasattr(out, "__len__") else ""))
    turned, action = out
    expect(hasattr(turned, "shape"), f"the turned heightmap should be an array, got {type(turned).__name__}")
    expect(hasattr(action, "__len__") and len(action) == 3,
           f"the turned action should be three numbers (row, col, rot), got {action!r}")
    return np.asarray(turned), action


def action_problem(action: object) -> str | None:
    """Why the turned action is not three ints (the course's value rule); None when it is. The check and the
    grader's judge both ask this."""
    if isinstance(action, (tuple, list, np.ndarray)) and len(action) == 3 \
            and any(isinstance(v, (float, np.floating)) for v in action):
        return (f"the turned action should be three ints, got {tuple(action)}: in Python 3 R / 2 is a float; use "
                "R // 2 (integer division)")
    return sequence_problem(action, 3, "int", "the turned action (row, col, rot)")


def _call_on(fn: Callable, *args: object) -> object:
    """``fn(*args)`` on the caller's own objects (no copies), a student error becoming a CheckFailure."""
    try:
        return fn(*args)
    except NotImplementedError:
        raise
    except Exception as exc:  # noqa: BLE001 - reported like call() does
        fail(f"{getattr(fn, '__name__', 'your function')}(...) raised {type(exc).__name__}: {exc}")


def _check_action_types(rotate_state_action: Callable) -> None:
    """The turned action is three Python ints (the exercise says so), the heightmap left as it was given."""
    hm = _grid(4, 4)
    given = hm.copy()
    _, action = _as_result(_call_on(rotate_state_action, given, (0, 1, 3), 1, 16))
    expect(np.array_equal(given, hm),
           "rotate_state_action changed the heightmap it was given (it was turned or overwritten in place): "
           "return a new turned array (np.rot90 returns one) and leave the caller's heightmap as it was")
    why = action_problem(action)
    expect(why is None, why)


def _check_pixel_rule(rotate_state_action: Callable) -> None:
    """The pixel of a non-square (H, W) map: (W - 1 - col, row) per quarter turn, the sides swapping each time."""
    _, (r, c, _) = _as_result(call(rotate_state_action, _grid(3, 5), (0, 0, 0), 1, 16))
    if (int(r), int(c)) == (2, 0):
        fail("for a (3, 5) heightmap and quarter_turns=1, pixel (0, 0) should land at (W - 1 - col, row) = (4, 0), "
             "got (2, 0): you used the height H = heightmap.shape[0] where the width W = heightmap.shape[1] belongs")
    _, (r, c, _) = _as_result(call(rotate_state_action, _grid(3, 5), (0, 1, 0), 2, 16))
    if (int(r), int(c)) == (4, 3):
        fail("for a (3, 5) heightmap and quarter_turns=2, pixel (0, 1) should land at (2, 3), got (4, 3): after "
             "each quarter turn the map's sides swap (a (3, 5) map becomes (5, 3)), so the next turn uses the "
             "turned map's width")


def _check_angle_rule(rotate_state_action: Callable) -> None:
    """rot' = (rot + k * R/2) mod R: by R/2 per quarter turn, for the R given, kept in 0 .. R - 1."""
    _, (_, _, rot) = _as_result(call(rotate_state_action, _grid(4, 4), (1, 2, 3), 1, 16))
    expect(int(rot) != 3, "for a quarter turn the gripper angle must turn with the scene: rotation index 3 "
                          "(angle 3·π/16) should become (3 + 16/2) mod 16 = 11, but it stayed 3")
    if int(rot) == 4:
        fail("a quarter turn (π/2) shifts the rotation index by R/2 = 8 steps of π/R, not by 1: rotation index 3 "
             "should become 11, got 4")
    _, (_, _, rot) = _as_result(call(rotate_state_action, _grid(4, 4), (1, 2, 15), 1, 16))
    if int(rot) == 23:
        fail("rotation index 15 turned by a quarter turn gave 23: rotation indices run over 0 .. R - 1 (angles "
             "modulo π), so take the result mod R: (15 + 8) mod 16 = 7")
    _, (_, _, rot) = _as_result(call(rotate_state_action, _grid(4, 4), (1, 2, 3), 1, 8))
    if int(rot) != 7:
        fail(f"with n_rotations=8 a quarter turn adds R/2 = 4: rotation index 3 should become 7, got {int(rot)}"
             + (": use n_rotations, not a fixed 16" if int(rot) in (3, 11) else ""))
    _, (_, _, rot) = _as_result(call(rotate_state_action, _grid(4, 4), (1, 2, 0), 2, 16))
    expect(int(rot) == 0, f"a half turn adds π to the gripper angle, the same grasp: rotation index 0 should stay 0 "
                          f"(mod R), got {rot}")


@check(points=3)
def check_rotate_state_action(rotate_state_action: Callable[..., tuple[np.ndarray, tuple[int, int, int]]]) -> str:
    """rotate_state_action(heightmap, action, quarter_turns, n_rotations) -> (turned map, (row, col, rot))."""
    # 1. the image: the world's +90 degrees is np.rot90(I, 1)
    hm = _grid(3, 4)
    turned, _ = _as_result(call(rotate_state_action, hm, (0, 0, 0), 1, 16))
    if turned.shape == (4, 3) and np.array_equal(turned, np.rot90(hm, -1)):
        fail("for quarter_turns=1 you turned the heightmap clockwise (np.rot90(I, -1)); the world's +90° "
             "(x axis onto y axis) is np.rot90(I, 1), counter-clockwise as imshow draws it")
    expect(turned.shape == (4, 3) and np.array_equal(turned, np.rot90(hm, 1)),
           f"for quarter_turns=1 a (3, 4) heightmap should become np.rot90(I, 1), shape (4, 3); got shape "
           f"{turned.shape}")

    _check_action_types(rotate_state_action)
    _check_angle_rule(rotate_state_action)  # 3. the gripper angle turns too

    # 2a. any integer number of quarter turns: only k mod 4 matters
    for k, same in ((-1, 3), (5, 1), (4, 0)):
        a = _as_result(call(rotate_state_action, _grid(3, 4), (0, 1, 2), k, 16))
        b = _as_result(call(rotate_state_action, _grid(3, 4), (0, 1, 2), same, 16))
        expect(a[0].shape == b[0].shape and np.array_equal(a[0], b[0]) and tuple(map(int, a[1])) == tuple(map(int, b[1])),
               f"quarter_turns={k} should give the same as quarter_turns={same} (four quarter turns are no turn "
               f"at all; use quarter_turns % 4), but got {tuple(map(int, a[1]))} instead of {tuple(map(int, b[1]))}")

    # 2. the pixel must point at the same spot of the turned map
    _check_pixel_rule(rotate_state_action)

    def same_spot(args, out):
        heightmap, action = args[0], args[1]
        t, (r, c, _) = _as_result(out)
        return 0 <= int(r) < t.shape[0] and 0 <= int(c) < t.shape[1] and t[int(r), int(c)] == heightmap[action[0], action[1]]

    for_all(rotate_state_action, [case for case in rsa_cases() if case[0].shape[0] < 10], same_spot,
            "move the pixel with the heightmap: turned_heightmap[row', col'] == heightmap[row, col]")


    # 4. everything: the image is np.rot90(I, k mod 4), the action as the stored cases say
    for (shape, action, k, n_rot), want in RSA:
        hm = _grid(*shape)
        turned, got = _as_result(call(rotate_state_action, hm, action, k, n_rot))
        expect(turned.shape == np.rot90(hm, k % 4).shape and np.array_equal(turned, np.rot90(hm, k % 4)),
               f"rotate_state_action(heightmap of shape {shape}, {action}, quarter_turns={k}, n_rotations={n_rot}): "
               f"the turned heightmap should be np.rot90(heightmap, {k % 4}), shape {np.rot90(hm, k % 4).shape}; "
               f"got shape {turned.shape}" + ("" if turned.shape != np.rot90(hm, k % 4).shape else ", other values"))
        why = action_problem(got)
        expect(why is None, why)
        expect(tuple(int(v) for v in got) == want,
               f"rotate_state_action(heightmap of shape {shape}, {action}, quarter_turns={k}, n_rotations={n_rot}): "
               f"the turned action should be {want}, got {tuple(int(v) for v in got)}")
    return f"{len(RSA)} turned (state, action) pairs right: the image, the pixel with it, the gripper angle"


# ------------------------------------------------------------------ exercise 2
class _Named:
    """A function with a readable name in check messages."""

    def __init__(self, name, fn):
        self.name, self.fn = name, fn

    def __call__(self, *args):
        return self.fn(*args)

    def __repr__(self):
        return self.name


def _turn(k):
    return _Named(f"rot90 k={k}", lambda t: torch.rot90(t, k, (-2, -1)))


def _fixed_conv(scale=1.0):
    g = torch.Generator().manual_seed(0)
    kernel = torch.randn(2, 1, 3, 3, generator=g)
    name = "a plain 3x3 convolution" if scale == 1 else f"{scale:g} x a plain 3x3 convolution"
    return _Named(name, lambda t: scale * torch.nn.functional.conv2d(t, kernel, padding=1))


def equivariance_cases() -> list[tuple]:
    """The inputs of the stored cases ``EE``: seeded random feature maps and the maps to test."""
    g = torch.Generator().manual_seed(1)
    x = torch.rand(1, 1, 5, 5, generator=g)
    x4 = torch.rand(2, 1, 4, 4, generator=g)
    ident = _Named("identity", lambda t: t)
    return [
        (ident, x, _turn(1), _turn(1)),
        (_Named("square", lambda t: t ** 2), x, _turn(1), _turn(1)),
        (_Named("transpose", lambda t: t.transpose(-2, -1)), x, _turn(1), _turn(-1)),
        (_Named("transpose", lambda t: t.transpose(-2, -1)), x, _turn(1), _turn(1)),
        (_fixed_conv(), x, _turn(1), _turn(1)),
        (_fixed_conv(1000.0), x, _turn(2), _turn(2)),
        (_Named("sum over the image", lambda t: t.sum(dim=(-2, -1))), x4, _turn(1), ident),
        (_Named("top-left pixel", lambda t: t[..., 0, 0]), x4, _turn(1), ident),
        (_Named("subsample every 2nd pixel", lambda t: t[..., ::2, ::2]), x4, _turn(1), _turn(1)),
        (_Named("zero", lambda t: 0 * t), x, _turn(1), _turn(1)),
    ]


# equivariance_error of each case of equivariance_cases() (torch's seeded generators make the inputs),
# from the grader-only reference in solutions/judges.py; tests/test_grading_course.py keeps them in step
EE = [0.0, 0.0, 0.0, 0.576198518, 0.811467111, 0.893715441, 0.0, 0.97857666, 0.985456049, 0.0]


def _float_problem(out: object) -> str | None:
    """Why ``out`` is not the Python float the exercise asks for (the course's value rule); None when it is."""
    return value_problem(out, "float", "the error")


def _probe_error(equivariance_error: Callable, f: Callable, x: torch.Tensor, t_in: Callable, t_out: Callable) -> float:
    out = call(equivariance_error, f, x, t_in, t_out)
    why = _float_problem(out)
    if why:
        fail(why)
    return out


def _check_error_formula(equivariance_error: Callable) -> None:
    """Each part of max |f(transform_in(x)) - transform_out(f(x))| / max |f(x)|, on inputs that single it out."""
    ident, zero = _Named("identity", lambda t: t), _Named("zero", lambda t: 0 * t)
    x = torch.rand(1, 1, 4, 4, generator=torch.Generator().manual_seed(2)) + 0.5
    same = _probe_error(equivariance_error, _fixed_conv(), x, _turn(1), _turn(1))
    scaled = _probe_error(equivariance_error, _fixed_conv(1000.0), x, _turn(1), _turn(1))
    expect(abs(same - scaled) <= 1e-5 * max(abs(same), 1e-6),
           f"the error should be relative (divide by max |f(x)|): 1000 x the same function gave {scaled!r} instead "
           f"of {same!r}")
    got = _probe_error(equivariance_error, ident, x, _turn(1), _turn(-1))
    if abs(got) < 1e-9:
        fail("with f the identity, transform_in a +90° turn and transform_out a -90° turn, f(transform_in(x)) and "
             "transform_out(f(x)) differ, yet you returned 0.0: turn the output f(x) with transform_out (how α "
             "acts on the output), not with transform_in")
    got = _probe_error(equivariance_error, ident, x, zero, ident)  # the difference is -x: error 1
    expect(got > 0, f"with f the identity and transform_in = 0·x the difference f(transform_in(x)) - "
                    f"transform_out(f(x)) = -x is negative everywhere and the error is 1.0; got {got!r}: take the "
                    "absolute value |…| before the max")
    got = _probe_error(equivariance_error, _Named("negate", lambda t: -t), x, zero, ident)  # f(x) = -x: error 1
    expect(got > 0 and abs(got - 1.0) < 1e-5,
           f"with f(t) = -t (outputs negative everywhere), transform_in = 0·x and transform_out the identity the "
           f"error is max |x| / max |-x| = 1.0; got {got!r}: divide by the largest absolute value, max |f(x)|")
    mask = torch.tensor([[2.0, 1.0], [1.0, 1.0]])
    got = _probe_error(equivariance_error, ident, torch.ones(1, 1, 2, 2), _Named("double one pixel", lambda t: t * mask),
                       ident)
    if abs(got - 0.25) < 1e-6:
        fail("on a 2 x 2 map of ones where transform_in doubles one pixel the error is 1.0 (the largest difference, "
             "1, over the largest |f(x)|, 1); got 0.25: use the max over the entries, not the mean")
    got = _probe_error(equivariance_error, zero, x, _turn(1), _turn(1))
    expect(got == got and abs(got) < 1e-9,
           f"for f(x) = 0 everywhere the error is 0.0 (divide by 1e-12 instead of 0, as the exercise says); got "
           f"{got!r}")
    corner = torch.zeros(1, 1, 3, 3)
    corner[..., -1, -1] = 1.0  # f(x) = x[0, 0] = 0, but the half turn brings the 1 to (0, 0)
    got = _probe_error(equivariance_error, _Named("top-left pixel", lambda t: t[..., 0, 0]), corner, _turn(2),
                       _Named("identity", lambda t: t))
    if abs(got) < 1e-9:
        fail("with f the top-left pixel, x zero except its bottom-right pixel and transform_in a half turn, f(x) = 0 "
             "everywhere but f(transform_in(x)) = 1: the function is not equivariant at all, yet you returned 0.0. "
             "Do not return 0 when f(x) is zero: divide by max(max |f(x)|, 1e-12) (.clamp_min(1e-12)), which gives "
             "1 / 1e-12 = 1e12 here")
    expect(abs(got - 1e12) <= 1e-5 * 1e12,
           f"with f the top-left pixel, x zero except its bottom-right pixel and transform_in a half turn, f(x) = 0 "
           f"and f(transform_in(x)) = 1, so the error is 1 / 1e-12 = 1e12 (divide by 1e-12 instead of 0); got {got!r}")


@check(points=2)
def check_equivariance_error(equivariance_error: Callable[..., float]) -> str:
    """equivariance_error(f, x, transform_in, transform_out) -> max |f(Tx) - T'f(x)| / max |f(x)|."""
    cases = equivariance_cases()
    _probe_error(equivariance_error, *cases[0])  # a Python float, not a tensor
    for_all(equivariance_error, cases, lambda args, out: _float_problem(out) is None,
            "return a Python float (use float(...) on a 0-d tensor)")
    _check_error_formula(equivariance_error)
    exact = [(case, value) for case, value in zip(cases, EE)]
    n = compare_on_table(equivariance_error, exact, rtol=1e-5, atol=1e-6)
    x = torch.rand(1, 1, 4, 4, requires_grad=True)
    out = call(equivariance_error, _Named("identity", lambda t: t), x, _turn(1), _turn(1))
    expect(not (isinstance(out, torch.Tensor) and out.requires_grad),
           "the error should not carry gradients: compute it under torch.no_grad() and return a float")
    return f"{n} functions measured right: equivariant ones give 0, the others their relative error"
