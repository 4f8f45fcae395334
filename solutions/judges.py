"""Grader-only hidden tests of the course: reference implementations and fresh inputs.

``leo grade`` loads this file *in its own process* (never inside a student's kernel, whose
sandbox does not see ``solutions/``). For each exercise below it draws inputs with a
generator seeded freshly per grading run, has the student's function evaluated on them in
the student's kernel, and compares the returned values with the references here (see
:mod:`leo_tutorial.course.judge`). Nothing in this file ships in the ``leo_tutorial`` package
that students import; the checks there compare against stored values of fixed cases,
computed from these references (``tests/test_grading_course.py`` keeps the two in step).

Every graded cell of the course has an entry (``leo grade`` warns about any that has not).
"""
from __future__ import annotations

import math

import numpy as np

from leo_tutorial.checks.nb09 import (COURSE_RUN, FREE_FIELDS, RUN_LENGTHS, closest_difference, course_config,
                                      course_configs)
from leo_tutorial.course.agent_grade import AgentJudge, AgentOption
from leo_tutorial.course.judge import Judge

WORKSPACE, CENTER = 0.3, (0.5, 0.0)


# --------------------------------------------------------------------------- 01 the block world
def pixel_to_world(row, col, size=128, workspace_size=WORKSPACE, center=CENTER):
    pixel = workspace_size / size
    return (center[0] - workspace_size / 2 + (row + 0.5) * pixel, center[1] - workspace_size / 2 + (col + 0.5) * pixel)


def world_to_pixel(x, y, size=128, workspace_size=WORKSPACE, center=CENTER):
    pixel = workspace_size / size
    return (int(np.floor((x - center[0] + workspace_size / 2) / pixel)),
            int(np.floor((y - center[1] + workspace_size / 2) / pixel)))


class _Answer(tuple):
    """A reference answer (a tuple) that also carries what the common mistakes give on the same input.

    ``mistakes``: (reason, value) pairs; a judge's compare names the first mistake whose value the
    student's answer matches (and the reference does not), so the feedback says what is wrong.
    """

    mistakes: tuple = ()

    def __new__(cls, value, mistakes=()):
        answer = super().__new__(cls, value)
        answer.mistakes = tuple(mistakes)
        return answer


def _named_mistake(got, expected, rtol=0.0, atol=0.0, same=None):
    """The reason of the first of ``expected.mistakes`` that ``got`` matches (and the reference does not)."""
    from leo_tutorial.checks._core import _mismatch

    same = same or (lambda a, b: _mismatch(a, b, rtol, atol) is None)
    for reason, value in getattr(expected, "mistakes", ()):
        try:
            if not same(value, expected) and same(got, value):
                return reason
        except Exception:  # noqa: BLE001 - a value the comparison cannot read matches no mistake
            continue
    return None


def _p2w_answer(row, col, size=128, workspace_size=WORKSPACE, center=CENTER):
    """pixel_to_world's answer with what each mistake of the exercise's rules gives."""
    ws, half = workspace_size, workspace_size / 2
    right = pixel_to_world(row, col, size, ws, center)
    side = ws / (size - 1) if size > 1 else ws
    return _Answer(right, [
        ("rows follow world x and columns world y: you swapped x and y", pixel_to_world(col, row, size, ws, center)),
        ("you returned the pixel's corner, not its centre (add half a pixel: row + 0.5)",
         pixel_to_world(row - 0.5, col - 0.5, size, ws, center)),
        ("pixel (0, 0) is the corner with the smallest x and y: start from center - workspace_size / 2, not from "
         "the centre", (right[0] + half, right[1] + half)),
        ("your answer ignores size (a pixel's side is workspace_size / size)", pixel_to_world(row, col, 128, ws, center)),
        ("your answer ignores workspace_size", pixel_to_world(row, col, size, WORKSPACE, center)),
        ("your answer ignores center", pixel_to_world(row, col, size, ws, CENTER)),
        ("center = (x, y): you swapped center[0] and center[1]", pixel_to_world(row, col, size, ws, center[::-1])),
        ("a pixel's side is workspace_size / size, not workspace_size / (size - 1)",
         (center[0] - half + (row + 0.5) * side, center[1] - half + (col + 0.5) * side)),
    ])


def _p2w_compare(got, expected):
    from leo_tutorial.checks._core import _mismatch
    from leo_tutorial.checks.nb01 import pair_problem

    why = pair_problem(got, "float")  # the course's value rule, as the check and the camera apply it
    if why:
        return why

    if _mismatch(got, expected, 0.0, 1e-9) is None:
        return None
    return _named_mistake(got, expected, atol=1e-9) or "wrong pixel centre"


def _w2p_answer(x, y, size=128, workspace_size=WORKSPACE, center=CENTER):
    """world_to_pixel's answer with what each mistake of the exercise's rules gives."""
    ws = workspace_size
    u = (x - center[0] + ws / 2) / (ws / size)
    v = (y - center[1] + ws / 2) / (ws / size)
    right = world_to_pixel(x, y, size, ws, center)
    return _Answer(right, [
        ("rows follow world x and columns world y: you swapped row and col", right[::-1]),
        ("round() sends a point in the right half of a pixel to the next one: use np.floor", (round(u), round(v))),
        ("outside the workspace the indices are negative and int() rounds them towards 0: use np.floor",
         (int(u), int(v))),
        ("your answer ignores size", world_to_pixel(x, y, 128, ws, center)),
        ("your answer ignores workspace_size", world_to_pixel(x, y, size, WORKSPACE, center)),
        ("your answer ignores center", world_to_pixel(x, y, size, ws, CENTER)),
        ("center = (x, y): you swapped center[0] and center[1]", world_to_pixel(x, y, size, ws, center[::-1])),
    ])


def _pixels(rng):
    cases = [tuple(int(v) for v in rng.integers(0, 128, 2)) for _ in range(6)]
    for _ in range(4):
        size = int(rng.choice([16, 32, 64, 100]))
        cases.append({"row": int(rng.integers(0, size)), "col": int(rng.integers(0, size)), "size": size,
                      "workspace_size": float(rng.uniform(0.1, 0.6)),
                      "center": (float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)))})
    return cases


