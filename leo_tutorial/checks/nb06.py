"""Checks for notebook 06, DQN and SDQfD: the strict margin loss and the ASR TD target."""
from __future__ import annotations

import traceback
from collections.abc import Callable

import numpy as np
import torch

from leo_tutorial.checks._core import CheckFailure, call, call_on_graph, check, compare_on_table, expect, fail


# ((q_values rows, expert indices, margin), loss): hand-checkable first, then random ones. The
# values come from the grader-only reference (solutions/judges.py, the library's loss), which
# judges on fresh inputs; tests/test_grading_course.py keeps them in step.
MARGIN = [
    (([[1.0, 0.95, 0.5]], [0], 0.1), 0.05),              # one violator: 0.05
    (([[0.0, 0.3, 0.2]], [0], 0.1), 0.35),               # two violators: mean(0.4, 0.3) = 0.35
    (([[1.0, 0.0]], [0], 0.5), 0.0),                     # none: 0 (the expert's own excess is not counted)
    (([[0.0, 0.5, 1.0]], [1], 0.5), 1.0),                # exactly l below: no violator; above: 1.0 + 0.5 - 0.5
    (([[0.25, 0.25, 0.25]], [2], 0.5), 0.5),             # ties with the expert are violators: 0.5
    (([[0.0, 1.0, 2.0, 3.0]], [0], 0.25), 2.25),         # all violate: mean(1.25, 2.25, 3.25)
    (([[1.0, 0.0], [0.0, 0.3]], [0, 0], 0.1), 0.2),      # batch mean with a zero sample: (0 + 0.4) / 2
    (([[0.2, 0.9, 0.4], [0.5, 0.1, 0.45], [0.0, 0.0, 0.0]], [1, 0, 2], 0.1), 0.05),
    (([[0.0, 0.3, 0.2]], [2], 0.0), 0.1),                # margin 0: only actions strictly above count
    (([[0.211, 0.355, -0.511, -0.028, 0.203], [0.27, 0.131, 0.299, 0.058, 0.11], [0.036, -0.215, -0.169, 0.076, -0.116],
       [0.254, 0.258, 0.36, -0.005, 0.277]], [3, 0, 2, 2], 0.1), 0.1861458),
]
# d loss / d q_values of GRADIENT_CASE: +1 / (B * violators of the row) for each violator, minus their sum
# for the expert's action (same source as MARGIN)
GRADIENT_CASE = ([[0.0, 0.3, 0.2, -0.5], [1.0, 0.0, 0.95, 0.2], [0.1, 0.1, 0.1, 0.1]], [0, 0, 2], 0.1)
GRADIENT = [[-1 / 3, 1 / 6, 1 / 6, 0.0], [-1 / 3, 0.0, 1 / 3, 0.0], [1 / 9, 1 / 9, -1 / 3, 1 / 9]]


_NO_MARGIN = object()  # strict_margin_loss called without a margin: its default


#: what the usual wrong losses are told that the stored values cannot show (the check's and the judge's words)
EXPERT_COLUMNS = ("q_values[:, expert_index] is a B x B table (every sample's values at every sample's expert "
                  "action), not each sample's own expert value: take q_values.gather(1, expert_index[:, None]) or "
                  "q_values[torch.arange(B), expert_index]")
FIXED_MARGIN = ("your loss ignores its margin argument: it gives the loss with margin 0.1 whatever margin is given "
                "(a fixed 0.1 where margin belongs)")


def sizes_why(error: BaseException) -> str | None:
    """The message for torch's refusal to combine tensors of different sizes, the trace of q_values[:, expert_index]
    in a batch whose B differs from A; None for other errors."""
    if isinstance(error, RuntimeError) and "must match the size of tensor" in str(error):
        return f"strict_margin_loss raised RuntimeError ({str(error).splitlines()[0]}): {EXPERT_COLUMNS}"
    return None


