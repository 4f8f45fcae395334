"""A run's record: the log (``log.csv`` + ``log.jsonl``, one row per evaluation), the paper-style
label of a run (:func:`run_label`), its learning curve (:func:`curves_of`) and a one-line summary
(:func:`run_summary`)."""
from __future__ import annotations

import csv
import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch

from leo_tutorial.training.config import FP32_WORDS, TrainConfig, load_config


class RunLog:
    """log.csv + log.jsonl, one row per evaluation; ``offsets()`` / ``truncate()`` give a
    resume the exact position of the last checkpointed row."""

    def __init__(self, run_dir: Path, columns: list[str]):
        self.csv_path, self.jsonl_path = run_dir / "log.csv", run_dir / "log.jsonl"
        self.columns = columns
        if not self.csv_path.exists():
            with open(self.csv_path, "w", newline="") as f:
                csv.writer(f).writerow(columns)
            self.jsonl_path.write_text("")
        else:  # a run started by an older version keeps its header; new fields go to log.jsonl only
            with open(self.csv_path, newline="") as f:
                self.columns = next(csv.reader(f), columns)

    def write(self, row: dict) -> None:
        with open(self.csv_path, "a", newline="") as f:
            csv.writer(f).writerow(["" if row.get(c) is None else row.get(c) for c in self.columns])
        with open(self.jsonl_path, "a") as f:
            f.write(json.dumps(row) + "\n")

    def offsets(self) -> dict:
        return {"csv": self.csv_path.stat().st_size, "jsonl": self.jsonl_path.stat().st_size}

    def truncate(self, offsets: dict) -> None:
        for path, key in ((self.csv_path, "csv"), (self.jsonl_path, "jsonl")):
            with open(path, "r+b") as f:
                f.truncate(offsets[key])


def read_log(run_dir: str | Path) -> list[dict]:
    """The rows of a run's log.jsonl."""
    path = Path(run_dir) / "log.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]

def run_label(config: TrainConfig) -> str:
    """Paper-style curve label: ``LEO-SDQfD-5``, ``DQN-100``, ``h-DQN-100 (original)``, plus the
    abstractor of LEO / h-DQN agents when it is not the invariant one, and the networks when
    they are not the default preset's (``{cpu}``, ``{cpu-wide}``, ``{cpu-film, plain CNN, fp32}``), so
    that runs differing in any of these are never averaged into one curve."""
    names = {"dqn": "DQN", "sdqfd": "SDQfD", "leo-dqn": "LEO-DQN", "leo-sdqfd": "LEO-SDQfD", "hdqn": "h-DQN",
             "hsdqfd": "h-SDQfD"}
    from leo_tutorial.agent import default_demos

    demos = default_demos(config.agent, config.task) if config.demos is None else config.demos
    label = f"{names[config.agent]}-{demos}"
    if config.agent in ("hdqn", "hsdqfd"):
        label += f" ({config.hdqn_reward})"
    if config.agent not in ("dqn", "sdqfd") and config.abstractor != "invariant":
        label += f" [{config.abstractor} abstractor]"
    changes = [f"{config.heightmap_size} px"] if config.heightmap_size is not None else []
    changes += ["plain CNN"] if not config.equivariant else []
    changes += ["fp32"] if config.autocast in FP32_WORDS else []
    changes += ["outlier detector"] if config.outlier_detector else []
    changes += [kind for kind in [off_path_kind(config.abstractor_path)] if kind]
    changes += [f"lr {config.network_preset().lr:g} to {config.lr_end:g}"] if config.lr_end is not None else []
    if config.preset != TrainConfig.preset or changes:
        label += " {" + ", ".join([config.preset, *changes]) + "}"
    return label


def off_path_kind(abstractor_path: str | None) -> str | None:
    """"near-miss abstractor" / "off-path abstractor" when the abstractor at ``abstractor_path``
    was trained on near-miss scenes only / also on perturbed ones (its checkpoint's meta,
    ``leo abstractor train --near-miss/--perturbed``); "on-policy abstractor" when it was also
    trained on the states trained agents visited (``--visited``); "wrong-stack abstractor" when it was
    trained on expert states and wrong stacks only (``--wrong-stacks``, no task check: issue #21);
    "committee of N abstractors" for several
    paths; None for the paper's expert-states-only abstractor or when there is no readable
    checkpoint."""
    from leo_tutorial.agent.goals import abstractor_paths

    if abstractor_path and len(abstractor_paths(abstractor_path)) > 1:
        return f"committee of {len(abstractor_paths(abstractor_path))} abstractors"
    if not abstractor_path or not Path(abstractor_path).exists():
        return None
    try:
        meta = torch.load(abstractor_path, map_location="cpu", weights_only=False).get("meta", {})
    except Exception:  # a label must not fail on a damaged file; training would say why
        return None
    if meta.get("visited_states"):
        return "on-policy abstractor"
    if meta.get("wrong_stack_episodes"):
        return "wrong-stack abstractor"
    if meta.get("perturbed_episodes"):
        return "off-path abstractor"
    return "near-miss abstractor" if meta.get("near_miss_episodes") else None


def curves_of(run_dirs: Iterable[str | Path]) -> dict:
    """``{label: [(steps, eval_success), ...one per run]}`` for ``plots.learning_curves``."""
    curves: dict = {}
    for run_dir in run_dirs:
        config = load_config(run_dir)
        rows = read_log(run_dir)
        steps = np.array([r["step"] for r in rows])
        success = np.array([r["eval_success"] for r in rows], dtype=float)
        curves.setdefault(run_label(config), []).append((steps, success))
    return curves


def run_summary(run_dir: str | Path, threshold: float = 0.9) -> dict:
    """One record of a run for a table of runs: label, task, preset, how far it got, its
    final and best eval success, the first update at which success reached ``threshold``,
    and the run's wall time in seconds (the log's ``wall_time``: time in the training loop,
    summed over resumes; setup, time between resumes and work lost to a kill are left out)."""
    run_dir = Path(run_dir)
    config = load_config(run_dir)
    rows = read_log(run_dir)
    if not rows:
        raise ValueError(f"{run_dir}: the log has no rows yet")
    success = [float(r["eval_success"]) for r in rows]
    reached = [r["step"] for r, value in zip(rows, success) if value >= threshold]
    best = max(range(len(rows)), key=lambda i: success[i])
    return {
        "run": str(run_dir), "label": run_label(config), "task": config.task, "agent": config.agent,
        "abstractor": config.abstractor, "preset": config.preset, "equivariant": config.equivariant,
        "autocast": config.autocast or "preset", "seed": config.seed, "eval_episodes": config.eval_episodes,
        "updates_done": rows[-1]["step"], "updates_planned": config.updates, "env_steps": rows[-1]["env_steps"],
        "final_success": success[-1], "best_success": success[best], "best_at": rows[best]["step"],
        f"first_at_{threshold:g}": reached[0] if reached else None,
        "wall_time_s": round(float(rows[-1]["wall_time"]), 1),
    }




