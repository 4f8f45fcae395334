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

import numpy as np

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
        idx = rng.integers(-size // 2, size + size // 2, 2)
        frac = rng.uniform(0.05, 0.95, 2)
        x, y = ((idx + frac) * pixel + np.array(CENTER) - ws / 2).tolist()
        cases.append({"x": float(x), "y": float(y), "size": size, "workspace_size": ws})
    return cases


def _pixel_pair(got, expected):
    if not isinstance(got, (tuple, list)) or len(got) != 2:
        return "should return a pair (row, col)"
    if not all(isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) for v in got):
        return "should return integer pixel indices"
    return None if tuple(int(v) for v in got) == tuple(expected) else "wrong pixel"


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
    for _ in range(5):
        n = int(rng.integers(1, 9))
        states = [int(v) for v in rng.choice(10_000, n + 1, replace=False)]
        actions = [tuple(int(v) for v in rng.integers(0, 128, 2)) + (int(rng.integers(0, 16)),) for _ in range(n)]
        cases.append(({"observations": states, "actions": actions},))
    return cases


def _transitions_compare(got, expected):
    if not isinstance(got, (list, tuple)) or len(got) != len(expected):
        return f"should return a list of {len(expected)} transitions"
    for k, (g, e) in enumerate(zip(got, expected)):
        if not isinstance(g, dict) or set(g) != set(e):
            return f"transition {k} should be a dict with the keys {sorted(e)}"
        whole = all(isinstance(g[key], (int, np.integer)) and not isinstance(g[key], (bool, np.bool_))
                    for key in ("steps_left", "next_steps_left"))
        try:
            same = (g["state"] == e["state"] and g["next_state"] == e["next_state"]
                    and tuple(int(v) for v in g["action"]) == e["action"] and whole
                    and (g["steps_left"], g["next_steps_left"]) == (e["steps_left"], e["next_steps_left"])
                    and float(g["reward"]) == e["reward"] and isinstance(g["done"], (bool, np.bool_))
                    and bool(g["done"]) == e["done"])
        except (TypeError, ValueError):
            same = False
        if not same:
            return f"transition {k} wrong"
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
    for _ in range(10):
        h, w = (int(v) for v in rng.integers(1, 9, 2))
        heightmap = (rng.permutation(h * w).reshape(h, w) + 1.0) / 1000.0
        n_rotations = int(rng.choice([4, 8, 16]))
        action = (int(rng.integers(h)), int(rng.integers(w)), int(rng.integers(n_rotations)))
        cases.append((heightmap, action, int(rng.integers(-6, 7)), n_rotations))
    return cases


def _rsa_compare(got, expected):
    if not isinstance(got, (tuple, list)) or len(got) != 2:
        return "should return a pair (turned_heightmap, (row, col, rot))"
    turned, action = got
    if not isinstance(turned, np.ndarray):
        return f"the turned heightmap should be an array, got {type(turned).__name__}"
    if turned.shape != expected[0].shape:
        return f"turned heightmap: expected shape {expected[0].shape}, got {turned.shape}"
    if not np.array_equal(turned, expected[0]):
        return "turned heightmap differs"
    if not isinstance(action, (tuple, list)) or len(action) != 3 or not all(
            isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) for v in action):
        return "the turned action should be three integers (row, col, rot)"
    return None if tuple(int(v) for v in action) == expected[1] else "wrong turned action"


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


def _ee_cases(rng):
    cases = []
    kinds = ["identity", "square", "transpose", "conv", "conv", "sum", "corner", "subsample"]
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
        turn = ("rot", k)
        out = {"transpose": ("rot", -k if rng.random() < 0.5 else k), "sum": ("id",), "corner": ("id",)}.get(kind, turn)
        if rng.random() < 0.2:
            turn, out = ("flip",), ("flip",)
        cases.append((f, x, turn, out))
    return cases


def _number_compare(got, expected):
    if isinstance(got, np.ndarray) and got.size == 1 and got.dtype.kind == "f":
        got = float(got.reshape(()))
    if isinstance(got, (bool, np.bool_)) or not isinstance(got, (int, float, np.floating)):
        return f"should return a number (a float), got {type(got).__name__}"
    return None if abs(float(got) - expected) <= 1e-6 + 1e-5 * abs(expected) else "wrong error"


