"""The abstractor's data: class samples of expert episodes, and the extra scene sets a course
run may add to them (near misses, perturbed scenes, wrong stacks, a trained agent's visited states).

* :func:`class_dataset`: ``samples_per_class`` expert episodes as class samples, cached under
  :data:`DATA_DIR`; :func:`load_dataset` validates a dict or .npz of them; :func:`split_by_episode`
  splits train / validation by expert episode.
* :func:`prepare_training_data`: everything :func:`~leo_tutorial.abstractor.train.train_abstractor`
  trains and scores on, as a :class:`TrainingData`: the expert set, the optional extra sets of
  :mod:`leo_tutorial.abstractor.scenes` and :func:`visited_scenes`, the split, the held-out sets.

Seeds: the expert set uses ``seed``, the held-out expert set ``seed +`` :data:`HELD_OUT_SEED_OFFSET`,
near misses ``seed + 2 x``, their held-out set ``seed + 3 x``, perturbed scenes ``seed + 4 x``,
wrong stacks ``seed + 5 x`` the offset.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from leo_tutorial.abstractor.scenes import near_miss_scenes, perturbed_scenes, wrong_pick_scenes, wrong_stack_scenes
from leo_tutorial.atomic import atomic_write
#: Samples per class of the LEO paper (each expert episode gives one sample of every class);
#: one table for the whole library, kept with the expert that makes the samples.
from leo_tutorial.planner import PAPER_SAMPLES_PER_CLASS

#: Where generated class datasets are cached (git-ignored).
DATA_DIR = Path("data") / "abstractor"

#: Seed offset of the held-out test set: never the seed of a training set.
HELD_OUT_SEED_OFFSET = 10_000

#: A class dataset: a dict of arrays (heightmaps, in_hands, labels, optional episode) or an .npz path.
Dataset = dict | str | os.PathLike


def dataset_path(task: str, samples_per_class: int, seed: int, heightmap_size: int, in_hand_size: int,
                 cache_dir: str | os.PathLike | None = None) -> Path:
    """Cache file of one class dataset: ``<cache_dir>/<TASK>_hm<H>_ih<h>_n<n>_seed<s>.npz``."""
    cache_dir = Path(cache_dir) if cache_dir is not None else DATA_DIR
    return cache_dir / f"{task.upper()}_hm{heightmap_size}_ih{in_hand_size}_n{samples_per_class}_seed{seed}.npz"


def class_dataset(task: str, samples_per_class: int, seed: int = 0, heightmap_size: int = 64, in_hand_size: int = 12,
                  cache_dir: str | os.PathLike | None = None, progress: bool = True, cache: bool = True) -> dict:
    """Class samples of ``task`` from ``samples_per_class`` expert episodes (cached as .npz).

    Returns dict heightmaps (M, 1, S, S) float16 m, in_hands (M, 1, h, h) float16 m, holding (M,),
    labels (M,), episode (M,) int (the expert episode each sample came from, for splits),
    M = samples_per_class * (2N - 1). The same arguments give the same data (in a fresh
    process: ``planner.generate`` is seeded). With ``cache``, a cached run of the same task,
    sizes and seed with more episodes is reused: its first n episodes are what a fresh run of
    n gives. The cache key holds no simulator version: delete ``data/abstractor/`` after the
    physics changes.
    """
    from leo_tutorial import planner
    from leo_tutorial.env import get_task

    n_classes = get_task(task).n_classes
    path = dataset_path(task, samples_per_class, seed, heightmap_size, in_hand_size, cache_dir)
    if cache and path.exists():
        with np.load(path) as f:
            return {k: f[k] for k in f.files}
    if cache:
        # ``planner.generate`` draws episodes one after another from one seeded generator, so
        # the first n episodes of a larger cached run with the same seed are this dataset.
        larger = _larger_cached(path, samples_per_class)
        if larger is not None:
            with np.load(larger) as f:
                keep = f["episode"] < samples_per_class
                return {k: f[k][keep] for k in f.files}
    episodes = planner.generate(task, samples_per_class, seed=seed, progress=progress,
                                heightmap_size=heightmap_size, in_hand_size=in_hand_size)
    data = planner.class_samples(episodes, samples_per_class)
    data["episode"] = np.repeat(np.arange(samples_per_class), n_classes)
    if cache:
        atomic_write(path, lambda tmp: np.savez_compressed(tmp, **data), ".tmp.npz")
    return data


def _larger_cached(path: Path, samples_per_class: int) -> Path | None:
    """The cached dataset of the same task, sizes and seed with the fewest episodes >= n, or None."""
    prefix, _, rest = path.name.partition(f"_n{samples_per_class}_")
    best = None
    for other in path.parent.glob(f"{prefix}_n*_{rest}"):
        try:
            n = int(other.name[len(prefix) + 2:].split("_", 1)[0])
        except ValueError:
            continue
        if n > samples_per_class and (best is None or n < best[0]):
            best = (n, other)
    return None if best is None else best[1]


def load_dataset(data: Dataset, n_classes: int) -> dict:
    """A class dataset from a dict or an .npz path (``planner.write_dataset``'s ``*_classes.npz``
    or :func:`class_dataset`'s cache), validated; adds ``episode`` when missing (samples come
    in blocks of n_classes per expert episode)."""
    if isinstance(data, (str, os.PathLike)):
        if not Path(data).exists():
            raise FileNotFoundError(f"dataset {str(data)!r} does not exist; write one with "
                                    "`leo expert --samples-per-class N` or abstractor.class_dataset")
        with np.load(data) as f:
            data = {k: f[k] for k in f.files}
    if not isinstance(data, dict):
        raise TypeError(f"data must be a dict or an .npz path; got {type(data).__name__}")
    missing = {"heightmaps", "in_hands", "labels"} - set(data)
    if missing:
        raise ValueError(f"dataset lacks {sorted(missing)}; it needs heightmaps, in_hands, labels")
    labels = np.asarray(data["labels"]).astype(np.int64)
    m = len(labels)
    if m == 0 or len(data["heightmaps"]) != m or len(data["in_hands"]) != m:
        raise ValueError(f"dataset arrays disagree: {len(data['heightmaps'])} heightmaps, "
                         f"{len(data['in_hands'])} in-hand images, {m} labels (need equal and > 0)")
    if labels.min() < 0 or labels.max() >= n_classes:
        raise ValueError(f"labels span {labels.min()}..{labels.max()}, outside 0..{n_classes - 1}: "
                         "is this dataset from another task?")
    if "episode" in data:
        episode = np.asarray(data["episode"]).astype(np.int64)
    elif m % n_classes == 0:
        episode = np.arange(m) // n_classes
    else:
        raise ValueError(f"dataset has {m} samples, not a multiple of {n_classes} classes, and no "
                         "'episode' array to split by")
    return {"heightmaps": np.asarray(data["heightmaps"]), "in_hands": np.asarray(data["in_hands"]),
            "labels": labels, "episode": episode}


def split_by_episode(data: dict, val_fraction: float, seed: int = 0) -> tuple[dict, dict]:
    """(train, val): a random ``val_fraction`` of the expert episodes (at least one) goes to
    validation, so no scene of a validation episode is seen in training."""
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction={val_fraction!r}: use a number in (0, 1), e.g. 0.1")
    episodes = np.unique(data["episode"])
    if len(episodes) < 2:
        raise ValueError("need at least 2 expert episodes to split train/validation by episode")
    rng = np.random.default_rng(seed)
    n_val = min(max(1, int(round(val_fraction * len(episodes)))), len(episodes) - 1)
    val_eps = rng.choice(episodes, n_val, replace=False)
    is_val = np.isin(data["episode"], val_eps)
    pick = lambda mask: {k: v[mask] for k, v in data.items()}  # noqa: E731
    return pick(~is_val), pick(is_val)


def visited_scenes(path: str | os.PathLike, heightmap_size: int, in_hand_size: int) -> dict:
    """The states of a ``visited.py`` npz as class samples: heightmaps (M, 1, S, S), in_hands
    (M, 1, h, h), labels (M,) = the env's true abstract state, episode (M,). Raises ValueError
    naming the file when a key is missing or the image sizes are not the preset's."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"visited={str(path)!r}: no such file; make it with `leo visited`")
    with np.load(path) as f:
        missing = {"heightmaps", "in_hands", "true_states", "episode"} - set(f.files)
        if missing:
            raise ValueError(f"visited={str(path)!r} lacks {sorted(missing)}: pass an npz written by "
                             "`leo visited`")
        out = {"heightmaps": f["heightmaps"], "in_hands": f["in_hands"], "labels": f["true_states"],
               "episode": f["episode"]}
    if out["heightmaps"].shape[-1] != heightmap_size or out["in_hands"].shape[-1] != in_hand_size:
        raise ValueError(f"visited={str(path)!r} has {out['heightmaps'].shape[-1]} px heightmaps / "
                         f"{out['in_hands'].shape[-1]} px in-hand images; this preset needs {heightmap_size} / "
                         f"{in_hand_size}")
    out["heightmaps"] = out["heightmaps"].reshape(len(out["labels"]), 1, heightmap_size, heightmap_size)
    out["in_hands"] = out["in_hands"].reshape(len(out["labels"]), 1, in_hand_size, in_hand_size)
    return out


