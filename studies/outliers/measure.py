"""HB4 abstractor off the expert's path: agreement on perturbed scenes, with and without the
Mahalanobis outlier detector (leo_tutorial.abstractor.detector).

    .venv/bin/python studies/outliers/measure.py --task HB4 --out results/outliers/HB4.json \
        --detector-out results/abstractors/HB4_cpu_invariant_ood.npz

Fit: penultimate features of 150 expert episodes (seed 1000); calibrate: 100 other expert
episodes (seed 2000), quantile 0.99; test: 100 held-out expert episodes (seed 3000) and
perturbed scenes from 200 expert episodes (seed 4000, 3 random actions each).
"""
import argparse
import json
from pathlib import Path

import numpy as np
import torch

from leo_tutorial import planner
from leo_tutorial.abstractor import load_abstractor
from leo_tutorial.abstractor.detector import MahalanobisDetector, agreement_report, penultimate_features, save_detector
from leo_tutorial.abstractor.scenes import perturbed_scenes
from leo_tutorial.atomic import atomic_write_text

parser = argparse.ArgumentParser()
parser.add_argument("--task", default="HB4")
parser.add_argument("--abstractor", default=None)
parser.add_argument("--quantile", type=float, default=0.99)
parser.add_argument("--out", default=None)
parser.add_argument("--detector-out", default=None, help="save the fitted detector here (.npz)")
args = parser.parse_args()
torch.set_num_threads(1)
path = args.abstractor or f"results/abstractors/{args.task}_cpu_invariant.pt"
model = load_abstractor(path, task=args.task)


def expert_states(episodes, seed):
    data = planner.class_samples(planner.generate(args.task, episodes, seed=seed, progress=False, heightmap_size=64,
                                                  in_hand_size=12), episodes)
    return data["heightmaps"].astype(np.float32), data["in_hands"].astype(np.float32), data["labels"]


fit_h, fit_i, fit_y = expert_states(150, 1000)
cal_h, cal_i, cal_y = expert_states(100, 2000)
test_h, test_i, test_y = expert_states(100, 3000)
off = perturbed_scenes(args.task, 200, seed=4000)

detector = MahalanobisDetector().fit(penultimate_features(model, fit_h, fit_i), fit_y, model.n_classes)
threshold = detector.calibrate(penultimate_features(model, cal_h, cal_i), args.quantile)
result = {"task": args.task, "abstractor": path, "quantile": args.quantile, "threshold": threshold,
          "softmax_flag": "max probability < 0.5"}
if args.detector_out:
    save_detector(detector, args.detector_out, task=args.task, abstractor=path, quantile=args.quantile,
                  fit="150 expert episodes, seed 1000", calibration="100 expert episodes, seed 2000")
    result["detector"] = args.detector_out
for name, (h, i, y) in {"expert_heldout": (test_h, test_i, test_y),
                        "perturbed": (off["heightmaps"], off["in_hands"], off["true_states"])}.items():
    argmax = model.predict(h, i, outlier_threshold=None)
    softmax = model.predict(h, i)  # the first course remedy: max softmax < 0.5 -> class 2N - 2
    low_confidence = model.predict_proba(h, i).max(axis=1) < 0.5
    flagged = detector.is_outlier(penultimate_features(model, h, i))
    result[name] = {"argmax": agreement_report(argmax, y),
                    "softmax_threshold_0.5": agreement_report(softmax, y, low_confidence, model.outlier_class),
                    "mahalanobis": agreement_report(argmax, y, flagged, model.outlier_class)}
    if name == "perturbed":
        result[name]["true_state_counts"] = {int(k): int(v) for k, v in zip(*np.unique(y, return_counts=True))}
text = json.dumps(result, indent=2)
print(text)
if args.out:
    atomic_write_text(Path(args.out), text + "\n")
