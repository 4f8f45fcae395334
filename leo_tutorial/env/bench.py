"""Speed of the block world, as JSON-ready numbers (``leo bench env``).

Measured per task: env steps per second driven by the expert (deconstruction steps, resets
included) and by random valid actions (resets included), expert episodes per second, and the
cost of one heightmap render. Compare numbers from one run: these machines are noisy.
"""
from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

import numpy as np

from leo_tutorial import planner
from leo_tutorial.env import TASK_NAMES, make_env


def _random_steps_per_s(task: str, steps: int, seed: int, **env_kwargs) -> float:
    env = make_env(task, **env_kwargs)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def _render_ms(task: str, n: int, **env_kwargs) -> float:
    env = make_env(task, **env_kwargs)
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(n):
        env.camera.render()
    ms = (time.perf_counter() - t0) / n * 1e3
    env.close()
    return ms


def run(quick: bool = False, tasks: Iterable[str] = TASK_NAMES, seed: int = 0, **env_kwargs: Any) -> dict:
    """Benchmark every task; ``quick`` uses fewer steps (a smoke test, not a measurement)."""
    n_eps, n_steps, n_render = (3, 30, 20) if quick else (40, 400, 200)
    out = {"quick": quick, "env": env_kwargs, "tasks": {}}
    for task in tasks:
        t0 = time.perf_counter()
        eps = planner.generate(task, n_eps, seed=seed, progress=False, **env_kwargs)
        dt = time.perf_counter() - t0
        out["tasks"][task] = {
            "expert_episodes_per_s": round(n_eps / dt, 2),
            "expert_episode_s": round(dt / n_eps, 4),
            "expert_steps_per_s": round(sum(len(e) for e in eps) / dt, 1),
            "random_steps_per_s": round(_random_steps_per_s(task, n_steps, seed, **env_kwargs), 1),
            "render_ms": round(_render_ms(task, n_render, **env_kwargs), 3),
        }
    return out