# --------------------------------------------------------------------------- 04 the state abstractor
def group_pool(x, n_fields):
    x = np.asarray(x)
    b, _, h, w = x.shape
    return x.reshape(b, n_fields, 8, h, w).max(axis=2)


def _pool_cases(rng):
    cases = []
    for _ in range(5):
        n = int(rng.integers(1, 4))
        shape = (int(rng.integers(1, 4)), 8 * n, int(rng.integers(1, 6)), int(rng.integers(1, 6)))
        cases.append((rng.normal(size=shape).astype(np.float32), n))
    return cases


def _tensor_compare(got, expected):
    if not isinstance(got, np.ndarray):
        return f"should return a torch.Tensor, got {getattr(got, 'name', type(got).__name__)}"
    if got.shape != expected.shape:
        return f"expected shape {expected.shape}, got {got.shape}"
    return None if np.allclose(got, expected, atol=1e-5, rtol=1e-5) else "wrong values"


# the student's step on a TinyAbstractor built from the case's plain values: in the grader and in the probe
STEP_BUILD = """
def _leo_step_output(fn, weight, bias, heightmaps, in_hands, labels, lr, stale):
    import torch
    from leo_tutorial.checks.nb04 import TinyAbstractor
    model = TinyAbstractor(weight, bias)
    model.eval()
    optimizer = torch.optim.SGD(model.parameters(), lr=lr)
    for parameter in model.parameters():
        parameter.grad = torch.full_like(parameter, stale)
    loss = fn(model, optimizer, torch.tensor(heightmaps, dtype=torch.float32),
              torch.tensor(in_hands, dtype=torch.float32), torch.tensor(labels, dtype=torch.int64))
    loss = float(loss.detach().reshape(())) if isinstance(loss, torch.Tensor) else loss
    return loss, model.linear.weight.detach().numpy().copy(), model.linear.bias.detach().numpy().copy()
"""
_step: dict = {}
exec(compile(STEP_BUILD, "<supervised_step inputs>", "exec"), _step)  # noqa: S102 - our own text


def supervised_step(weight, bias, heightmaps, in_hands, labels, lr, stale):
    """(loss before the step, weight, bias after one SGD step) of the library's supervised_step."""
    from leo_tutorial.abstractor import supervised_step as library_step

    return _step["_leo_step_output"](library_step, weight, bias, heightmaps, in_hands, labels, lr, stale)


def _step_cases(rng):
    cases = []
    for _ in range(4):
        n_classes, b = int(rng.integers(2, 6)), int(rng.integers(1, 7))
        cases.append((np.round(rng.normal(0.0, 0.3, (n_classes, 13)), 3), np.round(rng.normal(0.0, 0.2, n_classes), 3),
                      rng.uniform(0.0, 1.0, (b, 1, 3, 3)).astype(np.float32),
                      rng.uniform(0.0, 1.0, (b, 1, 2, 2)).astype(np.float32), rng.integers(0, n_classes, b),
                      float(rng.choice([0.1, 0.5, 1.0])), float(rng.choice([0.0, 0.1, -0.3]))))
    return cases


def _step_compare(got, expected):
    if not isinstance(got, tuple) or len(got) != 3:
        return "the step did not run"
    loss, weight, bias = got
    if not isinstance(loss, (int, float)) or isinstance(loss, bool):
        return "should return the loss as a float"
    if not (isinstance(weight, np.ndarray) and isinstance(bias, np.ndarray)
            and np.allclose(weight, expected[1], atol=1e-5) and np.allclose(bias, expected[2], atol=1e-5)):
        return "the parameters after the step are wrong (zero the gradients, cross-entropy, backward, step)"
    return None if abs(loss - expected[0]) <= 1e-5 else "wrong loss (the batch's cross-entropy before the step)"


# --------------------------------------------------------------------------- 05 the ASR Q-networks
def dynamic_conv3x3(features, filters):
    """Each sample's maps cross-correlated (zero padding 1) with the D4 mean of its own 3 x 3 kernels."""
    x, w = np.asarray(features, dtype=np.float64), np.asarray(filters, dtype=np.float64)
    turns = [np.rot90(w, k, axes=(-2, -1)) for k in range(4)]
    symmetric = np.mean(turns + [t[..., ::-1] for t in turns], axis=0)  # (B, C_out, C_in, 3, 3)
    batch, _, height, width = x.shape
    padded = np.pad(x, ((0, 0), (0, 0), (1, 1), (1, 1)))
    out = np.zeros((batch, w.shape[1], height, width))
    for dr in range(3):
        for dc in range(3):
            out += np.einsum("boi,bihw->bohw", symmetric[..., dr, dc], padded[:, :, dr:dr + height, dc:dc + width])
    return out.astype(np.asarray(features).dtype)  # the dtype of the features


