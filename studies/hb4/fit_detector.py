"""An outlier detector for the near-miss abstractor, fitted on what that abstractor was trained
on: expert states plus near-miss scenes. Then near misses count as known, and a scene unlike
both (a cube stacked on a brick lying on the ground) is flagged. It is scored on the saved
visited states.

    .venv/bin/python studies/hb4/fit_detector.py --abstractor results/abstractors/HB4_cpu_invariant_nearmiss.pt \
        --out results/abstractors/HB4_cpu_invariant_nearmiss_ood.npz --report results/hb4/detector_nearmiss.json

Fit: expert states of 300 episodes (the abstractor's own training set, seed 0) and near misses
of 300 (seed 20,000, also in its training set). Calibrate (quantile 0.99): 200 held-out expert
episodes (seed 10,000) and near misses of 200 (seed 30,000).
"""
import argparse
import glob
import json

import numpy as np
import torch


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--abstractor", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--report", required=True)
    p.add_argument("--quantile", type=float, default=0.99)
    p.add_argument("--near-miss", type=int, default=1, help="1: fit and calibrate on near misses too (default)")
    p.add_argument("--perturbed", type=int, default=0,
                   help="1: also perturbed scenes (fit: 300 episodes, seed 40,000, in the offpath abstractor's "
                        "training set; calibrate: 200, seed 50,000)")
    args = p.parse_args()
    torch.set_num_threads(1)
    from leo_tutorial.abstractor import class_dataset, load_abstractor
    from leo_tutorial.abstractor.detector import (MahalanobisDetector, penultimate_features, predict_with_detector,
                                                  save_detector)
    from leo_tutorial.abstractor.scenes import near_miss_scenes, perturbed_scenes

    model = load_abstractor(args.abstractor)

    def scenes(expert_n, expert_seed, near_n, near_seed, wild_seed):
        parts = [class_dataset("HB4", expert_n, seed=expert_seed, progress=False)]
        if args.near_miss:
            parts.append(near_miss_scenes("HB4", near_n, seed=near_seed))
        if args.perturbed:
            wild = perturbed_scenes("HB4", near_n, seed=wild_seed)
            parts.append(dict(wild, labels=wild["true_states"]))
        cat = lambda k: np.concatenate([part[k].astype(np.float32) for part in parts])  # noqa: E731
        return cat("heightmaps"), cat("in_hands"), np.concatenate([part["labels"] for part in parts])

    fh, fi, fy = scenes(300, 0, 300, 20_000, 40_000)
    ch, ci, _ = scenes(200, 10_000, 200, 30_000, 50_000)
    detector = MahalanobisDetector().fit(penultimate_features(model, fh, fi), fy, model.n_classes)
    threshold = detector.calibrate(penultimate_features(model, ch, ci), args.quantile)
    save_detector(detector, args.out, task="HB4", abstractor=args.abstractor, quantile=args.quantile,
                  fit=f"expert states of 300 episodes (seed 0), near misses {args.near_miss} (300, seed 20000), "
                      f"perturbed {args.perturbed} (300, seed 40000)",
                  calibration=f"200 expert episodes (seed 10000), near misses {args.near_miss} (200, seed 30000), "
                              f"perturbed {args.perturbed} (200, seed 50000)")
    report = {"abstractor": args.abstractor, "detector": args.out, "quantile": args.quantile,
              "near_miss": args.near_miss, "perturbed": args.perturbed,
              "threshold": threshold, "fit_scenes": int(len(fy)), "visited": []}
    for path in sorted(glob.glob("results/hb4/visited_*.npz")):
        with np.load(path) as f:
            d = {k: f[k] for k in f.files}
        raw = model.predict(d["heightmaps"], d["in_hands"], outlier_threshold=None)
        with_detector = predict_with_detector(model, detector, d["heightmaps"], d["in_hands"])
        flagged = with_detector == model.outlier_class
        row = {"visited": path, "states": int(len(raw)),
               "agreement_argmax": round(float((raw == d["true_states"]).mean()), 4),
               "agreement_with_detector": round(float((with_detector == d["true_states"]).mean()), 4),
               "flagged": round(float(flagged.mean()), 4),
               "false_progress_argmax": round(float((raw < d["true_states"]).mean()), 4),
               "false_progress_with_detector": round(float((with_detector < d["true_states"]).mean()), 4)}
        report["visited"].append(row)
        print(json.dumps(row))
    with open(args.report, "w") as f:
        json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
