"""``leo demo`` (the main job), ``leo expert`` (expert datasets) and ``leo bench env`` (the block world's speed)."""
from __future__ import annotations

import argparse

from leo_tutorial.cli._common import positive_int, print_json


def _cmd_demo(args) -> int:
    from leo_tutorial.demo import run_demo

    result = run_demo(task=args.task, episodes=args.episodes, out=args.out, seed=args.seed,
                      updates=args.updates, eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                      threads=args.threads)
    print_json(result)
    if "final_eval_success" in result:
        print(f"final eval success of {args.task} after {args.updates} updates: {result['final_eval_success']:.2f} "
              f"(learning curve: {result['learning_curve']}; record: {result['record']})")
    return 0


def _cmd_expert(args) -> int:
    from leo_tutorial import planner

    if args.verify:
        print_json(planner.verify(args.task, episodes=args.episodes, seed=args.seed))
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
    print_json(info)
    return 0


def _cmd_bench(args) -> int:
    from leo_tutorial.env.bench import run

    print_json(run(quick=args.quick))
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``leo demo``, ``leo expert`` and ``leo bench``."""
    d = sub.add_parser("demo", help="the main job: expert pictures, a short LEO training run, its learning curve")
    d.add_argument("--task", default="HB1", help="BS, HB1, HB2, HB3 or HB4")
    d.add_argument("--episodes", type=positive_int, default=3, help="expert episodes to picture")
    d.add_argument("--seed", type=int, default=0, help="seed of the expert episodes and of the short run")
    d.add_argument("--out", default="out/demo", help="folder for the pictures, the run and its curve")
    d.add_argument("--updates", type=int, default=300, help="LEO-SDQfD updates of the short run (0: none)")
    d.add_argument("--eval-every", type=positive_int, default=100, help="updates between greedy evaluations")
    d.add_argument("--eval-episodes", type=positive_int, default=20, help="greedy episodes per evaluation")
    d.add_argument("--threads", type=int, default=None, help="torch threads (default: the preset's)")
    d.set_defaults(func=_cmd_demo)

    e = sub.add_parser("expert", help="write expert datasets, or --verify the expert")
    e.add_argument("--task", default="HB4", help="BS, HB1, HB2, HB3 or HB4")
    e.add_argument("--episodes", type=positive_int, default=10, help="expert episodes to write (or to verify)")
    e.add_argument("--seed", type=int, default=0, help="planner seed of the first episode")
    e.add_argument("--out", default=None, help="dataset file (.npz)")
    e.add_argument("--samples-per-class", default=None, metavar="N|paper",
                   help="also write the abstractor's per-class sample set; 'paper' = 250 (BS, HB1), "
                        "500 (HB2, HB3), 1000 (HB4)")
    e.add_argument("--verify", action="store_true", help="replay reversed episodes and print JSON")
    e.set_defaults(func=_cmd_expert)

    b = sub.add_parser("bench", help="speed of the block world, printed as JSON (the networks' and the "
                                     "training loop's: python benchmarks/models_speed.py, train_speed.py)")
    b.add_argument("what", choices=["env"],
                   help="what to time: env (expert episodes, random steps and rendering of each task)")
    b.add_argument("--quick", action="store_true", help="fewer repetitions: a smoke test, not a measurement")
    b.set_defaults(func=_cmd_bench)
