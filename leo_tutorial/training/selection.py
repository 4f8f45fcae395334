"""``leo select RUN_DIR``: choose a run's checkpoint on validation episodes, then test it.

The in-training curve (a few episodes every 500 updates) moves by about 0.1 between points, and
a run's last checkpoint is not always its best, so reading the test episodes at every checkpoint
and reporting the highest would overstate the result (the best of several noisy numbers). This
keeps the two apart, as early stopping does:

1. every weights-only snapshot of the run (``snapshots/step_<N>.pt``, ``leo train
   --snapshot-every``) from update ``start`` on plays ``val_episodes`` greedy episodes on the
   *validation* seeds 4,000,000 + i (neither the training, the eval nor the test seeds);
2. the snapshot with the highest validation success (the later one on a tie) and the run's last
   snapshot each play ``test_episodes`` on the *test* seeds 2,000,000 + i (``leo eval``'s default).

Both test numbers go into the record (``selected`` and ``last``), with every validation number.
It was once the script ``results/hb4/select_and_test.py``; its records (``results/hb4/select_*.json``) have the
same fields.
"""
from __future__ import annotations

import re
import time
from collections.abc import Callable
from pathlib import Path

VALIDATION_SEED, TEST_SEED = 4_000_000, 2_000_000


def snapshots_of(run_dir: str | Path) -> dict[int, Path]:
    """``{update: snapshots/step_<N>.pt}`` of a run directory."""
    return {int(re.findall(r"\d+", p.stem)[0]): p for p in sorted(Path(run_dir, "snapshots").glob("step_*.pt"))}


def play(checkpoint: str | Path, episodes: int, seed: int, abstractor_path: str | None = None, n_envs: int = 5) -> dict:
    """``evaluate``'s record of ``episodes`` greedy episodes of a checkpoint (a run directory, a
    checkpoint folder or a snapshot) from env seed ``seed`` on ``n_envs`` envs (plus ``seconds``),
    acting with ``abstractor_path`` instead of the run's own when given."""
    from leo_tutorial.training.evaluate import evaluate
    from leo_tutorial.training.checkpoints import load_agent

    agent, config = load_agent(checkpoint, abstractor_path)
    config.network_preset().apply_threads()
    started = time.perf_counter()
    result = evaluate(agent, config.task, episodes, seed, n_envs=n_envs, max_steps=config.max_steps)
    result["seconds"] = round(time.perf_counter() - started, 1)
    return result


def select_and_test(run_dir: str | Path, start: int = 0, val_episodes: int = 50, test_episodes: int = 100,
                    abstractor_path: str | None = None, log: Callable[[str], None] | None = print) -> dict:
    """The record of the module docstring's protocol for the run in ``run_dir``."""
    for name, value in (("start", start), ("val_episodes", val_episodes), ("test_episodes", test_episodes)):
        if isinstance(value, bool) or not isinstance(value, int) or value < (0 if name == "start" else 1):
            raise ValueError(f"{name}={value!r} must be a{' non-negative' if name == 'start' else ' positive'} int")
    if not Path(run_dir).is_dir():
        raise FileNotFoundError(f"{run_dir} does not exist: give a run directory trained with --snapshot-every N")
    steps = snapshots_of(run_dir)
    candidates = {s: p for s, p in steps.items() if s >= start}
    if not candidates:
        raise ValueError(f"{run_dir}: no snapshots at or after update {start} (found {sorted(steps)}); "
                         "train with --snapshot-every N, or lower --from")
    _check_readable([steps[s] for s in sorted({*candidates, max(steps)})])
    validation = {}
    for step, path in sorted(candidates.items()):
        validation[step] = play(path, val_episodes, VALIDATION_SEED, abstractor_path)
        log(f"update {step}: validation success {validation[step]['success_rate']:.2f} "
            f"({validation[step]['seconds']} s)")
    chosen = max(validation, key=lambda s: (validation[s]["success_rate"], s))
    last = max(steps)
    tests = {step: play(steps[step], test_episodes, TEST_SEED, abstractor_path) for step in sorted({chosen, last})}
    for step, result in tests.items():
        log(f"update {step}: test success {result['success_rate']:.2f} over {test_episodes} episodes, "
            f"abstractor agreement {result['abstractor_agreement']:.3f}")
    return {"run": str(run_dir), "abstractor_path": abstractor_path, "validation_seed": VALIDATION_SEED,
            "test_seed": TEST_SEED, "validation_episodes": val_episodes, "test_episodes": test_episodes,
            "validation": {str(s): {"success_rate": r["success_rate"], "abstractor_agreement": r["abstractor_agreement"]}
                           for s, r in validation.items()},
            "selected": {"step": chosen, **tests[chosen]}, "last": {"step": last, **tests[last]}}


def _check_readable(snapshots: list[Path]) -> None:
    """Refuse, before any episode is played, a selection one of whose snapshots is truncated or
    corrupted: :class:`~leo_tutorial.training.checkpoints.CheckpointError` naming the file."""
    from leo_tutorial.training.checkpoints import CheckpointError, verify_file

    for path in snapshots:
        try:
            verify_file(path)
        except CheckpointError as exc:
            raise CheckpointError(f"{exc}; move it out of {path.parent} to select among the other snapshots") from None
