"""Checks for notebook 09 (the full HB4 training run): the configs, the finished runs, the abstractor's agreement."""
from __future__ import annotations

import copy
import dataclasses
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from leo_tutorial.checks._core import check, compare_on_table, expect, fail, type_name, value_problem

if TYPE_CHECKING:
    from leo_tutorial.training.config import TrainConfig


# --------------------------------------------------------------------------- the course's run
#: The course's HB4 run, in this one place: the settings of notebook 09's parameter cell, full (False) and quick
#: (True, ``LEO_QUICK=1``). :func:`check_config` and the grader (``solutions/judges.py``, which imports these as
#: its ``HB4_RUN``, ``FREE_FIELDS`` and the run lengths of its ``AGENT_OPTIONS``) accept exactly these runs;
#: tests/test_grading_course.py checks that the notebook's cells make them. To change the run for a class
#: (e.g. ``UPDATES = 5_000``), change it here.
#: ``recipe``: the optimiser and missed-goal rule of the course's recorded HB4 runs (the notebook's RECIPE): the
#: preset's Adam and a terminal missed goal, where TrainConfig's defaults are the authors' protocol.
HB4_RECIPE = dict(weight_decay=None, grad_clamp=None, margin_average=None, leo_miss="terminal")
COURSE_RUN = {
    False: dict(task="HB4", agent="leo-sdqfd", demos=25, preset="cpu-film-wide", updates=25_000, eval_every=500,
                eval_episodes=20, epsilon=0.0, tiny={}, recipe=HB4_RECIPE),
    True: dict(task="HB4", agent="leo-sdqfd", demos=1, preset="cpu-film-wide", updates=4, eval_every=2,
               eval_episodes=1, epsilon=0.0, recipe=HB4_RECIPE,
               tiny=dict(heightmap_size=32, patch_size=8, in_hand_size=8, n_envs=2, max_steps=4, target_update=2)),
}
#: the run lengths the course accepts in full mode: the full run and the notebook's class option (UPDATES = 1_000)
RUN_LENGTHS = {"full": 25_000, "class": 1_000}
#: left to the student (or to what the sandbox sees): which seeds, where, how fast, which abstractor
FREE_FIELDS = ("seed", "out", "progress", "threads", "async_envs", "abstractor", "abstractor_path",
               "outlier_detector")


