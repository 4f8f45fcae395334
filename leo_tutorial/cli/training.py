"""``leo train`` (every :class:`~leo_tutorial.training.TrainConfig` field is a flag, or
``--resume DIR``), ``leo eval``, ``leo plot``, ``leo summary``, ``leo select``, ``leo visited``
and ``leo probe``."""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from leo_tutorial.cli._common import write_text


def _flag_type(field: dataclasses.Field):
    if "flag_type" in field.metadata:  # a field that parses its own words (autocast: "none" = fp32)
        return field.metadata["flag_type"]
    kind = str(field.type)
    if "bool" in kind:
        return lambda text: {"1": True, "true": True, "yes": True, "0": False, "false": False,
                             "no": False}[text.lower()]
    if "int" in kind:
        return lambda text: None if text.lower() == "none" else int(text)
    if "float" in kind:
        return float
    return lambda text: None if text.lower() == "none" else text


def _add_train_parsers(sub) -> None:
    """``leo train``, ``leo eval``, ``leo plot`` and ``leo summary``."""
    from leo_tutorial.training.config import TrainConfig

    t = sub.add_parser("train", help="train an agent (every TrainConfig field is a flag), or --resume DIR")
    t.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the run in DIR from its checkpoint; with --updates N, to N updates in all")
    for field in dataclasses.fields(TrainConfig):
        t.add_argument("--" + field.name.replace("_", "-"), dest=field.name, type=_flag_type(field),
                       default=argparse.SUPPRESS, help=f"default {field.default!r}")
    t.set_defaults(func=_cmd_train)

    e = sub.add_parser("eval", help="evaluate a checkpoint (a run directory or a checkpoints/step_N folder)")
    e.add_argument("checkpoint")
    e.add_argument("--episodes", type=int, default=100)
    e.add_argument("--seed", type=int, default=2_000_000, help="eval episode i uses env seed SEED + i")
    e.add_argument("--n-envs", type=int, default=5)
    e.add_argument("--abstractor-path", default=None, metavar="A.pt[,B.pt,...]",
                   help="act with this abstractor (several comma-separated: a committee) instead of the run's own")
    e.set_defaults(func=_cmd_eval)

    p = sub.add_parser("plot", help="learning curves of runs: mean over seeds +- one standard error")
    p.add_argument("run_dirs", nargs="+")
    p.add_argument("--out", default="fig.png")
    p.set_defaults(func=_cmd_plot)

    s = sub.add_parser("summary", help="one JSON record per run: final/best success, updates, wall time")
    s.add_argument("run_dirs", nargs="+")
    s.add_argument("--out", default=None, help="also write the records to this JSON file")
    s.set_defaults(func=_cmd_summary)


def _cmd_train(args) -> int:
    from leo_tutorial.training import TrainConfig, read_log, resume, train

    options = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig) if hasattr(args, f.name)}
    if args.resume:
        refused = sorted(set(options) - {"updates", "threads"})
        if refused:
            raise ValueError(f"--resume takes the run's own config (only --updates N, a new total, and "
                             f"--threads N, for this process, may go with it); drop "
                             f"{', '.join('--' + k.replace('_', '-') for k in refused)}")
        run_dir = resume(args.resume, updates=options.get("updates"), threads=options.get("threads"))
    else:
        run_dir = train(TrainConfig(**options))
    rows = read_log(run_dir)
    print(json.dumps({"run_dir": str(run_dir), "last": rows[-1] if rows else None}, indent=2))
    return 0


def _cmd_eval(args) -> int:
    from leo_tutorial.training import evaluate, load_agent

    agent, config = load_agent(args.checkpoint, args.abstractor_path)
    config.network_preset().apply_threads()
    result = evaluate(agent, config.task, args.episodes, args.seed, n_envs=args.n_envs, max_steps=config.max_steps)
    print(json.dumps(result, indent=2))
    return 0


def _cmd_summary(args) -> int:
    from leo_tutorial.training import run_summary

    records = [run_summary(d) for d in args.run_dirs]
    text = json.dumps(records, indent=2)
    if args.out:
        write_text(args.out, text + "\n")
    print(text)
    return 0


def _cmd_plot(args) -> int:
    from leo_tutorial.plots import learning_curves
    from leo_tutorial.training import curves_of, load_config

    curves = curves_of(args.run_dirs)
    tasks = sorted({load_config(d).task for d in args.run_dirs})
    figure = learning_curves(curves, title=", ".join(tasks))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.out, dpi=150, bbox_inches="tight")  # the legend may sit below the axes
    print(args.out)
    return 0


