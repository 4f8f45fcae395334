"""Score the committed abstractors on a held-out set generated with today's simulator.

The training sets (and the held-out sets inside each run's JSON) were generated before a
physics change (solver iterations / closing steps, commit 482c505); this regenerates 200
held-out episodes per task (seed 10000) in a separate cache and scores every
results/abstractors/<TASK>_cpu_invariant.pt on them. Run: python studies/abstractors/eval_fresh.py
"""
import json
import sys
import time
from pathlib import Path

import torch

from leo_tutorial import abstractor as ab

ROOT = Path(__file__).resolve().parents[2]
CACHE = ROOT / "data" / "abstractor" / "fresh_physics"
torch.set_num_threads(1)
tasks = sys.argv[1:] or ["BS", "HB1", "HB2", "HB3", "HB4"]
out = {}
for task in tasks:
    t0 = time.perf_counter()
    data = ab.class_dataset(task, 200, seed=ab.HELD_OUT_SEED_OFFSET, heightmap_size=64, in_hand_size=12,
                            cache_dir=CACHE, progress=False)
    ckpt = ROOT / "results" / "abstractors" / f"{task}_cpu_invariant.pt"
    if not ckpt.exists():
        print(task, "no checkpoint yet", flush=True)
        continue
    model = ab.load_abstractor(ckpt, task=task, preset="cpu")
    r = ab.evaluate(model, data)
    r_out = ab.evaluate(model, data, ab.OUTLIER_THRESHOLD)
    out[task] = {"accuracy": r["accuracy"], "per_class": r["per_class"], "n": r["n"],
                 "with_outliers_accuracy": r_out["accuracy"], "confusion": r["confusion"],
                 "seconds": round(time.perf_counter() - t0, 1)}
    print(task, json.dumps({k: out[task][k] for k in ("accuracy", "with_outliers_accuracy", "n")}), flush=True)
path = ROOT / "results" / "abstractors" / "fresh_physics_held_out.json"
old = json.loads(path.read_text()) if path.exists() else {}
path.write_text(json.dumps({**old, **out}, indent=2, sort_keys=True))
