"""The ``leo`` command line: thin wrappers that parse arguments, call the library and print.

Each subcommand lives in one ``_cmd_*`` function below and imports what it needs lazily, so
``leo --help`` stays fast. Add a subcommand by writing its ``_cmd_`` function and one
``_add_*`` block in :func:`build_parser`.
"""
from __future__ import annotations

import argparse
import json
import sys


def _print_json(obj) -> None:
    print(json.dumps(obj, indent=2, sort_keys=True))


# --------------------------------------------------------------------------- block world
def _cmd_demo(args) -> int:
    from leo_tutorial.demo import run_demo

    result = run_demo(task=args.task, episodes=args.episodes, out=args.out, seed=args.seed,
                      updates=args.updates, eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                      threads=args.threads)
    _print_json(result)
    if "final_eval_success" in result:
        print(f"final eval success of {args.task} after {args.updates} updates: {result['final_eval_success']:.2f} "
              f"(learning curve: {result['learning_curve']})")
    return 0


def _cmd_expert(args) -> int:
    from leo_tutorial import planner

    if args.verify:
        _print_json(planner.verify(args.task, episodes=args.episodes, seed=args.seed))
        return 0
    if args.out is None:
        raise SystemExit("leo expert: --out FILE is required unless --verify is given")
    spc = args.samples_per_class
    if spc == "paper":
        spc = planner.PAPER_SAMPLES_PER_CLASS[args.task.upper()]
    elif spc is not None:
        if not spc.isdigit() or int(spc) < 1:
            raise ValueError(f"--samples-per-class={spc!r}: use a positive integer or 'paper'")
        spc = int(spc)
    info = planner.write_dataset(args.task, episodes=args.episodes, out=args.out, seed=args.seed,
                                 samples_per_class=spc)
    _print_json(info)
    return 0


def _cmd_bench(args) -> int:
    if args.what == "env":
        from leo_tutorial.env.bench import run
    else:
        from leo_tutorial.networks.bench import run
    _print_json(run(quick=args.quick))
    return 0


def _cmd_build_students(args) -> int:
    from leo_tutorial.course.build import build_students

    written = build_students(args.solutions, args.out)
    for path in written:
        print(path)
    return 0


def _cmd_grade(args) -> int:
    from leo_tutorial.course.grade import main_cli

    return main_cli(args)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="leo", description="leo-tutorial: Learning from Expert Observations")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="the main job: expert pictures, a short LEO training run, its learning curve")
    d.add_argument("--task", default="HB1")
    d.add_argument("--episodes", type=int, default=3)
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", default="out/demo")
    d.add_argument("--updates", type=int, default=300, help="LEO-SDQfD updates of the short run (0: none)")
    d.add_argument("--eval-every", type=int, default=100)
    d.add_argument("--eval-episodes", type=int, default=20)
    d.add_argument("--threads", type=int, default=None, help="torch threads (default: the preset's)")
    d.set_defaults(func=_cmd_demo)

    e = sub.add_parser("expert", help="write expert datasets, or --verify the expert")
    e.add_argument("--task", default="HB4")
    e.add_argument("--episodes", type=int, default=10)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--out", default=None, help="dataset file (.npz)")
    e.add_argument("--samples-per-class", default=None, metavar="N|paper",
                   help="also write the abstractor's per-class sample set; 'paper' = 250 (BS, HB1), "
                        "500 (HB2, HB3), 1000 (HB4)")
    e.add_argument("--verify", action="store_true", help="replay reversed episodes and print JSON")
    e.set_defaults(func=_cmd_expert)

    b = sub.add_parser("bench", help="speed benchmarks, printed as JSON")
    b.add_argument("what", choices=["env", "models"])
    b.add_argument("--quick", action="store_true")
    b.set_defaults(func=_cmd_bench)

    s = sub.add_parser("build-students", help="write notebooks/ from solutions/")
    s.add_argument("--solutions", default="solutions")
    s.add_argument("--out", default="notebooks")
    s.set_defaults(func=_cmd_build_students)

    from leo_tutorial.course.grade import build_parser as grade_args

    g = sub.add_parser("grade", help="grade a folder of student submissions into a CSV")
    grade_args(g)
    g.set_defaults(func=_cmd_grade)

    # ---- subcommands added by later pieces go below this line, one block each ----
    # state abstractor: leo abstractor train --task T [--preset cpu] [--cnn] ...
    from leo_tutorial.abstractor import add_abstractor_parser

    add_abstractor_parser(sub)

    # learning: leo train / leo train --resume DIR / leo eval CHECKPOINT / leo plot RUN_DIRS
    from leo_tutorial.probe import add_probe_parser
    from leo_tutorial.selection import add_select_parser
    from leo_tutorial.visited import add_visited_parser
    from leo_tutorial.train import add_train_parsers

    add_train_parsers(sub)
    add_select_parser(sub)  # leo select RUN_DIR: a snapshot chosen on validation episodes, then tested
    add_visited_parser(sub)  # leo visited CHECKPOINT: the states an agent visits, with their true labels
    add_probe_parser(sub)

    # sweeps: leo sweep SPEC --out DIR (Ray Tune); the paper's figure: leo figure DIRS --out fig.png
    from leo_tutorial.figure import add_figure_parser
    from leo_tutorial.sweep import add_sweep_parser

    add_sweep_parser(sub)
    add_figure_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, TypeError, FileNotFoundError) as exc:
        print(f"leo {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
