"""``leo train`` (every :class:`~leo_tutorial.training.TrainConfig` field is a flag, or
``--resume DIR``), ``leo eval``, ``leo plot``, ``leo summary``, ``leo select``, ``leo visited``
and ``leo probe``."""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from leo_tutorial import names
from leo_tutorial.cli._common import check_exists, flag, positive_int, write_text

if TYPE_CHECKING:
    from leo_tutorial.training.config import TrainConfig

#: What each :class:`~leo_tutorial.training.TrainConfig` field does: the help of its ``leo train``
#: flag (the default is added to it). tests/test_cli_startup.py checks every field has one.
TRAIN_FLAG_HELP = {
    "task": "the structure to build: BS (one stack of 4 cubes), HB1, HB2, HB3 or HB4 (houses of cubes, bricks "
            "and roofs; leo_tutorial.env.TASKS describes each)",
    "agent": "the learner: dqn, sdqfd (DQN with the expert margin loss), leo-dqn, leo-sdqfd (LEO: goals from "
             "the abstract state), hdqn or hsdqfd (h-DQN: a learned top level picks the goals)",
    "demos": "expert episodes in the replay buffer's permanent store; none = the paper's (LEO 5/5/5/15/25 for "
             "BS/HB1-HB4, the baselines 100)",
    "abstractor": "where LEO and h-DQN get the abstract state: invariant or cnn (a trained classifier C(s), "
                  "needs --abstractor-path) or true (the simulator's label: a perfect classifier)",
    "abstractor_path": "the trained abstractor checkpoint (.pt, `leo abstractor train`) for --abstractor "
                       "invariant or cnn; several comma-separated act as a committee",
    "outlier_detector": "an outlier detector (.npz, `leo abstractor fit-detector`) for the learned abstractor: "
                        "scenes it flags count as no progress",
    "hdqn_reward": "h-DQN's top-level reward: original (the env reward) or modified (minus 1 when the bottom "
                   "misses its goal)",
    "pretrain_updates": "h-DQN: updates of the bottom level on random goals before the top level chooses",
    "seed": "seed of the run: networks, exploration, the training scenes and the expert's demonstrations",
    "preset": "network preset (image sizes, widths, lr, batch): cpu-film, cpu, cpu-wide, cpu-128, "
              "cpu-film-wide or paper",
    "heightmap_size": "heightmap side in pixels instead of the preset's",
    "patch_size": "Q_theta's patch side in pixels instead of the preset's",
    "in_hand_size": "in-hand image side in pixels instead of the preset's",
    "equivariant": "equivariant networks (true) or their plain-CNN twins (false)",
    "autocast": "number format of the networks: bfloat16, or fp32 (also: none); not given: the preset's",
    "threads": "torch CPU threads; none = the preset's (cpu: 2); give 1 per run when several runs share the cores",
    "updates": "training steps in all (one gradient update per step of the envs, as the paper counts them)",
    "n_envs": "environments stepped in lockstep",
    "max_steps": "actions per episode before it is cut off; none = the task's (10 or 20)",
    "target_update": "updates between copies of the online networks into the target networks",
    "eval_every": "updates between greedy evaluations (one log row each)",
    "eval_episodes": "greedy episodes per evaluation",
    "eval_seed": "env seed of the first evaluation episode (episode i uses EVAL_SEED + i)",
    "epsilon_start": "exploration rate at the first update; none = the agent's protocol value (the authors': "
                     "LEO-SDQfD and SDQfD-100 0, SDQfD with fewer demos 0.01, DQN / LEO-DQN / h-DQN 0.5)",
    "epsilon_end": "exploration rate at the end of its decay; none = the agent's protocol value (DQN / LEO-DQN / "
                   "h-DQN 0.01 after 3,000 episodes; the others as their start)",
    "epsilon_decay_updates": "updates over which exploration falls linearly; none = half the run",
    "epsilon_decay_episodes": "training episodes (all envs together) over which exploration falls linearly; "
                              "replaces --epsilon-decay-updates (the authors' unit)",
    "lr": "Adam's learning rate; none = the preset's (cpu-film 1e-3)",
    "weight_decay": "Adam's L2 weight decay (the authors' 1e-5); none = the preset's (0)",
    "grad_clamp": "clamp each gradient element to [-C, C] before the step (the authors' 1); 0 = off, none = the "
                  "preset's (off)",
    "margin_average": "the strict margin loss's mean: expert (over the batch's expert samples) or batch (over "
                      "the whole batch, the authors'); none = the preset's (expert)",
    "leo_miss": "LEO's transition on a missed goal: terminal (done, the paper's reading) or bootstrap (not "
                "done, the next state is the reset observation: the authors' code)",
    "lr_end": "let the learning rate fall linearly to this by the last update; none = a constant lr",
    "lr_decay_start": "the update where the learning rate starts to fall to --lr-end; none = half the run",
    "buffer_size": "replay buffer capacity for online transitions (the expert's are kept apart)",
    "checkpoint_every": "updates between checkpoints (what --resume continues from)",
    "snapshot_every": "also keep the weights every N updates in snapshots/ (for `leo select`, `leo eval`); "
                      "none = no snapshots",
    "async_envs": "step the envs in a worker process while the update runs (faster; the update then "
                  "learns from transitions up to the step before)",
    "out": "the run directory to create (config.json, log.csv, checkpoints/)",
    "progress": "show a progress bar",
}