def _wrap(student_fn):
    """Calls the student's function on tensors built from nested lists, returns a float.

    Fails unless it returns a scalar (0-d) tensor and leaves q_values and expert_index as they were.
    """
    def on_lists(q_values, expert_index, margin=_NO_MARGIN):
        q, index = torch.tensor(q_values, dtype=torch.float32), torch.tensor(expert_index)
        try:
            out = student_fn(q, index) if margin is _NO_MARGIN else student_fn(q, index, margin)
        except RuntimeError as exc:
            why = sizes_why(exc)
            if why:
                fail(why)
            raise
        expect(q.shape == (len(q_values), len(q_values[0])) and torch.equal(q, torch.tensor(q_values))
               and torch.equal(index, torch.tensor(expert_index)),
               "strict_margin_loss changed q_values (or expert_index) in place: the agent uses its values "
               "again, so compute new tensors (q_values + margin, not q_values += margin or .add_)")
        if not isinstance(out, torch.Tensor):
            fail(f"strict_margin_loss returned a {type(out).__name__}; return a scalar torch tensor (no .item(), "
                 "float() or NumPy: the agent backpropagates through it)")
        expect(out.dim() == 0, f"strict_margin_loss should return a scalar (0-d) tensor, the batch mean; got a "
                               f"tensor of shape {tuple(out.shape)} (per_sample.mean())")
        return float(out.detach())

    on_lists.__name__ = "strict_margin_loss"  # how failing cases are shown
    return on_lists


def _margin_mistakes(wrapped) -> None:
    """The usual wrong answers, each told apart on a small hand-checkable case."""
    got = call(wrapped, [[1.0, 0.0]], [0], 0.5)
    if abs(got - 0.5) < 1e-6:
        fail("strict_margin_loss([[1.0, 0.0]], expert 0, margin 0.5) should be 0: the expert's action leads by "
             "1.0 >= 0.5, so nothing is pushed down. You returned 0.5, the margin: the expert's own action "
             "(excess Q(a_E) + l - Q(a_E) = l) must not count as a violator")
    got = call(wrapped, [[0.0, 0.3, 0.2]], [0], 0.1)
    for value, why in [(0.4, "0.4, the largest excess only (DQfD's max). The strict loss averages over *every* "
                             "violator"),
                       (0.7, "0.7, the sum: divide by the number of violators"),
                       (0.7 / 3, f"{0.7 / 3:.4f}, the sum divided by all A = 3 actions: divide by the number of "
                                 "violators only"),
                       (0.25, "0.25 = mean(0.3, 0.2): the margin l is part of each excess, Q(a) + l - Q(a_E)")]:
        if abs(got - value) < 1e-6:
            fail(f"strict_margin_loss([[0.0, 0.3, 0.2]], expert 0) should be mean(0.4, 0.3) = 0.35; you returned {why}")
    got = call(wrapped, [[1.0, 0.95, 0.5]], [0], 0.1)
    if abs(got - 0.025) < 1e-6:
        fail("strict_margin_loss([[1.0, 0.95, 0.5]], expert 0) should be 0.05 (one violator); you returned 0.025, "
             "the excess divided by A - 1 = 2 other actions: divide by the number of violators only")
    got = call(wrapped, [[0.0, 0.5, 1.0]], [1], 0.5)
    if abs(got - 0.6) < 1e-6:
        fail(f"strict_margin_loss([[0.0, 0.5, 1.0]], expert 1, margin 0.5) should be 1.0; you returned 0.6: {FIXED_MARGIN}")
    if abs(got - 0.5) < 1e-6:
        fail("strict_margin_loss([[0.0, 0.5, 1.0]], expert 1, margin 0.5) should be 1.0: action 0 is exactly l "
             "below the expert's, and Q(a) + l > Q(a_E) is a strict inequality, so it is not a violator (you "
             "counted it with excess 0: use >, not >=)")
    got = call(wrapped, [[0.25, 0.25, 0.25]], [2], 0.5)
    if abs(got) < 1e-6:
        fail("strict_margin_loss([[0.25, 0.25, 0.25]], expert 2, margin 0.5) should be 0.5: actions tied with the "
             "expert's value are violators (0.25 + 0.5 > 0.25); you returned 0")
    got = call(wrapped, [[0.0, 0.3], [0.4, 0.1]], [0, 1], 0.1)
    if abs(got - 0.1) < 1e-6:
        fail(f"strict_margin_loss([[0.0, 0.3], [0.4, 0.1]], experts [0, 1], margin 0.1) should be 0.4 (each sample's "
             f"other action leads its own expert action by 0.3); you returned 0.1: {EXPERT_COLUMNS}")
    got = call(wrapped, [[1.0, 0.0], [0.0, 0.3]], [0, 0], 0.1)
    if abs(got - 0.4) < 1e-6:
        fail("with a batch of two samples, one without violators (loss 0) and one with loss 0.4, the batch loss "
             "is (0 + 0.4) / 2 = 0.2; you returned 0.4: samples without violators count as 0 in the batch mean")
    try:
        got = call(wrapped, [[0.0, 0.3, 0.2]], [0])
    except CheckFailure as exc:
        if isinstance(exc.__cause__, TypeError) and "argument" in str(exc.__cause__):
            fail("strict_margin_loss(q_values, expert_index) without a margin raised TypeError: give margin its "
                 "default, def strict_margin_loss(q_values, expert_index, margin=0.1)")
        raise
    expect(abs(got - 0.35) < 1e-6, f"strict_margin_loss(q_values, expert_index) without a margin should use "
                                   f"margin=0.1 (0.35 on [[0.0, 0.3, 0.2]], expert 0); you returned {got:.4f}")


