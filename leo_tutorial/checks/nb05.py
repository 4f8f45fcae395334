"""Checks for notebook 05, the ASR Q-networks: the D4-symmetric dynamic filter."""
from __future__ import annotations

from collections.abc import Callable

import torch

from leo_tutorial.checks._core import _fmt, call_on_graph, check, expect, fail


def integer_case(batch: int, c_out: int, c_in: int, height: int, width: int,
                 seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Small whole-number features (B, C_in, H, W) and filters (B, C_out, C_in, 3, 3), float64."""
    g = torch.Generator().manual_seed(seed)
    features = torch.randint(-2, 3, (batch, c_in, height, width), generator=g).double()
    filters = torch.randint(-3, 4, (batch, c_out, c_in, 3, 3), generator=g).double()
    return features, filters


def _random_case(batch, c_out, c_in, height, width, seed, dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)
    features = torch.randn(batch, c_in, height, width, generator=g).to(dtype)
    filters = torch.randn(batch, c_out, c_in, 3, 3, generator=g).to(dtype)
    return features, filters


# 8 x the output on integer_case(2, 3, 2, 3, 4, seed=5): whole numbers, since the D4 mean of
# whole-number kernels is a multiple of 1/8. From the grader-only reference (solutions/judges.py);
# tests/test_grading_course.py keeps them in step.
STORED_CASE = (2, 3, 2, 3, 4, 5)
STORED_TIMES_8 = [
    [[[-32, -2, 8, 12], [24, 8, 26, -6], [0, -2, -32, 44]],
     [[-32, 94, 22, -60], [-48, -120, 0, 24], [64, 62, 46, -44]],
     [[-18, 108, -2, -78], [-30, -98, -18, 50], [6, 40, 52, -116]]],
    [[[24, 22, 16, 34], [-28, 64, 26, 52], [-40, -12, 36, -12]],
     [[-40, -46, 42, -110], [-54, 48, -52, 10], [12, -20, 38, 44]],
     [[22, 14, 8, 24], [22, -34, 46, 24], [-62, 78, -24, -12]]],
]


def _d4(x, g):
    """D4 element g (0..7: flip = g // 4 about the column axis after g % 4 quarter turns) on the last two axes."""
    x = torch.rot90(x, g % 4, dims=(-2, -1))
    return x.flip(-1) if g >= 4 else x


def _run(fn, features, filters, what):
    """``fn(features, filters)`` on fresh copies; (output, the names of the inputs it changed)."""
    given_features, given_filters = features.clone(), filters.clone()
    try:
        out = fn(given_features, given_filters)
    except NotImplementedError:
        raise
    except Exception as exc:  # noqa: BLE001 - reported like call() does
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        hint = ""
        if isinstance(exc, RuntimeError) and "stack" in first:
            hint = (" (turn the kernels over their two spatial axes, torch.rot90(filters, k, dims=(-2, -1)): "
                    "the other axes are samples and channels, of other lengths)")
        elif isinstance(exc, RuntimeError) and ("size" in first or "shape" in first):
            hint = (" (filters are (B, C_out, C_in, 3, 3): axis 1 is the output channel, axis 2 the input "
                    "channel; a grouped F.conv2d over (1, B * C_in, H, W) wants weights (B * C_out, C_in, 3, 3))")
        fail(f"dynamic_conv3x3 on {what} raised {type(exc).__name__}: {first}{hint}")
    changed = [name for name, before, after in (("features", features, given_features),
                                                ("filters", filters, given_filters))
               if after.shape != before.shape or not torch.equal(after, before)]
    if changed:
        fail(f"dynamic_conv3x3 changed its input {' and '.join(changed)} in place (on {what}). The network "
             "uses its filters again (and autograd needs them as they were): build new tensors, e.g. "
             "torch.rot90(...) and .flip(...) return copies, instead of writing into filters (+=, [...] =, .copy_)")
    if not isinstance(out, torch.Tensor):
        fail(f"dynamic_conv3x3 should return a torch.Tensor (B, C_out, H, W); on {what} it returned "
             f"{type(out).__name__}: keep the computation in torch (training differentiates through it)")
    return out


def _shape_message(got, features, filters):
    batch, c_in, height, width = features.shape
    c_out = filters.shape[1]
    expected = (batch, c_out, height, width)
    if tuple(got) == expected:
        return None
    if tuple(got) == (batch, c_out, height - 2, width - 2):
        return (f"the output is {tuple(got)}, two pixels short on each side of {expected}: pad by one pixel "
                "(padding=1), so that the maps keep their size")
    if tuple(got) == (batch, c_in, height, width):
        return (f"the output has {c_in} channels, the input's, but filters {tuple(filters.shape)} are "
                f"(B, C_out, C_in, 3, 3): it should have C_out = {c_out} (axis 1 of the filters is the output "
                "channel, axis 2 the input channel)")
    return f"the output should have shape (B, C_out, H, W) = {expected}; got {tuple(got)}"


#: what an output cut from autograd is told (the check's and the grader's judge's words)
NO_GRAPH = ("the output does not depend on the filters for autograd (it has no grad_fn): keep it in torch, "
            "without .detach(), .numpy() or torch.no_grad()")
CUT_FILTERS = ("the output is cut from the filters for autograd (their gradient is missing or zero): the network "
               "learns the filters through your layer, so keep them in the graph (no .detach() on filters)")
CUT_FEATURES = ("the output is cut from the features for autograd (their gradient is missing or zero): the layers "
                "before this one learn through it, so keep the features in the graph (no .detach() on features)")


def graph_why(connected: bool, features_reached: bool, filters_reached: bool) -> str | None:
    """What is wrong with the output's autograd graph, in words; None when it reaches both inputs."""
    if not connected:
        return NO_GRAPH
    return None if filters_reached and features_reached else CUT_FILTERS if not filters_reached else CUT_FEATURES


def _reached(grad) -> bool:
    return grad is not None and bool(torch.isfinite(grad).all()) and float(grad.abs().sum()) > 0


def _differentiable(dynamic_conv3x3):
    """Fails unless the output carries gradients back to both the filters and the features."""
    features, filters = _random_case(2, 2, 2, 4, 4, seed=4)
    features.requires_grad_(True)
    filters.requires_grad_(True)

    out = call_on_graph(dynamic_conv3x3, features, filters, name="dynamic_conv3x3",
                        in_place="dynamic_conv3x3 changed features or filters in place, which autograd refuses on the "
                                 "network's tensors: build new tensors (torch.rot90(...), .flip(...)) instead of "
                                 "writing into them")
    connected = isinstance(out, torch.Tensor) and out.requires_grad
    grads = torch.autograd.grad(out.sum(), (features, filters), allow_unused=True) if connected else (None, None)
    why = graph_why(connected, _reached(grads[0]), _reached(grads[1]))
    expect(why is None, why)


@check(points=4)
def check_dynamic_conv3x3(dynamic_conv3x3: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]) -> str:
    """dynamic_conv3x3(features (B, C_in, H, W), filters (B, C_out, C_in, 3, 3)) -> (B, C_out, H, W)."""
    # 1. the shape, on a case where every axis has its own length
    features, filters = _random_case(2, 3, 2, 5, 6, seed=1)
    out = _run(dynamic_conv3x3, features, filters, "features (2, 2, 5, 6), filters (2, 3, 2, 3, 3)")
    why = _shape_message(out.shape, features, filters)
    expect(why is None, why)
    # 2. the dtype follows the features
    features64, filters64 = _random_case(1, 2, 2, 4, 4, seed=2, dtype=torch.float64)
    out64 = _run(dynamic_conv3x3, features64, filters64, "float64 inputs")
    expect(out64.dtype == torch.float64,
           f"on float64 features the output is {out64.dtype}: return the dtype of the features (do not call "
           ".float() or .to(torch.float32) on the result; under bf16 autocast the network gives bfloat16)")
    # 3. each sample with its own filters, and only its own
    alone = [_run(dynamic_conv3x3, features[b:b + 1], filters[b:b + 1], f"sample {b} alone") for b in range(2)]
    for b in range(2):
        expect(torch.allclose(out[b:b + 1].float(), alone[b].float(), atol=1e-5, rtol=1e-5),
               f"in a batch of 2, sample {b}'s output differs from what the same sample gives alone: each sample "
               "must be convolved with its own filters[b] and nothing else (a grouped convolution with groups=B "
               "over the (1, B * C_in, H, W) reshaped features, or a loop over the batch)")
    # 4. equivariance: turning / mirroring the input turns / mirrors the output, whatever the filters
    features, filters = _random_case(3, 3, 3, 6, 6, seed=3)   # all axes of the filters of length 3
    base = _run(dynamic_conv3x3, features, filters, "features (3, 3, 6, 6), filters (3, 3, 3, 3, 3)")
    scale = float(base.abs().max()) or 1.0

    def error(g):
        turned = _run(dynamic_conv3x3, _d4(features, g), filters, f"the input turned by D4 element {g}")
        return float((turned - _d4(base, g)).abs().max()) / scale

    errors = [error(g) for g in range(1, 8)]
    # errors[:3]: the quarter turns; errors[3]: the mirror alone; errors[4:]: mirror and turn together
    turns_ok, mirror_ok, mirrors_ok = max(errors[:3]) < 1e-5, errors[3] < 1e-5, max(errors[3:]) < 1e-5
    if not turns_ok and not mirror_ok:
        fail(f"turning the input by 90 degrees does not turn the output (relative error {errors[0]:.2g}), nor does "
             "mirroring it: the filters are not symmetrised. Average each 3 x 3 kernel over the 8 elements of "
             "D4, torch.rot90(filters, k, dims=(-2, -1)) for k = 0..3, each also mirrored (.flip(-1)), before "
             "the convolution: a kernel no rotation or mirror changes keeps the layer equivariant. If you did, "
             "check the axes: the kernels' taps are the last two axes (dims=(-2, -1)), not the channels")
    if not turns_ok:
        fail(f"mirroring the input mirrors the output, but a quarter turn does not turn it (relative error "
             f"{max(errors[:3]):.2g}): average over the 4 quarter turns of the taps as well, "
             "torch.rot90(filters, k, dims=(-2, -1)) for k = 0, 1, 2, 3 (the last two axes are the 3 x 3 taps)")
    if not mirrors_ok:  # cannot happen for 3 x 3 taps once the turns are averaged, but a wrong flip can do it
        fail(f"a quarter turn of the input turns the output, but a mirror image does not mirror it (relative "
             f"error {max(errors[3:]):.2g}): average each kernel over the 8 elements of D4 (4 quarter turns, "
             "each with and without .flip(-1)), and nothing else")
    # 5. the values, on whole numbers: exact multiples of 1/8
    batch, c_out, c_in, height, width, seed = STORED_CASE
    features, filters = integer_case(batch, c_out, c_in, height, width, seed)
    got = _run(dynamic_conv3x3, features, filters, "the stored whole-number case")
    expected = torch.tensor(STORED_TIMES_8, dtype=torch.float64) / 8
    why = _shape_message(got.shape, features, filters)
    expect(why is None, why)
    got = got.double()
    if torch.allclose(got, 8 * expected, atol=1e-6):
        fail("the output is 8 times too large: you summed the 8 turned and mirrored kernels; average them "
             "(divide by 8, or .mean(dim=0) of the stacked copies)")
    if torch.allclose(got, 4 * expected, atol=1e-6) or torch.allclose(got, 2 * expected, atol=1e-6):
        fail(f"the output is {float((got / expected)[expected != 0].mean()):.0f} times too large: average the "
             "8 copies of each kernel (divide by the number you added up)")
    if not torch.allclose(got, expected, atol=1e-6):
        bad = (got - expected).abs() > 1e-6
        index = tuple(int(i) for i in bad.nonzero()[0])
        fail(f"on whole-number features {tuple(features.shape)} and filters {tuple(filters.shape)} (seed {seed}), "
             f"{int(bad.sum())} of {expected.numel()} outputs are wrong, first at index {index}: expected "
             f"{float(expected[index]):g}, got {float(got[index]):g}. The layer is a cross-correlation "
             "(F.conv2d) with zero padding 1 and the D4 mean of each kernel; output channel o of sample b sums "
             f"over the input channels i with filters[b, o, i]. Got: {_fmt(got[0, 0].tolist())}")
    # 6. the training differentiates through it, to the filters and to the features
    _differentiable(dynamic_conv3x3)
    return "right shape, dtype, samples apart, D4-equivariant for any filters, exact values, differentiable"
