"""Tests of the Q-networks: group actions, symmetry of Q_xy (D4) and Q_theta (C_{2R}),
the plain twins breaking it, export, target copies, greedy actions, presets.

Models are built small (few fields, small inputs); escnn construction dominates the time.
"""
import dataclasses

import pytest
import torch
from escnn import gspaces
from escnn import nn as enn

from leo_tutorial.networks import (
    PICK,
    PLACE,
    PRESETS,
    QTheta,
    QXY,
    build_q_networks,
    copy_to_target,
    crop_patch,
    d4_transform_image,
    d4_transform_pixel,
    export_for_acting,
    get_preset,
    greedy_action,
    make_target,
    rotate_patch_quarter_turns,
    rotate_rotation_index,
)

N_CLASSES = 3


def relative_error(a, b):
    return float((a - b).abs().max() / b.abs().max().clamp_min(1e-12))


def random_goal(batch, generator):
    goal = torch.zeros(batch, 2 * N_CLASSES)
    goal[torch.arange(batch), torch.randint(0, N_CLASSES, (batch,), generator=generator)] = 1
    goal[torch.arange(batch), N_CLASSES + torch.randint(0, N_CLASSES, (batch,), generator=generator)] = 1
    return goal


# ---------------------------------------------------------------- group actions


def test_d4_image_action_matches_escnn():
    gspace = gspaces.flipRot2dOnR2(4)
    field = enn.FieldType(gspace, [gspace.trivial_repr])
    image = torch.randn(1, 1, 6, 6)
    for g, element in enumerate(gspace.fibergroup.elements):
        expected = enn.GeometricTensor(image, field).transform(element).tensor
        assert torch.equal(d4_transform_image(image, g), expected), g


@pytest.mark.parametrize("height,width", [(5, 5), (4, 7)])
def test_d4_pixel_action_follows_the_image(height, width):
    generator = torch.Generator().manual_seed(0)
    for g in range(8):
        for _ in range(5):
            r = int(torch.randint(0, height, (1,), generator=generator))
            c = int(torch.randint(0, width, (1,), generator=generator))
            image = torch.zeros(height, width)
            image[r, c] = 1
            moved = d4_transform_image(image, g)
            r2, c2 = d4_transform_pixel(torch.tensor([r, c]), g, height, width).tolist()
            assert moved[r2, c2] == 1, (g, r, c)


def test_d4_rejects_bad_elements():
    with pytest.raises(ValueError, match="0..7"):
        d4_transform_image(torch.zeros(2, 2), 8)


def test_rotate_rotation_index():
    assert rotate_rotation_index(3, 8, 16) == 11
    assert rotate_rotation_index(15, 1, 16) == 0
    assert torch.equal(rotate_rotation_index(torch.tensor([0, 9]), -2, 16), torch.tensor([14, 7]))
    with pytest.raises(ValueError, match="n_rotations"):
        rotate_rotation_index(0, 1, 0)


def test_crop_patch_centres_and_pads_with_zeros():
    heightmap = torch.arange(1, 37, dtype=torch.float32).reshape(1, 1, 6, 6).repeat(2, 1, 1, 1)
    pixels = torch.tensor([[2, 3], [0, 0]])
    patch = crop_patch(heightmap, pixels, 4)
    assert patch.shape == (2, 1, 4, 4)
    assert patch[0, 0, 2, 2] == heightmap[0, 0, 2, 3]
    assert torch.equal(patch[0, 0], heightmap[0, 0, 0:4, 1:5])
    assert torch.equal(patch[1, 0, :2], torch.zeros(2, 4))  # above the top border
    assert torch.equal(patch[1, 0, 2:, 2:], heightmap[1, 0, 0:2, 0:2])
    odd = crop_patch(heightmap, pixels, 3)
    assert odd[0, 0, 1, 1] == heightmap[0, 0, 2, 3]
    with pytest.raises(ValueError, match="inside"):
        crop_patch(heightmap, torch.tensor([[6, 0], [0, 0]]), 4)
    with pytest.raises(TypeError, match="integer"):
        crop_patch(heightmap, pixels.float(), 4)


# ---------------------------------------------------------------- Q_xy symmetry

XY_CASES = {
    "cpu": dict(widths=PRESETS["cpu"].q_xy_widths, head_channels=4, condition_dim=8, size=16),
    # paper widths at the smallest size its 4 levels allow (8 -> 1 x 1 bottleneck)
    "paper": dict(widths=PRESETS["paper"].q_xy_widths, head_channels=4, condition_dim=8, size=8),
}