def _with_scenes(data: dict, extra: dict) -> dict:
    """``data`` with ``extra``'s samples appended, their episodes numbered after data's."""
    extra = dict(extra, episode=extra["episode"] + int(data["episode"].max()) + 1)
    return {k: np.concatenate([data[k], extra[k].astype(data[k].dtype)]) for k in data}



@dataclass
class TrainingData:
    """What :func:`~leo_tutorial.abstractor.train.fit_abstractor` trains and scores on, made by
    :func:`prepare_training_data`. Sample dicts hold heightmaps (M, 1, S, S) and in_hands
    (M, 1, h, h) in metres (float16 or float32), labels (M,) int64 abstract states, episode (M,) int64."""

    task: str  #: the task's name, e.g. ``"HB2"``
    preset: str  #: the network preset whose image sizes S / h the scenes were made at
    train: dict  #: training samples (expert set plus the extra sets), whole episodes
    val: dict  #: validation samples: the other episodes
    test: Dataset | None = None  #: held-out expert set (dict or .npz path) scored at the end, or None
    test_near_miss: dict | None = None  #: held-out near-miss scenes scored at the end, or None
    near_miss_episodes: int = 0  #: expert episodes the near-miss training scenes came from
    perturbed_episodes: int = 0  #: expert episodes the perturbed training scenes came from
    wrong_stack_episodes: int = 0  #: expert episodes the wrong-stack training scenes came from
    visited_states: int = 0  #: states of ``leo visited`` files in the data
    visited_files: list[str] = field(default_factory=list)  #: those files
    seconds: float = 0.0  #: time it took to make (or load) all of this, s
    wrong_pick_episodes: int = 0  #: expert episodes the wrong-pick training scenes came from


