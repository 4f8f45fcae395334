"""Issue #21: abstract-state sources for HB4 that use nothing but the expert's demonstrations,
compared on the states trained agents visited (true labels known) and on held-out expert states.

    .venv/bin/python studies/hb4_expert_only_sources.py \\
        --members results/abstractors/HB4_cpu_invariant.pt,results/abstractors/HB4_cpu_invariant_expert_s1.pt,... \\
        --visited results/hb4/visited_v2/*.npz --out results/hb4/expert_only_sources.json

Every member abstractor was trained on expert observations only (``leo abstractor train`` with
no ``--near-miss``, ``--perturbed`` or ``--visited``, whose labels come from the simulator's task
checks; ``--wrong-stacks`` is allowed: its scenes are labelled by construction from the expert's
first scene). The script refuses any other. Every threshold
is calibrated on a calibration set of expert states (200 fresh expert episodes, seed 50,000),
not on the visited states. The visited states only grade (``detector.label_report``: agreement,
false progress = a label closer to the goal than the truth, false reset = "nothing built" on a
scene that is something else). Expert agreement is on 200 other fresh expert episodes (seed 10,000);
the held-out wrong stacks (seed 70,000) show whether a source is fooled by the stacks an agent builds.

Sources (names as in the table):
* ``argmax``: the first member's most likely class (the paper's recipe); ``argmax (NAME)``: another
  member's alone.
* ``softmax 0.5``: the course rule, "nothing built" where no class has probability >= 0.5.
* ``mahalanobis``: the first member with its Mahalanobis detector (``--detector``, fitted and
  calibrated on expert states only).
* ``energy q``: the first member, "nothing built" where the free energy -logsumexp(logits) is
  above its q-quantile on the calibration set.
* ``committee K``: K members must agree (each with the softmax rule); a disagreement is
  "nothing built" (``agent.goals.CommitteeAbstractState``).
* ``committee K + energy q``: also "nothing built" where any member's energy is above its
  q-quantile.
"""
from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np
import torch

CALIBRATION_SEED = 50_000
WRONG_STACK_TEST_SEED = 70_000  # the training sets' wrong stacks use seed + 50,000
EXPERT_TEST_SEED = 10_000


def _expert_only(path: str) -> None:
    meta = torch.load(path, map_location="cpu", weights_only=False)["meta"]
    extra = {k: meta.get(k) for k in ("near_miss_episodes", "perturbed_episodes", "visited_states") if meta.get(k)}
    if extra:
        raise SystemExit(f"{path} was trained on more than expert states ({extra}); this study takes expert-only "
                         "abstractors (leo abstractor train without --near-miss / --perturbed / --visited)")


def _outputs(models, heightmaps, in_hands):
    """Per member: (softmax-rule labels (B,), argmax labels (B,), energy (B,))."""
    from leo_tutorial.abstractor import OUTLIER_THRESHOLD
    from leo_tutorial.abstractor.detector import energy_scores, hidden_and_logits

    out = []
    for model in models:
        _, logits = hidden_and_logits(model, heightmaps, in_hands)
        proba = torch.softmax(torch.from_numpy(logits).float(), dim=1).numpy()
        out.append((model.labels_from_proba(proba, OUTLIER_THRESHOLD), proba.argmax(axis=1),
                    energy_scores(logits)))
    return out