def build_small_q_xy(case, equivariant):
    torch.manual_seed(0)
    spec = XY_CASES[case]
    net = QXY(
        widths=spec["widths"], n_classes=N_CLASSES, goal_conditioned=True, equivariant=equivariant,
        head_channels=spec["head_channels"], condition_dim=spec["condition_dim"],
    )
    return net.eval(), spec["size"]


def xy_inputs(size, batch=2):
    generator = torch.Generator().manual_seed(1)
    heightmap = torch.rand(batch, 1, size, size, generator=generator)
    in_hand = torch.rand(batch, 1, 8, 8, generator=generator)
    return heightmap, in_hand, random_goal(batch, generator)


def max_d4_error(net, size):
    heightmap, in_hand, goal = xy_inputs(size)
    with torch.no_grad():
        maps, features = net(heightmap, in_hand, goal)
        assert maps.abs().max() > 1e-3, "outputs are trivially small"
        worst = 0.0
        for g in range(1, 8):
            moved_maps, moved_features = net(d4_transform_image(heightmap, g), in_hand, goal)
            worst = max(worst, relative_error(moved_maps, d4_transform_image(maps, g)))
            worst = max(worst, relative_error(moved_features, features))
    return worst


@pytest.mark.parametrize("case", ["cpu", "paper"])
def test_q_xy_is_d4_equivariant(case):
    net, size = build_small_q_xy(case, equivariant=True)
    assert max_d4_error(net, size) < 1e-4


def test_q_xy_plain_twin_is_not_equivariant():
    net, size = build_small_q_xy("cpu", equivariant=False)
    assert max_d4_error(net, size) > 1e-2


def test_q_xy_in_hand_and_goal_change_the_right_maps():
    net, size = build_small_q_xy("cpu", equivariant=True)
    heightmap, in_hand, goal = xy_inputs(size)
    with torch.no_grad():
        maps, _ = net(heightmap, in_hand, goal)
        other_hand, _ = net(heightmap, torch.rand_like(in_hand), goal)
        other_goal, _ = net(heightmap, in_hand, goal.flip(0))
    assert torch.equal(other_hand[:, PICK], maps[:, PICK])  # in-hand only feeds placing
    assert not torch.allclose(other_hand[:, PLACE], maps[:, PLACE])
    assert not torch.allclose(other_goal[:, PICK], maps[:, PICK])


def test_q_xy_input_checks():
    net, size = build_small_q_xy("cpu", equivariant=True)
    heightmap, in_hand, goal = xy_inputs(size)
    with pytest.raises(ValueError, match="goal_conditioned=True"):
        net(heightmap, in_hand)
    with pytest.raises(ValueError, match="divisible by 8"):
        net(heightmap[..., :12, :12], in_hand, goal)
    with pytest.raises(TypeError, match="floating"):
        net(heightmap.long(), in_hand, goal)


# ---------------------------------------------------------------- Q_theta symmetry

THETA_CASES = {
    "cpu": dict(widths=PRESETS["cpu"].q_theta_widths, patch=PRESETS["cpu"].patch_size),
    "paper": dict(widths=(4, 8, 8), patch=PRESETS["paper"].patch_size),  # paper depth, fewer fields
}


def build_small_q_theta(case, equivariant, n_rotations=16):
    torch.manual_seed(0)
    spec = THETA_CASES[case]
    net = QTheta(
        widths=spec["widths"], n_rotations=n_rotations, xy_feature_dim=5, n_classes=N_CLASSES,
        goal_conditioned=True, equivariant=equivariant, condition_dim=8,
    )
    return net.eval(), spec["patch"]


def theta_inputs(patch_size, batch=2):
    generator = torch.Generator().manual_seed(2)
    patch = torch.rand(batch, 1, patch_size, patch_size, generator=generator)
    in_hand = torch.rand(batch, 1, 8, 8, generator=generator)
    features = torch.rand(batch, 5, generator=generator)
    return patch, in_hand, features, random_goal(batch, generator)