def _add_select_parser(sub) -> None:
    """``leo select``."""
    s = sub.add_parser("select", help="choose a run's snapshot on validation episodes, then test it on the "
                                      "held-out test episodes")
    s.add_argument("run_dir")
    s.add_argument("--from", dest="start", type=int, default=0, help="first update to consider")
    s.add_argument("--val-episodes", type=int, default=50)
    s.add_argument("--test-episodes", type=int, default=100)
    s.add_argument("--abstractor-path", default=None,
                   help="act with this abstractor (comma-separated: a committee) instead of the run's own, "
                        "on validation and test alike (as `leo eval --abstractor-path`)")
    s.add_argument("--out", required=True, help="the record (JSON)")
    s.set_defaults(func=_cmd_select)


def _cmd_select(args) -> int:
    from leo_tutorial.atomic import atomic_write_text
    from leo_tutorial.training.selection import select_and_test

    record = select_and_test(args.run_dir, args.start, args.val_episodes, args.test_episodes, args.abstractor_path,
                             log=lambda line: print(line, flush=True))
    atomic_write_text(Path(args.out), json.dumps(record, indent=2) + "\n")
    print(args.out)
    return 0


def _add_visited_parser(sub) -> None:
    """``leo visited``."""
    from leo_tutorial.training.visited import VISITED_SEED

    s = sub.add_parser("visited", help="record the states a trained agent visits, with their true abstract states "
                                       "(npz), and the abstractor's agreement on them (JSON beside it)")
    s.add_argument("checkpoint", help="a run directory, a checkpoints/step_N folder or a snapshots/step_N.pt file")
    s.add_argument("--episodes", type=int, default=40)
    s.add_argument("--seed", type=int, default=VISITED_SEED, help="env seed of the first episode")
    s.add_argument("--abstractor-path", default=None,
                   help="act with this abstractor (comma-separated: a committee) instead of the run's own")
    s.add_argument("--out", required=True, help="the states (.npz); the report goes beside it (.json)")
    s.set_defaults(func=_cmd_visited)


def _cmd_visited(args) -> int:
    import numpy as np

    from leo_tutorial.atomic import atomic_write, atomic_write_text
    from leo_tutorial.training.visited import record_visited

    out = Path(args.out)
    if out.suffix != ".npz":
        raise ValueError(f"--out {args.out!r}: give a .npz file (the report is written beside it as .json)")
    states, report = record_visited(args.checkpoint, args.episodes, args.seed, args.abstractor_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(out, lambda tmp: np.savez_compressed(tmp, **states), suffix=".tmp.npz")
    atomic_write_text(out.with_suffix(".json"), json.dumps(report, indent=1) + "\n")
    print(json.dumps(report, indent=1))
    return 0


def _add_probe_parser(sub) -> None:
    """``leo probe imitation ...``."""
    p = sub.add_parser("probe", help="imitation probe: train on expert demos only, score on held-out episodes")
    p.add_argument("kind", choices=["imitation"])
    p.add_argument("--task", default="HB4")
    p.add_argument("--preset", default="cpu")
    p.add_argument("--updates", type=int, default=1000)
    p.add_argument("--demos", type=int, default=None, help="default: LEO's demos for the task (HB4: 25)")
    p.add_argument("--heldout", type=int, default=40, help="held-out expert episodes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--target-update", type=int, default=100)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a preset field, e.g. --set goal_pathway=film --set lr=3e-4")
    p.add_argument("--out", default=None, help="also write the JSON result here")
    p.set_defaults(func=_cmd_probe)


def _cmd_probe(args) -> int:
    from leo_tutorial.probe import imitation_probe, parse_overrides

    result = imitation_probe(args.task, args.preset, args.updates, args.demos, args.heldout, args.seed,
                             args.target_update, parse_overrides(args.overrides), args.threads)
    text = json.dumps(result, indent=2)
    if args.out:
        write_text(args.out, text + "\n")
    print(text)
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``leo train`` / ``eval`` / ``plot`` / ``summary`` / ``select`` / ``visited`` / ``probe``."""
    _add_train_parsers(sub)
    _add_select_parser(sub)  # a snapshot chosen on validation episodes, then tested
    _add_visited_parser(sub)  # the states an agent visits, with their true labels
    _add_probe_parser(sub)
