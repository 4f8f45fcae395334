"""Checks for notebook 04, the state abstractor: group pooling and the abstractor's training step."""
from __future__ import annotations

from collections.abc import Callable

import torch
from numpy.typing import ArrayLike

from leo_tutorial.checks._core import call, check, expect, fail, type_name, value_problem

GROUP_ORDER = 8


def _d4():
    from escnn import gspaces

    return gspaces.flipRot2dOnR2(N=4)


def _as_tensor(got, what):
    from escnn import nn as enn

    if isinstance(got, enn.GeometricTensor):
        got = got.tensor
    if isinstance(got, tuple) and hasattr(got, "values") and hasattr(got, "indices"):
        fail(f"{what} returned torch.max's (values, indices) pair: take .values, or use "
             "x.reshape(...).amax(dim=2), which gives the maxima only")
    expect(isinstance(got, torch.Tensor), f"{what} should return a torch.Tensor; got {type(got).__name__}")
    return got


#: what the usual wrong poolings are told (the check's and the grader's judge's words)
ABS_MAX = ("you took the largest absolute value of each field's 8 channels (abs().amax): group pooling takes the "
           "largest value itself, x.reshape(B, n_fields, 8, H, W).amax(dim=2)")
NOT_CONNECTED = ("the pooled maps are not connected to x for autograd (the abstractor trains through your "
                 "pooling): keep it in torch, without .detach(), .numpy() or torch.no_grad()")


def wrong_shape_why(got_shape: tuple, b: int, n: int, h: int, w: int, over_fields: bool) -> str | None:
    """The message for pooled maps of shape (B, 8, H, W) instead of (B, n_fields, H, W), n_fields != 8:
    ``over_fields``: the values are the max over the fields (x.reshape(B, n, 8, H, W).amax(dim=1)), else over
    groups of n_fields neighbouring channels (x.reshape(B, 8, n, H, W).amax(dim=2)). None for other shapes."""
    if tuple(got_shape) != (b, GROUP_ORDER, h, w) or n == GROUP_ORDER:
        return None
    if over_fields:
        return (f"the pooled maps have shape {tuple(got_shape)}: you took the max over the fields; take it over "
                f"each field's 8 channels, giving {(b, n, h, w)}")
    return (f"the pooled maps have shape {tuple(got_shape)}: you took the max over groups of n_fields = {n} "
            "neighbouring channels (reshape(B, 8, n_fields, H, W)); a field is 8 neighbouring channels: "
            f"reshape(B, n_fields, 8, H, W) and take the max over its 8, giving {(b, n, h, w)}")


def _pool_values(got, x, n, shape):
    """Fails with what is wrong unless ``got`` holds the max over each field's 8 channels of ``x``."""
    b, _, h, w = shape
    fields = x.reshape(b, n, GROUP_ORDER, h, w)
    if torch.allclose(got, fields.amax(dim=2), atol=1e-6):
        return  # each output map is the maximum of its field's 8 channels
    for value, mistake in [(fields.mean(dim=2), "averaged over"), (fields.amin(dim=2), "took the minimum of"),
                           (fields.sum(dim=2), "summed")]:
        if torch.allclose(got, value, atol=1e-5):
            fail(f"you {mistake} each field's 8 channels; group pooling here takes the maximum")
    if torch.allclose(got, fields.abs().amax(dim=2), atol=1e-6):
        fail(ABS_MAX)
    if torch.allclose(got, x.reshape(b, GROUP_ORDER, n, h, w).amax(dim=1), atol=1e-6):
        fail("you pooled channels k, k + n, k + 2n, ...: a regular field's 8 channels sit next to "
             "each other (field k is channels 8k .. 8k + 7)")
    if torch.allclose(got, fields[:, :, 0], atol=1e-6):
        fail("you kept one channel of each field (x[:, ::8]); take the maximum over all 8 channels of the field")
    fail(f"group_pool(x of shape {shape}, n_fields={n}) has the right shape but wrong values "
         "(the max over each field's 8 channels expected)")


def _pool_differentiable(group_pool, gen):
    """Fails unless the pooled maps carry the gradient back to x (the abstractor trains through them)."""
    x = torch.randn(2, 16, 3, 3, generator=gen, requires_grad=True)

    def pooled():  # no arguments: call() deep-copies them, which would cut the graph
        return group_pool(x, 2)

    pooled.__name__ = "group_pool"
    out = _as_tensor(call(pooled), "group_pool")
    expect(out.requires_grad, NOT_CONNECTED)
    (grad,) = torch.autograd.grad(out.sum(), x, allow_unused=True)
    expect(grad is not None and float(grad.sum()) == float(out.numel()),
           "the gradient does not reach x as a max does (1 for each field's largest channel): take the max")


