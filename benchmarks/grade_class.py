"""Wall time of grading a class: N students who each hand in every solution notebook, quick mode.

Each student's folder holds a copy of ``solutions/NN_*.ipynb`` (all ten lessons; 00 has no
exercise and is not graded); ``leo grade`` runs them in the sandbox with ``--jobs`` notebooks at
a time, the way the instructor guide says. The copies hand in no ``runs/hb4/`` folder, so every
row should read 41 of 45 (09's two agent points: "no trained agent"). The target (issue #20): a
class of 30 in at most 45 minutes on 2 cores.

Prints JSON: the wall time, seconds per student, the per-notebook seconds (median over the class)
and every total the rows got.

    .venv/bin/python benchmarks/grade_class.py --students 30 --jobs 2 > results/bench_grade_class30.json
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--students", type=int, default=30, help="class size (default 30)")
    p.add_argument("--jobs", type=int, default=2, help="notebooks graded at the same time (default 2)")
    p.add_argument("--timeout", type=float, default=600, help="seconds per notebook (default 600)")
    args = p.parse_args()
    if args.students < 1 or args.jobs < 1:
        raise ValueError(f"--students {args.students} and --jobs {args.jobs} must be at least 1")
    from leo_tutorial.course.grade import grade

    lessons = sorted((ROOT / "solutions").glob("[0-9][0-9]_*.ipynb"))
    with tempfile.TemporaryDirectory(prefix="leo-class-") as tmp:
        subs = Path(tmp) / "submissions"
        for i in range(args.students):
            folder = subs / f"s{i + 1:02d}"
            folder.mkdir(parents=True)
            for lesson in lessons:
                shutil.copy(lesson, folder / lesson.name)
        start = time.perf_counter()
        summary = grade(subs, Path(tmp) / "out" / "grades.csv", solutions_dir=ROOT / "solutions",
                        timeout_per_notebook=args.timeout, jobs=args.jobs, progress=sys.stderr.isatty())
        wall = time.perf_counter() - start
    students = summary["students"]
    per_notebook: dict[str, list[float]] = {}
    for report in students.values():
        for stem, nb in report["notebooks"].items():
            per_notebook.setdefault(stem, []).append(float(nb.get("seconds", 0.0)))
    totals = sorted({f"{r['total']}/{r['max_total']}" for r in students.values()})
    print(json.dumps({
        "students": args.students, "jobs": args.jobs, "mode": "quick",
        "wall_s": round(wall, 1), "wall_min": round(wall / 60, 1), "per_student_s": round(wall / args.students, 1),
        "notebook_median_s": {k: round(statistics.median(v), 1) for k, v in sorted(per_notebook.items())},
        "totals": totals, "target_min": 45, "within_target": wall / 60 <= 45,
        "cpus": os.cpu_count(), "machine": platform.processor() or platform.machine(),
    }, indent=2))


if __name__ == "__main__":
    main()
