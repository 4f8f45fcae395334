"""Training C(s): the supervised step, the training loop, and :func:`train_abstractor`, which
prepares the data (:mod:`leo_tutorial.abstractor.data`) and fits an abstractor on it.

Cross-entropy, Adam (lr 1e-3), batches of 32, 12,000 steps in the paper; the best checkpoint by
validation loss is kept.
"""
from __future__ import annotations

import math
import os
import time
from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from leo_tutorial.abstractor.checkpoints import save_abstractor, train_mode_state
from leo_tutorial.abstractor.data import Dataset, TrainingData, prepare_training_data
from leo_tutorial.abstractor.metrics import evaluate
from leo_tutorial.abstractor.model import OUTLIER_THRESHOLD, StateAbstractor, build_abstractor

#: ``training_step(model, optimizer, heightmaps (B, 1, S, S), in_hands (B, 1, h, h), labels (B,)) -> loss``.
TrainingStep = Callable[[nn.Module, torch.optim.Optimizer, torch.Tensor, torch.Tensor, torch.Tensor], float]
#: ``pool_fn(x (B, F * 8, s, s), n_fields F) -> (B, F, s, s)``: the heightmap encoder's group pooling.
PoolFn = Callable[[torch.Tensor, int], torch.Tensor]


def supervised_step(model: nn.Module, optimizer: torch.optim.Optimizer, heightmaps: torch.Tensor,
                    in_hands: torch.Tensor, labels: torch.Tensor) -> float:
    """One supervised step of C(s) on a batch; returns the batch's loss *before* the step (float).

    heightmaps (B, 1, H, W) float32, metres; in_hands (B, 1, h, h) float32, metres; labels (B,)
    int64 abstract states in [0, n_classes). The step: ``model.train()`` (evaluation leaves the
    model in eval mode, where escnn's layers cache their filters and a second backward fails),
    logits (B, n_classes) ``= model(heightmaps, in_hands)``, the mean cross-entropy of the
    logits against the labels, gradients zeroed, backward, ``optimizer.step()``. The inputs are
    not modified. The default ``training_step`` of :func:`train_abstractor`.
    """
    model.train()
    loss = F.cross_entropy(model(heightmaps, in_hands), labels)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(loss.detach())


def _step_loss(value: object, step: int) -> float:
    """The float loss a ``training_step`` returned at ``step``, or a TypeError / ValueError naming it."""
    if isinstance(value, torch.Tensor) and value.numel() == 1:
        value = float(value.detach())
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
        raise TypeError(f"training_step must return the batch loss as a float; at step {step} it returned "
                        f"{type(value).__name__}: end it with `return float(loss.detach())`")
    if not math.isfinite(float(value)):
        raise ValueError(f"training_step returned the loss {value!r} at step {step}: the training diverged "
                         "(check the learning rate and that the loss is the cross-entropy of the logits)")
    return float(value)