def course_config(seed: int, quick: bool, updates: int | None = None) -> dict:
    """The course's TrainConfig for ``seed`` in the mode ``quick``, as a dict (as notebook 09's make_config);
    ``updates``: another run length the course accepts (one of :data:`RUN_LENGTHS`, in full mode)."""
    import dataclasses

    from leo_tutorial.training.config import TrainConfig

    run = COURSE_RUN[bool(quick)]
    updates = run["updates"] if updates is None else updates
    config = TrainConfig(task=run["task"], agent=run["agent"], demos=run["demos"], seed=int(seed), preset=run["preset"],
                         updates=updates, eval_every=run["eval_every"], eval_episodes=run["eval_episodes"],
                         checkpoint_every=run["eval_every"], epsilon_start=run["epsilon"], epsilon_end=run["epsilon"],
                         epsilon_decay_updates=max(updates // 2, 1), **run["tiny"], **run["recipe"])
    return dataclasses.asdict(config)


def course_configs(seed: int, quick: bool) -> list[dict]:
    """Every run the course accepts in the mode ``quick``: the toy run in quick mode; in full mode the full run
    first, then the other lengths of :data:`RUN_LENGTHS` (the class option)."""
    if quick:
        return [course_config(seed, True)]
    full = COURSE_RUN[False]["updates"]
    return [course_config(seed, False, u) for u in [full, *sorted(set(RUN_LENGTHS.values()) - {full})]]


def config_difference(got: object, expected: dict, what: str, with_seed: bool = True) -> str | None:
    """None when the config fields ``got`` (a dict) are the course's run ``expected`` in every field but the free
    ones; else the differences in words (the run's length first)."""
    if not isinstance(got, dict):
        return f"{what} should be a TrainConfig, got {getattr(got, 'name', type(got).__name__)}"
    skip = set(FREE_FIELDS) - ({"seed"} if with_seed else set())
    first = ("updates", "eval_every", "eval_episodes", "demos")
    keys = [*first, *(k for k in expected if k not in first)]
    wrong = [f"{k}={got.get(k)!r} (the course's run: {expected[k]!r})" for k in keys
             if k not in skip and got.get(k) != expected[k]]
    more = f" and {len(wrong) - 4} more" if len(wrong) > 4 else ""
    return f"{what} is not the course's run: {', '.join(wrong[:4])}{more}" if wrong else None


def closest_difference(got: object, candidates: list[dict], what: str, with_seed: bool = True) -> str | None:
    """None when ``got`` is one of the accepted ``candidates``; else the differences from the closest (the first
    on a tie: the course's full run)."""
    whys = [config_difference(got, want, what, with_seed) for want in candidates]
    if any(why is None for why in whys):
        return None
    return min(whys, key=lambda why: why.count("(the course's run"))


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
    from leo_tutorial import quick

    for i, config in enumerate(configs):  # the course's run, in this grading mode, as the grader's judge asks
        why = closest_difference(dataclasses.asdict(config), course_configs(config.seed, quick.is_quick()),
                                 f"configs[{i}]", with_seed=False)
        expect(why is None, f"{why}. Keep the parameter cell's settings (the grader accepts the course's run"
                            f"{'' if quick.is_quick() else ' or its class option, UPDATES = 1_000'})")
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


# more label sets, checked but not counted in the praise: repeated (true, predicted) pairs (each must be
# counted, not just marked), NumPy arrays as inputs, a class that never occurs
AGREEMENT_MORE = [
    (([0, 0, 1, 1, 1], [0, 0, 1, 0, 1], 2), (0.8, [[2, 1], [0, 2]])),
    ((np.array([1, 1, 0, 1]), np.array([1, 0, 0, 1]), 3), (0.75, [[1, 1, 0], [0, 2, 0], [0, 0, 0]])),
]
# (predicted, true, n_classes) whose two label lists differ in length: "Raise a ValueError"
MISMATCHED = [([2], [2, 2, 0], 3), ([0, 1, 2], [0, 1], 3), (np.array([1, 0]), np.array([1, 0, 0, 1]), 2)]


def _agreement_why(agreement, expected: float, confusion: np.ndarray) -> str | None:
    """None when ``agreement`` is the Python float ``expected``; else what is wrong with it, in words."""
    why = value_problem(agreement, "float", "agreement (the fraction of states labelled right)")
    if why:
        return why
    if abs(agreement - expected) <= 1e-9:
        return None
    total, right, n_classes = int(confusion.sum()), int(np.trace(confusion)), confusion.shape[0]
    if abs(agreement - right) <= 1e-9:
        return f"agreement is the number of states labelled right ({right}); divide by the number of states ({total})"
    if abs(agreement - right / n_classes) <= 1e-9:
        return (f"agreement divides the number of states labelled right ({right}) by n_classes ({n_classes}); "
                f"divide by the number of states ({total})")
    if abs(agreement - (1.0 - expected)) <= 1e-9:
        return "agreement came out as the error rate: it is the fraction of states labelled right, not wrong"
    seen = confusion.sum(1) > 0
    if seen.any() and abs(agreement - float(np.mean(np.diag(confusion)[seen] / confusion.sum(1)[seen]))) <= 1e-9:
        return ("agreement is averaged over the classes: it is the fraction of all states labelled right "
                "(each state counts once), not the mean per class")
    return "agreement is wrong (the fraction of states whose predicted label equals the true one)"


def _agreement_compare(got, expected):
    if not isinstance(got, tuple) or len(got) != 2:
        return "should return a pair (agreement, confusion)"
    agreement, confusion = got
    try:
        confusion = np.asarray(confusion)
    except Exception:  # noqa: BLE001 - a confusion that is no array is a wrong answer
        return f"confusion should be an (n_classes, n_classes) integer array, got {type_name(got[1])}"
    want = np.asarray(expected[1])
    if confusion.shape != want.shape:
        return (f"confusion should have shape (n_classes, n_classes) = {want.shape}, got {confusion.shape}: use "
                "n_classes, also for classes that never occur")
    if np.array_equal(confusion, want.T) and not np.array_equal(confusion, want):
        return "confusion is transposed: rows are the true abstract states, columns the predicted ones"
    if np.array_equal(confusion, (want > 0).astype(want.dtype)) and not np.array_equal(confusion, want):
        return ("confusion counts each (true, predicted) pair at most once: `confusion[true, predicted] += 1` does "
                "not add up repeated pairs; use np.add.at(confusion, (true, predicted), 1) or a loop")
    if not np.array_equal(confusion, want):
        return "confusion counts are wrong"
    if confusion.dtype.kind not in "iu":
        return f"confusion should hold whole-number counts (an integer array), got dtype {confusion.dtype}"
    return _agreement_why(agreement, float(expected[0]), want)


def _refusal_why(raised: str | None, predicted, true) -> str | None:
    """None when labels of different lengths raised ValueError; else what happened instead, in words."""
    if raised == "ValueError":
        return None
    what = f"{len(predicted)} predicted labels and {len(true)} true ones"
    if raised is not None:
        return f"should raise ValueError for {what} (the lengths differ), it raised {raised}"
    return (f"should raise ValueError for {what}: the two label lists differ in length, but it returned a value "
            "(numpy broadcasts a single label, and zip stops at the shorter list: compare the lengths yourself)")


@check(points=2)
def check_abstractor_agreement(abstractor_agreement: Callable[..., tuple[float, np.ndarray]]) -> str:
    """abstractor_agreement(predicted, true, n_classes) -> (agreement, (n_classes, n_classes) confusion)."""
    n = compare_on_table(abstractor_agreement, AGREEMENT, compare=_agreement_compare)
    compare_on_table(abstractor_agreement, AGREEMENT_MORE, compare=_agreement_compare)
    for predicted, true, n_classes in MISMATCHED:
        try:
            abstractor_agreement(copy.deepcopy(predicted), copy.deepcopy(true), n_classes)
        except NotImplementedError:
            raise
        except Exception as exc:  # noqa: BLE001 - any error is reported by its type
            raised = type(exc).__name__
        else:
            raised = None
        why = _refusal_why(raised, predicted, true)
        if why:
            fail(f"abstractor_agreement({list(predicted)}, {list(true)}, {n_classes}) {why}")
    return f"{n} label sets right: agreement and the confusion of true (rows) against predicted (columns)"
