"""bf16 autocast against fp32 on this CPU: seconds per training forward + backward of both
Q-networks of a preset (batch of the preset), one torch thread, measured in one run.

    .venv/bin/python benchmarks/bf16_vs_fp32.py [--preset cpu-film-wide] [--repeats 3]

Prints JSON: the seconds of each, their ratio, and whether this CPU has native bf16 kernels
(``leo_tutorial.networks.presets.cpu_has_fast_bf16``; where it has none, the presets run fp32).
Both are forced here (``torch.autocast`` directly), so the ratio is measured on any CPU.
"""
import argparse
import contextlib
import json
import time

import torch

from leo_tutorial.networks import build_q_networks, get_preset
from leo_tutorial.networks.presets import cpu_has_fast_bf16


def seconds_per_step(preset, bf16: bool, repeats: int) -> float:
    torch.manual_seed(0)
    q_xy, q_theta = build_q_networks(preset, 11)
    b = preset.batch_size
    heightmap = torch.rand(b, 1, preset.heightmap_size, preset.heightmap_size) * 0.1
    in_hand = torch.rand(b, 1, preset.in_hand_size, preset.in_hand_size) * 0.1
    patch = torch.rand(b, 1, preset.patch_size, preset.patch_size) * 0.1
    goal = torch.zeros(b, 22)
    goal[:, 3], goal[:, 13] = 1, 1

    def step():
        context = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
        with context:
            maps, features = q_xy(heightmap, in_hand, goal)
            values = q_theta(patch, in_hand, features, goal)
        (maps.float().mean() + values.float().mean()).backward()

    step()  # warm-up
    started = time.perf_counter()
    for _ in range(repeats):
        step()
    return (time.perf_counter() - started) / repeats


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="cpu-film-wide")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    preset = get_preset(args.preset)
    fp32 = seconds_per_step(preset, False, args.repeats)
    bf16 = seconds_per_step(preset, True, args.repeats)
    print(json.dumps({"preset": args.preset, "threads": 1, "cpu_capability": torch.backends.cpu.get_cpu_capability(),
                      "cpu_has_fast_bf16": cpu_has_fast_bf16(), "fp32_s": round(fp32, 3), "bf16_s": round(bf16, 3),
                      "bf16_over_fp32": round(bf16 / fp32, 2)}, indent=2))