def max_c2r_error(net, patch_size):
    """Worst relative error of Q(rot90^j P)[i] == Q(P)[i - j*R/2] (folded, R values) and of
    the same law for the 2R full-circle values, over j = 1, 2, 3."""
    patch, in_hand, features, goal = theta_inputs(patch_size)
    half = net.n_rotations // 2
    with torch.no_grad():
        values = net(patch, in_hand, features, goal)
        circle = net.full_circle_values(patch, in_hand, features, goal)
        assert values.abs().max() > 1e-5, "outputs are trivially small"
        worst = 0.0
        for j in (1, 2, 3):
            turned = rotate_patch_quarter_turns(patch, j)
            shift = j * half
            # value at index i moves to rotate_rotation_index(i, shift, R)
            expected = values[:, (torch.arange(net.n_rotations) - shift) % net.n_rotations]
            worst = max(worst, relative_error(net(turned, in_hand, features, goal), expected))
            expected_circle = torch.roll(circle, shifts=shift, dims=1)
            worst = max(worst, relative_error(net.full_circle_values(turned, in_hand, features, goal), expected_circle))
    return worst


@pytest.mark.parametrize("case", ["cpu", "paper"])
def test_q_theta_rotation_shifts_values(case):
    net, patch_size = build_small_q_theta(case, equivariant=True)
    assert max_c2r_error(net, patch_size) < 1e-4


def test_q_theta_quarter_turn_maps_index_i_to_i_plus_half():
    net, patch_size = build_small_q_theta("cpu", equivariant=True)
    patch, in_hand, features, goal = theta_inputs(patch_size)
    with torch.no_grad():
        values = net(patch, in_hand, features, goal)
        turned = net(rotate_patch_quarter_turns(patch, 1), in_hand, features, goal)
    for i in range(16):
        moved = rotate_rotation_index(i, 8, 16)
        assert moved == (i + 8) % 16
        assert torch.allclose(turned[:, moved], values[:, i], rtol=1e-4, atol=1e-7)
    assert torch.equal(turned.argmax(1), rotate_rotation_index(values.argmax(1), 8, 16))


def test_q_theta_plain_twin_is_not_equivariant():
    net, patch_size = build_small_q_theta("cpu", equivariant=False)
    assert max_c2r_error(net, patch_size) > 1e-2


def test_q_theta_rejects_odd_rotation_counts():
    with pytest.raises(ValueError, match="even"):
        QTheta(widths=(1,), n_rotations=15, xy_feature_dim=2)


# ---------------------------------------------------------------- presets, acting, export, targets


def test_get_preset_names_bad_value():
    assert get_preset("cpu") is PRESETS["cpu"]
    with pytest.raises(ValueError, match=r"'gpu'.*\['cpu', 'cpu-128', 'cpu-film', 'cpu-film-wide', 'cpu-wide', 'paper'\]"):
        get_preset("gpu")


def tiny_preset():
    return dataclasses.replace(
        PRESETS["cpu"], name="tiny", heightmap_size=16, patch_size=8, in_hand_size=8,
        q_xy_widths=(1, 2, 2), q_xy_head_channels=2, q_theta_widths=(1, 2), condition_dim=4,
    )


@pytest.fixture(scope="module")
def tiny_nets():
    torch.manual_seed(0)
    return build_q_networks(tiny_preset(), N_CLASSES)


def tiny_state(batch=2, seed=3):
    generator = torch.Generator().manual_seed(seed)
    heightmap = torch.rand(batch, 1, 16, 16, generator=generator)
    in_hand = torch.rand(batch, 1, 8, 8, generator=generator)
    return heightmap, in_hand, random_goal(batch, generator)


def test_seeded_construction_is_deterministic(tiny_nets):
    torch.manual_seed(0)
    again_xy, again_theta = build_q_networks(tiny_preset(), N_CLASSES)
    for a, b in ((tiny_nets[0], again_xy), (tiny_nets[1], again_theta)):
        for (name, p), q in zip(a.state_dict().items(), b.state_dict().values()):
            assert torch.equal(p, q), name


def test_export_for_acting_matches_live(tiny_nets):
    q_xy, q_theta = tiny_nets
    heightmap, in_hand, goal = tiny_state()
    q_xy.eval(), q_theta.eval()
    exported_xy, exported_theta = export_for_acting(q_xy), export_for_acting(q_theta)
    assert not any(isinstance(m, enn.R2Conv) for m in exported_xy.modules())
    with torch.no_grad():
        maps, features = q_xy(heightmap, in_hand, goal)
        maps_e, features_e = exported_xy(heightmap, in_hand, goal)
        patch = crop_patch(heightmap, torch.tensor([[4, 5], [9, 1]]), 8)
        values = q_theta(patch, in_hand, features, goal)
        values_e = exported_theta(patch, in_hand, features, goal)
    assert torch.allclose(maps, maps_e, atol=1e-6) and torch.allclose(features, features_e, atol=1e-6)
    assert torch.allclose(values, values_e, atol=1e-6)


