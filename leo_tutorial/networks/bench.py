"""Speed benchmark of the Q-networks: ``run(quick=False) -> dict`` (used by
``benchmarks/models_speed.py`` and ``leo bench models``).

For each preset (and its non-equivariant twin) it measures, on random inputs:

* ``train_step_ms``: one update at the preset's batch size: target ``Q_xy'`` and
  ``Q_theta'`` forward for the TD target ``r + gamma * max Q_theta'(at argmax Q_xy')``,
  online ``Q_xy`` + ``Q_theta`` forward, smooth-L1 on both, backward, Adam step;
* ``act_ms``: one environment, greedy action with exported eval-mode nets;
* ``construction_s`` and parameter counts.

Times are medians over a few repeats after one warm-up; they vary up to 2x between
processes on a shared CPU, so compare numbers from the same run.
"""
from __future__ import annotations

import statistics
import time

import torch
import torch.nn.functional as F

from leo_tutorial.networks.acting import export_for_acting, greedy_action, make_target
from leo_tutorial.networks.presets import PRESETS, Preset, build_q_networks
from leo_tutorial.networks.symmetry import crop_patch

N_CLASSES = 4  # a typical abstract-state count; it only sizes the goal MLP


def _random_batch(preset: Preset, batch: int, generator: torch.Generator) -> dict:
    size, hand = preset.heightmap_size, preset.in_hand_size

    def images(side):
        return torch.rand(batch, 1, side, side, generator=generator) * 0.1

    goal = torch.zeros(batch, 2 * N_CLASSES)
    goal[torch.arange(batch), torch.randint(0, N_CLASSES, (batch,), generator=generator)] = 1
    goal[torch.arange(batch), N_CLASSES + torch.randint(0, N_CLASSES, (batch,), generator=generator)] = 1
    return {
        "heightmap": images(size), "in_hand": images(hand),
        "next_heightmap": images(size), "next_in_hand": images(hand),
        "holding": torch.randint(0, 2, (batch,), generator=generator),
        "next_holding": torch.randint(0, 2, (batch,), generator=generator),
        "pixel": torch.randint(0, size, (batch, 2), generator=generator),
        "rot": torch.randint(0, preset.n_rotations, (batch,), generator=generator),
        "reward": torch.rand(batch, generator=generator), "done": torch.zeros(batch),
        "goal": goal,
    }


def td_train_step(preset, q_xy, q_theta, target_xy, target_theta, optimizer, batch) -> float:
    """One DQN-style update of both networks (the cost the benchmark measures)."""
    index = torch.arange(batch["holding"].shape[0])
    with torch.no_grad(), preset.autocast("cpu"):
        next_maps, next_features = target_xy(batch["next_heightmap"], batch["next_in_hand"], batch["goal"])
        chosen = next_maps[index, batch["next_holding"]].flatten(1).float()
        flat = chosen.argmax(dim=1)
        width = next_maps.shape[-1]
        next_pixel = torch.stack([flat // width, flat % width], dim=1)
        next_patch = crop_patch(batch["next_heightmap"], next_pixel, preset.patch_size)
        next_values = target_theta(next_patch, batch["next_in_hand"], next_features, batch["goal"])
        target = batch["reward"] + preset.gamma * (1 - batch["done"]) * next_values.float().amax(dim=1)
    with preset.autocast("cpu"):
        maps, features = q_xy(batch["heightmap"], batch["in_hand"], batch["goal"])
        pixel = batch["pixel"]
        xy_value = maps[index, batch["holding"], pixel[:, 0], pixel[:, 1]].float()
        patch = crop_patch(batch["heightmap"], pixel, preset.patch_size)
        theta_value = q_theta(patch, batch["in_hand"], features, batch["goal"])[index, batch["rot"]].float()
    loss = F.smooth_l1_loss(xy_value, target) + F.smooth_l1_loss(theta_value, target)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(loss.detach())


def _time_ms(function, repeats: int, warm_up: bool = True) -> dict:
    """Median and minimum wall time of ``function()`` in ms. The minimum is the better
    estimate on a shared machine (other jobs only ever add time)."""
    if warm_up:
        function()  # first call allocates, builds oneDNN kernels, escnn expands filters
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append((time.perf_counter() - start) * 1000)
    return {"median": round(statistics.median(times), 2), "min": round(min(times), 2)}


def _count(net) -> int:
    return sum(p.numel() for p in net.parameters())


def bench_preset(
    preset: Preset, equivariant: bool = True, train_repeats: int = 3, act_repeats: int = 20, warm_up: bool = True
) -> dict:
    """Measure one preset (or its plain twin). ``train_repeats=0`` skips the update;
    ``warm_up=False`` skips the untimed first update (for the multi-second paper preset)."""
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    start = time.perf_counter()
    q_xy, q_theta = build_q_networks(preset, N_CLASSES, goal_conditioned=True, equivariant=equivariant)
    construction_s = time.perf_counter() - start
    result = {
        "preset": preset.name,
        "equivariant": equivariant,
        "heightmap": preset.heightmap_size,
        "patch": preset.patch_size,
        "batch_size": preset.batch_size,
        "autocast": preset.autocast_dtype or "float32",
        "channels_last": preset.channels_last,
        "construction_s": round(construction_s, 2),
        "q_xy_params": _count(q_xy),
        "q_theta_params": _count(q_theta),
    }
    if train_repeats:
        target_xy, target_theta = make_target(q_xy), make_target(q_theta)
        optimizer = torch.optim.Adam(list(q_xy.parameters()) + list(q_theta.parameters()), lr=preset.lr)
        batch = _random_batch(preset, preset.batch_size, generator)
        timing = _time_ms(
            lambda: td_train_step(preset, q_xy, q_theta, target_xy, target_theta, optimizer, batch),
            train_repeats,
            warm_up,
        )
        result["train_step_ms"], result["train_step_ms_min"] = timing["median"], timing["min"]
    acting_xy, acting_theta = export_for_acting(q_xy), export_for_acting(q_theta)
    one = _random_batch(preset, 1, generator)

    def act():
        with preset.autocast("cpu"):
            greedy_action(acting_xy, acting_theta, one["heightmap"], one["in_hand"], one["holding"], one["goal"])

    timing = _time_ms(act, act_repeats)
    result["act_ms"], result["act_ms_min"] = timing["median"], timing["min"]
    return result


def run(quick: bool = False, presets=("cpu", "paper")) -> dict:
    """Benchmark the named presets (``cpu`` first: it is the one that must be fast) and the
    plain twin of ``cpu``; returns a JSON-ready dict.

    quick=True: fewer repeats, and ``paper`` skips the update (about 1-2 minutes per
    step on 2 cores). The paper twin (48M parameters) is never trained here.
    Uses 2 torch threads (the course machine's core count)."""
    threads_before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        rows = []
        for name in presets:
            preset = PRESETS[name]
            slow = name == "paper"
            train_repeats = (0 if slow else 3) if quick else (1 if slow else 5)
            act_repeats = 3 if slow or quick else 20
            rows.append(bench_preset(preset, True, train_repeats, act_repeats, warm_up=not slow))
            if not slow:
                rows.append(bench_preset(preset, False, train_repeats, act_repeats))
        return {"threads": 2, "torch": torch.__version__, "quick": quick, "results": rows}
    finally:
        torch.set_num_threads(threads_before)
