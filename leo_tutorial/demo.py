"""``leo demo``: the main job of the course in a few minutes on a CPU.

1. Expert episodes of a task, saved, and a picture of the structure being built step by step.
2. A short, real training run of LEO-SDQfD on that task at the default preset (``cpu-film``), with the
   invariant state abstractor shipped in ``results/abstractors/`` (the true abstract state when
   that file is missing), evaluated greedily on held-out seeds.
3. The learning curve as a PNG, and the final evaluation success printed.
"""
from __future__ import annotations

import time
from pathlib import Path

from leo_tutorial import planner, plots

ROOT = Path(__file__).resolve().parents[1]


def shipped_abstractor(task: str) -> Path | None:
    """The committed invariant abstractor checkpoint of ``task`` (cpu preset), if present."""
    path = ROOT / "results" / "abstractors" / f"{task.upper()}_cpu_invariant.pt"
    return path if path.exists() else None


def run_demo(task: str = "HB1", episodes: int = 3, out: str | Path = "out/demo", seed: int = 0, updates: int = 300,
             eval_every: int = 100, eval_episodes: int = 20, threads: int | None = None) -> dict:
    """Expert pictures, then ``updates`` LEO-SDQfD updates (0: skip training)."""
    if not isinstance(updates, int) or updates < 0:
        raise ValueError(f"updates={updates!r}: use an integer >= 0 (0 skips the training run)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    eps = planner.generate(task, episodes, seed=seed)
    seconds = time.perf_counter() - t0
    data = planner.save_episodes(eps, out / f"{task}_expert.npz", seed=seed)
    pictures = []
    for i, ep in enumerate(eps):
        fig = plots.episode_strip(ep, title=f"{task}: expert episode {i} (seed {seed})")
        path = out / f"{task}_episode{i}.png"
        fig.savefig(path, dpi=110)
        pictures.append(str(path))
    result = {"task": task, "episodes": episodes, "expert_seconds": round(seconds, 2), "dataset": str(data),
              "pictures": pictures}
    if updates == 0:
        return result

    from leo_tutorial.training import TrainConfig, curves_of, read_log, train

    abstractor = shipped_abstractor(task)
    run_dir = out / f"{task}_leo-sdqfd_s{seed}_{time.strftime('%Y%m%d-%H%M%S')}"
    config = TrainConfig(task=task, agent="leo-sdqfd", demos=5, seed=seed, updates=updates,  # the default preset
                         eval_every=eval_every, eval_episodes=eval_episodes, checkpoint_every=max(eval_every, 100),
                         abstractor="invariant" if abstractor else "true",
                         abstractor_path=str(abstractor) if abstractor else None, threads=threads,
                         out=str(run_dir))
    t0 = time.perf_counter()
    train(config)
    rows = read_log(run_dir)
    fig = plots.learning_curves(curves_of([run_dir]), title=f"{task}: LEO-SDQfD-5, {config.preset} preset, seed {seed}")
    curve = out / f"{task}_learning_curve.png"
    fig.savefig(curve, dpi=130)
    result.update(run_dir=str(run_dir), learning_curve=str(curve), updates=updates,
                  abstractor=config.abstractor, train_seconds=round(time.perf_counter() - t0, 1),
                  eval_success=[(r["step"], r["eval_success"]) for r in rows],
                  final_eval_success=rows[-1]["eval_success"])
    return result