def _filter_cases(rng):
    cases = []
    for k in range(5):
        batch, c_in, c_out = (int(v) for v in rng.integers(1, 4, 3))
        height, width = (int(v) for v in rng.integers(3, 9, 2))
        dtype = np.float64 if k == 4 else np.float32
        cases.append((rng.normal(size=(batch, c_in, height, width)).astype(dtype),
                      rng.normal(size=(batch, c_out, c_in, 3, 3)).astype(dtype)))
    return cases


def _filter_compare(got, expected):
    if not isinstance(got, np.ndarray):
        return f"should return a torch.Tensor, got {getattr(got, 'name', type(got).__name__)}"
    if got.shape != expected.shape:
        return f"expected shape {expected.shape}, got {got.shape}"
    if got.dtype != expected.dtype:
        return f"{expected.dtype} features should give {expected.dtype} maps, got {got.dtype}"
    return None if np.allclose(got, expected, atol=1e-4, rtol=1e-4) else "wrong values"


# --------------------------------------------------------------------------- 06 DQN and SDQfD
# the student's target on the check's stand-in networks, built from the case's plain values
TD_BUILD = """
def _leo_td_output(fn, reward, done, next_heightmap, next_in_hand, next_holding, next_goal, gamma, patch_size):
    import torch
    from leo_tutorial.checks.nb06 import FakeNets
    def tensor(x, dtype=torch.float32):
        return None if x is None else torch.tensor(x, dtype=dtype)
    batch = {"reward": tensor(reward), "done": tensor(done), "next_heightmap": tensor(next_heightmap),
             "next_in_hand": tensor(next_in_hand), "next_holding": tensor(next_holding, torch.int64),
             "next_goal": tensor(next_goal)}
    with torch.no_grad():
        y = fn(FakeNets(), batch, gamma, patch_size)
    return (str(y.dtype), y.detach().double().numpy()) if isinstance(y, torch.Tensor) else y
"""
_td: dict = {}
exec(compile(TD_BUILD, "<asr_td_target inputs>", "exec"), _td)  # noqa: S102 - our own text


def asr_td_target(reward, done, next_heightmap, next_in_hand, next_holding, next_goal, gamma, patch_size):
    """(dtype, y) of the library's asr_td_target on the check's stand-in online / target networks."""
    from leo_tutorial.agent.asr import asr_td_target as library_target

    return _td["_leo_td_output"](library_target, reward, done, next_heightmap, next_in_hand, next_holding,
                                 next_goal, gamma, patch_size)


def _td_cases(rng):
    cases = []
    for k in range(5):
        b, height, width = int(rng.integers(1, 7)), int(rng.integers(3, 9)), int(rng.integers(3, 9))
        goal = rng.integers(0, 2, (b, 2)).astype(np.float32) if k % 2 else None
        cases.append((rng.choice([-1.0, 0.0, 1.0], b).astype(np.float32), rng.integers(0, 2, b).astype(np.float32),
                      rng.uniform(0.0, 0.1, (b, 1, height, width)).astype(np.float32),
                      rng.uniform(0.0, 0.05, (b, 1, 2, 2)).astype(np.float32), rng.integers(0, 2, b), goal,
                      float(rng.choice([0.5, 0.9, 0.95, 1.0])), 3))
    return cases


def _td_compare(got, expected):
    if not isinstance(got, tuple) or len(got) != 2:
        return "should return a torch tensor of targets"
    if got[0] != expected[0]:
        return f"targets should be {expected[0]}, got {got[0]}"
    if not isinstance(got[1], np.ndarray) or got[1].shape != expected[1].shape:
        return f"should return one target per sample, shape {expected[1].shape}"
    return None if np.allclose(got[1], expected[1], atol=1e-5) else "wrong targets"