def prepare_training_data(task: str, preset: str = "cpu", samples_per_class: int | None = None,
                          val_fraction: float = 0.1, seed: int = 0, data: Dataset | None = None,
                          test_data: Dataset | int | None = None, near_miss: int = 0, perturbed: int = 0,
                          wrong_stacks: int = 0, visited: str | os.PathLike | list | None = None,
                          cache_dir: str | os.PathLike | None = None, progress: bool = True,
                          wrong_picks: int = 0) -> TrainingData:
    """The data of one abstractor training run (the arguments are
    :func:`~leo_tutorial.abstractor.train.train_abstractor`'s).

    The expert set: ``data`` (a dict or .npz path of class samples) or, when None,
    ``samples_per_class`` expert episodes (None: :data:`PAPER_SAMPLES_PER_CLASS`) made at the
    preset's image sizes with ``seed`` by :func:`class_dataset` (cached under ``cache_dir``).
    Appended to it, in this order, each numbered as episodes after the data before it: the
    scenes of ``perturbed``, ``wrong_stacks``, ``wrong_picks`` and ``near_miss`` more expert episodes
    (:mod:`leo_tutorial.abstractor.scenes`) and the states of the ``visited`` files (a path or a
    list of paths, :func:`visited_scenes`). Then ``val_fraction`` of the episodes go to
    validation (:func:`split_by_episode` with ``seed``). ``test_data`` (dict, path, or an int n:
    n fresh expert episodes with seed + :data:`HELD_OUT_SEED_OFFSET`; with ``near_miss`` also n
    held-out near-miss episodes) is kept for scoring at the end.
    """
    from leo_tutorial.env import get_task
    from leo_tutorial.networks import get_preset

    spec, p = get_task(task), get_preset(preset)
    t0 = time.perf_counter()
    if data is None:
        n = samples_per_class if samples_per_class is not None else PAPER_SAMPLES_PER_CLASS[spec.name]
        data = class_dataset(spec.name, n, seed, p.heightmap_size, p.in_hand_size, cache_dir, progress)
    data = load_dataset(data, spec.n_classes)
    for name, value in (("near_miss", near_miss), ("perturbed", perturbed), ("wrong_stacks", wrong_stacks),
                        ("wrong_picks", wrong_picks)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{name}={value!r}: use an int >= 0 (expert episodes to make such scenes from)")
    sizes = dict(heightmap_size=p.heightmap_size, in_hand_size=p.in_hand_size, n_rotations=p.n_rotations,
                 progress=progress)
    data = _with_off_path_scenes(data, spec.name, spec.n_classes, seed, sizes, near_miss, perturbed, wrong_stacks,
                                 wrong_picks)
    test_near_miss = None
    held_out = isinstance(test_data, int) and not isinstance(test_data, bool)
    if near_miss and held_out and test_data > 0:
        test_near_miss = near_miss_scenes(spec.name, test_data, seed + 3 * HELD_OUT_SEED_OFFSET, **sizes)
    if held_out:
        test_data = class_dataset(spec.name, test_data, seed + HELD_OUT_SEED_OFFSET, p.heightmap_size,
                                  p.in_hand_size, cache_dir, progress)
    visited_files = [str(v) for v in ([visited] if isinstance(visited, (str, Path)) else (visited or []))]
    visited_states = 0
    for path in visited_files:
        scenes = visited_scenes(path, p.heightmap_size, p.in_hand_size)
        visited_states += len(scenes["labels"])
        data = _with_scenes(data, load_dataset(scenes, spec.n_classes))
    train, val = split_by_episode(data, val_fraction, seed)
    return TrainingData(spec.name, preset, train, val, test_data, test_near_miss, near_miss, perturbed, wrong_stacks,
                        visited_states, visited_files, time.perf_counter() - t0, wrong_picks)


def _with_off_path_scenes(data: dict, task: str, n_classes: int, seed: int, sizes: dict, near_miss: int,
                          perturbed: int, wrong_stacks: int, wrong_picks: int = 0) -> dict:
    """``data`` with the perturbed (seed + 4 x offset), wrong-stack (+ 5 x), wrong-pick (+ 6 x) and
    near-miss (+ 2 x) scenes of that many more expert episodes appended, in that order (0: none of
    that kind)."""
    if perturbed:
        wild = perturbed_scenes(task, perturbed, seed + 4 * HELD_OUT_SEED_OFFSET, **sizes)
        wild["labels"] = wild.pop("true_states")
        data = _with_scenes(data, load_dataset(wild, n_classes))
    if wrong_stacks:
        made = wrong_stack_scenes(task, wrong_stacks, seed + 5 * HELD_OUT_SEED_OFFSET, **sizes)
        data = _with_scenes(data, load_dataset({k: made[k] for k in ("heightmaps", "in_hands", "holding", "labels",
                                                                     "episode")}, n_classes))
    if wrong_picks:
        made = wrong_pick_scenes(task, wrong_picks, seed + 6 * HELD_OUT_SEED_OFFSET, **sizes)
        data = _with_scenes(data, load_dataset({k: made[k] for k in ("heightmaps", "in_hands", "holding", "labels",
                                                                     "episode")}, n_classes))
    if near_miss:
        data = _with_scenes(data, load_dataset(
            near_miss_scenes(task, near_miss, seed + 2 * HELD_OUT_SEED_OFFSET, **sizes), n_classes))
    return data