#: Values of TrainConfig fields, from the torch-free ``leo_tutorial.names`` and, for the presets
#: (``networks.PRESETS`` lives in a module that imports torch), copied here
#: so that ``leo train`` refuses a misspelt one at once; tests/test_cli_startup.py checks that
#: they match. ``FLAT_AGENTS``: the agents without goals, which use no abstractor.
TORCH_FREE_CHOICES = {
    "agent": names.AGENT_NAMES,
    "abstractor": names.ABSTRACTOR_KINDS,
    "hdqn_reward": names.HDQN_REWARDS,
    "preset": ("paper", "cpu", "cpu-wide", "cpu-128", "cpu-film", "cpu-film-wide"),
}
FLAT_AGENTS = ("dqn", "sdqfd")
#: What ``leo eval`` / ``visited`` load (``training.checkpoints.load_agent``) and what an abstractor file is.
CHECKPOINT_KINDS = "give a run directory, a checkpoints/step_N folder or a snapshots/step_N.pt file"
ABSTRACTOR_FILE = "a checkpoint of `leo abstractor train`"
_BOOL_WORDS = {"1": True, "true": True, "yes": True, "0": False, "false": False, "no": False}


def _flag_type(field: dataclasses.Field):
    """The argparse type of a TrainConfig field's flag: its own (``flag_type`` metadata), or a
    bool / int / float / str parser that takes ``none`` for None where the field allows it and
    refuses anything else with a message saying what to give."""
    if "flag_type" in field.metadata:  # a field that parses its own words (autocast: "none" = fp32)
        return field.metadata["flag_type"]
    kind = str(field.type)
    optional = "None" in kind
    if "bool" in kind:
        parse, what = (lambda text: _BOOL_WORDS[text.lower()]), "true or false (also yes/no, 1/0)"
    elif "int" in kind:
        parse, what = int, "a whole number"
    elif "float" in kind:
        parse, what = float, "a number"
    else:
        parse, what = str, "a word"

    def convert(text: str):
        if optional and text.lower() == "none":
            return None
        try:
            return parse(text)
        except (KeyError, ValueError):
            raise argparse.ArgumentTypeError(f"{text!r}: give {what}" + (" or none" if optional else "")) from None

    return convert


def _shown(value: object) -> str:
    """A default as one types it: ``none``, ``true``, ``10000``, ``HB1``."""
    return "none" if value is None else str(value).lower() if isinstance(value, bool) else str(value)


def _add_train_parser(sub) -> None:
    """``leo train``: one flag per TrainConfig field, or ``--resume DIR``."""
    from leo_tutorial.training.config import TrainConfig

    t = sub.add_parser("train", help="train an agent (every TrainConfig field is a flag), or --resume DIR",
                       usage="leo train [--FIELD VALUE ...] | leo train --resume DIR [--updates N] [--threads N]")
    t.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the run in DIR from its checkpoint; with --updates N, to N updates in all")
    for field in dataclasses.fields(TrainConfig):
        text = TRAIN_FLAG_HELP.get(field.name, f"TrainConfig.{field.name}")
        if "flag_type" not in field.metadata:  # a field that parses its own words says its default itself
            text += f" (default: {_shown(field.default)})"
        t.add_argument(flag(field.name), dest=field.name, type=_flag_type(field), default=argparse.SUPPRESS,
                       metavar=field.name.upper(), help=text)
    t.set_defaults(func=_cmd_train)