def strict_margin_loss(q_values, expert_index, margin):
    """The library's strict margin loss (the system's own implementation) as a float."""
    import torch

    from leo_tutorial.agent import losses

    return float(losses.strict_margin_loss(torch.tensor(np.asarray(q_values), dtype=torch.float32),
                                           torch.tensor(np.asarray(expert_index)), margin))


def _margin_cases(rng):
    cases = []
    for _ in range(5):
        b, a = int(rng.integers(1, 9)), int(rng.integers(2, 40))
        q = np.round(rng.normal(0.0, 0.2, size=(b, a)), 3)
        expert = rng.integers(0, a, b)
        if rng.random() < 0.5:  # ties with the expert's value: they are violators too
            q[0, (expert[0] + 1) % a] = q[0, expert[0]]
        cases.append((q.tolist(), expert.tolist(), float(rng.choice([0.0, 0.05, 0.1, 0.3]))))
    return cases


# --------------------------------------------------------------------------- 07 LEO
def leo_step(abstract_state, next_abstract_state, env_reward, terminated, truncated):
    from leo_tutorial.agent import goals

    return goals.leo_step(abstract_state, next_abstract_state, env_reward, terminated, truncated)


def _leo_step_cases(rng):
    cases = []
    for _ in range(16):
        state = int(rng.integers(0, 19))
        goal = max(state - 1, 0)
        next_state = int(rng.choice([goal, goal, state, state + 1, 0, int(rng.integers(0, 19))]))
        reward = 1.0 if next_state == 0 and rng.random() < 0.6 else 0.0
        cases.append((state, next_state, reward, reward > 0, bool(rng.random() < 0.3)))
    return cases


def _leo_step_compare(got, expected):
    if not isinstance(got, dict) or set(expected) - set(got):
        return f"should return a dict with the keys {sorted(expected)}"
    for key, value in expected.items():
        kinds = {bool: (bool, np.bool_), float: (float, np.floating), int: (int, np.integer)}[type(value)]
        if not isinstance(got[key], kinds) or (type(value) is int and isinstance(got[key], (bool, np.bool_))):
            return f"{key!r} should be a {type(value).__name__}, got {type(got[key]).__name__}"
        if got[key] != value:
            return f"wrong {key!r}"
    return None


# --------------------------------------------------------------------------- 08 the hierarchical baseline
def top_level_reward(env_reward, achieved, scheme):
    if scheme == "original":
        return float(env_reward)
    return float(env_reward) + (0.0 if achieved else -1.0)


def _top_cases(rng):
    return [(float(rng.choice([0.0, 1.0, round(float(rng.uniform(0, 1)), 3)])), bool(rng.random() < 0.5),
             str(rng.choice(["original", "modified"]))) for _ in range(10)]


def q_learning_step(q, state, goal, reward, next_state, episode_over, lr=0.1, gamma=0.95):
    q = np.array(q, dtype=np.float64)
    target = float(reward) + (0.0 if episode_over else gamma * q[int(next_state)].max())
    q[int(state), int(goal)] += lr * (target - q[int(state), int(goal)])
    return q


def _q_cases(rng):
    cases = []
    for _ in range(6):
        n = int(rng.integers(2, 9))
        cases.append({"q": rng.normal(size=(n, n)).round(3), "state": int(rng.integers(n)),
                      "goal": int(rng.integers(n)), "reward": float(rng.choice([-1.0, 0.0, 1.0])),
                      "next_state": int(rng.integers(n)), "episode_over": bool(rng.random() < 0.3),
                      "lr": float(rng.choice([0.1, 0.5, 1.0])), "gamma": float(rng.choice([0.5, 0.9, 0.95]))})
    return cases


# --------------------------------------------------------------------------- 09 the full HB4 run
def abstractor_agreement(predicted, true, n_classes):
    predicted = np.asarray(predicted, dtype=np.int64).ravel()
    true = np.asarray(true, dtype=np.int64).ravel()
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
    return cases


def _agreement_compare(got, expected):
    from leo_tutorial.checks.nb09 import _agreement_compare as compare

    return compare(got, (expected[0], expected[1].tolist()))