def sources(models, names, detector, thresholds, quantiles):
    """``{source name: f(scenes) -> labels}``; ``scenes`` holds one set's ``heightmaps``,
    ``in_hands`` and ``outs`` (every member's :func:`_outputs`, computed once per set);
    ``thresholds[q][i]`` is member i's energy threshold at quantile q."""
    from leo_tutorial.abstractor.detector import predict_with_detector

    outlier = models[0].outlier_class

    def committee(members, q=None):
        def label(scenes):
            outs = [scenes["outs"][i] for i in members]
            votes = np.stack([o[0] for o in outs])
            labels = np.where((votes == votes[0]).all(axis=0), votes[0], outlier)
            if q is not None:
                high = np.stack([o[2] > thresholds[q][i] for i, o in zip(members, outs)]).any(axis=0)
                labels = np.where(high, outlier, labels)
            return labels
        return label

    def single(rule, q=None, member=0):
        def label(scenes):
            soft, arg, energy = scenes["outs"][member]
            if rule == "argmax":
                return arg
            if rule == "softmax":
                return soft
            return np.where(energy > thresholds[q][member], outlier, arg)
        return label

    table = {"argmax": single("argmax"), "softmax 0.5": single("softmax")}
    for member in range(1, len(models)):
        table[f"argmax ({names[member]})"] = single("argmax", member=member)
    if detector is not None:
        table["mahalanobis"] = lambda scenes: predict_with_detector(models[0], detector, scenes["heightmaps"],
                                                                    scenes["in_hands"], outlier_threshold=0.0)
    for q in quantiles:
        table[f"energy {q}"] = single("energy", q)
    for size in range(2, len(models) + 1):
        for members in itertools.combinations(range(len(models)), size):
            if size < len(models) and 0 not in members:
                continue  # subsets always hold the paper's abstractor
            name = f"committee {size} ({'+'.join(names[i] for i in members)})"
            table[name] = committee(members)
            if size == len(models):
                for q in quantiles:
                    table[f"{name} + energy {q}"] = committee(members, q)
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--members", required=True, help="comma-separated expert-only abstractor checkpoints; "
                                                         "the first is the paper's recipe")
    parser.add_argument("--detector", default="results/abstractors/HB4_cpu_invariant_ood.npz",
                        help="Mahalanobis detector of the first member (expert-only); '' for none")
    parser.add_argument("--visited", nargs="+", required=True, help="visited.py npz files (true labels)")
    parser.add_argument("--quantiles", default="0.99,0.995", help="energy thresholds: quantiles of calibration energy")
    parser.add_argument("--wrong-stack-episodes", type=int, default=100,
                        help="held-out wrong stacks (scenes.wrong_stack_scenes, seed 70,000) to score too; 0: none")
    parser.add_argument("--out", required=True, help="JSON of every source on every set")
    args = parser.parse_args()
    torch.set_num_threads(1)
    from leo_tutorial.abstractor import class_dataset, load_abstractor
    from leo_tutorial.abstractor.detector import label_report, load_detector

    paths = args.members.split(",")
    for path in paths:
        _expert_only(path)
    models = [load_abstractor(p, task="HB4") for p in paths]
    names = [Path(p).stem.removeprefix("HB4_cpu_") for p in paths]  # invariant, invariant_wrongstacks, cnn_expert_s0
    quantiles = [float(q) for q in args.quantiles.split(",") if q]
    calibration = class_dataset("HB4", 200, seed=CALIBRATION_SEED, progress=False)
    cal_energy = [o[2] for o in _outputs(models, calibration["heightmaps"], calibration["in_hands"])]
    thresholds = {q: [float(np.quantile(e, q)) for e in cal_energy] for q in quantiles}
    detector = load_detector(args.detector) if args.detector else None
    table = sources(models, names, detector, thresholds, quantiles)

    expert = class_dataset("HB4", 200, seed=EXPERT_TEST_SEED, progress=False)
    sets = {"expert held out": (expert["heightmaps"], expert["in_hands"], expert["labels"])}
    if args.wrong_stack_episodes:
        from leo_tutorial.abstractor.scenes import wrong_stack_scenes

        wrong = wrong_stack_scenes("HB4", args.wrong_stack_episodes, seed=WRONG_STACK_TEST_SEED)
        sets["wrong stacks held out"] = (wrong["heightmaps"], wrong["in_hands"], wrong["true_states"])
    for path in args.visited:
        with np.load(path) as f:
            sets[Path(path).stem] = (f["heightmaps"], f["in_hands"], f["true_states"])
    outlier = models[0].outlier_class
    results = {"members": paths, "member_names": names, "energy_thresholds": thresholds,
               "calibration_seed": CALIBRATION_SEED, "expert_test_seed": EXPERT_TEST_SEED, "sources": {}}
    scenes = {name: {"heightmaps": hm, "in_hands": ih, "outs": _outputs(models, hm, ih)}
              for name, (hm, ih, _) in sets.items()}  # every member's outputs, once per set
    for name, label in table.items():
        per_set = {}
        for set_name, (_, _, truth) in sets.items():
            per_set[set_name] = label_report(label(scenes[set_name]), truth, outlier)
        visited = [k for k in per_set if not k.endswith("held out")]
        n = sum(per_set[k]["scenes"] for k in visited)
        pooled = {m: round(sum(per_set[k][m] * per_set[k]["scenes"] for k in visited) / n, 4)
                  for m in ("agreement", "false_progress", "false_reset")}
        results["sources"][name] = {"visited_pooled": dict(pooled, scenes=n),
                                    "expert_agreement": round(per_set["expert held out"]["agreement"], 4),
                                    "per_set": per_set}
        wrong = per_set.get("wrong stacks held out", {}).get("agreement", float("nan"))
        print(f"{name:<60} expert {per_set['expert held out']['agreement']:.4f}  wrong stacks {wrong:.3f}  "
              f"visited agreement {pooled['agreement']:.4f}  false progress {pooled['false_progress']:.4f}  "
              f"false reset {pooled['false_reset']:.4f}", flush=True)
    Path(args.out).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