def _batch(data: dict, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Batch ``idx`` of ``data`` as float32 heightmaps / in-hand images (metres) and int64 labels."""
    return (torch.from_numpy(data["heightmaps"][idx].astype(np.float32)),
            torch.from_numpy(data["in_hands"][idx].astype(np.float32)),
            torch.from_numpy(data["labels"][idx]))


def train_abstractor(task: str, preset: str = "cpu", invariant: bool = True, samples_per_class: int | None = None,
                     steps: int = 12000, batch_size: int = 32, lr: float = 1e-3, val_fraction: float = 0.1,
                     seed: int = 0, out: str | os.PathLike | None = None, progress: bool = True,
                     data: Dataset | None = None, test_data: Dataset | int | None = None,
                     widths: dict | None = None, eval_every: int | None = None,
                     cache_dir: str | os.PathLike | None = None, near_miss: int = 0, perturbed: int = 0,
                     training_step: TrainingStep | None = None, visited: str | os.PathLike | list | None = None,
                     wrong_stacks: int = 0, pool_fn: PoolFn | None = None,
                     wrong_picks: int = 0) -> tuple[StateAbstractor, dict]:
    """Train C(s) for ``task``; returns ``(abstractor, report)``, the abstractor at its best
    validation loss, in eval mode.

    Data: ``data`` (a dict or .npz path of class samples) or, when None, ``samples_per_class``
    expert episodes (None: the paper's, :data:`PAPER_SAMPLES_PER_CLASS`) generated at the
    preset's image sizes with ``seed`` and cached under ``data/abstractor/``. ``val_fraction`` of
    the episodes is held back for validation. ``test_data`` (dict, path, or an int n: n fresh
    episodes with seed + :data:`HELD_OUT_SEED_OFFSET`) is a held-out test set scored at the end.

    ``near_miss`` (default 0: the paper's expert states only): add the near-miss scenes of
    ``near_miss`` more expert episodes (:func:`leo_tutorial.abstractor.scenes.near_miss_scenes`, seed
    + 2 x HELD_OUT_SEED_OFFSET, labelled by the task's success checks), split by episode with
    the rest; with a held-out ``test_data`` of n episodes, n near-miss episodes of another seed
    are scored too (``report["test_near_miss"]``). **Not in the paper**: its classifier sees
    expert states only; these scenes teach the task's tolerance (``results/hb4/README.md``).
    ``perturbed`` (default 0): likewise, the scenes :func:`leo_tutorial.abstractor.scenes.perturbed_scenes`
    makes from that many more expert episodes (random picks and places, the wild states of an
    exploring agent), labelled by the task's checks; also not in the paper.
    ``visited`` (default None): paths of ``leo visited`` files (npz of the states a
    trained agent's greedy episodes visited, each with the env's true abstract state) added to
    the training data, split by episode with the rest: the abstractor learns the scenes its
    own agent runs into (a DAgger-style round for C(s)). Also not in the paper; the labels come
    from the simulator's task checks, which a real robot would not have.
    ``wrong_stacks`` (default 0): add the scenes :func:`leo_tutorial.abstractor.scenes.wrong_stack_scenes`
    makes from that many more expert episodes (seed + 5 x HELD_OUT_SEED_OFFSET): objects stacked
    in relations the expert never builds, labelled "nothing built" from the expert's own first
    scene, by construction. Not in the paper either, but it needs no task check: the abstractor
    stays one trained from expert observations.
    ``wrong_picks`` (default 0): likewise the scenes :func:`leo_tutorial.abstractor.scenes.wrong_pick_scenes`
    makes from that many more expert episodes (seed + 6 x HELD_OUT_SEED_OFFSET): the hand holding
    an object the expert would not pick at that stage (HB2: the roof first), labelled "nothing
    built" by construction. Not in the paper; no task check either.

    Training: Adam(lr), ``steps`` batches of ``batch_size`` drawn by shuffled epochs, each one
    ``training_step(model, optimizer, heightmaps, in_hands, labels) -> float loss`` (default
    :func:`supervised_step`, the cross-entropy step; notebook 04 passes the student's own).
    ``pool_fn`` (default None: the library's ``group_pool``): the heightmap encoder's group
    pooling, ``(x (B, F * 8, s, s), n_fields F) -> (B, F, s, s)``, notebook 04 passes the
    student's own; it stays on the returned model and is not saved (a loaded abstractor pools
    with the library's). Validation every ``eval_every`` steps (default steps // 40, at least
    25); the best weights by validation loss are kept and, with ``out``, written atomically each
    time they improve. ``report`` (JSON-able): task, preset, invariant, steps, best_step, seconds,
    train/val sizes, val (and test) accuracy, per-class accuracy and confusion, checkpoint.

    The two halves are public: :func:`~leo_tutorial.abstractor.data.prepare_training_data` (the
    data) and :func:`fit_abstractor` (the training); this is the one after the other.
    """
    from leo_tutorial.env import get_task
    from leo_tutorial.networks import get_preset

    get_task(task)  # an unknown task, then an unknown preset, is named before any other argument
    get_preset(preset)
    training_step = _check_training_args(steps, batch_size, lr, pool_fn, training_step)
    prepared = prepare_training_data(task, preset, samples_per_class, val_fraction, seed, data, test_data, near_miss,
                                     perturbed, wrong_stacks, visited, cache_dir, progress, wrong_picks)
    return fit_abstractor(prepared, invariant, steps, batch_size, lr, seed, out, progress, widths, eval_every,
                          training_step, pool_fn)


def _check_training_args(steps: int, batch_size: int, lr: float, pool_fn: PoolFn | None,
                         training_step: TrainingStep | None) -> TrainingStep:
    """The training step to use (``supervised_step`` for None); ValueError / TypeError on a bad argument."""
    for name, value in (("steps", steps), ("batch_size", batch_size)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name}={value!r}: use a positive int")
    if not lr > 0:
        raise ValueError(f"lr={lr!r}: use a positive learning rate, e.g. 1e-3")
    if pool_fn is not None and not callable(pool_fn):
        raise TypeError(f"pool_fn={pool_fn!r}: pass a function (x, n_fields) -> pooled tensor, or None for "
                        "the library's group_pool")
    if training_step is None:
        return supervised_step
    if not callable(training_step):
        raise TypeError(f"training_step={training_step!r}: pass a function (model, optimizer, heightmaps, "
                        "in_hands, labels) -> float loss, or None for supervised_step")
    return training_step


def fit_abstractor(data: TrainingData, invariant: bool = True, steps: int = 12000, batch_size: int = 32,
                   lr: float = 1e-3, seed: int = 0, out: str | os.PathLike | None = None, progress: bool = True,
                   widths: dict | None = None, eval_every: int | None = None,
                   training_step: TrainingStep | None = None,
                   pool_fn: PoolFn | None = None) -> tuple[StateAbstractor, dict]:
    """Train a fresh abstractor (seeded ``seed``) on prepared ``data``; returns ``(abstractor, report)``
    as :func:`train_abstractor` does, the abstractor at its best validation loss, in eval mode.

    The arguments are :func:`train_abstractor`'s; the network has ``data.preset``'s image sizes
    (ValueError when the samples have others) and ``widths``. With ``out``, the best weights
    are written there each time they improve and once more at the end, with the test accuracy.
    """
    training_step = _check_training_args(steps, batch_size, lr, pool_fn, training_step)
    t0 = time.perf_counter()
    model = build_abstractor(data.task, data.preset, invariant, widths, seed)
    model.heightmap_encoder.pool_fn = pool_fn
    hm_px, ih_px = data.train["heightmaps"].shape[-1], data.train["in_hands"].shape[-1]
    if hm_px != model.heightmap_size or ih_px != model.in_hand_size:
        raise ValueError(f"data has {hm_px} px heightmaps / {ih_px} px in-hand images but preset {data.preset!r} "
                         f"needs {model.heightmap_size} / {model.in_hand_size}")
    meta = {"task": data.task, "preset": data.preset, "near_miss_episodes": data.near_miss_episodes,
            "perturbed_episodes": data.perturbed_episodes, "visited_states": data.visited_states,
            "visited_files": data.visited_files, "wrong_stack_episodes": data.wrong_stack_episodes,
            "wrong_pick_episodes": data.wrong_pick_episodes}
    best, history, train_s = _train_loop(model, data, steps, batch_size, lr, seed, eval_every, training_step,
                                         out, meta, progress)
    model.train()
    model.load_state_dict(best["state"])
    model.eval()
    val_eval = evaluate(model, data.val)
    report = {"task": data.task, "preset": data.preset, "invariant": bool(invariant), "steps": steps,
              "batch_size": batch_size, "lr": lr, "seed": seed, "best_step": best["step"],
              "n_train": int(len(data.train["labels"])), "n_val": int(len(data.val["labels"])),
              "train_episodes": int(len(np.unique(data.train["episode"]))),
              "widths": {k: list(v) for k, v in model.widths.items()},
              "data_seconds": round(data.seconds, 1), "train_seconds": round(train_s, 1),
              "val": val_eval, "history": history}
    report.update(_test_scores(model, data))
    report["near_miss_episodes"], report["perturbed_episodes"] = data.near_miss_episodes, data.perturbed_episodes
    report["wrong_stack_episodes"] = data.wrong_stack_episodes
    report["wrong_pick_episodes"] = data.wrong_pick_episodes
    report["visited_states"], report["visited_files"] = data.visited_states, data.visited_files
    report["seconds"] = round(data.seconds + time.perf_counter() - t0, 1)
    if out is not None:
        extra = {"test_accuracy": report["test"]["accuracy"]} if "test" in report else {}
        save_abstractor(model, out, **meta, best_step=best["step"], val_loss=val_eval["loss"],
                        val_accuracy=val_eval["accuracy"], **extra)
        report["checkpoint"] = str(out)
    model.meta = {**model.metadata(), **meta, "best_step": best["step"], "val_accuracy": val_eval["accuracy"]}
    return model, report


def _train_loop(model: StateAbstractor, data: TrainingData, steps: int, batch_size: int, lr: float, seed: int,
                eval_every: int | None, training_step: TrainingStep, out: str | os.PathLike | None, meta: dict,
                progress: bool) -> tuple[dict, list[dict], float]:
    """Adam(lr) over ``steps`` batches drawn by shuffled epochs (numpy seed ``seed``), validation
    every ``eval_every`` steps (None: steps // 40, at least 25) and at the last step. Returns
    ``(best, history, seconds)``: best = {loss, step, accuracy, state (a train-mode state_dict)}
    at the lowest validation loss, history one dict per validation. With ``out``, each new best
    is saved there with ``meta``."""
    from tqdm.auto import tqdm

    train, val = data.train, data.val
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    rng = np.random.default_rng(seed)
    eval_every = eval_every or max(25, steps // 40)
    best = {"loss": math.inf, "step": 0, "state": None}
    history = []
    order, pos = rng.permutation(len(train["labels"])), 0
    t_train = time.perf_counter()
    bar = tqdm(range(1, steps + 1), desc=f"C(s) {data.task} {'inv' if model.invariant else 'cnn'}",
               disable=not progress)
    for step in bar:
        if pos + batch_size > len(order):
            order, pos = rng.permutation(len(train["labels"])), 0
        idx = order[pos:pos + batch_size]
        pos += batch_size
        hm, ih, y = _batch(train, idx)
        loss = _step_loss(training_step(model, opt, hm, ih, y), step)
        if step % eval_every == 0 or step == steps:
            v = evaluate(model, val)
            history.append({"step": step, "train_loss": loss, "val_loss": v["loss"], "val_accuracy": v["accuracy"]})
            if v["loss"] < best["loss"]:
                best = {"loss": v["loss"], "step": step, "accuracy": v["accuracy"], "state": train_mode_state(model)}
                if out is not None:
                    save_abstractor(model, out, **meta, best_step=step, val_loss=v["loss"], val_accuracy=v["accuracy"])
            bar.set_postfix(val_loss=f"{v['loss']:.3f}", val_acc=f"{v['accuracy']:.3f}")
    return best, history, time.perf_counter() - t_train


def _test_scores(model: StateAbstractor, data: TrainingData) -> dict:
    """The report's held-out scores: ``test`` and ``test_with_outliers`` (accuracy and per-class
    with the outlier rule) on the held-out expert set, ``test_near_miss``; only those there are."""
    scores = {}
    if data.test is not None:
        scores["test"] = evaluate(model, data.test)
        scores["test_with_outliers"] = {
            k: evaluate(model, data.test, OUTLIER_THRESHOLD)[k] for k in ("accuracy", "per_class")}
    if data.test_near_miss is not None:
        scores["test_near_miss"] = evaluate(model, data.test_near_miss)
    return scores