@check(points=2)
def check_group_pool(group_pool: Callable[[torch.Tensor, int], torch.Tensor]) -> str:
    """group_pool(x, n_fields): (B, n_fields * 8, H, W) -> (B, n_fields, H, W), max over each field."""
    gen = torch.Generator().manual_seed(4)
    # the 9-pixel case first: on it no wrong pooling can agree with another by chance
    for shape, n, dtype in [((2, 16, 3, 3), 2, torch.float32), ((1, 8, 1, 1), 1, torch.float32),
                            ((3, 24, 5, 4), 3, torch.float32), ((2, 16, 2, 3), 2, torch.float64)]:
        x = torch.randn(*shape, generator=gen).to(dtype)
        got = _as_tensor(call(group_pool, x.clone(), n), "group_pool")
        want = (shape[0], n, shape[2], shape[3])
        b, _, h, w = shape
        over_fields = tuple(got.shape) == (b, GROUP_ORDER, h, w) and torch.allclose(
            got.to(x.dtype), x.reshape(b, n, GROUP_ORDER, h, w).amax(dim=1), atol=1e-6)
        why = wrong_shape_why(got.shape, b, n, h, w, over_fields)
        expect(why is None, f"group_pool(x of shape {shape}, n_fields={n}): {why}")
        expect(tuple(got.shape) == want,
               f"group_pool(x of shape {shape}, n_fields={n}) should have shape {want}; got {tuple(got.shape)}")
        expect(got.dtype == x.dtype, f"group_pool(x of dtype {x.dtype}) returned {got.dtype} maps: the max of a "
                                     "field's channels keeps x's dtype (do not convert it)")
        _pool_values(got, x, n, shape)
    # the property that matters: pooled regular fields are invariant scalar fields
    from escnn import nn as enn

    gs = _d4()
    regular = enn.FieldType(gs, 2 * [gs.regular_repr])
    scalar = enn.FieldType(gs, 2 * [gs.trivial_repr])
    x = enn.GeometricTensor(torch.randn(2, 16, 6, 6, generator=gen), regular)
    pooled = enn.GeometricTensor(_as_tensor(call(group_pool, x.tensor, 2), "group_pool"), scalar)
    for element in gs.fibergroup.elements:
        got = _as_tensor(call(group_pool, x.transform(element).tensor, 2), "group_pool")
        expect(torch.allclose(got, pooled.transform(element).tensor, atol=1e-6),
               f"pooling a transformed field (element {element}) should give the pooled maps moved in space only")
    expect(torch.allclose(pooled.tensor, enn.GroupPooling(regular)(x).tensor, atol=1e-6),
           "your result differs from escnn's own GroupPooling")
    _pool_differentiable(group_pool, gen)
    return "each regular field became one invariant scalar map"


class TinyAbstractor(torch.nn.Module):
    """A stand-in for C(s) small enough to check by hand: logits = W [flat(heightmap), flat(in_hand)] + b.

    heightmap (B, 1, 3, 3), in_hand (B, 1, 2, 2) -> logits (B, n_classes). ``weight``
    (n_classes, 13) and ``bias`` (n_classes,) are given as nested lists; ``train_modes``
    records ``self.training`` at every forward pass (the step must train in train mode).
    """

    def __init__(self, weight, bias):
        super().__init__()
        weight = torch.tensor(weight, dtype=torch.float32)
        self.linear = torch.nn.Linear(weight.shape[1], weight.shape[0])
        with torch.no_grad():
            self.linear.weight.copy_(weight)
            self.linear.bias.copy_(torch.tensor(bias, dtype=torch.float32))
        self.train_modes: list[bool] = []

    def forward(self, heightmap: torch.Tensor, in_hand: torch.Tensor) -> torch.Tensor:
        self.train_modes.append(self.training)
        return self.linear(torch.cat([heightmap.flatten(1), in_hand.flatten(1)], dim=1))