def _margin_gradient(strict_margin_loss) -> None:
    """Fails unless the loss is a tensor connected to q_values with the right gradient."""
    q = torch.tensor(GRADIENT_CASE[0])
    index = torch.tensor(GRADIENT_CASE[1])
    mine = q.clone().requires_grad_(True)

    out = call_on_graph(strict_margin_loss, mine, index, GRADIENT_CASE[2], name="strict_margin_loss",
                        in_place="strict_margin_loss changed q_values in place, which autograd refuses on the "
                                 "network's values ({error}): compute new tensors instead")
    expect(isinstance(out, torch.Tensor) and out.requires_grad,
           "return a torch tensor that is connected to q_values (no .item(), float() or NumPy inside), so the "
           "agent can backpropagate through it")
    (grad,) = torch.autograd.grad(out.float().reshape(()), mine)
    expect(torch.allclose(grad.float(), torch.tensor(GRADIENT), atol=1e-6),
           "the values are right but the gradient is not: each violator should get +1 / (B * its sample's "
           "number of violators), the expert's action minus the sum of those")
    expect(torch.equal(q, mine.detach()), "leave q_values unchanged (do not modify it in place)")


@check(points=4)
def check_strict_margin_loss(strict_margin_loss: Callable[[torch.Tensor, torch.Tensor, float], torch.Tensor]) -> str:
    """strict_margin_loss(q_values (B, A), expert_index (B,), margin=0.1) -> scalar tensor."""
    wrapped = _wrap(strict_margin_loss)
    _margin_mistakes(wrapped)
    n = compare_on_table(wrapped, MARGIN, rtol=1e-5, atol=1e-6)
    _margin_gradient(strict_margin_loss)
    return f"{n} cases and the gradient match, ties and the expert's own action included"


#: what an indexing maps[:, next_holding] is told (the check's and the grader's judge's words)
ALL_SAMPLES = ("maps[:, next_holding] takes, for every sample, the maps of every sample's primitive (a B x B "
               "selection): take each sample's own map, maps[torch.arange(B), next_holding] (pick map where "
               "next_holding == 0, place map where it is 1)")


def _indexes_all_samples(maps: torch.Tensor, index) -> bool:
    """Whether ``maps[index]`` is ``maps[:, rows]`` with one row per sample: the B x B selection."""
    if not isinstance(index, tuple) or len(index) < 2 or index[0] != slice(None):
        return False
    rows = index[1]
    return isinstance(rows, (torch.Tensor, list, np.ndarray)) and len(rows) == maps.shape[0] > 1


class _WatchedMaps(torch.Tensor):
    """Q_xy's maps that note on their network (``owner.all_samples_indexed``) an indexing maps[:, next_holding];
    everything computed from them is a plain tensor."""

    @classmethod
    def __torch_function__(cls, func, types, args=(), kwargs=None):
        with torch._C.DisableTorchFunctionSubclass():
            if func is torch.Tensor.__getitem__ and len(args) == 2 and _indexes_all_samples(args[0], args[1]):
                owner = args[0].__dict__.get("owner")
                if owner is not None:
                    owner.all_samples_indexed = True
            return func(*args, **(kwargs or {}))


