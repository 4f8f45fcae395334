"""``leo demo``: expert episodes for a task and a picture of the structure being built."""
from __future__ import annotations

import time
from pathlib import Path

from leo_tutorial import planner, plots


def run_demo(task: str = "HB1", episodes: int = 3, out="out/demo", seed: int = 0) -> dict:
    """Generate ``episodes`` expert episodes of ``task``, save them and a strip per episode."""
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
    return {"task": task, "episodes": episodes, "seconds": round(seconds, 2), "dataset": str(data),
            "pictures": pictures}