# --- notebook 09's configuration and finished runs: the course's run, in the grading mode.
# The settings of solutions/09's parameter cell, full and quick (tests/test_grading_course.py
# runs the notebook's cells in both modes and checks they give these configs). A student who
# switches to quick mode inside a notebook graded in full mode (or edits the run down) trains
# another run than the course's: the judges compare the configs the notebook uses and the
# config.json of the runs it trained with these, not the run's having finished.
HB4_RUN = {
    False: dict(task="HB4", agent="leo-sdqfd", demos=25, preset="cpu-film-wide", updates=25_000, eval_every=500,
                eval_episodes=20, epsilon=0.0, tiny={}),
    True: dict(task="HB4", agent="leo-sdqfd", demos=1, preset="cpu-film-wide", updates=4, eval_every=2,
               eval_episodes=1, epsilon=0.0,
               tiny=dict(heightmap_size=32, patch_size=8, in_hand_size=8, n_envs=2, max_steps=4, target_update=2)),
}
# left to the student (or to what the sandbox sees): which seeds, where, how fast, which abstractor
FREE_FIELDS = ("seed", "out", "progress", "threads", "async_envs", "abstractor", "abstractor_path",
               "outlier_detector")

# --- notebook 09 graded on the agent the student trained (leo_tutorial.course.agent_grade): the
# run folders handed in beside the notebook (runs/hb4/seed<N>/), replayed and played by the grader
# on held-out seeds it draws. The runs the course accepts and their points, in this one place: the
# class option of the notebook (UPDATES = 1_000) and the full run (25,000). A held-out success of
# at least `rate` earns `points` (the highest reached; the check cell's points are the most).
# Measured (100 held-out episodes, results/runs/ and results/hb4/README.md): the committee agents at
# 1,000 updates 0.85 / 0.83 (the task's current pair rule: eval100_step1000_pairrule.json), the expert-only ones at
# 2,500-3,000 updates 0.83 / 0.82; the paper's
# level is 0.8 (the authors' HB4 curve at its end 0.8-0.9).
AGENT_OPTIONS = {
    "full": AgentOption(updates=25_000, thresholds=((0.5, 1), (0.7, 2), (0.8, 3))),
    "class": AgentOption(updates=1_000, thresholds=((0.4, 1), (0.6, 2), (0.75, 3))),
}