class FakeQXY(torch.nn.Module):
    """A stand-in for Q_xy whose values can be checked by hand: ``(maps (B, 2, H, W), features (B, 1))``.

    pick map = ``a * heightmap + goal term``, place map = ``a * (0.1 - heightmap) + 0.01 * column``
    (so the two maps peak at different pixels), features = ``c * sum(in_hand)``; the goal term is
    ``0.05 * goal[:, 0]`` (0 when goal is None).
    """

    def __init__(self, a, c):
        super().__init__()
        self.a, self.c = float(a), float(c)
        self.all_samples_indexed = False  # set when the maps are indexed maps[:, next_holding]

    def forward(self, heightmap: torch.Tensor, in_hand: torch.Tensor,
                goal: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        h = heightmap[:, 0].float()
        goal_term = 0.0 if goal is None else 0.05 * goal[:, :1, None].float()
        columns = torch.arange(h.shape[-1], dtype=torch.float32)
        maps = torch.stack([self.a * h + goal_term, self.a * (0.1 - h) + 0.01 * columns], dim=1).as_subclass(
            _WatchedMaps)
        maps.owner = self
        return maps, self.c * in_hand.flatten(1).float().sum(dim=1, keepdim=True)


class FakeQTheta(torch.nn.Module):
    """A stand-in for Q_theta: (B, 4) values ``k * sum(patch * K_j) + features + goal term``, K_j the
    kernel ``[[1, 2, 3], ...]`` turned by j quarter turns (3 x 3 patches)."""

    def __init__(self, k):
        super().__init__()
        self.k = float(k)
        base = torch.tensor([[1.0, 2.0, 0.0], [0.0, 1.0, 3.0], [0.5, 0.0, 0.0]])
        self.register_buffer("kernels", torch.stack([torch.rot90(base, j) for j in range(4)]))

    def forward(self, patch: torch.Tensor, in_hand: torch.Tensor, xy_features: torch.Tensor,
                goal: torch.Tensor | None = None) -> torch.Tensor:
        goal_term = 0.0 if goal is None else 0.02 * goal[:, 1:2].float()
        return (self.k * torch.einsum("bhw,jhw->bj", patch[:, 0].float(), self.kernels)
                + xy_features.float() + goal_term)


class FakeNets:
    """Online and target stand-ins, as an ASRAgent holds them (``q_xy``, ``q_theta``, ``target_xy``,
    ``target_theta``); online and target have different weights, as between two hard updates."""

    def __init__(self):
        self.q_xy, self.q_theta = FakeQXY(-1.0, 0.3), FakeQTheta(-2.0)
        self.target_xy, self.target_theta = FakeQXY(1.0, 0.1), FakeQTheta(1.5)

    @property
    def all_samples_indexed(self) -> bool:
        """Whether a Q_xy's maps were indexed maps[:, next_holding] (see :data:`ALL_SAMPLES`)."""
        return self.q_xy.all_samples_indexed or self.target_xy.all_samples_indexed


def td_case(height: int, width: int, with_goal: bool) -> tuple[FakeNets, dict[str, torch.Tensor | None], float, int]:
    """A fixed batch (B = 4) of next states: the dict asr_td_target receives, gamma 0.9, patch 3."""
    cells = torch.arange(4 * height * width, dtype=torch.float32).reshape(4, 1, height, width)
    batch = {
        "reward": torch.tensor([0.0, 1.0, -1.0, 0.0]), "done": torch.tensor([0.0, 1.0, 0.0, 0.0]),
        "next_heightmap": 0.05 * (1.0 + torch.sin(1.3 * cells + 0.2 * height)),
        "next_in_hand": 0.01 * torch.arange(4 * 4, dtype=torch.float32).reshape(4, 1, 2, 2),
        "next_holding": torch.tensor([0, 1, 1, 0]),
        "next_goal": (torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.0, 0.0]]) if with_goal else None),
    }
    return FakeNets(), batch, 0.9, 3


