"""``leo abstractor train``: train and save a state abstractor C(s) (:mod:`leo_tutorial.abstractor`);
``leo abstractor fit-detector``: fit and save an outlier detector for one (:mod:`leo_tutorial.abstractor.detector`)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from leo_tutorial.cli._common import print_json


def cmd_abstractor(args: argparse.Namespace) -> int:
    """``leo abstractor train``: train C(s), write the checkpoint, print a JSON report
    (val/held-out accuracy per class, best step, seconds, checkpoint path)."""
    import torch

    from leo_tutorial.abstractor import train_abstractor
    from leo_tutorial.atomic import atomic_write

    if args.action == "fit-detector":
        return _cmd_fit_detector(args)
    if args.threads:
        torch.set_num_threads(args.threads)
    kind = "cnn" if args.cnn else "invariant"
    out = args.out or f"results/abstractors/{args.task.upper()}_{args.preset}_{kind}.pt"
    _, report = train_abstractor(
        args.task, preset=args.preset, invariant=not args.cnn, samples_per_class=args.samples_per_class,
        steps=args.steps, batch_size=args.batch_size, lr=args.lr, seed=args.seed, out=out,
        progress=not args.no_progress, test_data=args.held_out or None, near_miss=args.near_miss,
        perturbed=args.perturbed, visited=[v for v in (args.visited or "").split(",") if v],
        wrong_stacks=args.wrong_stacks)
    summary = {k: report[k] for k in ("task", "preset", "invariant", "steps", "best_step", "n_train", "n_val",
                                      "seconds", "train_seconds", "data_seconds", "checkpoint",
                                      "near_miss_episodes", "perturbed_episodes", "visited_states",
                                      "visited_files", "wrong_stack_episodes")}
    if "test_near_miss" in report:
        summary["held_out_near_miss_accuracy"] = report["test_near_miss"]["accuracy"]
        summary["held_out_near_miss_n"] = report["test_near_miss"]["n"]
        summary["held_out_near_miss_confusion"] = report["test_near_miss"]["confusion"]
    summary["command"] = _command_line(args)
    summary["torch_threads"] = torch.get_num_threads()
    summary["val_accuracy"] = report["val"]["accuracy"]
    summary["val_per_class"] = report["val"]["per_class"]
    if "test" in report:
        summary["held_out_accuracy"] = report["test"]["accuracy"]
        summary["held_out_per_class"] = report["test"]["per_class"]
        summary["held_out_n"] = report["test"]["n"]
        summary["held_out_confusion"] = report["test"]["confusion"]
        summary["held_out_with_outliers_accuracy"] = report["test_with_outliers"]["accuracy"]
    if args.report:
        atomic_write(Path(args.report), lambda tmp: Path(tmp).write_text(json.dumps(
            {**summary, "history": report["history"]}, indent=2, sort_keys=True)), ".tmp.json")
    print_json(summary)
    return 0


def _cmd_fit_detector(args: argparse.Namespace) -> int:
    """``leo abstractor fit-detector``: fit a Mahalanobis outlier detector on the abstractor's
    features of expert states, calibrate it on held-out ones, write it (.npz), print the report."""
    import torch

    from leo_tutorial.abstractor import load_abstractor
    from leo_tutorial.abstractor.detector import fit_detector, save_detector

    if not args.abstractor or not args.out or not str(args.out).endswith(".npz"):
        raise ValueError(f"--abstractor A.pt and --out D.npz are needed (got {args.abstractor!r}, {args.out!r})")
    if args.threads:
        torch.set_num_threads(args.threads)
    model = load_abstractor(args.abstractor, task=args.task)
    spc = 300 if args.samples_per_class is None else args.samples_per_class
    detector, report = fit_detector(model, args.task.upper(), spc, args.held_out, quantile=args.quantile,
                                    near_miss_episodes=args.near_miss, seed=args.seed, progress=not args.no_progress)
    command = (f"leo abstractor fit-detector --task {args.task} --abstractor {args.abstractor} "
               f"--samples-per-class {spc} --held-out {args.held_out} --quantile {args.quantile:g} "
               f"--near-miss {args.near_miss} "
               f"--seed {args.seed} --out {args.out}")
    save_detector(detector, args.out, abstractor=args.abstractor, command=command, **report)
    report.update(detector=args.out, abstractor=args.abstractor, command=command)
    if args.report:
        from leo_tutorial.cli._common import write_text

        write_text(args.report, json.dumps(report, indent=2, sort_keys=True) + "\n")
    print_json(report)
    return 0


def _command_line(args: argparse.Namespace) -> str:
    """The ``leo abstractor train`` command that reproduces this run (all options spelled out)."""
    parts = ["leo abstractor train", f"--task {args.task}", f"--preset {args.preset}"]
    parts += ["--cnn"] if args.cnn else []
    if args.samples_per_class is not None:
        parts.append(f"--samples-per-class {args.samples_per_class}")
    parts += [f"--steps {args.steps}", f"--batch-size {args.batch_size}", f"--lr {args.lr:g}",
              f"--seed {args.seed}", f"--held-out {args.held_out}"]
    parts += [f"--near-miss {args.near_miss}"] if args.near_miss else []
    parts += [f"--perturbed {args.perturbed}"] if args.perturbed else []
    parts += [f"--visited {args.visited}"] if args.visited else []
    parts += [f"--wrong-stacks {args.wrong_stacks}"] if args.wrong_stacks else []
    parts += [f"--threads {args.threads}"] if args.threads else []
    parts += [f"--out {args.out}"] if args.out else []
    return " ".join(parts)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``leo abstractor train ...`` on the ``leo`` parser's subparsers."""
    a = sub.add_parser("abstractor", help="train the state abstractor C(s) (train), or fit an outlier detector "
                                          "for a trained one (fit-detector --abstractor A.pt --out D.npz)")
    a.add_argument("action", choices=["train", "fit-detector"],
                   help="train: train C(s) on expert states; fit-detector: fit an outlier detector for a trained one")
    a.add_argument("--abstractor", default=None, metavar="A.pt", help="fit-detector: the abstractor checkpoint")
    a.add_argument("--quantile", type=float, default=0.99,
                   help="fit-detector: flag scenes beyond this quantile of held-out expert states' scores")
    a.add_argument("--task", required=True, help="BS, HB1, HB2, HB3 or HB4")
    a.add_argument("--preset", default="cpu", choices=["cpu", "paper"], help="image sizes and widths")
    a.add_argument("--cnn", action="store_true", help="train the plain-CNN twin instead of the invariant one")
    a.add_argument("--samples-per-class", type=int, default=None,
                   help="expert episodes (= samples per class); default the paper's 250/500/1000")
    a.add_argument("--steps", type=int, default=12000, help="gradient steps of the classifier")
    a.add_argument("--batch-size", type=int, default=32, help="scenes per gradient step")
    a.add_argument("--lr", type=float, default=1e-3, help="Adam's learning rate")
    a.add_argument("--seed", type=int, default=0, help="seed of the expert episodes, the split and the network")
    a.add_argument("--held-out", type=int, default=200,
                   help="held-out test episodes (seed + 10000) scored at the end; 0 to skip (fit-detector: the "
                        "held-out expert episodes it is calibrated on)")
    a.add_argument("--near-miss", type=int, default=0, metavar="EPISODES",
                   help="also train on near-miss scenes branched from this many more expert episodes, labelled "
                        "by the task's checks (not in the paper; leo_tutorial.abstractor.scenes.near_miss_scenes); "
                        "default 0")
    a.add_argument("--perturbed", type=int, default=0, metavar="EPISODES",
                   help="also train on perturbed scenes (random picks and places) from this many more expert "
                        "episodes, labelled by the task's checks (not in the paper); default 0")
    a.add_argument("--visited", default=None, metavar="A.npz,B.npz",
                   help="also train on the states trained agents visited (`leo visited` files, "
                        "labelled by the env's true abstract state; not in the paper); comma-separated")
    a.add_argument("--wrong-stacks", type=int, default=0, metavar="EPISODES",
                   help="also train on scenes stacked in relations the expert never builds, made from this many "
                        "more expert episodes and labelled 'nothing built' by construction, no task check (not in "
                        "the paper; leo_tutorial.abstractor.scenes.wrong_stack_scenes); default 0")
    a.add_argument("--out", default=None, help="checkpoint (default results/abstractors/<TASK>_<preset>_<kind>.pt)")
    a.add_argument("--report", default=None, help="also write the JSON report (with history) here")
    a.add_argument("--threads", type=int, default=0,
                   help="torch CPU threads (0: torch's default); 1 is steadier on a busy 2-core machine")
    a.add_argument("--no-progress", action="store_true", help="no progress bar")
    a.set_defaults(func=cmd_abstractor)