def test_target_copies_are_live_and_frozen(tiny_nets):
    online = tiny_nets[0]
    heightmap, in_hand, goal = tiny_state()
    online.eval()
    with torch.no_grad():
        expected, _ = online(heightmap, in_hand, goal)
    target = make_target(online)
    torch.manual_seed(5)
    fresh, _ = build_q_networks(tiny_preset(), N_CLASSES)
    fresh.eval()  # the trap: eval-mode escnn layers have cached their own filters
    online.train()  # during training the online net is in train mode (no cached filters)
    copy_to_target(online, fresh)
    assert online.training
    online.eval()
    with torch.no_grad():
        assert torch.allclose(target(heightmap, in_hand, goal)[0], expected)
        assert torch.allclose(fresh(heightmap, in_hand, goal)[0], expected)
    assert not any(p.requires_grad for p in target.parameters())


def test_greedy_action_uses_pick_or_place_map(tiny_nets):
    q_xy, q_theta = tiny_nets
    q_xy.eval(), q_theta.eval()
    heightmap, in_hand, goal = tiny_state(batch=2)
    holding = torch.tensor([0, 1])
    row, col, rot = greedy_action(q_xy, q_theta, heightmap, in_hand, holding, goal)
    with torch.no_grad():
        maps, features = q_xy(heightmap, in_hand, goal)
    for b, channel in enumerate((PICK, PLACE)):
        flat = int(maps[b, channel].argmax())
        assert (int(row[b]), int(col[b])) == divmod(flat, 16)
    patch = crop_patch(heightmap, torch.stack([row, col], 1), 8)
    with torch.no_grad():
        assert torch.equal(rot, q_theta(patch, in_hand, features, goal).argmax(1))
    with pytest.raises(ValueError, match="holding"):
        greedy_action(q_xy, q_theta, heightmap, in_hand, torch.tensor([0, 2]), goal)


@pytest.fixture
def cpu_bf16(monkeypatch):
    """Set LEO_CPU_BF16 for one test (the bf16 detection is cached: cleared before and after)."""
    from leo_tutorial.networks.presets import cpu_has_fast_bf16

    def force(value):
        monkeypatch.setenv("LEO_CPU_BF16", value)
        cpu_has_fast_bf16.cache_clear()

    yield force
    monkeypatch.delenv("LEO_CPU_BF16", raising=False)
    cpu_has_fast_bf16.cache_clear()


def test_bf16_channels_last_forward_and_backward_run(tiny_nets, cpu_bf16):
    cpu_bf16("1")  # bf16 even where this CPU would emulate it
    preset = tiny_preset()
    q_xy, _ = tiny_nets
    q_xy.train()
    heightmap, in_hand, goal = tiny_state()
    with preset.autocast("cpu"):
        maps, _ = q_xy(heightmap, in_hand, goal)
    assert maps.dtype == torch.bfloat16 and torch.isfinite(maps.float()).all()
    maps.float().mean().backward()
    assert all(p.grad is not None for p in q_xy.parameters() if p.requires_grad)


def test_bf16_autocast_falls_back_to_fp32_on_a_cpu_without_bf16(tiny_nets, cpu_bf16):
    """Emulated bf16 was 11x slower than fp32 on an AVX2-only CPU: the preset then runs fp32."""
    from leo_tutorial.networks.presets import cpu_has_fast_bf16

    cpu_bf16("0")
    preset = tiny_preset()
    assert preset.autocast_dtype == "bfloat16" and not cpu_has_fast_bf16()
    q_xy, _ = tiny_nets
    heightmap, in_hand, goal = tiny_state()
    with torch.no_grad(), preset.autocast("cpu"):
        maps, _ = q_xy(heightmap, in_hand, goal)
    assert maps.dtype == torch.float32
    cpu_bf16("maybe")
    with pytest.raises(ValueError, match="LEO_CPU_BF16"):
        cpu_has_fast_bf16()


def test_dqn_networks_without_goal():
    torch.manual_seed(0)
    q_xy, q_theta = build_q_networks(tiny_preset(), N_CLASSES, goal_conditioned=False)
    heightmap, in_hand, _ = tiny_state()
    maps, features = q_xy(heightmap, in_hand)
    values = q_theta(crop_patch(heightmap, torch.tensor([[0, 0], [15, 15]]), 8), in_hand, features)
    assert maps.shape == (2, 2, 16, 16) and values.shape == (2, 16)
