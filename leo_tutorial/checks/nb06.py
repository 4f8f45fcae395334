"""Checks for notebook 06, DQN and SDQfD: the strict margin loss and the TD target."""
from __future__ import annotations

import numpy as np
import torch

from leo_tutorial.agent import losses as _losses
from leo_tutorial.checks._core import call, check, compare_on_cases, expect, fail


def _as_float(value, what: str) -> float:
    if isinstance(value, torch.Tensor):
        expect(value.numel() == 1, f"{what} should return a scalar (one number, the batch mean); "
                                   f"got a tensor of shape {tuple(value.shape)}")
        return float(value.detach().reshape(()))
    expect(isinstance(value, (int, float, np.floating)) and not isinstance(value, bool),
           f"{what} should return a scalar torch tensor; got {type(value).__name__}")
    return float(value)


def _margin_cases():
    """(q_values rows, expert indices, margin): hand-checkable first, then random ones."""
    cases = [
        ([[1.0, 0.95, 0.5]], [0], 0.1),               # one violator: 0.05
        ([[0.0, 0.3, 0.2]], [0], 0.1),                # two violators: mean(0.4, 0.3) = 0.35
        ([[1.0, 0.0]], [0], 0.5),                     # none: 0 (the expert's own excess is not counted)
        ([[0.0, 0.5, 1.0]], [1], 0.5),                # exactly l below: no violator; above: 1.0 + 0.5 - 0.5 = 1.0
        ([[0.25, 0.25, 0.25]], [2], 0.5),             # ties with the expert are violators: 0.5
        ([[0.0, 1.0, 2.0, 3.0]], [0], 0.25),          # all violate: mean(1.25, 2.25, 3.25)
        ([[1.0, 0.0], [0.0, 0.3]], [0, 0], 0.1),      # batch mean with a zero sample: (0 + 0.4) / 2
        ([[0.2, 0.9, 0.4], [0.5, 0.1, 0.45], [0.0, 0.0, 0.0]], [1, 0, 2], 0.1),
        ([[0.0, 0.3, 0.2]], [2], 0.0),                # margin 0: only actions strictly above count
    ]
    rng = np.random.default_rng(6)
    for batch, actions, margin in [(4, 5, 0.1), (8, 16, 0.1), (3, 64, 0.3), (16, 12, 0.05)]:
        q = np.round(rng.normal(0.0, 0.2, size=(batch, actions)), 3)
        cases.append((q.tolist(), rng.integers(0, actions, batch).tolist(), margin))
    return cases


def _reference(q_values, expert_index, margin):
    return float(_losses.strict_margin_loss(torch.tensor(q_values, dtype=torch.float32),
                                            torch.tensor(expert_index), margin))


def _wrap(student_fn):
    """Calls the student's function on tensors built from nested lists, returns a float."""
    def strict_margin_loss(q_values, expert_index, margin):
        out = student_fn(torch.tensor(q_values, dtype=torch.float32), torch.tensor(expert_index), margin)
        return _as_float(out, "strict_margin_loss")

    return strict_margin_loss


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
    n = compare_on_cases(wrapped, _reference, _margin_cases(), rtol=1e-5, atol=1e-6)

    # differentiable, with the same gradient as the library's loss
    g = torch.Generator().manual_seed(3)
    q = torch.randn(6, 10, generator=g) * 0.1
    index = torch.randint(0, 10, (6,), generator=g)
    mine = q.clone().requires_grad_(True)

    def with_gradient():  # no arguments: call() deep-copies arguments, which would cut the graph
        return strict_margin_loss(mine, index, 0.1)

    with_gradient.__name__ = "strict_margin_loss"
    out = call(with_gradient)
    expect(isinstance(out, torch.Tensor) and out.requires_grad,
           "return a torch tensor that is connected to q_values (no .item(), float() or NumPy inside), so the "
           "agent can backpropagate through it")
    (grad,) = torch.autograd.grad(out.float().reshape(()), mine)
    ref = q.clone().requires_grad_(True)
    (ref_grad,) = torch.autograd.grad(_losses.strict_margin_loss(ref, index, 0.1), ref)
    expect(torch.allclose(grad, ref_grad, atol=1e-6),
           "the values are right but the gradient is not: each violator should get +1 / (B * its sample's "
           "number of violators), the expert's action minus the sum of those")
    expect(torch.equal(q, mine.detach()), "leave q_values unchanged (do not modify it in place)")
    return f"{n} cases and the gradient match, ties and the expert's own action included"


def _td_target(reward, done, next_value, gamma):
    return np.asarray(reward, np.float64) + gamma * (1.0 - np.asarray(done, np.float64)) * np.asarray(next_value)


def _wrap_td(student_fn):
    def td_target(reward, done, next_value, gamma):
        out = student_fn(torch.tensor(reward, dtype=torch.float32), torch.tensor(done, dtype=torch.float32),
                         torch.tensor(next_value, dtype=torch.float32), gamma)
        expect(isinstance(out, torch.Tensor), f"td_target should return a torch tensor; got {type(out).__name__}")
        return out.detach().double().numpy()

    return td_target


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
    cases = [([0.0], [0.0], [0.8], 0.95), ([1.0], [1.0], [0.5], 0.95), ([-1.0, 0.0, 1.0], [1.0, 0.0, 0.0],
             [0.3, -0.2, 0.9], 0.95), ([0.0, 0.0], [0.0, 0.0], [0.5, 1.0], 0.0), ([0.0, -1.0], [0.0, 0.0],
             [0.5, 1.0], 1.0), ([0.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 1.0], [0.1, 0.2, 0.3, 0.4], 0.5)]
    n = compare_on_cases(wrapped, _td_target, cases, rtol=1e-5, atol=1e-6)
    return f"{n} cases right"
