"""Pick a run's checkpoint on validation episodes, then measure it on the held-out test episodes.

    .venv/bin/python results/hb4/select_and_test.py RUN_DIR [--from 4000] [--val-episodes 50] \
        [--test-episodes 100] [--abstractor-path A.pt] --out results/hb4/select_NAME.json

The in-training curve (20 episodes every 500 updates) moves by about 0.1 between points, and a
run's last checkpoint is not always its best, so reading the test episodes at every checkpoint
and reporting the highest would overstate the result (the best of several noisy numbers). This
keeps the two apart, as early stopping does:

1. every weights-only snapshot of the run (``snapshots/step_<N>.pt``, ``leo train
   --snapshot-every``) from update ``--from`` on plays ``--val-episodes`` greedy episodes on the
   *validation* seeds 4,000,000 + i (neither training seeds nor the test seeds);
2. the snapshot with the highest validation success (the later one on a tie) and the run's last
   snapshot each play ``--test-episodes`` on the *test* seeds 2,000,000 + i, the seeds of
   ``leo eval``'s default.

Both test numbers go into the JSON (``selected`` and ``last``), with every validation number.
"""
import argparse
import json
import re
import time
from pathlib import Path

from leo_tutorial.atomic import atomic_write_text
from leo_tutorial.evaluate import evaluate
from leo_tutorial.train import load_agent

VALIDATION_SEED, TEST_SEED = 4_000_000, 2_000_000

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("run_dir")
parser.add_argument("--from", dest="start", type=int, default=0, help="first update to consider")
parser.add_argument("--val-episodes", type=int, default=50)
parser.add_argument("--test-episodes", type=int, default=100)
parser.add_argument("--abstractor-path", default=None,
                    help="act with this abstractor (comma-separated: a committee) instead of the run's own, "
                         "on validation and test alike (as `leo eval --abstractor-path`)")
parser.add_argument("--out", required=True)
args = parser.parse_args()

snapshots = sorted(Path(args.run_dir, "snapshots").glob("step_*.pt"))
steps = {int(re.findall(r"\d+", p.stem)[0]): p for p in snapshots}
candidates = {s: p for s, p in steps.items() if s >= args.start}
if not candidates:
    raise SystemExit(f"{args.run_dir}: no snapshots at or after update {args.start} "
                     f"(found {sorted(steps)}); train with --snapshot-every N")


def play(path, episodes, seed):
    agent, config = load_agent(path, args.abstractor_path)
    config.network_preset().apply_threads()
    started = time.perf_counter()
    result = evaluate(agent, config.task, episodes, seed, n_envs=5, max_steps=config.max_steps)
    result["seconds"] = round(time.perf_counter() - started, 1)
    return result


validation = {}
for step, path in sorted(candidates.items()):
    validation[step] = play(path, args.val_episodes, VALIDATION_SEED)
    print(f"update {step}: validation success {validation[step]['success_rate']:.2f} "
          f"({validation[step]['seconds']} s)", flush=True)
chosen = max(validation, key=lambda s: (validation[s]["success_rate"], s))
last = max(steps)
tests = {step: play(steps[step], args.test_episodes, TEST_SEED) for step in sorted({chosen, last})}
for step, result in tests.items():
    print(f"update {step}: test success {result['success_rate']:.2f} over {args.test_episodes} episodes, "
          f"abstractor agreement {result['abstractor_agreement']:.3f}", flush=True)
record = {
    "run": str(args.run_dir), "abstractor_path": args.abstractor_path, "validation_seed": VALIDATION_SEED, "test_seed": TEST_SEED,
    "validation_episodes": args.val_episodes, "test_episodes": args.test_episodes,
    "validation": {str(s): {"success_rate": r["success_rate"], "abstractor_agreement": r["abstractor_agreement"]}
                   for s, r in validation.items()},
    "selected": {"step": chosen, **tests[chosen]}, "last": {"step": last, **tests[last]},
}
atomic_write_text(Path(args.out), json.dumps(record, indent=2) + "\n")
print(args.out)
