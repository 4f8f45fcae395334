"""Checks for notebook 04, the state abstractor: group pooling and one escnn conv + pool block."""
from __future__ import annotations

import torch

from leo_tutorial.checks._core import call, check, expect, fail

GROUP_ORDER = 8


def _d4():
    from escnn import gspaces

    return gspaces.flipRot2dOnR2(N=4)


def _as_tensor(got, what):
    from escnn import nn as enn

    if isinstance(got, enn.GeometricTensor):
        got = got.tensor
    expect(isinstance(got, torch.Tensor), f"{what} should return a torch.Tensor; got {type(got).__name__}")
    return got


@check(points=2)
def check_group_pool(group_pool):
    """group_pool(x, n_fields): (B, n_fields * 8, H, W) -> (B, n_fields, H, W), max over each field."""
    gen = torch.Generator().manual_seed(4)
    for shape, n in [((1, 8, 1, 1), 1), ((2, 16, 3, 3), 2), ((3, 24, 5, 4), 3)]:
        x = torch.randn(*shape, generator=gen)
        got = _as_tensor(call(group_pool, x.clone(), n), "group_pool")
        want = (shape[0], n, shape[2], shape[3])
        expect(tuple(got.shape) == want,
               f"group_pool(x of shape {shape}, n_fields={n}) should have shape {want}; got {tuple(got.shape)}")
        b, _, h, w = shape
        fields = x.reshape(b, n, GROUP_ORDER, h, w)
        if all(torch.allclose(got[:, k], fields[:, k].amax(dim=1), atol=1e-6) for k in range(n)):
            continue  # each output map is the maximum of its field's 8 channels
        if torch.allclose(got, x.reshape(b, n, GROUP_ORDER, h, w).mean(dim=2), atol=1e-6):
            fail("you averaged over each field's 8 channels; group pooling here takes the maximum")
        if torch.allclose(got, x.reshape(b, GROUP_ORDER, n, h, w).amax(dim=1), atol=1e-6):
            fail("you pooled channels k, k + n, k + 2n, ...: a regular field's 8 channels sit next to "
                 "each other (field k is channels 8k .. 8k + 7)")
        fail(f"group_pool(x of shape {shape}, n_fields={n}) has the right shape but wrong values "
             "(the max over each field's 8 channels expected)")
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
    return "each regular field became one invariant scalar map"


def _expect_layers(block, in_type, out_type):
    """The block's escnn layers, in order: R2Conv(3x3, padding 1), ReLU, 2x2 PointwiseMaxPool2D."""
    from escnn import nn as enn

    layers = [m for m in block.modules() if isinstance(m, (enn.R2Conv, enn.ReLU, enn.PointwiseMaxPool2D,
                                                           enn.PointwiseAvgPool2D, enn.NormMaxPool, enn.ELU))]
    names = [type(m).__name__ for m in layers]
    asked = "build R2Conv(kernel_size=3, padding=1), then ReLU, then PointwiseMaxPool2D(kernel_size=2), in that order"
    expect(names == ["R2Conv", "ReLU", "PointwiseMaxPool2D"],
           f"equivariant with the right shapes, but not the block asked for: its layers are {names}; {asked}")
    conv, _, pool = layers
    expect(conv.in_type == in_type and conv.out_type == out_type,
           "the R2Conv should map in_type to the out_fields regular fields")
    expect(conv.kernel_size == 3 and conv.padding in (1, (1, 1)),
           f"the R2Conv should have kernel_size=3 and padding=1, got kernel_size={conv.kernel_size}, "
           f"padding={conv.padding}")
    expect(pool.kernel_size in (2, (2, 2)), f"the pooling should be 2 x 2, got kernel_size={pool.kernel_size}")


@check(points=3)
def check_conv_pool_block(conv_pool_block):
    """conv_pool_block(in_type, out_fields) -> escnn module: 3x3 R2Conv, ReLU, 2x2 max pool."""
    from escnn import nn as enn

    gs = _d4()
    cases = [(enn.FieldType(gs, [gs.trivial_repr]), 3), (enn.FieldType(gs, 2 * [gs.regular_repr]), 2)]
    for in_type, out_fields in cases:
        torch.manual_seed(0)
        block = call(conv_pool_block, in_type, out_fields)
        expect(isinstance(block, enn.EquivariantModule),
               f"conv_pool_block should return an escnn module (e.g. enn.SequentialModule); got {type(block).__name__}")
        want_type = enn.FieldType(gs, out_fields * [gs.regular_repr])
        expect(block.in_type == in_type, "the block's in_type should be the in_type you were given")
        expect(block.out_type == want_type,
               f"out_type should be {out_fields} regular fields of flipRot2dOnR2(4) ({8 * out_fields} channels); "
               f"got {block.out_type.size} channels")
        block.eval()
        gen = torch.Generator().manual_seed(1)
        x = enn.GeometricTensor(torch.randn(2, in_type.size, 16, 16, generator=gen), in_type)
        with torch.no_grad():
            y = call(block, x)
            expect(isinstance(y, enn.GeometricTensor), "calling the block should return a GeometricTensor")
            expect(tuple(y.shape) == (2, want_type.size, 8, 8),
                   f"a 16 x 16 input should give (2, {want_type.size}, 8, 8) (3x3 conv with padding 1 keeps "
                   f"the size, the 2x2 pooling halves it); got {tuple(y.shape)}")
            expect(float(y.tensor.min()) >= 0.0, "outputs should be >= 0: a ReLU comes before the pooling")
            for element in gs.fibergroup.elements:
                moved = block(x.transform(element)).tensor
                expect(torch.allclose(moved, y.transform(element).tensor, atol=1e-4),
                       f"the block is not equivariant under {element}: only escnn layers that respect "
                       "the field types keep the symmetry")
        _expect_layers(block, in_type, want_type)
    return "an equivariant conv + pool stage, exactly as the abstractor's"
