"""Score abstractors on saved visited states (``visited.py``'s npz): argmax agreement with the
env's true abstract state, with and without an outlier detector, and the confusion matrix.

    .venv/bin/python studies/hb4/score_abstractor.py results/hb4/visited_*.npz \
        --abstractor results/abstractors/HB4_cpu_invariant.pt results/abstractors/HB4_cpu_invariant_nearmiss.pt
"""
import argparse
import json

import numpy as np
import torch


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("visited", nargs="+")
    p.add_argument("--abstractor", nargs="+", required=True)
    p.add_argument("--detector", default=None, help="an outlier detector .npz fitted for the first abstractor")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    from leo_tutorial.abstractor import confusion_matrix, load_abstractor
    from leo_tutorial.abstractor.detector import load_detector, predict_with_detector

    results = []
    for path in args.visited:
        with np.load(path) as f:
            data = {k: f[k] for k in f.files}
        for i, apath in enumerate(args.abstractor):
            model = load_abstractor(apath)
            pred = model.predict(data["heightmaps"], data["in_hands"], outlier_threshold=None)
            conf = confusion_matrix(data["true_states"], pred, model.n_classes)
            row = {"visited": path, "abstractor": apath, "states": int(len(pred)),
                   "agreement_argmax": round(float((pred == data["true_states"]).mean()), 4),
                   "confusion_true_rows": conf.tolist()}
            if args.detector and i == 0:
                flagged = predict_with_detector(model, load_detector(args.detector), data["heightmaps"],
                                                data["in_hands"])
                row["agreement_with_detector"] = round(float((flagged == data["true_states"]).mean()), 4)
            results.append(row)
            print(json.dumps({k: v for k, v in row.items() if k != "confusion_true_rows"}))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
