"""How long ``leo`` takes to answer before it does any work: ``leo --help``, subcommands' ``--help``
and argument errors, in CPU seconds (user + system) of fresh subprocesses, and as a ratio to
``python -c pass`` timed in the same run (the machines are shared and noisy: compare ratios).

    python benchmarks/cli_startup.py [--repeats 5] [--tree DIR] [--machine TEXT] [--load TEXT]

``--tree DIR``: time the package in DIR instead of this checkout (e.g. an older commit exported with
``git archive REV leo_tutorial | tar -x -C DIR``): the commands run in DIR, so ``python -m`` finds
that copy first. ``leo ...`` runs as ``python -m leo_tutorial.cli ...`` (what the ``leo`` script
calls). Prints JSON: per command
the median CPU and wall seconds, the ratio, the exit status, and whether pybullet's start-up banner
reached stdout or stderr.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
COMMANDS = {
    "leo --help": ["--help"],
    "leo train --help": ["train", "--help"],
    "leo eval --help": ["eval", "--help"],
    "leo grade --help": ["grade", "--help"],
    "leo train --agent led (a misspelt choice)": ["train", "--agent", "led"],
    "leo train --updates many (not a number)": ["train", "--updates", "many"],
    "leo eval missing.pt (no such file)": ["eval", "missing.pt"],
}


def _timed(command: list[str], cwd: Path) -> dict:
    """CPU seconds (user + system, of the child and what it waited for) and wall seconds of one run."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    result = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"cpu_s": cpu, "wall_s": wall, "rc": result.returncode,
            "banner": "pybullet build time" in result.stdout + result.stderr}


def measure(repeats: int, tree: Path | None) -> dict:
    """Every command of ``COMMANDS`` and ``python -c pass``, ``repeats`` times each, interleaved."""
    cwd = REPO if tree is None else tree
    runs: dict[str, list[dict]] = {"python -c pass": [], **{name: [] for name in COMMANDS}}
    for _ in range(repeats):
        runs["python -c pass"].append(_timed([sys.executable, "-c", "pass"], cwd))
        for name, args in COMMANDS.items():
            runs[name].append(_timed([sys.executable, "-m", "leo_tutorial.cli", *args], cwd))
    base = statistics.median(r["cpu_s"] for r in runs["python -c pass"])
    out = {}
    for name, results in runs.items():
        cpu = statistics.median(r["cpu_s"] for r in results)
        out[name] = {"cpu_s": round(cpu, 3), "wall_s": round(statistics.median(r["wall_s"] for r in results), 3),
                     "cpu_ratio_to_python": round(cpu / base, 1) if base > 0 else None,
                     "rc": sorted({r["rc"] for r in results}), "pybullet_banner": any(r["banner"] for r in results)}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5, help="runs of each command (the median is kept)")
    parser.add_argument("--tree", type=Path, default=None, help="time the leo_tutorial package in this folder")
    parser.add_argument("--machine", default=f"{platform.machine()}, {os.cpu_count()} cores",
                        help="what the machine is, for the record")
    parser.add_argument("--load", default="not recorded", help="what else was running, for the record")
    args = parser.parse_args()
    print(json.dumps({"machine": args.machine, "load": args.load, "python": platform.python_version(),
                      "tree": str(args.tree) if args.tree else "this checkout", "repeats": args.repeats,
                      "commands": measure(args.repeats, args.tree)}, indent=2))


if __name__ == "__main__":
    main()