# (height, width, with_goal) -> y of the fixed batch, and what the usual wrong answers give on it
# (grader-only reference: solutions/judges.py, the library's asr_td_target; tests/test_grading_course.py
# recomputes every row, the wrong ones from the wrong answers they name).
TD_CASES = [(6, 6, False), (5, 7, True)]
TD_TARGET = {
    (6, 6, False): [0.679106, 1.0, -0.590985, 0.680085],
    (5, 7, True): [0.488689, 1.0, -0.416243, 0.532757],
}
TD_WRONG = {
    (6, 6, False): {
        'online': [-0.442571, 1.0, -1.080849, 0.144228],
        'other_map': [0.385886, 1.0, -0.291305, 0.282888],
        'swapped_axes': [0.824799, 1.0, -0.492699, 0.732381],
        'no_done': [0.679106, 1.338032, -0.590985, 0.680085],
        'done_inverted': [0.0, 1.338032, -1.0, 0.0],
        'no_gamma': [0.754562, 1.0, -0.545539, 0.75565],
        'wrong_sign': [-0.679106, 1.0, -1.409015, -0.680085],
        'mean_angles': [0.634614, 1.0, -0.724486, 0.51397],
        'xy_value': [0.089911, 1.0, -0.873041, 0.089901],
    },
    (5, 7, True): {
        'online': [-0.515643, 1.0, -1.111546, -0.577344],
        'other_map': [0.566129, 1.0, -0.502384, 0.585917],
        'no_done': [0.488689, 1.675014, -0.416243, 0.532757],
        'done_inverted': [0.0, 1.675014, -1.0, 0.0],
        'no_gamma': [0.542988, 1.0, -0.351382, 0.591952],
        'wrong_sign': [-0.488689, 1.0, -1.583756, -0.532757],
        'mean_angles': [0.438925, 1.0, -0.501983, 0.482148],
        'xy_value': [0.134857, 1.0, -0.856812, 0.089844],
        'no_goal': [0.488689, 1.0, -0.434244, 0.532757],
    },
}
TD_WRONG_MESSAGES = {
    "online": "you used the online networks q_xy / q_theta: the target comes from the frozen copies "
              "nets.target_xy and nets.target_theta (that is what keeps it from chasing itself)",
    "other_map": "you took the other primitive's map: at s' use the pick map (channel 0) where next_holding == 0 "
                 "and the place map (channel 1) where next_holding == 1",
    "swapped_axes": "the argmax pixel has row and column swapped: for a flat index k of an H x W map, "
                    "row = k // W and column = k % W",
    "no_done": "where done = 1 the next state is not bootstrapped: y = r + gamma * (1 - done) * next_value",
    "done_inverted": "(1 - done) is the other way round: bootstrap where done = 0, not where done = 1",
    "no_gamma": "the next state's value is discounted: y = r + gamma * (1 - done) * next_value",
    "wrong_sign": "the discounted next value is added to the reward, not subtracted",
    "mean_angles": "take the max over the angles of Q_theta'(patch), not the mean: the greedy next action",
    "xy_value": "next_value is the target Q_theta' at the best angle, on the patch around the argmax pixel, "
                "not the largest value of the Q_xy' map",
    "no_goal": "pass batch['next_goal'] to both target networks (goal-conditioned networks need it)",
}
# more of the usual wrong answers, by the same rule (TD_WRONG's kinds are the ones tests/test_grading_course.py
# rebuilds): what they give on the fixed batches, from the grader-only solutions/judges.py (its _td_variant;
# tests/test_check_judge_agreement.py recomputes them)
TD_WRONG_MORE = {
    (6, 6, False): {"reward_masked": [0.679106, 0.0, -0.590985, 0.680085], "argmax_value": [0.9, 1.0, 1.7, 2.7],
                    "argmax_pixel": [9.0, 1.0, 19.699999, 16.199999]},
    (5, 7, True): {"reward_masked": [0.488689, 0.0, -0.416243, 0.532757], "argmax_value": [1.8, 1.0, -0.1, 1.8],
                   "argmax_pixel": [13.5, 1.0, 17.0, 23.4]},
}
TD_MORE_MESSAGES = {
    "reward_masked": "where done = 1 the target is the reward itself, y = r: (1 - done) multiplies only the "
                     "bootstrap term gamma * next_value, not the reward",
    "argmax_value": "you used an argmax's index (which angle) as the next state's value: the value is the largest "
                    "Q_theta' value itself, .amax(dim=1) (or .max(dim=1).values), not .argmax",
    "argmax_pixel": "you used the argmax pixel's flat index as the next state's value: the value is the target "
                    "Q_theta' at that pixel's patch, at its best angle",
}
TD_MESSAGES = {**TD_WRONG_MESSAGES, **TD_MORE_MESSAGES}