def step_case() -> tuple[list, list, torch.Tensor, torch.Tensor, torch.Tensor, float, float]:
    """The fixed case of the check: weights, inputs, labels (B = 4, 3 classes), SGD lr, stale gradient."""
    k = torch.arange(3 * 13, dtype=torch.float32).reshape(3, 13)
    weight = (0.3 * torch.sin(1.7 * k + 0.4)).tolist()
    bias = [0.1, -0.2, 0.05]
    b = torch.arange(4 * 13, dtype=torch.float32).reshape(4, 13)
    # heights as the net sees them, 0 .. 3: not rescaled to a maximum of 1 (a step that rescales them, in place
    # or not, shows), and large enough that the gradients' norm is over 1 (a step that clips them shows)
    x = 1.5 * (1.0 + torch.cos(2.3 * b))
    heightmaps, in_hands = x[:, :9].reshape(4, 1, 3, 3), x[:, 9:].reshape(4, 1, 2, 2)
    return weight, bias, heightmaps, in_hands, torch.tensor([0, 2, 1, 2]), 0.5, 0.1


# Stored values of the fixed case (grader-only reference: solutions/judges.py; the library's
# supervised_step; tests/test_grading_course.py keeps them in step): the loss before the step,
# the parameters after one SGD step (lr 0.5) with the gradients zeroed first, and the loss the
# usual wrong answers give on the same batch.
STEP_LOSS = 1.2576712
STEP_BIAS = [0.00166967, -0.13276267, 0.08109303]
STEP_WEIGHT_ROW0 = [0.17978936, -0.04774317, -0.32935587, -0.20220795, -0.12023546, 0.1268166, -0.37873238,
                    -0.41122916, 0.35029942, -0.22766867, -0.53588778, 0.13013895, -0.04914883]
STEP_LOSS_AFTER = 0.8289708
WRONG_LOSSES = {
    "nll_on_logits": [-0.2200612],              # F.nll_loss(logits, labels): no log-softmax
    "double_softmax": [1.1044035],              # F.cross_entropy(logits.softmax(dim=1), labels)
    "sum": [5.0306849],                         # reduction="sum"
    "labels_off_by_one": [1.1470418, 1.4983627],  # labels + 1, labels - 1 (modulo n_classes)
}
#: the loss on heightmaps / heightmaps.max() (the inputs rescaled, out of place)
STEP_LOSS_RESCALED = 1.1707073
RESCALED = ("you rescaled the heightmaps (heightmaps / heightmaps.max()): the model takes them as they are given, "
            "heights in the units the data has; leave the inputs as they are")


def step_scale_why(before: ArrayLike, got: ArrayLike, want: ArrayLike) -> str | None:
    """When the parameters ``got`` after the step moved from ``before`` along the right step (to ``want``) but
    not as far: the gradients clipped or rescaled, or another learning rate. None otherwise. The check and the
    grader's judge both ask this (on the bias)."""
    moved, right = torch.as_tensor(got) - torch.as_tensor(before), torch.as_tensor(want) - torch.as_tensor(before)
    ratio = float(moved.norm() / right.norm().clamp_min(1e-12))
    aligned = float(torch.nn.functional.cosine_similarity(moved, right, dim=0)) > 1 - 1e-4
    if not aligned or abs(ratio - 1) < 1e-3:
        return None
    return (f"the step went the right way but {ratio:.2f} times as far as one plain step (lr times the gradient): "
            "do not clip or rescale the gradients (clip_grad_norm_ shortens the step whenever their norm is over "
            "its limit, as here), and keep the optimizer's own learning rate")


def loss_problem(value: object) -> str | None:
    """Why the returned loss is not the Python float the exercise asks for (the course's value rule); None when
    it is. The check and the grader's judge both ask this."""
    size = value.numel() if isinstance(value, torch.Tensor) else getattr(value, "size", 1)
    if getattr(value, "ndim", 0) and size != 1:
        return (f"supervised_step should return the batch's loss, one number; got a {type_name(value)} of shape "
                f"{tuple(value.shape)} (take the mean over the batch)")
    why = value_problem(value, "float", "the returned loss")
    return why and f"{why} (float(loss.detach()), the batch's loss)"


def _returned_loss(value):
    why = loss_problem(value)
    if why:
        fail(why)
    return float(value)


def _run_step(supervised_step, model, optimizer, heightmaps, in_hands, labels):
    """The student's step on this model and optimiser (not deep-copied: they share parameters)."""
    def one_step():
        return supervised_step(model, optimizer, heightmaps, in_hands, labels)

    one_step.__name__ = "supervised_step"
    return call(one_step)


