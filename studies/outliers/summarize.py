"""Print the table of results/outliers/README.md from the measure.py JSON files.

    .venv/bin/python studies/outliers/summarize.py
"""
import json
from pathlib import Path

HERE = Path(__file__).resolve().parents[2] / "results" / "outliers"  # the data this summarises
RULES = (("argmax", "argmax"), ("softmax_threshold_0.5", "softmax < 0.5"), ("mahalanobis", "Mahalanobis, q = 0.99"))
print("| task | test set | rule | scenes | agreement | flagged | agreement of unflagged | false progress |")
print("|---|---|---|---|---|---|---|---|")
for task in ("BS", "HB1", "HB2", "HB3", "HB4"):
    path = HERE / f"{task}.json"
    if not path.exists():
        continue
    result = json.loads(path.read_text())
    for split, split_name in (("expert_heldout", "expert, held out"), ("perturbed", "perturbed")):
        for key, rule in RULES:
            d = result[split][key]
            cells = [d["agreement"], d.get("flagged_rate"), d.get("agreement_unflagged"),
                     d.get("false_progress_rate", d["wrong_ahead_rate"])]
            text = ["" if c is None else f"{c:.3f}" for c in cells]
            if key.startswith("softmax") and "softmax_flag" not in result:
                text[1:3] = ["n/m", "n/m"]  # older files counted every 2N - 2 label as flagged: not measured
            print(f"| {task} | {split_name} | {rule} | {d['scenes']} | " + " | ".join(text) + " |")