def course_config(seed, quick, updates=None):
    """The course's TrainConfig for ``seed`` in the grading mode, as a dict (as notebook 09's make_config);
    ``updates``: another run length the course accepts (an option of AGENT_OPTIONS, in full mode)."""
    import dataclasses

    from leo_tutorial.train import TrainConfig

    run = HB4_RUN[bool(quick)]
    updates = run["updates"] if updates is None else updates
    config = TrainConfig(task=run["task"], agent=run["agent"], demos=run["demos"], seed=int(seed), preset=run["preset"],
                         updates=updates, eval_every=run["eval_every"], eval_episodes=run["eval_episodes"],
                         checkpoint_every=run["eval_every"], epsilon_start=run["epsilon"], epsilon_end=run["epsilon"],
                         epsilon_decay_updates=max(updates // 2, 1), **run["tiny"])
    return dataclasses.asdict(config)


def course_configs(seed, quick):
    """Every run the course accepts in the grading mode: the toy run in quick mode; in full mode the
    full run first, then the other options (the class option)."""
    if quick:
        return [course_config(seed, True)]
    lengths = [HB4_RUN[False]["updates"]] + sorted({o.updates for o in AGENT_OPTIONS.values()}
                                                   - {HB4_RUN[False]["updates"]})
    return [course_config(seed, False, u) for u in lengths]


def _config_diff(got, expected, what, with_seed=True):
    if not isinstance(got, dict):
        return f"{what} should be a TrainConfig, got {getattr(got, 'name', type(got).__name__)}"
    skip = set(FREE_FIELDS) - ({"seed"} if with_seed else set())
    first = ("updates", "eval_every", "eval_episodes", "demos")  # the run's length first
    keys = [*first, *(k for k in expected if k not in first)]
    wrong = [f"{k}={got.get(k)!r} (the course's run: {expected[k]!r})" for k in keys
             if k not in skip and got.get(k) != expected[k]]
    more = f" and {len(wrong) - 4} more" if len(wrong) > 4 else ""
    return f"{what} is not the course's run: {', '.join(wrong[:4])}{more}" if wrong else None


def _closest_diff(got, candidates, what, with_seed=True):
    """None when ``got`` is one of the accepted ``candidates``; else the differences from the closest
    (the first on a tie: the course's full run)."""
    whys = [_config_diff(got, want, what, with_seed) for want in candidates]
    if any(why is None for why in whys):
        return None
    return min(whys, key=lambda why: why.count("(the course's run"))


def configs_of_the_run(seeds, quick):
    return [course_configs(s, quick) for s in seeds]


def _configs_compare(got, expected):
    if not isinstance(got, tuple) or len(got) != 2 or not isinstance(got[1], list):
        return "no configs"
    made, used = got
    for seed_config, wants in zip(made, expected):
        why = _closest_diff(seed_config, wants, f"make_config({wants[0]['seed']})")
        if why:
            return why
    if not used:
        return "configs is empty"
    for config in used:
        why = _closest_diff(config, expected[0], "a config in configs", with_seed=False)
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
    "01_block_world:check_pixel_to_world": Judge("pixel_to_world", _pixels, pixel_to_world, atol=1e-9),
    "01_block_world:check_world_to_pixel": Judge("world_to_pixel", _points, world_to_pixel, compare=_pixel_pair),
    "02_expert_observations:check_construction_transitions": Judge(
        "construction_transitions", _deconstructions, construction_transitions, compare=_transitions_compare,
        inputs_unchanged=True),
    "03_symmetry:check_rotate_state_action": Judge("rotate_state_action", _rsa_cases, rotate_state_action,
                                                   compare=_rsa_compare, inputs_unchanged=True),
    "03_symmetry:check_equivariance_error": Judge(
        "equivariance_error", _ee_cases, equivariance_error, compare=_number_compare, prelude=EE_BUILD,
        adapt="lambda f, x, tin, tout: _leo_ee_call(fn, f, x, tin, tout)"),
    "04_state_abstractor:check_group_pool": Judge(
        "group_pool", _pool_cases, group_pool, compare=_tensor_compare,
        adapt="lambda x, n: (lambda out: getattr(out, 'tensor', out))(fn(__import__('torch').tensor(x), n))"),
    "04_state_abstractor:check_supervised_step": Judge(
        "supervised_step", _step_cases, supervised_step, compare=_step_compare, prelude=STEP_BUILD,
        adapt="lambda *args: _leo_step_output(fn, *args)"),
    "05_asr_q_networks:check_dynamic_conv3x3": Judge(
        "dynamic_conv3x3", _filter_cases, dynamic_conv3x3, compare=_filter_compare,
        adapt="lambda x, w: fn(__import__('torch').tensor(x), __import__('torch').tensor(w))"),
    "06_dqn_and_sdqfd:check_asr_td_target": Judge(
        "asr_td_target", _td_cases, asr_td_target, compare=_td_compare, prelude=TD_BUILD,
        adapt="lambda *args: _leo_td_output(fn, *args)"),
    "06_dqn_and_sdqfd:check_strict_margin_loss": Judge(
        "strict_margin_loss", _margin_cases, strict_margin_loss, rtol=1e-5, atol=1e-6,
        adapt="lambda q, e, m: float(__import__('torch').as_tensor(fn(__import__('torch').tensor(q, "
              "dtype=__import__('torch').float32), __import__('torch').tensor(e), m)).detach().reshape(()))"),
    "07_leo:check_leo_step": Judge("leo_step", _leo_step_cases, leo_step, compare=_leo_step_compare),
    "08_hierarchical_baseline:check_top_level_reward": Judge("top_level_reward", _top_cases, top_level_reward,
                                                             atol=1e-12),
    "08_hierarchical_baseline:check_q_learning_step": Judge("q_learning_step", _q_cases, q_learning_step,
                                                            rtol=1e-9, atol=1e-12),
    "09_full_hb4_training:check_config": Judge(
        "make_config", lambda rng, quick: [([int(v) for v in rng.integers(0, 10**6, 3)], bool(quick))],
        configs_of_the_run, compare=_configs_compare, mode=True, prelude=CONFIG_PRELUDE,
        adapt="lambda seeds, quick: ([_leo_config_fields(fn(s)) for s in seeds], "
              "[_leo_config_fields(c) for c in _ns.get('configs', [])])"),
    "09_full_hb4_training:check_abstractor_agreement": Judge(
        "abstractor_agreement", _label_sets, abstractor_agreement, compare=_agreement_compare),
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
