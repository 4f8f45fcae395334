"""The greedy trained agent building HB1 and HB4, one episode each, as PNG strips beside this file.

    nice -n 10 .venv/bin/python studies/pictures/make_strips.py          # both
    nice -n 10 .venv/bin/python studies/pictures/make_strips.py HB1      # one

Each strip is episode 0 of ``leo eval``'s test seeds (scene seed 2,000,000): the agent's greedy
actions, one panel per action (the heightmap before it, the action's pixel, the true abstract
state, the agent's own where it differs, its goal), drawn by ``leo_tutorial.pictures.agent_strip``.
``strips.json`` records what each episode did and how long it took (one torch thread).
"""
import json
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("agg")
import torch  # noqa: E402

from leo_tutorial import pictures  # noqa: E402

HERE = Path(__file__).resolve().parents[2] / "results" / "pictures"  # where the strips go
SEED = 2_000_000  # leo eval's first test scene
STRIPS = {
    "HB1": ("HB1_leo-sdqfd-5_greedy_strip.png", "shipped", "HB1_leo-sdqfd-5_cpu-film_step500"),
    "HB4": ("HB4_leo-sdqfd-25-committee_greedy_strip.png", "repo",
            "results/runs/hb4-leo-sdqfd-25-committee-s0-filmwide/run/checkpoints/step_00001000"),
}


def make_strip(task: str) -> dict:
    png, kind, source = STRIPS[task]
    started = time.perf_counter()
    agent, config = (pictures.load_shipped_agent if kind == "shipped" else pictures.load_repo_agent)(source)
    loaded = time.perf_counter()
    fig = pictures.agent_strip(agent, task, seed=SEED, max_steps=config.max_steps)
    drawn = time.perf_counter()
    fig.savefig(HERE / png, dpi=72)
    result = fig.episode["result"]
    return {"png": png, "checkpoint": source, "scene_seed": SEED, "success": bool(result["success_rate"]),
            "actions": len(fig.episode["steps"]), "load_s": round(loaded - started, 1),
            "episode_and_strip_s": round(drawn - loaded, 1)}


if __name__ == "__main__":
    torch.set_num_threads(1)
    record_path = HERE / "strips.json"
    record = json.loads(record_path.read_text()) if record_path.exists() else {}
    for task in sys.argv[1:] or list(STRIPS):
        record[task] = make_strip(task)
        print(task, record[task], flush=True)
    record_path.write_text(json.dumps(record, indent=2) + "\n")
