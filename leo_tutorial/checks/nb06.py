"""Checks for notebook 06, DQN and SDQfD: the strict margin loss and the TD target."""
from __future__ import annotations

import numpy as np
import torch

from leo_tutorial.checks._core import call, check, compare_on_table, expect, fail


def _as_float(value, what: str) -> float:
    if isinstance(value, torch.Tensor):
        expect(value.numel() == 1, f"{what} should return a scalar (one number, the batch mean); "
                                   f"got a tensor of shape {tuple(value.shape)}")
        return float(value.detach().reshape(()))
    expect(isinstance(value, (int, float, np.floating)) and not isinstance(value, bool),
           f"{what} should return a scalar torch tensor; got {type(value).__name__}")
    return float(value)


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


def _wrap(student_fn):
    """Calls the student's function on tensors built from nested lists, returns a float."""
    def on_lists(q_values, expert_index, margin):
        out = student_fn(torch.tensor(q_values, dtype=torch.float32), torch.tensor(expert_index), margin)
        return _as_float(out, "strict_margin_loss")

    on_lists.__name__ = "strict_margin_loss"  # how failing cases are shown
    return on_lists


@check(points=4)
def check_strict_margin_loss(strict_margin_loss):
    """strict_margin_loss(q_values (B, A), expert_index (B,), margin=0.1) -> scalar tensor."""
    wrapped = _wrap(strict_margin_loss)
    got = call(wrapped, [[1.0, 0.0]], [0], 0.5)
    if abs(got - 0.5) < 1e-6:
        fail("strict_margin_loss([[1.0, 0.0]], expert 0, margin 0.5) should be 0: the expert's action leads by "
             "1.0 >= 0.5, so nothing is pushed down. You returned 0.5, the margin: the expert's own action "
             "(excess Q(a_E) + l - Q(a_E) = l) must not count as a violator")
    got = call(wrapped, [[0.0, 0.3, 0.2]], [0], 0.1)
    if abs(got - 0.4) < 1e-6:
        fail("strict_margin_loss([[0.0, 0.3, 0.2]], expert 0) should be mean(0.4, 0.3) = 0.35; you returned 0.4, "
             "the largest excess only (DQfD's max). The strict loss averages over *every* violator")
    if abs(got - 0.7) < 1e-6:
        fail("strict_margin_loss([[0.0, 0.3, 0.2]], expert 0) should be mean(0.4, 0.3) = 0.35; you returned 0.7, "
             "the sum: divide by the number of violators")
    if abs(got - 0.7 / 3) < 1e-6:
        fail("strict_margin_loss([[0.0, 0.3, 0.2]], expert 0) should be mean(0.4, 0.3) = 0.35; you returned "
             f"{got:.4f}, the sum divided by all A = 3 actions: divide by the number of violators only")
    got = call(wrapped, [[1.0, 0.0], [0.0, 0.3]], [0, 0], 0.1)
    if abs(got - 0.4) < 1e-6:
        fail("with a batch of two samples, one without violators (loss 0) and one with loss 0.4, the batch loss "
             "is (0 + 0.4) / 2 = 0.2; you returned 0.4: samples without violators count as 0 in the batch mean")
    n = compare_on_table(wrapped, MARGIN, rtol=1e-5, atol=1e-6)

    # differentiable, with the right gradient
    q = torch.tensor(GRADIENT_CASE[0])
    index = torch.tensor(GRADIENT_CASE[1])
    mine = q.clone().requires_grad_(True)

    def with_gradient():  # no arguments: call() deep-copies arguments, which would cut the graph
        return strict_margin_loss(mine, index, GRADIENT_CASE[2])

    with_gradient.__name__ = "strict_margin_loss"
    out = call(with_gradient)
    expect(isinstance(out, torch.Tensor) and out.requires_grad,
           "return a torch tensor that is connected to q_values (no .item(), float() or NumPy inside), so the "
           "agent can backpropagate through it")
    (grad,) = torch.autograd.grad(out.float().reshape(()), mine)
    expect(torch.allclose(grad.float(), torch.tensor(GRADIENT), atol=1e-6),
           "the values are right but the gradient is not: each violator should get +1 / (B * its sample's "
           "number of violators), the expert's action minus the sum of those")
    expect(torch.equal(q, mine.detach()), "leave q_values unchanged (do not modify it in place)")
    return f"{n} cases and the gradient match, ties and the expert's own action included"


# ((reward, done, next_value, gamma), target) of fixed cases (same source as MARGIN)
TD = [(([0.0], [0.0], [0.8], 0.95), [0.76]), (([1.0], [1.0], [0.5], 0.95), [1.0]),
      (([-1.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.3, -0.2, 0.9], 0.95), [-1.0, -0.19, 1.855]),
      (([0.0, 0.0], [0.0, 0.0], [0.5, 1.0], 0.0), [0.0, 0.0]), (([0.0, -1.0], [0.0, 0.0], [0.5, 1.0], 1.0), [0.5, 0.0]),
      (([0.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 1.0], [0.1, 0.2, 0.3, 0.4], 0.5), [0.05, 0.0, 0.15, 1.0])]


def _wrap_td(student_fn):
    def on_lists(reward, done, next_value, gamma):
        out = student_fn(torch.tensor(reward, dtype=torch.float32), torch.tensor(done, dtype=torch.float32),
                         torch.tensor(next_value, dtype=torch.float32), gamma)
        expect(isinstance(out, torch.Tensor), f"td_target should return a torch tensor; got {type(out).__name__}")
        return out.detach().double().numpy()

    on_lists.__name__ = "td_target"  # how failing cases are shown
    return on_lists


@check(points=1)
def check_td_target(td_target):
    """td_target(reward, done, next_value, gamma) -> (B,) float tensor."""
    wrapped = _wrap_td(td_target)
    got = call(wrapped, [0.0], [1.0], [0.8], 0.95)
    expect(got.shape == (1,), f"td_target should return one value per sample, shape (B,); got shape {got.shape}")
    expect(abs(got[0] - 0.76) > 1e-6, "where done = 1 the next state is not bootstrapped: y = r (here 0), "
                                      "not r + gamma * next_value")
    got = call(wrapped, [0.0], [0.0], [0.8], 0.95)
    expect(abs(got[0]) > 1e-6, "where done = 0 the target bootstraps: y = r + gamma * next_value (here 0.76); "
                               "you returned 0 -- is (1 - done) the other way round?")
    n = compare_on_table(wrapped, [(case, np.array(want)) for case, want in TD], rtol=1e-5, atol=1e-6)
    return f"{n} cases right"
