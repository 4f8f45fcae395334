"""Checks for notebook 09 (the full HB4 training run): the configs, the finished runs, the abstractor's agreement."""
from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from leo_tutorial.checks._core import check, compare_on_table, expect, fail

if TYPE_CHECKING:
    from leo_tutorial.training.config import TrainConfig


@check(points=1)
def check_config(configs: list[TrainConfig]) -> str:
    """configs: a list of TrainConfig, one per seed, ready for chunked training."""
    from leo_tutorial.training.config import TrainConfig

    expect(isinstance(configs, (list, tuple)) and len(configs) > 0, "configs should be a non-empty list of TrainConfig")
    for config in configs:
        expect(isinstance(config, TrainConfig), f"every config should be a TrainConfig, got {type(config).__name__}")
        try:
            config.validate()
        except ValueError as exc:
            fail(f"config for seed {config.seed} is not valid: {exc}")
        expect(config.updates % config.eval_every == 0,
               f"updates ({config.updates}) should be a multiple of eval_every ({config.eval_every}): training goes "
               "chunk by chunk, one evaluation per chunk")
        expect(config.eval_every % config.checkpoint_every == 0,
               f"eval_every ({config.eval_every}) should be a multiple of checkpoint_every ({config.checkpoint_every}) "
               "so that every chunk ends on a checkpoint")
        expect(config.epsilon_decay_updates is not None,
               "set epsilon_decay_updates (e.g. updates // 2): otherwise the exploration schedule would follow each "
               "chunk's target instead of the whole run's")
    seeds = [c.seed for c in configs]
    expect(len(set(seeds)) == len(seeds), f"seeds should differ, got {seeds}")
    outs = [str(c.out) for c in configs]
    expect(len(set(outs)) == len(outs), f"every seed needs its own out folder, got {outs}")
    return f"{len(configs)} valid config(s): {configs[0].task}, {configs[0].agent}, {configs[0].updates} updates"


@check(points=1)
def check_run_complete(run_dirs: Sequence[str | Path], updates: int) -> str:
    """Every run in run_dirs reached ``updates`` with a continuous log and a final checkpoint."""
    from leo_tutorial.training.checkpoints import latest_checkpoint
    from leo_tutorial.training.runlog import read_log

    expect(len(run_dirs) > 0, "no runs given")
    for run_dir in map(Path, run_dirs):
        expect((run_dir / "config.json").exists(), f"{run_dir}: no config.json -- has this run been started?")
        target = json.loads((run_dir / "config.json").read_text())["updates"]
        rows = read_log(run_dir) if (run_dir / "log.jsonl").exists() else []
        expect(rows, f"{run_dir}: the log is empty -- run the training cell")
        steps = [r["step"] for r in rows]
        expect(steps == sorted(set(steps)), f"{run_dir}: the log's steps are not increasing and unique: {steps[:12]}")
        expect(steps[-1] >= updates,
               f"{run_dir}: reached update {steps[-1]} of {updates} -- run the training cell again, it resumes")
        checkpoint = latest_checkpoint(run_dir)
        expect(checkpoint is not None, f"{run_dir}: no checkpoint")
        step = json.loads((run_dir / "checkpoints" / "latest.json").read_text())["step"]
        expect(step == steps[-1] == target, f"{run_dir}: last checkpoint at {step}, log at {steps[-1]}, "
               f"config.json's target {target}: they should all be {updates}")
    return f"{len(run_dirs)} run(s) complete at {updates} updates"