def _add_train_parsers(sub) -> None:
    """``leo train``, ``leo eval``, ``leo plot`` and ``leo summary``."""
    _add_train_parser(sub)
    e = sub.add_parser("eval", help="evaluate a checkpoint (a run directory, a checkpoints/step_N folder or a "
                                    "snapshot file)")
    e.add_argument("checkpoint", help="a run directory (its latest checkpoint), a checkpoints/step_N folder or a "
                                      "snapshots/step_N.pt file, in its run or copied anywhere")
    e.add_argument("--episodes", type=positive_int, default=100, help="greedy episodes to play")
    e.add_argument("--seed", type=int, default=2_000_000, help="eval episode i uses env seed SEED + i")
    e.add_argument("--n-envs", type=positive_int, default=5, help="environments played in lockstep")
    e.add_argument("--abstractor-path", default=None, metavar="A.pt[,B.pt,...]",
                   help="act with this abstractor (several comma-separated: a committee) instead of the run's own")
    e.set_defaults(func=_cmd_eval)

    p = sub.add_parser("plot", help="learning curves of runs: mean over seeds +- one standard error")
    p.add_argument("run_dirs", nargs="+", help="run directories (runs of one configuration are averaged)")
    p.add_argument("--out", default="fig.png", help="the figure (PNG)")
    p.set_defaults(func=_cmd_plot)

    s = sub.add_parser("summary", help="one JSON record per run: final/best success, updates, wall time")
    s.add_argument("run_dirs", nargs="+", help="run directories")
    s.add_argument("--out", default=None, help="also write the records to this JSON file")
    s.set_defaults(func=_cmd_summary)


def _checked_config(options: dict) -> TrainConfig:
    """The TrainConfig of ``leo train``'s flags, once what can be told wrong before torch is
    imported or anything is built is refused: a value outside a field's choices, a checkpoint or
    detector file that does not exist, a learned abstractor without its checkpoint, an --out
    that already holds a run, and then everything :meth:`TrainConfig.validate` checks."""
    from leo_tutorial.env.tasks import TASKS
    from leo_tutorial.training.config import FP32_WORDS, LEO_MISS_RULES, TrainConfig

    choices = {**TORCH_FREE_CHOICES, "task": tuple(TASKS), "leo_miss": LEO_MISS_RULES,
               "margin_average": ("expert", "batch"), "autocast": ("bfloat16", *FP32_WORDS)}
    for name, allowed in choices.items():
        value = options.get(name)
        if value is not None and (value.upper() if name == "task" else value) not in allowed:
            raise ValueError(f"{flag(name)} {value}: choose one of {', '.join(allowed)}")
    config = TrainConfig(**options)
    check_exists("--abstractor-path", config.abstractor_path, ABSTRACTOR_FILE, commas=True)
    check_exists("--outlier-detector", config.outlier_detector, "a detector of `leo abstractor fit-detector`")
    if config.abstractor != "true" and config.abstractor_path is None and config.agent not in FLAT_AGENTS:
        raise ValueError(f"--abstractor {config.abstractor} needs --abstractor-path A.pt (a trained abstractor); "
                         "or use --abstractor true (the simulator's labels)")
    if (Path(config.out) / "config.json").exists():
        raise ValueError(f"{config.out} already holds a run: resume it with `leo train --resume {config.out}` "
                         "or choose another --out")
    config.validate()  # ranges and the rest, still without torch (leo_tutorial.names)
    return config


def _cmd_train(args: argparse.Namespace) -> int:
    """``leo train``: check the flags, train (or resume), print the run directory and its last log
    row. Ctrl-C ends it with one line saying where it stopped and how to resume (exit 130)."""
    from leo_tutorial.training.config import TrainConfig

    options = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig) if hasattr(args, f.name)}
    if args.resume:
        refused = sorted(set(options) - {"updates", "threads"})
        if refused:
            raise ValueError(f"--resume takes the run's own config (only --updates N, a new total, and "
                             f"--threads N, for this process, may go with it); drop "
                             f"{', '.join(flag(k) for k in refused)}")
        check_exists("--resume", Path(args.resume) / "config.json", "give the --out folder of an earlier `leo train`")
        run_dir = Path(args.resume)
    else:
        config = _checked_config(options)
        run_dir = Path(config.out)
    from leo_tutorial.training import read_log, resume, train

    reported = []  # the log rows so far: where the run stood, should Ctrl-C come
    try:
        if args.resume:
            resume(run_dir, updates=options.get("updates"), threads=options.get("threads"), report=reported.append)
        else:
            train(config, report=reported.append)
    except KeyboardInterrupt as stop:
        print(f"leo train: {_stopped_line(run_dir, stop, reported)}", file=sys.stderr)
        return 130
    rows = read_log(run_dir)
    print(json.dumps({"run_dir": str(run_dir), "last": rows[-1] if rows else None}, indent=2))
    return 0