def _td_error(exc: CheckFailure, batch: dict) -> None:
    """Say which of the student's values made the library (or the batch, or nets) raise, when one did."""
    cause = exc.__cause__
    if isinstance(cause, KeyError):
        fail(f"asr_td_target looked up {cause}, which is not there: batch has the keys {sorted(batch)} and nets "
             "has target_xy, target_theta, q_xy, q_theta")
    if isinstance(cause, AttributeError) and "FakeNets" in str(cause):
        fail(f"asr_td_target used {str(cause).split('attribute')[-1].strip()} of nets, which it does not have: the "
             "target networks are nets.target_xy and nets.target_theta")
    frames = traceback.extract_tb(cause.__traceback__) if cause is not None else []
    if any(frame.name == "crop_patch" for frame in frames):
        fail(f"crop_patch refused the pixels your code gave it ({type(cause).__name__}: {cause}): pass them as a "
             "(B, 2) long tensor of (row, col) inside the map, row = k // W and column = k % W of the flat argmax k "
             "(torch.stack([k // W, k % W], dim=1))")


def _student_target(run, batch, nets):
    """The student's y (B,) from ``run()`` as a float64 array, after checking type, shape and dtype."""
    try:
        out = call(run)
    except CheckFailure as exc:
        if nets.all_samples_indexed:
            fail(f"{exc}: {ALL_SAMPLES}")
        _td_error(exc, batch)
        raise
    expect(isinstance(out, torch.Tensor), f"asr_td_target should return a torch tensor; got {type(out).__name__}")
    b = batch["reward"].shape[0]
    expect(tuple(out.shape) == (b,), f"asr_td_target should return one target per sample, shape ({b},); got "
                                     f"{tuple(out.shape)} (take the max over the angles, dim=1)")
    expect(out.dtype == torch.float32, f"asr_td_target should return float32 targets, as the networks' values; "
                                       f"got {out.dtype}")
    return out.detach().double().numpy()


def _batch_unchanged(batch: dict, kept: dict, given: dict) -> None:
    """Fails unless ``batch`` has the keys, the very tensors and the values it was given."""
    added, removed = sorted(set(batch) - set(kept)), sorted(set(kept) - set(batch))
    if added:
        fail(f"asr_td_target added batch[{added[0]!r}]; leave batch unchanged (keep what you compute in local "
             "variables)")
    if removed:
        fail(f"asr_td_target removed batch[{removed[0]!r}] (del or .pop); leave batch unchanged")
    for name, value in batch.items():
        expect(value is given[name], f"asr_td_target replaced batch[{name!r}] with a new value; leave batch "
                                     "unchanged (keep converted tensors in local variables)")
        expect(value is None or (value.dtype == kept[name].dtype and torch.equal(value, kept[name])),
               f"asr_td_target changed batch[{name!r}] in place; compute new tensors instead")


@check(points=4)
def check_asr_td_target(asr_td_target: Callable[..., torch.Tensor]) -> str:
    """asr_td_target(nets, batch, gamma, patch_size) -> (B,) float32 targets from the target networks."""
    for key in TD_CASES:
        nets, batch, gamma, patch_size = td_case(*key)
        kept = {k: (None if v is None else v.clone()) for k, v in batch.items()}
        given = dict(batch)

        def on_case():  # no arguments: call() would deep-copy them; we want to see in-place changes
            return asr_td_target(nets, batch, gamma, patch_size)

        on_case.__name__ = "asr_td_target"
        got = _student_target(on_case, batch, nets)
        _batch_unchanged(batch, kept, given)
        want = np.array(TD_TARGET[key])
        if np.allclose(got, want, atol=1e-5):
            continue
        if nets.all_samples_indexed:
            fail(f"on a batch of {key[0]} x {key[1]} next heightmaps: {ALL_SAMPLES}")
        for kind, values in [*TD_WRONG[key].items(), *TD_WRONG_MORE[key].items()]:
            if np.allclose(got, np.array(values), atol=1e-5):
                fail(f"on a batch of {key[0]} x {key[1]} next heightmaps: " + TD_MESSAGES[kind])
        fail(f"on a batch of {key[0]} x {key[1]} next heightmaps (next_holding {batch['next_holding'].tolist()}, "
             f"done {batch['done'].tolist()}, gamma {gamma}) y should be {np.round(want, 5).tolist()}, got "
             f"{np.round(got, 5).tolist()}")
    return "targets from the target networks, the right map, pixel, patch and angle, on both batches"
