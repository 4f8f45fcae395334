"""Q-network speed: the real training update (``ASRAgent.update``) and one greedy action, per
preset and for the plain (non-equivariant) twin. Prints JSON.

    python benchmarks/models_speed.py                 # presets cpu and paper
    python benchmarks/models_speed.py --quick --presets cpu cpu-film

For each preset it builds a LEO-SDQfD agent (``agent.make_agent``, HB1, goal-conditioned) and a
replay buffer filled with random transitions of the preset's image sizes (half of them in the
expert store, so the strict margin loss runs), then times:

* ``update_ms``: ``agent.update(buffer.sample(batch_size))``: the TD target through the target
  networks, the online forward, TD + margin losses, backward and the Adam step: the exact
  update the training loop runs (no copy of it here);
* ``act_ms``: ``agent.act`` on one state, greedy;
* ``construction_s`` and parameter counts.

Times are medians (and minima, the better estimate on a shared machine) over a few repeats
after one warm-up; they vary up to 2x between processes on a shared CPU, so compare numbers of
one run as ratios. Uses 2 torch threads (the course machine's core count).
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch

N_RANDOM = 256  # random transitions in each store of the buffer


def _time_ms(function, repeats: int, warm_up: bool = True) -> dict:
    """Median and minimum wall time of ``function()`` in ms."""
    if warm_up:
        function()  # the first call allocates, builds oneDNN kernels, escnn expands filters
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append((time.perf_counter() - start) * 1000)
    return {"median": round(statistics.median(times), 2), "min": round(min(times), 2)}


def random_transitions(preset, agent, n: int, rng: np.random.Generator) -> dict:
    """``n`` random transitions in the replay buffer's fields for ``preset``'s image sizes."""
    from leo_tutorial.agent.replay import transition_fields

    H, r = preset.heightmap_size, preset.n_rotations
    out = {}
    for name, (dtype, shape) in transition_fields(H, preset.in_hand_size).items():
        if name == "is_expert":
            continue
        if dtype in (np.float16, np.float32) and shape:
            out[name] = (rng.random((n, *shape)) * 0.1).astype(dtype)
        else:
            out[name] = np.zeros((n, *shape), dtype)
    out["holding"] = out["next_holding"] = rng.integers(0, 2, n).astype(np.int8)
    out["action"] = np.stack([rng.integers(0, H, n), rng.integers(0, H, n), rng.integers(0, r, n)], 1)
    out["reward"] = -rng.integers(0, 2, n).astype(np.float32)
    out["done"] = rng.integers(0, 2, n).astype(np.float32)
    for name in ("abstract_state", "next_abstract_state", "goal"):
        out[name] = rng.integers(0, agent.n_classes - 1, n)
    return out


def bench_preset(preset, equivariant: bool = True, update_repeats: int = 3, act_repeats: int = 20,
                 warm_up: bool = True) -> dict:
    """Measure one preset (or its plain twin). ``update_repeats=0`` skips the update."""
    import dataclasses

    from leo_tutorial.agent import ReplayBuffer, make_agent

    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    agent = make_agent("leo-sdqfd", "HB1", dataclasses.replace(preset), demos=1, equivariant=equivariant)
    construction_s = time.perf_counter() - start
    learner = agent.learner
    result = {"preset": preset.name, "equivariant": equivariant, "heightmap": preset.heightmap_size,
              "patch": preset.patch_size, "batch_size": preset.batch_size,
              "autocast": preset.autocast_dtype or "float32", "construction_s": round(construction_s, 2),
              "q_xy_params": sum(p.numel() for p in learner.q_xy.parameters()),
              "q_theta_params": sum(p.numel() for p in learner.q_theta.parameters())}
    if update_repeats:
        buffer = ReplayBuffer(preset.heightmap_size, preset.in_hand_size, capacity=N_RANDOM)
        buffer.add(random_transitions(preset, agent, N_RANDOM, rng))
        buffer.add_expert(random_transitions(preset, agent, N_RANDOM, rng))
        timing = _time_ms(lambda: agent.update(buffer.sample(preset.batch_size, rng)), update_repeats, warm_up)
        result["update_ms"], result["update_ms_min"] = timing["median"], timing["min"]
    one = random_transitions(preset, agent, 1, rng)
    timing = _time_ms(lambda: agent.act(one["heightmap"], one["in_hand"], one["holding"], one["abstract_state"],
                                        one["goal"], epsilon=0.0), act_repeats)
    result["act_ms"], result["act_ms_min"] = timing["median"], timing["min"]
    return result


def run(quick: bool = False, presets=("cpu", "paper")) -> dict:
    """Benchmark the named presets and the plain twin of each but ``paper`` (48M parameters,
    whose update takes 1-2 minutes on 2 cores: skipped in quick mode, timed once otherwise)."""
    from leo_tutorial.networks import PRESETS

    torch.set_num_threads(2)
    rows = []
    for name in presets:
        slow = name == "paper"
        update_repeats = (0 if slow else 3) if quick else (1 if slow else 5)
        act_repeats = 3 if slow or quick else 20
        rows.append(bench_preset(PRESETS[name], True, update_repeats, act_repeats, warm_up=not slow))
        if not slow:
            rows.append(bench_preset(PRESETS[name], False, update_repeats, act_repeats))
    return {"threads": 2, "torch": torch.__version__, "quick": quick, "results": rows}


if __name__ == "__main__":
    from leo_tutorial.networks import PRESETS

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer repeats; paper preset: no update")
    parser.add_argument("--presets", nargs="+", default=["cpu", "paper"], choices=sorted(PRESETS))
    args = parser.parse_args()
    print(json.dumps(run(quick=args.quick, presets=tuple(args.presets)), indent=2))