@check(points=3)
def check_trained_agent(run_dirs: Sequence[str | Path], episodes: int = 10, seed: int = 3_000_000) -> str:
    """Play every run's final checkpoint greedily on ``episodes`` held-out scenes (env seeds
    ``seed + i``, neither the training, the eval nor the test seeds) and report its success.

    This is your own look at what the grader grades: ``leo grade`` plays the run folders you hand
    in beside the notebook (``runs/hb4/seed<N>/``) on seeds of its own, after replaying each
    log's last evaluation from its checkpoint, and gives points by the success rate
    (the instructor's thresholds; the paper's level is 0.8)."""
    from leo_tutorial.training.selection import play
    from leo_tutorial.training.checkpoints import latest_checkpoint
    from leo_tutorial.training.config import load_config

    expect(isinstance(run_dirs, (list, tuple)) and len(run_dirs) > 0, "no runs given: pass run_dirs")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} must be a positive int")
    rates = []
    for run_dir in map(Path, run_dirs):
        expect((run_dir / "config.json").exists(), f"{run_dir}: no config.json -- run the training cell first")
        expect(latest_checkpoint(run_dir) is not None, f"{run_dir}: no checkpoint -- run the training cell first")
        result = play(run_dir, episodes, seed, n_envs=min(load_config(run_dir).n_envs, episodes))
        rates.append(result["success_rate"])
    mean = float(np.mean(rates))
    return (f"your agent built the house in {mean:.0%} of {episodes} held-out episodes per run "
            f"({', '.join(f'{r:.0%}' for r in rates)}); the paper's level is 80 %. Hand in "
            f"{', '.join(str(Path(d)) for d in run_dirs)} beside the notebook: the grader plays them on its own seeds")


# (predicted, true, n_classes) -> (agreement, confusion with row = true, column = predicted); the
# values come from the grader-only reference (solutions/judges.py), which judges on fresh inputs.
AGREEMENT = [
    (([0, 1, 2], [0, 1, 2], 3), (1.0, [[1, 0, 0], [0, 1, 0], [0, 0, 1]])),
    (([1, 1, 0, 2], [1, 0, 0, 1], 3), (0.5, [[1, 1, 0], [0, 1, 1], [0, 0, 0]])),
    (([2, 2, 2, 2], [0, 1, 2, 3], 4), (0.25, [[0, 0, 1, 0], [0, 0, 1, 0], [0, 0, 1, 0], [0, 0, 1, 0]])),
    (([0], [1], 2), (0.0, [[0, 0], [1, 0]])),
    (([3, 0, 1, 1, 2, 0], [3, 0, 2, 1, 2, 2], 5),
     (0.6666666666666666, [[1, 0, 0, 0, 0], [0, 1, 0, 0, 0], [1, 1, 1, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 0]])),
]


def _agreement_compare(got, expected):
    if not isinstance(got, tuple) or len(got) != 2:
        return "should return a pair (agreement, confusion)"
    agreement, confusion = got
    if isinstance(agreement, bool) or not isinstance(agreement, (int, float, np.floating)):
        return f"agreement should be a number (the fraction of states labelled right), got {type(agreement).__name__}"
    confusion = np.asarray(confusion)
    want = np.asarray(expected[1])
    if confusion.shape != want.shape:
        return f"confusion should have shape (n_classes, n_classes) = {want.shape}, got {confusion.shape}"
    if np.array_equal(confusion, want.T) and not np.array_equal(confusion, want):
        return "confusion is transposed: rows are the true abstract states, columns the predicted ones"
    if not np.array_equal(confusion, want):
        return "confusion counts are wrong"
    if confusion.dtype.kind not in "iu":
        return f"confusion should hold whole-number counts (an integer array), got dtype {confusion.dtype}"
    if abs(float(agreement) - expected[0]) > 1e-9:
        return "agreement is wrong (the fraction of states whose predicted label equals the true one)"
    return None


@check(points=2)
def check_abstractor_agreement(abstractor_agreement: Callable[..., tuple[float, np.ndarray]]) -> str:
    """abstractor_agreement(predicted, true, n_classes) -> (agreement, (n_classes, n_classes) confusion)."""
    n = compare_on_table(abstractor_agreement, AGREEMENT, compare=_agreement_compare)
    return f"{n} label sets right: agreement and the confusion of true (rows) against predicted (columns)"