def _stopped_line(run_dir: Path, stop: KeyboardInterrupt, reported: list[dict]) -> str:
    """``stopped at update N; the last checkpoint is update M; resume with ...``. N is read from
    the training loop's frame in the interrupt's traceback (its ``run.step``), else from the last
    log row reported; progress bars found there are closed first, so the line comes last."""
    from tqdm import tqdm

    from leo_tutorial.training.checkpoints import updates_done

    step = reported[-1]["step"] if reported else None
    frame_tb = stop.__traceback__
    while frame_tb is not None:
        for value in frame_tb.tb_frame.f_locals.values():
            if isinstance(value, tqdm):
                value.close()
            elif isinstance(getattr(value, "step", None), int) and hasattr(value, "run_dir"):  # the loop's run
                step = value.step
        frame_tb = frame_tb.tb_next
    if not (run_dir / "config.json").is_file():
        return "stopped before the run began; nothing was written"
    where = f"stopped at update {step}" if step is not None else "stopped before the first update"
    done = updates_done(run_dir)
    saved = f"the last checkpoint is update {done}" if done else "no checkpoint yet (resuming starts the run over)"
    return f"{where}; {saved}; resume with `leo train --resume {run_dir}`"


def _cmd_eval(args) -> int:
    """``leo eval``: the checkpoint's agent plays greedy episodes; prints ``evaluate``'s record.
    Paths are checked before torch is imported, the weights read before the agent is built."""
    check_exists("", args.checkpoint, CHECKPOINT_KINDS)
    check_exists("--abstractor-path", args.abstractor_path, ABSTRACTOR_FILE, commas=True)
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
    s.add_argument("run_dir", help="a run directory trained with --snapshot-every N (its snapshots/)")
    s.add_argument("--from", dest="start", type=int, default=0, help="first update to consider")
    s.add_argument("--val-episodes", type=positive_int, default=50,
                   help="validation episodes per snapshot (env seeds 4,000,000 + i)")
    s.add_argument("--test-episodes", type=positive_int, default=100,
                   help="test episodes of the chosen and of the last snapshot (env seeds 2,000,000 + i)")
    s.add_argument("--abstractor-path", default=None,
                   help="act with this abstractor (comma-separated: a committee) instead of the run's own, "
                        "on validation and test alike (as `leo eval --abstractor-path`)")
    s.add_argument("--out", required=True, help="the record (JSON)")
    s.set_defaults(func=_cmd_select)


def _cmd_select(args) -> int:
    """``leo select``: the selection's record to --out (paths checked before torch is imported)."""
    check_exists("", args.run_dir, "give a run directory trained with --snapshot-every N")
    check_exists("--abstractor-path", args.abstractor_path, ABSTRACTOR_FILE, commas=True)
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
    s.add_argument("--episodes", type=positive_int, default=40, help="greedy episodes to play")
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
    check_exists("", args.checkpoint, CHECKPOINT_KINDS)
    check_exists("--abstractor-path", args.abstractor_path, ABSTRACTOR_FILE, commas=True)
    states, report = record_visited(args.checkpoint, args.episodes, args.seed, args.abstractor_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(out, lambda tmp: np.savez_compressed(tmp, **states), suffix=".tmp.npz")
    atomic_write_text(out.with_suffix(".json"), json.dumps(report, indent=1) + "\n")
    print(json.dumps(report, indent=1))
    return 0


def _add_probe_parser(sub) -> None:
    """``leo probe imitation ...``."""
    p = sub.add_parser("probe", help="imitation probe: train on expert demos only, score on held-out episodes")
    p.add_argument("kind", choices=["imitation"], help="the probe: imitation (can the networks copy the expert?)")
    p.add_argument("--task", default="HB4", help="BS, HB1, HB2, HB3 or HB4")
    p.add_argument("--preset", default="cpu", help="the network preset (see `leo train --preset`)")
    p.add_argument("--updates", type=positive_int, default=1000, help="gradient updates on the expert's transitions")
    p.add_argument("--demos", type=int, default=None,
                   help="expert episodes to train on; default: LEO's demos for the task (HB4: 25)")
    p.add_argument("--heldout", type=positive_int, default=40, help="held-out expert episodes it is scored on")
    p.add_argument("--seed", type=int, default=0, help="seed of the networks and the expert episodes")
    p.add_argument("--target-update", type=positive_int, default=100,
                   help="updates between copies into the target networks")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (0: torch's default)")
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
