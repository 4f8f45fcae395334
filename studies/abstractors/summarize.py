"""Print a markdown table of the abstractor runs in results/abstractors/*.json."""
import json
from pathlib import Path

HERE = Path(__file__).resolve().parents[2] / "results" / "abstractors"  # the runs it summarises
fresh = json.loads((HERE / "fresh_physics_held_out.json").read_text()) if (HERE / "fresh_physics_held_out.json").exists() else {}
print("| run | samples/class (train+val) | steps | best step | train s | val acc | held-out acc | worst class | "
      "held-out, today's physics |")
print("|---|---|---|---|---|---|---|---|---|")
for path in sorted(HERE.glob("*.json")):
    if path.name == "fresh_physics_held_out.json":
        continue
    r = json.loads(path.read_text())
    n = (r["n_train"] + r["n_val"]) // len(r["val_per_class"])
    f = fresh.get(r["task"], {}) if path.name.endswith("_cpu_invariant.json") else {}
    fresh_txt = f"{f['accuracy']:.4f} (worst {min(f['per_class']):.3f})" if f else ""
    print(f"| {path.stem} | {n} | {r['steps']} | {r['best_step']} | {r['train_seconds']:.0f} | {r['val_accuracy']:.4f} | "
          f"{r['held_out_accuracy']:.4f} | {min(r['held_out_per_class']):.3f} | {fresh_txt} |")
