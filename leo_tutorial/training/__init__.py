"""Training an agent, and everything a run leaves on disk.

* :mod:`~leo_tutorial.training.config`: :class:`TrainConfig` (every hyperparameter of a run);
* :mod:`~leo_tutorial.training.loop`: :func:`train`, :func:`resume`, :func:`extend` (the loop);
* :mod:`~leo_tutorial.training.envpool`: the envs a run steps in lockstep (optionally in a worker);
* :mod:`~leo_tutorial.training.evaluate`: greedy evaluation episodes on held-out seeds;
* :mod:`~leo_tutorial.training.checkpoints`: atomic checkpoints, snapshots, the run lock, :func:`load_agent`;
* :mod:`~leo_tutorial.training.runlog`: the log, run labels, learning curves, summaries;
* :mod:`~leo_tutorial.training.selection`, :mod:`~leo_tutorial.training.visited`: a snapshot chosen on
  validation episodes (``leo select``), the states an agent visits (``leo visited``);
* :mod:`~leo_tutorial.training.sweep`: grids of runs on Ray Tune (``leo sweep``).

This package's ``__init__`` re-exports the names a notebook or script needs to train and read
runs; ``leo_tutorial.train`` (the path notebooks 07-09 import) is the same set of names.
"""
from leo_tutorial.training.checkpoints import (CHECKPOINT_FILES, KEEP_CHECKPOINTS, CheckpointError, RunBusyError,
                                               RunLock, checkpoint_candidates, latest_checkpoint, load_agent,
                                               load_checkpoint, load_weights, save_checkpoint, save_snapshot,
                                               updates_done, verify_checkpoint)
from leo_tutorial.training.config import DEMO_SEED_OFFSET, FP32_WORDS, TrainConfig, agent_from_config, load_config
from leo_tutorial.training.evaluate import evaluate, make_envs
from leo_tutorial.training.loop import extend, is_finished, resume, train
from leo_tutorial.training.runlog import RunLog, curves_of, off_path_kind, read_log, run_label, run_summary

__all__ = ["CHECKPOINT_FILES", "KEEP_CHECKPOINTS", "CheckpointError", "DEMO_SEED_OFFSET", "FP32_WORDS",
           "RunBusyError", "RunLock", "RunLog", "TrainConfig", "agent_from_config", "checkpoint_candidates",
           "curves_of", "evaluate", "extend", "is_finished", "latest_checkpoint", "load_agent", "load_checkpoint",
           "load_config", "load_weights", "make_envs", "off_path_kind", "read_log", "resume", "run_label",
           "run_summary", "save_checkpoint", "save_snapshot", "train", "updates_done", "verify_checkpoint"]
