"""Training-loop speed: envs stepped in this process vs in a worker process (``async_envs``),
and the share of an update spent expanding escnn filters. Prints JSON.

    python benchmarks/train_speed.py --task HB4 --updates 200            # both modes, one run each
    python benchmarks/train_speed.py --task HB4 --updates 200 --threads 2

Each mode trains LEO-SDQfD (perfect abstractor, the default preset, epsilon 0) for ``--updates``
updates from scratch in a temporary folder and reports seconds per update of the training loop
(the log's ``wall_time`` between the first and the last row, evaluation excluded: one eval
episode at each end). Both modes run in this one process, one after the other, so compare them
as the ratio printed here (the machine is noisy). ``filter_expansion`` times, on the same
preset, one training-mode forward + backward of Q_xy and Q_theta with and without escnn
re-expanding the filters (``R2Conv`` expands its basis on every training-mode forward).
"""
import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def loop_seconds_per_update(task, updates, async_envs, threads, preset):
    from leo_tutorial.training import TrainConfig, read_log, train

    with tempfile.TemporaryDirectory() as folder:
        config = TrainConfig(task=task, agent="leo-sdqfd", abstractor="true", preset=preset, updates=updates,
                             eval_every=updates, eval_episodes=1, checkpoint_every=10 * updates, threads=threads,
                             epsilon_start=0.0, async_envs=async_envs, progress=False, out=str(Path(folder) / "run"))
        rows = read_log(train(config))
    eval_start = rows[0]["wall_time"]  # the step-0 evaluation
    return (rows[-1]["wall_time"] - eval_start) / updates


def filter_expansion(preset_name, threads, repeats=5):
    """Seconds per training-mode forward+backward of both nets with escnn's per-forward filter
    expansion, and with the expanded filters frozen (what eval mode caches)."""
    from escnn import nn as enn

    from leo_tutorial.networks import build_q_networks, get_preset

    torch.set_num_threads(threads)
    preset = get_preset(preset_name)
    q_xy, q_theta = build_q_networks(preset, 11)
    batch = preset.batch_size
    heightmap = torch.rand(batch, 1, preset.heightmap_size, preset.heightmap_size) * 0.1
    in_hand = torch.rand(batch, 1, preset.in_hand_size, preset.in_hand_size) * 0.1
    patch = torch.rand(batch, 1, preset.patch_size, preset.patch_size) * 0.1
    goal = torch.zeros(batch, 22)
    goal[:, 3], goal[:, 11 + 2] = 1, 1

    def step():
        with preset.autocast("cpu"):
            maps, features = q_xy(heightmap, in_hand, goal)
            values = q_theta(patch, in_hand, features, goal)
        (maps.float().mean() + values.float().mean()).backward()

    def timed():
        step()
        started = time.perf_counter()
        for _ in range(repeats):
            step()
        return (time.perf_counter() - started) / repeats

    with_expansion = timed()
    convs = [m for net in (q_xy, q_theta) for m in net.modules() if isinstance(m, enn.R2Conv)]
    expansion_only = 0.0
    started = time.perf_counter()
    for _ in range(repeats):
        for conv in convs:
            conv.expand_parameters()
    expansion_only = (time.perf_counter() - started) / repeats
    return {"train_forward_backward_s": round(with_expansion, 4), "filter_expansion_s": round(expansion_only, 4),
            "expansion_share": round(expansion_only / with_expansion, 3), "r2convs": len(convs)}


if __name__ == "__main__":
    from leo_tutorial.networks import DEFAULT_PRESET, PRESETS

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="HB4")
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--preset", default=DEFAULT_PRESET, choices=sorted(PRESETS))
    args = parser.parse_args()
    result = {"task": args.task, "updates": args.updates, "threads": args.threads, "preset": args.preset,
              "filter_expansion": filter_expansion(args.preset, args.threads)}
    for mode in (False, True):
        result["async_envs" if mode else "sync_envs"] = {
            "seconds_per_update": round(loop_seconds_per_update(args.task, args.updates, mode, args.threads,
                                                                args.preset), 4)}
    result["async_speedup"] = round(result["sync_envs"]["seconds_per_update"]
                                    / result["async_envs"]["seconds_per_update"], 3)
    result["hours_for_25k_updates_async"] = round(result["async_envs"]["seconds_per_update"] * 25_000 / 3600, 2)
    print(json.dumps(result, indent=2))