@check(points=3)
def check_supervised_step(supervised_step: Callable[..., float]) -> str:
    """supervised_step(model, optimizer, heightmaps, in_hands, labels) -> float loss before the step."""
    weight, bias, heightmaps, in_hands, labels, lr, stale = step_case()
    model = TinyAbstractor(weight, bias)
    model.eval()  # as evaluation leaves it
    optimizer = torch.optim.SGD(model.parameters(), lr=lr)
    for parameter in model.parameters():  # the previous step's gradients, still there
        parameter.grad = torch.full_like(parameter, stale)
    inputs = [t.clone() for t in (heightmaps, in_hands, labels)]
    before = [p.detach().clone() for p in (model.linear.weight, model.linear.bias)]
    loss = _returned_loss(_run_step(supervised_step, model, optimizer, heightmaps, in_hands, labels))

    expect(model.train_modes, "supervised_step never called model(heightmaps, in_hands)")
    expect(model.train_modes[0], "the model was in eval mode during your forward pass: call model.train() first. "
                                 "Evaluation leaves the model in eval mode, and the abstractor's escnn layers then "
                                 "cache their filters (the second step fails: 'backward through the graph a second "
                                 "time')")
    for name, got, was in zip(("heightmaps", "in_hands", "labels"), (heightmaps, in_hands, labels), inputs):
        expect(torch.equal(got, was), f"supervised_step changed {name} in place; leave the inputs as they are")
    w, b = model.linear.weight.detach(), model.linear.bias.detach()
    want_b = torch.tensor(STEP_BIAS)
    if torch.equal(w, before[0]) and torch.equal(b, before[1]):
        fail("the parameters did not change: compute the loss, call loss.backward(), then optimizer.step(). "
             "Zero the gradients before backward, not between backward and step (that erases them)")
    if torch.allclose(b, want_b - lr * stale, atol=1e-5):
        fail("the step used the previous step's gradients as well: call optimizer.zero_grad() before "
             "loss.backward() (backward adds to what .grad already holds)")
    if torch.allclose(b, 2 * before[1] - want_b, atol=1e-5):
        fail("the parameters moved uphill, making the loss larger: minimise the cross-entropy itself "
             "(no minus sign in front of it)")
    if not torch.allclose(b, want_b, atol=1e-5):
        for kind, values in WRONG_LOSSES.items():
            if any(abs(loss - value) < 1e-4 for value in values):
                fail({"nll_on_logits": "F.nll_loss expects log-probabilities; on raw logits it is not the "
                                       "cross-entropy. Use F.cross_entropy(logits, labels), which applies "
                                       "log-softmax itself",
                      "double_softmax": "you took the softmax before F.cross_entropy, which applies log-softmax "
                                        "itself: pass the raw logits",
                      "sum": "you summed the losses of the batch; take the mean (F.cross_entropy's default)",
                      "labels_off_by_one": "your loss is the cross-entropy against labels shifted by one: the "
                                           "labels are the classes themselves (0 .. n_classes - 1), use them as "
                                           "they are"}[kind])
        if abs(loss - STEP_LOSS_RESCALED) < 1e-4:
            fail(RESCALED)
        why = step_scale_why(before[1], b, want_b)
        if why:
            fail(why)
        fail(f"after one SGD step (lr {lr}) the bias should be {[round(v, 4) for v in STEP_BIAS]}, got "
             f"{[round(v, 4) for v in b.tolist()]}: the step should minimise F.cross_entropy(model(heightmaps, "
             "in_hands), labels)")
    expect(torch.allclose(w[0], torch.tensor(STEP_WEIGHT_ROW0), atol=1e-5),
           "the bias is right after the step but the weights are not: let the optimiser update every parameter")
    if abs(loss - STEP_LOSS_AFTER) < 1e-4 and abs(loss - STEP_LOSS) > 1e-4:
        fail(f"return the loss of the batch before the step ({STEP_LOSS:.4f}); you returned the loss after it")
    expect(abs(loss - STEP_LOSS) < 1e-4, f"the step is right but the returned loss is {loss:.4f}; return the "
                                         f"cross-entropy of the batch before the step, {STEP_LOSS:.4f}")

    # the property that matters: repeated steps learn (Adam, as train_abstractor), in train mode each time
    model = TinyAbstractor(weight, bias)
    optimizer = torch.optim.Adam(model.parameters(), lr=0.05)
    losses = []
    for _ in range(40):
        model.eval()
        losses.append(_returned_loss(_run_step(supervised_step, model, optimizer, heightmaps, in_hands, labels)))
    expect(losses[-1] < 0.25 * losses[0], f"40 steps on one batch should fit it (loss {losses[0]:.3f} -> "
                                          f"{losses[-1]:.3f}); the loss should fall steadily")
    return f"one step is exactly right, and 40 steps fit a batch (loss {losses[0]:.2f} -> {losses[-1]:.3f})"
