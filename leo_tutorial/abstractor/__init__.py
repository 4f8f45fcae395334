"""The state abstractor C(s): which abstract state is this scene in?

LEO's agent never sees the expert's labels at run time: a classifier ``C(s)`` turns each scene
``s = (I, H, k)`` into an abstract state ``s̄ in {0, ..., 2N - 2}`` (optimal steps still needed)
and the goal is achieved when ``C(s') == ḡ``. It is trained by supervised learning on the
expert's labelled states (cross-entropy, Adam lr 1e-3, batch 32, 12,000 steps in the paper;
samples per class in :data:`PAPER_SAMPLES_PER_CLASS`), the best checkpoint kept by validation loss.

The package, one concern a module (each imports only its siblings, never this package):

* :mod:`~leo_tutorial.abstractor.model`: the network (D4-invariant heightmap branch or its
  plain-CNN twin, in-hand branch, head), ``predict`` with its outlier rule, the constants;
* :mod:`~leo_tutorial.abstractor.checkpoints`: ``save_abstractor`` / ``load_abstractor``;
* :mod:`~leo_tutorial.abstractor.data`: class datasets of expert episodes (cached), the extra
  scene sets, the train / validation split, ``prepare_training_data``;
* :mod:`~leo_tutorial.abstractor.scenes`: scenes off the expert's path made from expert episodes
  (near misses, perturbed scenes, wrong stacks);
* :mod:`~leo_tutorial.abstractor.metrics`: confusion matrix, per-class accuracy, ``evaluate``;
* :mod:`~leo_tutorial.abstractor.train`: ``supervised_step``, ``fit_abstractor`` and
  ``train_abstractor`` (data, then training);
* :mod:`~leo_tutorial.abstractor.detector`: grading an abstractor off the expert's path and the
  Mahalanobis outlier detector (not imported here: ``from leo_tutorial.abstractor.detector import ...``).

``leo abstractor train`` is :mod:`leo_tutorial.cli.abstractor`. Everything below is importable
from here as before the split: ``from leo_tutorial import abstractor; abstractor.train_abstractor(...)``.
"""
from __future__ import annotations

from leo_tutorial.abstractor.checkpoints import load_abstractor, save_abstractor
from leo_tutorial.abstractor.data import (
    DATA_DIR,
    HELD_OUT_SEED_OFFSET,
    PAPER_SAMPLES_PER_CLASS,
    TrainingData,
    class_dataset,
    dataset_path,
    load_dataset,
    prepare_training_data,
    split_by_episode,
    visited_scenes,
)
from leo_tutorial.abstractor.metrics import confusion_matrix, evaluate, per_class_accuracy, plot_confusion
from leo_tutorial.abstractor.model import (
    ABSTRACTOR_WIDTHS,
    GROUP_ORDER,
    HEIGHT_UNIT,
    N_STAGES,
    OUTLIER_THRESHOLD,
    HeightmapEncoder,
    InHandEncoder,
    StateAbstractor,
    as_image_tensor,
    build_abstractor,
)
from leo_tutorial.abstractor.train import fit_abstractor, supervised_step, train_abstractor

__all__ = [
    "ABSTRACTOR_WIDTHS", "DATA_DIR", "GROUP_ORDER", "HEIGHT_UNIT", "HELD_OUT_SEED_OFFSET", "N_STAGES",
    "OUTLIER_THRESHOLD", "PAPER_SAMPLES_PER_CLASS",
    "HeightmapEncoder", "InHandEncoder", "StateAbstractor", "as_image_tensor", "build_abstractor",
    "load_abstractor", "save_abstractor",
    "TrainingData", "class_dataset", "dataset_path", "load_dataset", "prepare_training_data", "split_by_episode",
    "visited_scenes",
    "confusion_matrix", "evaluate", "per_class_accuracy", "plot_confusion",
    "fit_abstractor", "supervised_step", "train_abstractor",
]
