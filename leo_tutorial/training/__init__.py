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
They are imported from their modules on first use (:class:`leo_tutorial.env._imports.LazyPackage`),
so that importing one light module of the package (``training.config`` for ``leo --help``)
costs no torch.
"""
from leo_tutorial.env._imports import lazy_package

lazy_package(__name__, {
    "checkpoints": ("CHECKPOINT_FILES", "KEEP_CHECKPOINTS", "CheckpointError", "RunBusyError", "RunLock",
                    "checkpoint_candidates", "latest_checkpoint", "load_agent", "load_checkpoint", "load_weights",
                    "save_checkpoint", "save_snapshot", "updates_done", "verify_checkpoint"),
    "config": ("DEMO_SEED_OFFSET", "FP32_WORDS", "TrainConfig", "agent_from_config", "load_config",
               "protocol_exploration", "protocol_lr"),
    "evaluate": ("evaluate", "make_envs"),
    "loop": ("extend", "is_finished", "resume", "train"),
    "runlog": ("RunLog", "curves_of", "off_path_kind", "read_log", "run_label", "run_summary"),
})

__all__ = ["CHECKPOINT_FILES", "KEEP_CHECKPOINTS", "CheckpointError", "DEMO_SEED_OFFSET", "FP32_WORDS",
           "RunBusyError", "RunLock", "RunLog", "TrainConfig", "agent_from_config", "checkpoint_candidates",
           "curves_of", "evaluate", "extend", "is_finished", "latest_checkpoint", "load_agent", "load_checkpoint",
           "load_config", "load_weights", "make_envs", "off_path_kind", "protocol_exploration", "protocol_lr",
           "read_log", "resume", "run_label", "run_summary", "save_checkpoint", "save_snapshot", "train", "updates_done", "verify_checkpoint"]
