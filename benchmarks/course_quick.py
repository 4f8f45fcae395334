"""Wall time of the whole course in quick mode: every solution notebook, top to bottom, each in
a fresh kernel, one after another (``LEO_QUICK=1``, the mode CI runs them in).

Prints JSON: seconds per notebook and the total. The target (issue #11) is the whole course
within 15 minutes on the course's 2-core machine.

    .venv/bin/python benchmarks/course_quick.py                  # all of solutions/*.ipynb
    .venv/bin/python benchmarks/course_quick.py --full solutions/05_asr_q_networks.ipynb
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "book"))
from lessons import execute_lesson  # noqa: E402  (the book's own executor: fresh kernel, temp dir)


def run_notebook(path: Path, quick: bool = True, timeout: int = 3600) -> float:
    """Execute ``path`` in a fresh kernel (``book/lessons.execute_lesson``, output thrown away);
    return its wall time (s)."""
    with tempfile.TemporaryDirectory(prefix="leo-course-") as out:
        start = time.perf_counter()
        execute_lesson(path, out_dir=Path(out), timeout=timeout, quick=quick)
        return time.perf_counter() - start


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("notebooks", nargs="*", type=Path, help="default: every solutions/*.ipynb")
    p.add_argument("--full", action="store_true", help="full mode instead of quick mode")
    args = p.parse_args()
    paths = args.notebooks or sorted((ROOT / "solutions").glob("[0-9][0-9]_*.ipynb"))
    for path in paths:
        if not path.is_file():
            raise ValueError(f"{path} is not a notebook file; pass paths like solutions/00_*.ipynb")
    seconds = {}
    for path in paths:
        seconds[path.name] = round(run_notebook(path, quick=not args.full), 1)
    print(json.dumps({"mode": "full" if args.full else "quick", "notebooks": seconds,
                      "total_s": round(sum(seconds.values()), 1), "cpus": os.cpu_count(),
                      "machine": platform.processor() or platform.machine()}, indent=2))


if __name__ == "__main__":
    main()