def _points(rng):
    """Points inside and outside the workspace (negative indices), none within 1e-6 pixel of a border."""
    cases = []
    for _ in range(12):
        size = int(rng.choice([32, 64, 128]))
        ws = float(rng.choice([0.3, 0.4]))
        pixel = ws / size
        idx = rng.integers(-size // 2, size + size // 2, 2) if len(cases) > 1 else rng.integers(-size // 2, 0, 2)
        frac = rng.uniform(0.55, 0.95, 2) if len(cases) < 4 else rng.uniform(0.05, 0.95, 2)
        center = CENTER if len(cases) % 2 else tuple(float(c) for c in rng.uniform(-1, 1, 2))
        x, y = ((idx + frac) * pixel + np.array(center) - ws / 2).tolist()
        cases.append({"x": float(x), "y": float(y), "size": size, "workspace_size": ws, "center": center})
    return cases


def _pixel_pair(got, expected):
    from leo_tutorial.checks.nb01 import pair_problem

    why = pair_problem(got, "int")  # the course's value rule, as the check and the camera apply it
    if why:
        return why
    if tuple(int(v) for v in got) == tuple(expected):
        return None
    return _named_mistake(tuple(int(v) for v in got), expected, same=lambda a, b: tuple(a) == tuple(b)) or "wrong pixel"


# --------------------------------------------------------------------------- 02 expert observations
def construction_transitions(deconstruction):
    observations, actions = deconstruction["observations"], deconstruction["actions"]
    T = len(actions)
    states, moves = list(observations)[::-1], list(actions)[::-1]
    return [{"state": states[k], "steps_left": T - k, "action": tuple(moves[k]), "reward": float(k == T - 1),
             "next_state": states[k + 1], "next_steps_left": T - k - 1, "done": k == T - 1} for k in range(T)]


def _deconstructions(rng):
    """Five deconstructions of 1..8 steps; states are distinct ints, actions (row, col, rotation)."""
    cases = []
    for i in range(5):
        n = int(rng.integers(3 if i < 2 else 1, 9))
        states = [int(v) for v in rng.choice(10_000, n + 1, replace=False)]
        actions = [tuple(int(v) for v in rng.integers(0, 128, 2)) + (int(rng.integers(0, 16)),) for _ in range(n)]
        cases.append(({"observations": states, "actions": actions},))
    return cases


# the student's transitions on observation objects (dicts, as the environment's), in the kernel: each state
# the student returns that is one of those objects comes back as its number, any other dict holding one (a
# copy, a conversion) as {"copy of": number}; what the function did to the deconstruction shows on the
# probe's argument (inputs_unchanged)
CT_BUILD = """
def _leo_ct_output(fn, deconstruction):
    numbers = list(deconstruction["observations"])
    objects = [{"observation": v} for v in numbers]
    pairs = list(zip(objects, numbers))
    given = dict(deconstruction, observations=objects)
    kept = given["observations"]
    out = fn(given)
    def back(value):
        for o, v in pairs:
            if value is o:
                return v
        if isinstance(value, dict) and set(value) == {"observation"}:
            return {"copy of": value["observation"]}
        return value
    for key in [k for k in deconstruction if k not in given]:
        del deconstruction[key]
    for key, value in given.items():
        if key != "observations":
            deconstruction[key] = value
        elif value is kept:
            deconstruction[key][:] = [back(v) for v in value]
        else:
            deconstruction[key] = [back(v) for v in value] if isinstance(value, list) else value
    if isinstance(out, (list, tuple)):
        out = type(out)({**t, **{k: back(t[k]) for k in ("state", "next_state") if k in t}}
                        if isinstance(t, dict) else t for t in out)
    return out
"""


def _transitions_compare(got, expected):
    n = len(expected)
    if not isinstance(got, (list, tuple)):
        return f"should return a list of the {n} transitions, got {type(got).__name__}"
    if len(got) != n:
        return f"should return one transition per action, {n}, got {len(got)}"
    for k, (g, e) in enumerate(zip(got, expected)):
        if not isinstance(g, dict):
            return f"transition {k} should be a dict, got {type(g).__name__}"
        if set(g) != set(e):
            missing, extra = sorted(set(e) - set(g)), sorted(map(str, set(g) - set(e)))
            return f"transition {k} should have exactly the keys {sorted(e)} (missing {missing}, extra {extra})"
        reason = _transition_reason(k, g, e, expected)
        if reason:
            return f"transition {k}: {reason}"
    return None


def _transition_reason(k, g, e, expected):
    """What is wrong with transition ``k`` of the student's list, in the exercise's words; None if right."""
    if any(isinstance(g[key], dict) and "copy of" in g[key] for key in ("state", "next_state")):
        return ("state and next_state should be the observation objects themselves "
                "(deconstruction['observations'][j]), not copies or conversions")
    if g["state"] == e["next_state"] and g["next_state"] == e["state"]:
        return "state and next_state are swapped (the construction goes towards the built structure, o_0)"
    if g["state"] != e["state"]:
        if k == 0 and g["state"] == expected[-1]["next_state"]:
            return ("starts in the built structure: the transitions are still in the deconstruction's order (the "
                    "construction starts where the deconstruction ended)")
        return "wrong state"
    if g["next_state"] != e["next_state"]:
        return "wrong next_state (the scene after the step)"
    try:
        action = tuple(int(v) for v in g["action"])
    except (TypeError, ValueError):
        return "the action should be the (row, col, rotation) triple"
    if action != e["action"]:
        near = [j for j in (k - 1, k + 1) if 0 <= j < len(expected) and expected[j]["action"] == action]
        if near:
            return ("one off: the action is the deconstruction action between the same two scenes (a trajectory has "
                    "one state more than actions)")
        if any(other["action"] == action for other in expected):
            return ("the action of another step: it is the deconstruction action taken between the same two scenes, "
                    "in the other direction")
        return "wrong action"
    from leo_tutorial.checks.nb02 import field_problem  # the course's value rule, as the check applies it

    why = field_problem("action", g["action"]) or field_problem("steps_left", g["steps_left"]) \
        or field_problem("next_steps_left", g["next_steps_left"])
    if why:
        return why
    if g["steps_left"] != e["steps_left"]:
        if g["steps_left"] == k:
            return "steps_left counts the steps done so far; it should count the steps still needed, T - k"
        return ("steps_left one off (the first construction state needs all T steps, the built structure 0)"
                if abs(g["steps_left"] - e["steps_left"]) == 1 else "wrong steps_left")
    if g["next_steps_left"] != e["next_steps_left"]:
        return "next_steps_left should be steps_left - 1 (one step is done)"
    why = field_problem("reward", g["reward"])
    if why:
        return why
    if float(g["reward"]) != e["reward"]:
        return "the reward is 1.0 only on the step that finishes the structure (the last), 0.0 on every other"
    why = field_problem("done", g["done"])
    if why:
        return why
    if bool(g["done"]) != e["done"]:
        return "done is True only on the step that finishes the structure (the last), False on every other"
    return None


# --------------------------------------------------------------------------- 03 symmetry
def rotate_state_action(heightmap, action, quarter_turns, n_rotations=16):
    """The library's group actions (the ones the networks are tested with), composed."""
    import torch

    from leo_tutorial.networks.symmetry import d4_transform_image, d4_transform_pixel, rotate_rotation_index

    k = quarter_turns % 4
    height, width = np.asarray(heightmap).shape
    turned = d4_transform_image(torch.from_numpy(np.ascontiguousarray(heightmap)), k).numpy()
    row, col = d4_transform_pixel(torch.tensor([int(action[0]), int(action[1])]), k, height, width).tolist()
    rot = rotate_rotation_index(int(action[2]), k * (n_rotations // 2), n_rotations)
    return turned, (int(row), int(col), int(rot))


def _rsa_cases(rng):
    """Heightmaps whose every pixel differs (any wrong turn shows), any number of quarter turns."""
    cases = []
    for i in range(10):
        h, w = (int(v) for v in rng.integers(1, 9, 2))
        if i == 0:  # square (an in-place turn works there), the angle near R (mod R shows)
            w = h = int(rng.integers(2, 9))
        elif i < 4:  # not square, turned -1 / 1 / 2 times (the pixel rule's width and the sides' swap show)
            h, w = int(rng.integers(2, 5)), int(rng.integers(5, 9))
        heightmap = (rng.permutation(h * w).reshape(h, w) + 1.0) / 1000.0
        n_rotations = (8, 4, 16)[i] if i < 3 else int(rng.choice([4, 8, 16]))
        rot = n_rotations - 1 if i == 0 else int(rng.integers(n_rotations))
        action = (int(rng.integers(h)), int(rng.integers(w)), rot)
        k = (1, -1, 1, 2)[i] if i < 4 else int(rng.integers(-6, 7))
        cases.append((heightmap, action, k, n_rotations))
    return cases


def _rsa_pixel(row, col, k, height, width, *, swap_sides=True, use_height=False):
    """The pixel turned k counter-clockwise quarter turns, with the mistakes of the rule as options."""
    for _ in range(k):
        row, col = (height if use_height else width) - 1 - col, row
        if swap_sides:
            height, width = width, height
    return row, col


def _rsa_answer(heightmap, action, quarter_turns, n_rotations=16):
    """rotate_state_action's answer with what each mistake of the exercise's rules gives, as (image, action)
    pairs (None: that part as the answer's)."""
    turned, right = rotate_state_action(heightmap, action, quarter_turns, n_rotations)
    hm, k, n = np.asarray(heightmap), quarter_turns % 4, n_rotations
    (row, col, rot), (r2, c2, rot2) = (int(v) for v in action), right
    height, width = hm.shape
    mistakes = [
        ("you turned the heightmap clockwise (np.rot90(I, -k)); the world's +90° is np.rot90(I, 1)",
         (np.rot90(hm, -k), None)),
        ("the heightmap was not turned", (hm, None)),
        ("a transpose is a mirror flip, not a turn: use np.rot90(I, k)", (hm.T, None)),
        *([(f"the rotation index did not turn by R/2 = {n // 2} for n_rotations = {n} (a fixed shift of 8, as for "
            "R = 16, leaves it unchanged mod R): use n_rotations", (None, (r2, c2, rot)))] if n != 16 else []),
        ("the gripper angle did not turn with the scene (rot' = (rot + k·R/2) mod R)", (None, (r2, c2, rot))),
        ("a quarter turn shifts the rotation index by R/2, not by 1", (None, (r2, c2, (rot + k) % n))),
        ("the rotation index shift ignores n_rotations (a fixed 16 where R belongs)",
         (None, (r2, c2, (rot + k * 8) % n))),
        ("take the rotation index mod R (indices run over 0 .. R - 1)", (None, (r2, c2, rot + k * (n // 2)))),
        ("quarter_turns can be negative: turn the pixel quarter_turns % 4 times",
         (None, (*_rsa_pixel(row, col, max(quarter_turns, 0), height, width), rot2))),
        ("the pixel did not move with the heightmap", (None, (row, col, rot2))),
        ("a pixel (row, col) of an (H, W) map lands at (W - 1 - col, row): you used H",
         (None, (*_rsa_pixel(row, col, k, height, width, use_height=True), rot2))),
        ("after each quarter turn the map's sides swap: the next turn uses the turned map's width",
         (None, (*_rsa_pixel(row, col, k, height, width, swap_sides=False), rot2))),
    ]
    return _Answer((turned, right), mistakes)


def _rsa_mistake(turned, action, expected):
    """The reason of the first mistake of ``expected`` that the student's (turned, action) matches."""
    image, right = expected
    for reason, (m_image, m_action) in getattr(expected, "mistakes", ()):
        if m_image is not None and m_image.shape == turned.shape and not (
                m_image.shape == image.shape and np.array_equal(m_image, image)) and np.array_equal(turned, m_image):
            return reason
        if m_action is not None and tuple(m_action) != right and tuple(action) == tuple(m_action):
            return reason
    return None


def _rsa_compare(got, expected):
    if not isinstance(got, (tuple, list)) or len(got) != 2:
        return "should return a pair (turned_heightmap, (row, col, rot))"
    turned, action = got
    if not isinstance(turned, np.ndarray):
        return f"the turned heightmap should be an array, got {type(turned).__name__}"
    from leo_tutorial.checks.nb03 import action_problem  # the course's value rule, as the check applies it

    why = action_problem(action)
    if why:
        return why
    image_right = turned.shape == expected[0].shape and np.array_equal(turned, expected[0])
    if image_right and tuple(action) == expected[1]:
        return None
    reason = _rsa_mistake(turned, tuple(action), expected)
    if reason:
        return reason
    if turned.shape != expected[0].shape:
        return f"turned heightmap: expected shape {expected[0].shape}, got {turned.shape}"
    return "turned heightmap differs" if not image_right else "wrong turned action"


# The functions and transforms of equivariance_error's inputs, built from plain descriptions
# (the cases cross into the kernel as JSON): this text runs in the grader and in the probe.
EE_BUILD = """
def _leo_ee_function(desc):
    import torch
    kind = desc[0]
    if kind == "identity":
        return lambda t: t
    if kind == "square":
        return lambda t: t ** 2
    if kind == "transpose":
        return lambda t: t.transpose(-2, -1)
    if kind == "conv":
        weight, scale = torch.tensor(desc[1], dtype=torch.float32), float(desc[2])
        return lambda t: scale * torch.nn.functional.conv2d(t, weight, padding=weight.shape[-1] // 2)
    if kind == "sum":
        return lambda t: t.sum(dim=(-2, -1))
    if kind == "corner":
        return lambda t: t[..., 0, 0]
    if kind == "subsample":
        return lambda t: t[..., ::2, ::2]
    if kind == "zero":
        return lambda t: 0 * t
    raise ValueError(f"unknown function {kind!r}")


def _leo_ee_transform(desc):
    import torch
    if desc[0] == "rot":
        return lambda t: torch.rot90(t, int(desc[1]), (-2, -1))
    if desc[0] == "flip":
        return lambda t: torch.flip(t, (-1,))
    return lambda t: t


def _leo_ee_call(fn, f, x, transform_in, transform_out):
    import torch
    return fn(_leo_ee_function(f), torch.tensor(x, dtype=torch.float32), _leo_ee_transform(transform_in),
              _leo_ee_transform(transform_out))
"""
_ee: dict = {}
exec(compile(EE_BUILD, "<equivariance_error inputs>", "exec"), _ee)  # noqa: S102 - our own text


def tensor_equivariance_error(f, x, transform_in, transform_out):
    """The reference on a real function, tensor and transforms (the notebook's signature, what its check calls)."""
    import torch

    with torch.no_grad():
        y = f(x)
        diff = f(transform_in(x)) - transform_out(y)
        return float(diff.abs().max() / y.abs().max().clamp_min(1e-12))


def equivariance_error(f, x, transform_in, transform_out):
    """The reference on the described inputs (what the probe's call gives the student's function)."""
    return _ee["_leo_ee_call"](tensor_equivariance_error, f, x, transform_in, transform_out)


class _FloatAnswer(float):
    """A reference number that also carries what the common mistakes give (see :class:`_Answer`)."""

    mistakes: tuple = ()

    def __new__(cls, value, mistakes=()):
        answer = super().__new__(cls, value)
        answer.mistakes = tuple(mistakes)
        return answer


def _ee_mistakes(f, x, t_in, t_out):
    """(reason, value) of each mistake of the exercise's formula, on real functions and tensors."""
    import torch

    with torch.no_grad():
        y, moved = f(x), f(t_in(x))
        diff, scale = moved - t_out(y), y.abs().max().clamp_min(1e-12)
        return [
            ("the error should be relative: divide by max |f(x)|", float(diff.abs().max())),
            ("use the largest difference and the largest |f(x)| (max), not the mean",
             float(diff.abs().mean() / y.abs().mean().clamp_min(1e-12))),
            ("take |…| of the difference before the max", float(diff.max() / scale)),
            ("divide by the largest absolute value max |f(x)|, not by max f(x)",
             float(diff.abs().max() / y.max().clamp_min(1e-12))),
            ("if f(x) is zero everywhere divide by 1e-12 instead of 0", float(diff.abs().max() / y.abs().max())),
            ("f(x) is zero everywhere but f(transform_in(x)) is not, yet you returned 0.0: do not return 0 when f(x) "
             "is zero, divide by max(max |f(x)|, 1e-12) (.clamp_min(1e-12))",
             0.0 if float(y.abs().max()) == 0 else float(diff.abs().max() / scale)),
        ] + ([("turn the output f(x) with transform_out, not with transform_in",
               float((moved - t_in(y)).abs().max() / scale))] if y.shape == x.shape else [])


def _ee_answer(f, x, transform_in, transform_out):
    """equivariance_error's answer on the described inputs, with what each mistake gives."""
    value = equivariance_error(f, x, transform_in, transform_out)
    mistakes = _ee["_leo_ee_call"](_ee_mistakes, f, x, transform_in, transform_out)
    return _FloatAnswer(value, mistakes)


def _ee_cases(rng):
    cases = []
    kinds = ["identity", "square", "transpose", "conv", "conv", "sum", "corner", "subsample", "zero"]
    for kind in rng.permutation(kinds).tolist():
        size = int(rng.choice([4, 6])) if kind == "subsample" else int(rng.integers(3, 8))
        x = rng.uniform(0.0, 1.0, size=(int(rng.integers(1, 3)), 1, size, size)).astype(np.float32)
        if kind == "conv":
            weight = rng.normal(size=(2, 1, 3, 3))
            if rng.random() < 0.5:  # a kernel that is symmetric under the quarter turn: equivariant
                weight = sum(np.rot90(weight, k, (-2, -1)) for k in range(4))
            f = ("conv", np.round(weight, 3).tolist(), float(rng.choice([1.0, 1000.0])))
        else:
            f = (kind,)
        k = int(rng.integers(1, 4))
        k = 1 if kind == "transpose" and k == 2 else k  # a half turn is its own inverse: transform_in would pass
        turn = ("rot", k)
        out = {"transpose": ("rot", -k), "sum": ("id",), "corner": ("id",)}.get(kind, turn)
        if rng.random() < 0.2 and kind != "transpose":
            turn, out = ("flip",), ("flip",)
        cases.append((f, x, turn, out))
    # f(x) = 0 everywhere, f(transform_in(x)) not: the 1e-12 guard, not a 0 (the top-left pixel, x zero but
    # for its bottom-right pixel, which a half turn brings to the top left)
    x = np.zeros((1, 1, int(rng.integers(2, 7)), int(rng.integers(2, 7))), dtype=np.float32)
    x[..., -1, -1] = rng.uniform(0.5, 1.0)
    return cases + [(("corner",), x, ("rot", 2), ("id",))]


def _number_compare(got, expected):
    from leo_tutorial.checks._core import value_problem

    why = value_problem(got, "float", "the error")  # the course's value rule (a torch tensor crosses as an array)
    if why:
        return why

    def close(a, b):
        if math.isinf(a) or math.isinf(b):
            return a == b
        return (math.isnan(a) and math.isnan(b)) or abs(float(a) - float(b)) <= 1e-6 + 1e-5 * abs(float(b))

    if close(got, expected):
        return None
    return _named_mistake(got, expected, same=close) or "wrong error"


# --------------------------------------------------------------------------- 04 the state abstractor
class _TaggedArray(np.ndarray):
    """A reference array that also carries ``wrong``: what the usual mistakes give on the same inputs."""


class _TaggedTuple(tuple):
    """A reference tuple that also carries ``wrong`` (see :class:`_TaggedArray`)."""


def _tagged(value, **wrong):
    """``value`` (an array or a tuple) tagged with the wrong answers' values on its inputs, by message."""
    out = np.asarray(value).view(_TaggedArray) if isinstance(value, np.ndarray) else _TaggedTuple(value)
    out.wrong = wrong
    return out


def _known_mistake(got, expected, atol=1e-5, rtol=1e-5):
    """The message of the first known wrong answer that ``got`` matches, else None."""
    for message, value in getattr(expected, "wrong", {}).items():
        value = np.asarray(value)
        if value.shape == np.shape(got) and np.allclose(np.asarray(got, dtype=np.float64), value, atol=atol, rtol=rtol):
            return message
    return None


def _not_a_tensor(got):
    """A reason when a kernel-side result was tagged as not a torch tensor (its type name), else None."""
    if isinstance(got, str):
        if got.startswith("max"):
            return ("you returned torch.max's (values, indices) pair: take .values, or use "
                    "x.reshape(...).amax(dim=2)")
        return f"should return a torch.Tensor, got {got}"
    if not isinstance(got, np.ndarray):
        return f"should return a torch.Tensor, got {getattr(got, 'name', type(got).__name__)}"
    return None


def group_pool(x, n_fields):
    """The max over each field's 8 channels; given a torch tensor (a probe's check), a torch tensor."""
    from leo_tutorial.checks.nb04 import ABS_MAX

    if type(x).__module__.startswith("torch"):
        b, _, h, w = x.shape
        return x.reshape(b, n_fields, 8, h, w).amax(dim=2)
    x = np.asarray(x)
    b, _, h, w = x.shape
    fields = x.reshape(b, n_fields, 8, h, w)
    out = _tagged(fields.max(axis=2), **{
        "you averaged over each field's 8 channels; group pooling takes the maximum": fields.mean(axis=2),
        "you took the minimum over each field's 8 channels; group pooling takes the maximum": fields.min(axis=2),
        "you summed each field's 8 channels; group pooling takes the maximum": fields.sum(axis=2),
        ABS_MAX: np.abs(fields).max(axis=2),
        "you kept one channel of each field (x[:, ::8]); take the maximum over all 8": fields[:, :, 0],
        "you pooled channels k, k + n, k + 2n, ...: field k is channels 8k .. 8k + 7": x.reshape(
            b, 8, n_fields, h, w).max(axis=1)})
    out.over_fields = fields.max(axis=1)  # (B, 8, H, W): the max over the fields
    return out


# the student's function on the grader's arrays as tensors (sharing their memory: in place changes show on them),
# then on copies that require a gradient, in the kernel: (the output, [connected to autograd's graph, then for
# each array whether its gradient is there, finite and not zero]), or the type's name of what came back instead.
# group_pool and dynamic_conv3x3 (an escnn GeometricTensor counts as its tensor)
GRAPH_BUILD = """
def _leo_with_graph(fn, arrays, *rest):
    import torch
    def plain(out):
        return getattr(out, "tensor", out)
    out = plain(fn(*(torch.from_numpy(a) for a in arrays), *rest))
    if not isinstance(out, torch.Tensor):
        return type(out).__name__
    graph = [True] * (1 + len(arrays))
    try:
        given = [torch.tensor(a, requires_grad=True) for a in arrays]
        again = plain(fn(*given, *rest))
        graph[0] = isinstance(again, torch.Tensor) and again.requires_grad
        if graph[0]:
            grads = torch.autograd.grad(again.sum(), given, allow_unused=True)
            graph[1:] = [g is not None and bool(torch.isfinite(g).all()) and float(g.abs().sum()) > 0 for g in grads]
    except Exception:
        pass  # a function that writes into its inputs: the first call's arguments show it
    return out, graph
"""


def _pool_cases(rng):
    cases = []
    for k in range(5):
        n = int(rng.integers(2 if k == 0 else 1, 4))  # the first with two fields or more: nothing agrees by chance
        shape = (int(rng.integers(1, 4)), 8 * n, int(rng.integers(1, 6)), int(rng.integers(1, 6)))
        cases.append((rng.normal(size=shape).astype(np.float64 if k == 4 else np.float32), n))  # one float64
    return cases


def _tensor_compare(got, expected):
    from leo_tutorial.checks.nb04 import NOT_CONNECTED, wrong_shape_why

    got, graph = got if isinstance(got, tuple) and len(got) == 2 else (got, [True])
    why = _not_a_tensor(got)
    if why:
        return why
    if got.shape != expected.shape:
        b, n, h, w = expected.shape
        over = getattr(expected, "over_fields", None)
        over_fields = over is not None and over.shape == got.shape and np.allclose(got, over, atol=1e-5)
        return wrong_shape_why(got.shape, b, n, h, w, over_fields) \
            or f"expected shape (B, n_fields, H, W) = {expected.shape}, got {got.shape}"
    if got.dtype != expected.dtype:
        return f"{expected.dtype} fields should give {expected.dtype} maps (the max keeps x's dtype), got {got.dtype}"
    if not np.allclose(got, expected, atol=1e-5, rtol=1e-5):
        return _known_mistake(got, expected) or "wrong values (the max over each field's 8 channels expected)"
    return None if graph[0] else NOT_CONNECTED


# the student's step on a TinyAbstractor built from the case's plain values: in the grader and in the probe.
# (loss as returned, weight, bias after the step, train mode at the first forward pass, the inputs it changed)
STEP_BUILD = """
def _leo_step_output(fn, weight, bias, heightmaps, in_hands, labels, lr, stale):
    import torch
    from leo_tutorial.checks.nb04 import TinyAbstractor
    model = TinyAbstractor(weight, bias)
    model.eval()
    optimizer = torch.optim.SGD(model.parameters(), lr=lr)
    for parameter in model.parameters():
        parameter.grad = torch.full_like(parameter, stale)
    given = {"heightmaps": torch.tensor(heightmaps, dtype=torch.float32),
             "in_hands": torch.tensor(in_hands, dtype=torch.float32), "labels": torch.tensor(labels, dtype=torch.int64)}
    kept = {k: v.clone() for k, v in given.items()}
    loss = fn(model, optimizer, given["heightmaps"], given["in_hands"], given["labels"])
    changed = [k for k in given if given[k].dtype != kept[k].dtype or not torch.equal(given[k], kept[k])]
    trained = bool(model.train_modes[0]) if model.train_modes else None
    return (loss, model.linear.weight.detach().numpy().copy(), model.linear.bias.detach().numpy().copy(), trained,
            changed)
"""
_step: dict = {}
exec(compile(STEP_BUILD, "<supervised_step inputs>", "exec"), _step)  # noqa: S102 - our own text


def supervised_step(weight, bias, heightmaps, in_hands, labels, lr, stale):
    """(loss before the step, weight, bias after one SGD step) of the library's supervised_step.

    Tagged with ``wrong``: what the usual mistakes give (the parameters as named arrays, the losses as numbers).
    """
    import torch
    import torch.nn.functional as F

    from leo_tutorial.abstractor import supervised_step as library_step
    from leo_tutorial.checks.nb04 import RESCALED, TinyAbstractor

    loss, w, b = _step["_leo_step_output"](library_step, weight, bias, heightmaps, in_hands, labels, lr, stale)[:3]
    model = TinyAbstractor(weight, bias)
    hm, ih = torch.tensor(heightmaps, dtype=torch.float32), torch.tensor(in_hands, dtype=torch.float32)
    y = torch.tensor(labels, dtype=torch.int64)
    with torch.no_grad():
        logits = model(hm, ih)
        n = logits.shape[1]
        after = TinyAbstractor(w.tolist(), b.tolist())(hm, ih)
        losses = {"F.nll_loss expects log-probabilities; on raw logits it is not the cross-entropy (use "
                  "F.cross_entropy(logits, labels))": [F.nll_loss(logits, y)],
                  "you took the softmax before F.cross_entropy, which applies log-softmax itself: pass the raw "
                  "logits": [F.cross_entropy(logits.softmax(dim=1), y)],
                  "you summed the losses of the batch; take the mean": [F.cross_entropy(logits, y, reduction="sum")],
                  "the cross-entropy against labels shifted by one: use the labels as they are": [
                      F.cross_entropy(logits, (y + 1) % n), F.cross_entropy(logits, (y - 1) % n)],
                  "you returned the loss after the step; return the loss before it": [F.cross_entropy(after, y)]}
    before_b = np.asarray(bias, dtype=np.float32)
    rescaled = np.asarray(heightmaps) / np.asarray(heightmaps).max()
    params = {"the parameters did not change: loss.backward() then optimizer.step(), with the gradients zeroed "
              "before backward, not between backward and step": before_b,
              "the parameters moved uphill: minimise the cross-entropy (no minus sign)": 2 * before_b - b,
              RESCALED: _step["_leo_step_output"](library_step, weight, bias, rescaled, in_hands, labels, lr, stale)[2]}
    if stale:
        params["the step used the previous step's gradients as well: call optimizer.zero_grad() before "
               "loss.backward()"] = b - lr * stale
    out = _tagged((loss, w, b), **{k: v for k, v in params.items() if not np.allclose(v, b, atol=1e-5)})
    out.wrong_losses = {k: [float(v) for v in vs] for k, vs in losses.items()}
    out.before_bias = before_b
    return out


def _step_cases(rng):
    cases = []
    for k in range(4):
        n_classes, b = int(rng.integers(2, 6)), int(rng.integers(1, 7))
        stale = float(rng.choice([0.1, -0.3] if k == 0 else [0.0, 0.1, -0.3]))  # one case with stale gradients
        # heights up to 2 .. 4, not 1 (a step that rescales them shows), and large enough that the gradients'
        # norm is over 1 (a step that clips them shows)
        top = float(rng.uniform(2.0, 4.0))
        cases.append((np.round(rng.normal(0.0, 0.3, (n_classes, 13)), 3), np.round(rng.normal(0.0, 0.2, n_classes), 3),
                      rng.uniform(0.0, top, (b, 1, 3, 3)).astype(np.float32),
                      rng.uniform(0.0, top, (b, 1, 2, 2)).astype(np.float32), rng.integers(0, n_classes, b),
                      float(rng.choice([0.1, 0.5, 1.0])), stale))
    return cases


def _step_compare(got, expected):
    if not isinstance(got, tuple) or len(got) != 5:
        return "the step did not run"
    loss, weight, bias, trained, changed = got
    if trained is None:
        return "supervised_step never called model(heightmaps, in_hands)"
    if not trained:
        return "the model was in eval mode during your forward pass: call model.train() first"
    if changed:
        return f"supervised_step changed {', '.join(map(str, changed))} in place; leave the inputs as they are"
    from leo_tutorial.checks.nb04 import loss_problem, step_scale_why

    why = loss_problem(loss)  # the course's value rule, as the check applies it (a tensor crosses as an array)
    if why:
        return why
    if not (isinstance(weight, np.ndarray) and isinstance(bias, np.ndarray)
            and np.allclose(weight, expected[1], atol=1e-5) and np.allclose(bias, expected[2], atol=1e-5)):
        named = _known_mistake(bias, expected) if isinstance(bias, np.ndarray) else None
        for message, values in getattr(expected, "wrong_losses", {}).items():
            if named is None and any(abs(loss - v) <= 1e-5 for v in values) and "after the step" not in message:
                named = message
        if named is None and isinstance(bias, np.ndarray) and bias.shape == expected[2].shape:
            named = step_scale_why(expected.before_bias, bias, expected[2])
        return named or "the parameters after the step are wrong (zero the gradients, cross-entropy, backward, step)"
    if abs(loss - expected[0]) <= 1e-5:
        return None
    for message, values in getattr(expected, "wrong_losses", {}).items():
        if "after the step" in message and any(abs(loss - v) <= 1e-5 for v in values):
            return message
    return "wrong loss (the batch's cross-entropy before the step)"


# --------------------------------------------------------------------------- 05 the ASR Q-networks
def _conv3x3(x, kernels):
    """Each sample's maps cross-correlated (zero padding 1) with its own (C_out, C_in, 3, 3) kernels."""
    batch, _, height, width = x.shape
    padded = np.pad(x, ((0, 0), (0, 0), (1, 1), (1, 1)))
    out = np.zeros((batch, kernels.shape[1], height, width))
    for dr in range(3):
        for dc in range(3):
            out += np.einsum("boi,bihw->bohw", kernels[..., dr, dc], padded[:, :, dr:dr + height, dc:dc + width])
    return out


def dynamic_conv3x3(features, filters):
    """Each sample's maps cross-correlated (zero padding 1) with the D4 mean of its own 3 x 3 kernels.

    Given torch tensors (a probe's check) it returns a torch tensor; given arrays, an array tagged with
    what the usual wrong answers give on the same inputs.
    """
    if type(features).__module__.startswith("torch"):  # on the kernel side: in torch, differentiable
        import torch
        import torch.nn.functional as F

        turned = [torch.rot90(filters, k, dims=(-2, -1)) for k in range(4)]
        kernels = torch.stack(turned + [t.flip(-1) for t in turned]).mean(dim=0)
        batch, c_in, height, width = features.shape
        out = F.conv2d(features.reshape(1, batch * c_in, height, width),
                       kernels.reshape(-1, c_in, 3, 3).to(features.dtype), padding=1, groups=batch)
        return out.reshape(batch, kernels.shape[1], height, width)
    x, w = np.asarray(features, dtype=np.float64), np.asarray(filters, dtype=np.float64)
    turns = [np.rot90(w, k, axes=(-2, -1)) for k in range(4)]
    symmetric = np.mean(turns + [t[..., ::-1] for t in turns], axis=0)  # (B, C_out, C_in, 3, 3)
    out = _conv3x3(x, symmetric).astype(np.asarray(features).dtype)  # the dtype of the features
    wrong = {"not symmetrised: average each kernel over the 8 elements of D4 (4 quarter turns of the taps, "
             "each also mirrored) before the convolution": _conv3x3(x, w),
             "only mirrored: average over the 4 quarter turns of the taps as well": _conv3x3(x, (w + w[..., ::-1]) / 2),
             "8 times too large: you summed the 8 turned and mirrored kernels; average them": 8 * out,
             "one filter bank for the whole batch: each sample must be convolved with its own filters[b]":
                 _conv3x3(x, np.broadcast_to(symmetric[:1], symmetric.shape))}
    if w.shape[1] == w.shape[2]:
        wrong["output and input channels swapped: axis 1 of the filters is the output channel, axis 2 the "
              "input channel"] = _conv3x3(x, symmetric.swapaxes(1, 2))
    return _tagged(out, **wrong)


def _filter_cases(rng):
    cases = []
    for k in range(5):
        batch, c_in, c_out = (int(v) for v in rng.integers(1, 4, 3))
        if k == 0:
            batch, c_in, c_out = 2, 2, 2   # a batch, and as many output as input channels
        height, width = (int(v) for v in rng.integers(3, 9, 2))
        dtype = np.float64 if k == 4 else np.float32
        cases.append((rng.normal(size=(batch, c_in, height, width)).astype(dtype),
                      rng.normal(size=(batch, c_out, c_in, 3, 3)).astype(dtype)))
    return cases


def _filter_compare(got, expected):
    from leo_tutorial.checks.nb05 import graph_why

    got, graph = got if isinstance(got, tuple) and len(got) == 2 else (got, [True, True, True])
    why = _not_a_tensor(got)
    if why:
        return why
    if got.shape != expected.shape:
        b, c_out, h, w = expected.shape
        if got.shape == (b, c_out, h - 2, w - 2):
            return f"expected shape {expected.shape}, got {got.shape}: pad by one pixel (padding=1)"
        return f"expected shape (B, C_out, H, W) = {expected.shape}, got {got.shape}"
    if got.dtype != expected.dtype:
        return f"{expected.dtype} features should give {expected.dtype} maps (the dtype of the features), got {got.dtype}"
    if not np.allclose(got, expected, atol=1e-4, rtol=1e-4):
        return _known_mistake(got, expected, atol=1e-4, rtol=1e-4) or "wrong values"
    return graph_why(*(bool(v) for v in graph))


# --------------------------------------------------------------------------- 06 DQN and SDQfD
# the student's target on the check's stand-in networks, built from the case's plain values:
# (dtype, y) of a tensor (else what was returned) and what it did to the batch (keys added / removed, in place)
TD_BUILD = """
def _leo_td_output(fn, reward, done, next_heightmap, next_in_hand, next_holding, next_goal, gamma, patch_size):
    import torch
    from leo_tutorial.checks.nb06 import FakeNets
    def tensor(x, dtype=torch.float32):
        return None if x is None else torch.tensor(x, dtype=dtype)
    batch = {"reward": tensor(reward), "done": tensor(done), "next_heightmap": tensor(next_heightmap),
             "next_in_hand": tensor(next_in_hand), "next_holding": tensor(next_holding, torch.int64),
             "next_goal": tensor(next_goal)}
    kept = dict(batch)
    values = {k: None if v is None else v.clone() for k, v in batch.items()}
    nets = FakeNets()
    with torch.no_grad():
        try:
            y = fn(nets, batch, gamma, patch_size)
        except Exception as exc:
            if not nets.all_samples_indexed:
                raise
            return (f"raised {type(exc).__name__}", str(exc)[:120], [], True)
    changed = sorted(set(batch) ^ set(kept)) + [k for k in kept if k in batch and (batch[k] is not kept[k] or (
        values[k] is not None and not torch.equal(kept[k], values[k])))]
    return ((str(y.dtype), y.detach().double().numpy(), changed, nets.all_samples_indexed)
            if isinstance(y, torch.Tensor) else (type(y).__name__, y, changed, nets.all_samples_indexed))
"""
_td: dict = {}
exec(compile(TD_BUILD, "<asr_td_target inputs>", "exec"), _td)  # noqa: S102 - our own text


def _td_variant(kind):
    """asr_td_target with one of the usual mistakes (a key of checks.nb06.TD_WRONG_MESSAGES)."""
    import torch

    from leo_tutorial.networks import crop_patch

    def target(nets, batch, gamma, patch_size):
        xy, theta = (nets.q_xy, nets.q_theta) if kind == "online" else (nets.target_xy, nets.target_theta)
        goal = None if kind == "no_goal" else batch["next_goal"]
        heightmap, in_hand = batch["next_heightmap"], batch["next_in_hand"]
        maps, features = xy(heightmap, in_hand, goal)
        holding = batch["next_holding"].long()
        holding = 1 - holding if kind == "other_map" else holding
        chosen = maps[torch.arange(len(holding)), holding].flatten(1)
        flat, width = chosen.argmax(dim=1), maps.shape[-1]
        rows, cols = (flat % width, flat // width) if kind == "swapped_axes" else (flat // width, flat % width)
        values = theta(crop_patch(heightmap, torch.stack([rows, cols], 1), patch_size), in_hand, features, goal)
        value = values.mean(dim=1) if kind == "mean_angles" else values.amax(dim=1)
        value = {"xy_value": lambda: chosen.amax(dim=1), "argmax_value": lambda: values.argmax(dim=1).float(),
                 "argmax_pixel": lambda: flat.float()}.get(kind, lambda: value)()
        done = batch["done"]
        keep = 1.0 if kind == "no_done" else done if kind == "done_inverted" else 1.0 - done
        sign = -1.0 if kind == "wrong_sign" else 1.0
        y = batch["reward"] + sign * (1.0 if kind == "no_gamma" else gamma) * keep * value
        return y * (1.0 - done) if kind == "reward_masked" else y

    return target


def asr_td_target(reward, done, next_heightmap, next_in_hand, next_holding, next_goal, gamma, patch_size):
    """(dtype, y, batch changes) of the library's asr_td_target on the check's stand-in online / target networks.

    Tagged with ``wrong``: what the usual mistakes give on the same batch, by the check's messages.
    """
    from leo_tutorial.agent.asr import asr_td_target as library_target
    from leo_tutorial.checks.nb06 import TD_MESSAGES

    args = (reward, done, next_heightmap, next_in_hand, next_holding, next_goal, gamma, patch_size)
    out = _td["_leo_td_output"](library_target, *args)
    wrong = {}
    for kind, message in TD_MESSAGES.items():
        try:
            y = _td["_leo_td_output"](_td_variant(kind), *args)[1]
        except (ValueError, IndexError):  # a pixel outside the map: the mistake shows as an error there
            continue
        if isinstance(y, np.ndarray) and not np.allclose(y, out[1], atol=1e-5):
            wrong[message] = y
    result = _tagged(out, **wrong)
    return result


def _td_cases(rng):
    cases = []
    for k in range(5):
        b, height, width = int(rng.integers(1, 7)), int(rng.integers(3, 9)), int(rng.integers(3, 9))
        goal = rng.integers(0, 2, (b, 2)).astype(np.float32) if k % 2 else None
        done = rng.integers(0, 2, b).astype(np.float32)
        done[0] = 1.0 if k == 0 else 0.0 if k % 2 else done[0]   # a terminal sample; a bootstrapped one
        if goal is not None:
            goal[0, 1] = 1.0  # a goal that changes Q_theta's values: the target must pass it on
        cases.append((rng.choice([-1.0, 0.0, 1.0], b).astype(np.float32), done,
                      rng.uniform(0.0, 0.1, (b, 1, height, width)).astype(np.float32),
                      rng.uniform(0.0, 0.05, (b, 1, 2, 2)).astype(np.float32), rng.integers(0, 2, b), goal,
                      float(rng.choice([0.5, 0.9, 0.95]) if k == 0 else rng.choice([0.5, 0.9, 0.95, 1.0])), 3))
    return cases


def _td_compare(got, expected):
    from leo_tutorial.checks.nb06 import ALL_SAMPLES

    if not isinstance(got, tuple) or len(got) != 4:
        return "should return a torch tensor of targets"
    kind, y, changed, all_samples = got
    if kind.startswith("raised "):
        return f"asr_td_target {kind} ({y}): {ALL_SAMPLES}"
    if not isinstance(y, np.ndarray) or kind in ("ndarray", "list", "float", "tuple"):
        return f"should return a torch tensor of targets, got {kind}"
    if changed:
        return (f"asr_td_target changed batch[{changed[0]!r}] (in place, or added / replaced it); leave batch "
                "unchanged and compute new tensors")
    if kind != expected[0]:
        return f"targets should be {expected[0]} (as the networks' values), got {kind}"
    if y.shape != expected[1].shape:
        return f"should return one target per sample, shape {expected[1].shape}, got {y.shape}"
    if np.allclose(y, expected[1], atol=1e-5):
        return None
    if all_samples:
        return ALL_SAMPLES
    for message, value in getattr(expected, "wrong", {}).items():
        if np.allclose(y, value, atol=1e-5):
            return message
    return "wrong targets: y = r + gamma (1 - done) max_theta Q_theta'(patch at the argmax of the next primitive's map)"


# the student's loss on float32 values that require a gradient: (value, d loss / d q_values, q_values changed),
# or what was wrong with the returned value; margin None: called without it (its default)
MARGIN_BUILD = """
def _leo_margin_output(fn, q_values, expert_index, margin=None):
    import torch
    q = torch.tensor(q_values, dtype=torch.float32, requires_grad=True)
    index = torch.tensor(expert_index)
    kept = q.detach().clone()
    try:
        out = fn(q, index) if margin is None else fn(q, index, margin)
    except RuntimeError as exc:
        if "leaf Variable" in str(exc):
            return ("in place", str(exc)[:120])
        if "must match the size of tensor" in str(exc):
            return ("sizes", str(exc).splitlines()[0][:120])
        raise
    if not isinstance(out, torch.Tensor):
        return ("not a tensor", type(out).__name__)
    if out.dim() != 0:
        return ("shape", list(out.shape))
    changed = not torch.equal(q.detach(), kept) or not torch.equal(index, torch.tensor(expert_index))
    if not out.requires_grad:
        return (float(out.detach()), None, changed)
    (grad,) = torch.autograd.grad(out.float(), q, allow_unused=True)
    return (float(out.detach()), None if grad is None else grad.numpy(), changed)
"""
_margin: dict = {}
exec(compile(MARGIN_BUILD, "<strict_margin_loss inputs>", "exec"), _margin)  # noqa: S102 - our own text


def strict_margin_loss(q_values, expert_index, margin=0.1):
    """The library's strict margin loss (the system's own implementation): a float, a tensor on tensors."""
    import torch

    from leo_tutorial.agent import losses

    if isinstance(q_values, torch.Tensor):
        return losses.strict_margin_loss(q_values, expert_index, margin)
    return float(losses.strict_margin_loss(torch.tensor(np.asarray(q_values), dtype=torch.float32),
                                           torch.tensor(np.asarray(expert_index)), margin))


def _margin_variants(q, expert, margin):
    """What the usual wrong losses give (float32, as the student's), by message."""
    q = np.asarray(q, dtype=np.float32)
    rows = np.arange(q.shape[0])
    qe = q[rows, expert][:, None]
    others = np.ones(q.shape, dtype=bool)
    others[rows, expert] = False
    excess = q + np.float32(margin) - qe

    def mean_of(violates, values=excess):
        """The per-sample mean over ``violates``, then the batch mean; it carries its gradient (to tell apart two
        mistakes that give the same loss on an input)."""
        count = np.maximum(violates.sum(1, keepdims=True), 1)
        loss = _FloatAnswer(float(((values * violates).sum(1) / count[:, 0]).mean()))
        loss.grad = violates / (q.shape[0] * count)
        loss.grad[rows, expert] -= violates.any(1) / q.shape[0]
        return loss

    strict = (excess > 0) & others
    from leo_tutorial.checks.nb06 import EXPERT_COLUMNS, FIXED_MARGIN

    fixed = q + np.float32(0.1) - qe
    columns = q + np.float32(margin) - q[:, expert] if q.shape[0] == q.shape[1] else excess  # (B, A) - (B, B)
    return {
        "the expert's own action (excess l) must not count as a violator": mean_of((excess > 0)),
        "an action exactly l below the expert's is not a violator: Q(a) + l > Q(a_E) is strict": mean_of(
            (excess >= 0) & others),
        "actions tied with the expert's value are violators too": mean_of(strict & (q != qe)),
        "the margin l is part of the excess: Q(a) + l - Q(a_E)": mean_of((q - qe > 0) & others, q - qe),
        "you took the largest excess only (DQfD's max); the strict loss averages over every violator": float(
            np.where(strict, excess, 0).max(1).mean()),
        "you summed the excesses: divide by the number of violators": float((excess * strict).sum(1).mean()),
        "you divided by all A actions: divide by the number of violators only": float(
            ((excess * strict).sum(1) / q.shape[1]).mean()),
        "you divided by A - 1 (all other actions): divide by the number of violators only": float(
            ((excess * strict).sum(1) / (q.shape[1] - 1)).mean()),
        "samples without violators count as 0 in the batch mean": float(
            ((excess * strict).sum(1) / np.maximum(strict.sum(1), 1))[strict.any(1)].mean()) if strict.any() else 0.0,
        FIXED_MARGIN: mean_of((fixed > 0) & others, fixed),
        EXPERT_COLUMNS: mean_of((columns > 0) & others, columns),
    }


def _margin_reference(q_values, expert_index, margin=None):
    """(loss, gradient, False) of the library's loss, tagged with the wrong losses' values by message."""
    out = _margin["_leo_margin_output"](strict_margin_loss, q_values, expert_index, margin)
    wrong = {k: v for k, v in _margin_variants(q_values, expert_index, 0.1 if margin is None else margin).items()
             if abs(v - out[0]) > 1e-5}
    result = _tagged(out)
    result.wrong_losses, result.defaulted = wrong, margin is None
    return result


def _margin_cases(rng):
    cases = []
    for k in range(5):
        b, a = int(rng.integers(1, 9)), int(rng.integers(2, 40))
        if k < 2:  # quarters, exactly representable: an action exactly l below the expert's, and a tie
            b, a = int(rng.integers(2, 6)), int(rng.integers(4, 12))
            q, margin = rng.integers(-8, 9, size=(b, a)) / 4, float(rng.choice([0.25, 0.5]))
            expert = rng.integers(0, a, b)
            q[0, (expert[0] + 1) % a] = q[0, expert[0]] - margin
            q[1, (expert[1] + 1) % a] = q[1, expert[1]]
            q[1, (expert[1] + 2) % a] = q[1, expert[1]] + margin
            q[-1] = np.where(np.arange(a) == expert[-1], 2.0, -2.0)   # a sample without violators
            cases.append((q.tolist(), expert.tolist(), margin) if k == 0 else (q.tolist(), expert.tolist()))
            continue
        if k == 2:  # as many samples as actions, each with its own expert action: q_values[:, expert] shows
            b = a = int(rng.integers(2, 6))
        q = np.round(rng.normal(0.0, 0.2, size=(b, a)), 3)
        expert = rng.permutation(a)[:b] if k == 2 else rng.integers(0, a, b)
        if rng.random() < 0.5:  # ties with the expert's value: they are violators too
            q[0, (expert[0] + 1) % a] = q[0, expert[0]]
        cases.append((q.tolist(), expert.tolist(), float(rng.choice([0.0, 0.05, 0.1, 0.3]))))
    return cases


def _margin_compare(got, expected):
    if not isinstance(got, tuple) or len(got) not in (2, 3):
        return "should return a scalar torch tensor"
    if got[0] == "not a tensor":
        return f"should return a scalar torch tensor (no .item() or float()), got {got[1]}"
    if got[0] == "in place":
        return "strict_margin_loss changed q_values in place (autograd refuses it on the network's values); " \
               "compute new tensors instead"
    if got[0] == "shape":
        return f"should return a scalar (0-d) tensor, the batch mean; got a tensor of shape {tuple(got[1])}"
    if got[0] == "sizes":
        from leo_tutorial.checks.nb06 import EXPERT_COLUMNS

        return f"strict_margin_loss raised RuntimeError ({got[1]}): {EXPERT_COLUMNS}"
    import math

    value, grad, changed = got
    if changed:
        return "strict_margin_loss changed q_values (or expert_index) in place; compute new tensors instead"
    if not math.isclose(value, expected[0], rel_tol=1e-5, abs_tol=1e-6):
        if getattr(expected, "defaulted", False):
            return "wrong loss when called without a margin: the margin should default to 0.1"
        named = [(message, wrong) for message, wrong in getattr(expected, "wrong_losses", {}).items()
                 if math.isclose(value, wrong, rel_tol=1e-5, abs_tol=1e-6)]
        if len(named) > 1 and grad is not None:  # two mistakes give this loss here: the gradient tells them apart
            named = [(m, w) for m, w in named if getattr(w, "grad", None) is not None
                     and np.allclose(grad, w.grad, atol=1e-6)] or named
        return named[0][0] if named else "wrong loss"
    if grad is None:
        return "the loss is not connected to q_values: keep it differentiable (torch operations only)"
    if not np.allclose(grad, expected[1], atol=1e-6):
        return "the values are right but the gradient is not (+1 / (B * violators) for each violator)"
    return None


# --------------------------------------------------------------------------- 07 LEO
def leo_step(abstract_state, next_abstract_state, env_reward, terminated, truncated):
    from leo_tutorial.agent import goals

    return goals.leo_step(abstract_state, next_abstract_state, env_reward, terminated, truncated)


class _StepExpected(dict):
    """The reference's dict for one case, carrying the case (so the judge can say what is wrong, in words)."""

    case: tuple = ()


def _leo_step_expected(abstract_state, next_abstract_state, env_reward, terminated, truncated):
    """The judge's reference: the library's step, with its case attached for :func:`_leo_step_compare`."""
    out = _StepExpected(leo_step(abstract_state, next_abstract_state, env_reward, terminated, truncated))
    out.case = (abstract_state, next_abstract_state, env_reward, terminated, truncated)
    return out


def _leo_step_cases(rng):
    cases = []
    for _ in range(16):
        state = int(rng.integers(0, 19))
        goal = max(state - 1, 0)
        next_state = int(rng.choice([goal, goal, state, state + 1, 0, int(rng.integers(0, 19))]))
        reward = 1.0 if next_state == 0 and rng.random() < 0.6 else 0.0
        cases.append((state, next_state, reward, reward > 0, bool(rng.random() < 0.3)))
    # every branch of the rules, on fresh states: a goal > 0 reached, reached on the truncating step, and
    # missed on the step that finished the structure; goal 0 by the env's reward whatever the label, and
    # missed although the label says 0; a reached goal on a terminating step; an achieved goal 0 truncated
    high = int(rng.integers(3, 19))
    cases += [(high, high - 1, 0.0, False, False), (high, high - 1, 0.0, False, True), (high, 0, 1.0, True, False),
              (int(rng.integers(0, 2)), int(rng.integers(1, 19)), 1.0, True, False), (1, 0, 0.0, False, False),
              (high, high - 1, 0.0, True, False), (1, 0, 1.0, False, True), (0, 0, 0.0, False, True)]
    return cases


def _leo_step_compare(got, expected):
    from leo_tutorial.checks.nb07 import _why_not

    case = getattr(expected, "case", ())
    if case:
        return _why_not(got, case, (expected["goal"], expected["reward"], expected["achieved"], expected["reset"]))
    if not isinstance(got, dict) or set(expected) - set(got):
        return f"should return a dict with the keys {sorted(expected)}"
    for key, value in expected.items():
        if got[key] != value:
            return f"wrong {key!r}"
    return None


# --------------------------------------------------------------------------- 08 the hierarchical baseline
def top_level_reward(env_reward, achieved, scheme):
    if scheme == "original":
        return float(env_reward)
    if scheme == "modified":
        return float(env_reward) + (0.0 if achieved else -1.0)
    raise ValueError(f"unknown scheme {scheme!r}")


class _Reward(float):
    """The reference's reward for one case, carrying the case (so the judge can say which rule is broken)."""

    case: tuple = ()


#: kernel-side: what the student's function raised becomes a value the judge can compare (an unknown
#: scheme must raise ValueError); NotImplementedError still means "not done yet" where ``not_done`` (an
#: input the exercise's function answers; for an unknown scheme it is the wrong error, not a stub)
RAISED_PRELUDE_0809 = """
def _leo_raised(fn, *args, not_done=True):
    try:
        return fn(*args)
    except NotImplementedError as exc:
        if not_done:
            raise
        return {"raised": type(exc).__name__, "message": str(exc)[:200]}
    except Exception as exc:
        return {"raised": type(exc).__name__, "message": str(exc)[:200]}
"""


def _top_expected(env_reward, achieved, scheme):
    """The judge's reference: the reward with its case, or what an unknown scheme must do (raise ValueError)."""
    if scheme not in ("original", "modified"):
        return {"raised": "ValueError", "scheme": scheme}
    out = _Reward(top_level_reward(env_reward, achieved, scheme))
    out.case = (env_reward, achieved, scheme)
    return out


def _top_cases(rng):
    cases = [(float(rng.choice([0.0, 1.0, round(float(rng.uniform(0, 1)), 3)])), bool(rng.random() < 0.5),
              str(rng.choice(["original", "modified"]))) for _ in range(10)]
    # every branch: both schemes, achieved or missed, with a reward; and schemes that are neither
    r = round(float(rng.uniform(0.1, 1.0)), 3)
    cases += [(r, achieved, scheme) for scheme in ("original", "modified") for achieved in (True, False)]
    # "a number, 0 or 1; return a Python float": an int and a NumPy float as the env reward
    cases += [(int(rng.integers(0, 2)), False, "modified"), (np.float32(rng.integers(0, 2)), True, "original")]
    achieved = bool(rng.random() < 0.5)
    return cases + [(0.0, achieved, "Original"), (0.0, not achieved, str(rng.choice(["best", "", "modified "])))]


def _top_compare(got, expected):
    from leo_tutorial.checks.nb08 import _refusal_why, _reward_type, _reward_why

    if isinstance(expected, dict):
        raised = got.get("raised") if isinstance(got, dict) else None
        return _refusal_why(None if raised is None else str(raised), got, expected["scheme"])
    if isinstance(got, dict) and "raised" in got:
        return f"raised {got['raised']}: {str(got.get('message', ''))[:120]}"
    return _reward_type(got) or _reward_why(got, expected.case, float(expected))


def q_learning_step(q, state, goal, reward, next_state, episode_over, lr=0.1, gamma=0.95):
    q = np.array(q, dtype=np.float64)
    target = float(reward) + (0.0 if episode_over else gamma * q[int(next_state)].max())
    q[int(state), int(goal)] += lr * (target - q[int(state), int(goal)])
    return q


class _Table(np.ndarray):
    """The reference's table for one case, carrying the case (so the judge can say which rule is broken)."""

    case: dict = {}


def _q_expected(q, state, goal, reward, next_state, episode_over, **rates):
    """The judge's reference: the updated table, with its case attached for :func:`_q_compare`."""
    out = q_learning_step(q, state, goal, reward, next_state, episode_over, **rates).view(_Table)
    out.case = dict(q=np.array(q, dtype=np.float64), state=state, goal=goal, reward=reward, next_state=next_state,
                    episode_over=episode_over, **rates)
    return out


def _q_cases(rng):
    cases = []
    for k in range(8):
        n = int(rng.integers(2, 9))
        case = {"q": rng.normal(size=(n, n)).round(3), "state": int(rng.integers(n)),
                "goal": int(rng.integers(n)), "reward": float(rng.choice([-1.0, 0.0, 1.0])),
                "next_state": int(rng.integers(n)), "episode_over": bool(rng.random() < 0.3) if k < 6 else k == 7}
        if k < 6:  # the last two use the defaults lr=0.1, gamma=0.95, once with and once without a bootstrap
            case.update(lr=float(rng.choice([0.1, 0.5, 1.0])), gamma=float(rng.choice([0.5, 0.9, 0.95])))
        else:  # a bootstrap whose best next goal is not the goal taken, from another state's row
            case.update(next_state=(case["state"] + 1) % n, goal=int(np.argmin(case["q"][(case["state"] + 1) % n])))
        cases.append(case)
    return cases


def _q_compare(got, expected):
    from leo_tutorial.checks.nb08 import _q_why

    case = getattr(expected, "case", {})
    return _q_why(got, case, float(expected[case["state"], case["goal"]]))


# --------------------------------------------------------------------------- 09 the full HB4 run
def abstractor_agreement(predicted, true, n_classes):
    predicted = np.asarray(predicted, dtype=np.int64).ravel()
    true = np.asarray(true, dtype=np.int64).ravel()
    if predicted.shape != true.shape:
        raise ValueError(f"{predicted.size} predicted labels but {true.size} true ones")
    confusion = np.zeros((n_classes, n_classes), dtype=np.int64)
    np.add.at(confusion, (true, predicted), 1)
    return float((predicted == true).mean()), confusion


def _label_sets(rng):
    """Labels as an agent's visited states give them: skewed classes, some never visited, lists or arrays."""
    cases = []
    for k in range(6):
        n_classes = int(rng.integers(2, 12))
        n = int(rng.integers(1, 300))
        p = rng.dirichlet(np.full(n_classes, 0.5))
        true = rng.choice(n_classes, size=n, p=p)
        right = rng.random(n) < rng.uniform(0.2, 1.0)
        predicted = np.where(right, true, rng.integers(0, n_classes, n))
        if k % 2:
            cases.append((predicted.tolist(), true.tolist(), n_classes))
        else:
            cases.append((predicted.astype(np.int64), true.astype(np.int64), n_classes))
    # the highest classes never occur (the confusion is still n_classes x n_classes)
    n_classes = int(rng.integers(4, 12))
    true = rng.integers(0, n_classes - 2, 30)
    cases.append((np.where(rng.random(30) < 0.7, true, rng.integers(0, n_classes - 2, 30)).tolist(), true.tolist(),
                  n_classes))
    # label lists of different lengths must raise ValueError: one that numpy would broadcast (a single
    # predicted label), one a zip would silently cut
    n = int(rng.integers(2, 40))
    labels = rng.integers(0, 4, n + 1)
    cases += [(labels[:1].tolist(), labels[1:].tolist(), 4), (labels[1:], labels[:-1][: n - 1], 4)]
    return cases


def _agreement_expected(predicted, true, n_classes):
    """The judge's reference: (agreement, confusion), or what labels of different lengths must do."""
    if len(predicted) != len(true):
        return {"raised": "ValueError", "predicted": list(predicted), "true": list(true)}
    return abstractor_agreement(predicted, true, n_classes)


def _agreement_compare(got, expected):
    from leo_tutorial.checks.nb09 import _agreement_compare as compare, _refusal_why

    if isinstance(expected, dict):
        raised = got.get("raised") if isinstance(got, dict) else None
        return _refusal_why(None if raised is None else str(raised), expected["predicted"], expected["true"])
    if isinstance(got, dict) and "raised" in got:
        return f"raised {got['raised']}: {str(got.get('message', ''))[:120]}"
    return compare(got, (expected[0], expected[1].tolist()))


# --- notebook 09's configuration and finished runs: the course's run, in the grading mode.
# The settings of solutions/09's parameter cell, full and quick, are COURSE_RUN of leo_tutorial.checks.nb09
# (tests/test_grading_course.py runs the notebook's cells in both modes and checks they give these configs),
# so that notebook 09's check_config accepts exactly the runs these judges accept. A student who
# switches to quick mode inside a notebook graded in full mode (or edits the run down) trains
# another run than the course's: the judges compare the configs the notebook uses and the
# config.json of the runs it trained with these, not the run's having finished.
HB4_RUN = COURSE_RUN  # the course's run and the fields left free: leo_tutorial.checks.nb09, which the check uses

# --- notebook 09 graded on the agent the student trained (leo_tutorial.course.agent_grade): the
# run folders handed in beside the notebook (runs/hb4/seed<N>/), replayed and played by the grader
# on held-out seeds it draws. The runs the course accepts are the run lengths of leo_tutorial.checks.nb09
# (RUN_LENGTHS: the class option of the notebook, UPDATES = 1_000, and the full run, 25,000), which
# notebook 09's check_config accepts too; their points here. A held-out success of
# at least `rate` earns `points` (the highest reached; the check cell's points are the most).
# Measured (100 held-out episodes, results/runs/ and results/hb4/README.md): the committee agents at
# 1,000 updates 0.85 / 0.83 (the task's current pair rule: eval100_step1000_pairrule.json), the expert-only ones at
# 2,500-3,000 updates 0.83 / 0.82; the paper's
# level is 0.8 (the authors' HB4 curve at its end 0.8-0.9).
THRESHOLDS = {"full": ((0.5, 1), (0.7, 2), (0.8, 3)), "class": ((0.4, 1), (0.6, 2), (0.75, 3))}
AGENT_OPTIONS = {name: AgentOption(updates=RUN_LENGTHS[name], thresholds=THRESHOLDS[name]) for name in THRESHOLDS}


def configs_of_the_run(seeds, quick):
    return [course_configs(s, quick) for s in seeds]


def _configs_compare(got, expected):
    if not isinstance(got, tuple) or len(got) != 2 or not isinstance(got[1], list):
        return "no configs"
    made, used = got
    for seed_config, wants in zip(made, expected):
        why = closest_difference(seed_config, wants, f"make_config({wants[0]['seed']})")
        if why:
            return why
    if not used:
        return "configs is empty"
    for config in used:
        why = closest_difference(config, expected[0], "a config in configs", with_seed=False)
        if why:
            return why
    if len({c.get("seed") for c in used}) != len(used) or len({c.get("out") for c in used}) != len(used):
        return "configs should have one seed and one out folder per run"
    return None


CONFIG_PRELUDE = """
def _leo_config_fields(config):
    import dataclasses
    return dataclasses.asdict(config) if dataclasses.is_dataclass(config) else config
"""

JUDGES = {
    "01_block_world:check_pixel_to_world": Judge("pixel_to_world", _pixels, _p2w_answer, compare=_p2w_compare,
                                                 atol=1e-9),
    "01_block_world:check_world_to_pixel": Judge("world_to_pixel", _points, _w2p_answer, compare=_pixel_pair),
    "02_expert_observations:check_construction_transitions": Judge(
        "construction_transitions", _deconstructions, construction_transitions, compare=_transitions_compare,
        inputs_unchanged=True, prelude=CT_BUILD, adapt="lambda deconstruction: _leo_ct_output(fn, deconstruction)"),
    "03_symmetry:check_rotate_state_action": Judge("rotate_state_action", _rsa_cases, _rsa_answer,
                                                   compare=_rsa_compare, inputs_unchanged=True),
    "03_symmetry:check_equivariance_error": Judge(
        "equivariance_error", _ee_cases, _ee_answer, compare=_number_compare, prelude=EE_BUILD,
        adapt="lambda f, x, tin, tout: _leo_ee_call(fn, f, x, tin, tout)"),
    "04_state_abstractor:check_group_pool": Judge(
        "group_pool", _pool_cases, group_pool, compare=_tensor_compare, prelude=GRAPH_BUILD,
        adapt="lambda x, n: _leo_with_graph(fn, [x], n)"),
    "04_state_abstractor:check_supervised_step": Judge(
        "supervised_step", _step_cases, supervised_step, compare=_step_compare, prelude=STEP_BUILD,
        adapt="lambda *args: _leo_step_output(fn, *args)"),
    "05_asr_q_networks:check_dynamic_conv3x3": Judge(
        "dynamic_conv3x3", _filter_cases, dynamic_conv3x3, compare=_filter_compare, inputs_unchanged=True,
        prelude=GRAPH_BUILD, adapt="lambda x, w: _leo_with_graph(fn, [x, w])"),
    "06_dqn_and_sdqfd:check_asr_td_target": Judge(
        "asr_td_target", _td_cases, asr_td_target, compare=_td_compare, prelude=TD_BUILD,
        adapt="lambda *args: _leo_td_output(fn, *args)"),
    "06_dqn_and_sdqfd:check_strict_margin_loss": Judge(
        "strict_margin_loss", _margin_cases, _margin_reference, compare=_margin_compare, prelude=MARGIN_BUILD,
        adapt="lambda q, e, m=None: _leo_margin_output(fn, q, e, m)"),
    "07_leo:check_leo_step": Judge("leo_step", _leo_step_cases, _leo_step_expected, compare=_leo_step_compare),
    "08_hierarchical_baseline:check_top_level_reward": Judge(
        "top_level_reward", _top_cases, _top_expected, compare=_top_compare, prelude=RAISED_PRELUDE_0809,
        adapt="lambda env_reward, achieved, scheme: _leo_raised(fn, env_reward, achieved, scheme, "
              "not_done=scheme in ('original', 'modified'))"),
    "08_hierarchical_baseline:check_q_learning_step": Judge("q_learning_step", _q_cases, _q_expected,
                                                            compare=_q_compare),
    "09_full_hb4_training:check_config": Judge(
        "make_config", lambda rng, quick: [([int(v) for v in rng.integers(0, 10**6, 3)], bool(quick))],
        configs_of_the_run, compare=_configs_compare, mode=True, prelude=CONFIG_PRELUDE,
        adapt="lambda seeds, quick: ([_leo_config_fields(fn(s)) for s in seeds], "
              "[_leo_config_fields(c) for c in _ns.get('configs', [])])"),
    "09_full_hb4_training:check_abstractor_agreement": Judge(
        "abstractor_agreement", _label_sets, _agreement_expected, compare=_agreement_compare,
        prelude=RAISED_PRELUDE_0809, adapt="lambda predicted, true, n_classes: _leo_raised(fn, predicted, true, n_classes)"),
}

# The library's own copy of an exercise's function ("twins" the package needs): an exercise whose
# twin the submission reaches (by name, or through dynamic imports/attribute tricks) scores 0,
# checked statically on the submitted file before it runs (leo_tutorial.course.twins).
TWINS = {
    "01_block_world:check_pixel_to_world": ("pixel_to_world",),  # Camera.pixel_to_world
    "01_block_world:check_world_to_pixel": ("world_to_pixel",),  # Camera.world_to_pixel
    # planner.reverse_episode reverses and labels an episode; Agent.expert_transitions pairs (s, a, s')
    "02_expert_observations:check_construction_transitions": ("reverse_episode", "expert_transitions"),
    "04_state_abstractor:check_group_pool": ("group_pool",),  # leo_tutorial.networks.blocks
    "05_asr_q_networks:check_dynamic_conv3x3": ("dynamic_conv3x3",),  # leo_tutorial.networks.blocks
    "04_state_abstractor:check_supervised_step": ("supervised_step",),  # leo_tutorial.abstractor
    "06_dqn_and_sdqfd:check_asr_td_target": ("asr_td_target", "td_target"),  # leo_tutorial.agent
    "06_dqn_and_sdqfd:check_strict_margin_loss": ("strict_margin_loss",),  # leo_tutorial.agent.losses
    # leo_tutorial.agent.goals (leo_step and its parts), Agent.learning_step / learning_reward (which call them)
    "07_leo:check_leo_step": ("leo_step", "goal_reward", "next_goal", "learning_step", "learning_reward"),
    "08_hierarchical_baseline:check_top_level_reward": ("top_reward",),  # leo_tutorial.agent.hierarchical
    # TabularTopLevel.learn is the library's one-step Q-learning update of the top level's table
    "08_hierarchical_baseline:check_q_learning_step": ("learn",),
    # the exercise says "NumPy only": the library's group actions (leo_tutorial.networks.symmetry) are its
    # twins, and so is the notebook's given helper turn_action, which calls them
    "03_symmetry:check_rotate_state_action": ("d4_transform_pixel", "rotate_rotation_index", "d4_transform_image"),
    # leo_tutorial.abstractor.confusion_matrix counts (true, predicted) pairs as the exercise asks
    "09_full_hb4_training:check_abstractor_agreement": ("confusion_matrix",),
}

# The judged exercises without a library twin, and why (tests/test_grading_course.py checks that
# every judged exercise is in TWINS or here, and that every twin named above exists in the library).
NO_TWIN = {
    "03_symmetry:check_equivariance_error": "the library has no function that measures an equivariance error",
    "09_full_hb4_training:check_config": "the notebook's own make_config; the library's TrainConfig is the "
                                         "class it fills in, not an answer",
}

# The exercise graded on the student's trained agent (see AGENT_OPTIONS above): the course's full
# run in every TrainConfig field but the free ones and the run's length, which the option gives.
# check_run_complete's point: a handed-in run of an accepted option, complete, whose checkpoint replays
# its log (any success rate); the same folders and the same play as check_trained_agent (played once).
AGENT_JUDGES = {
    "09_full_hb4_training:check_trained_agent": AgentJudge(
        config=course_config(0, quick=False), options=AGENT_OPTIONS, free=FREE_FIELDS, folder="runs/hb4",
        episodes=20, timeout=900.0),
    "09_full_hb4_training:check_run_complete": AgentJudge(
        config=course_config(0, quick=False), free=FREE_FIELDS, folder="runs/hb4", episodes=20, timeout=900.0,
        options={name: AgentOption(updates=o.updates, thresholds=((0.0, 1),)) for name, o in AGENT_OPTIONS.items()}),
}
