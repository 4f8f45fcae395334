"""``leo build-students`` (student notebooks from the solutions) and ``leo grade`` (batch grading)."""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

_GIB_DEFAULTS = {"memory_limit": 6.0, "sandbox_memory": 8.0, "scratch": 2.0}
#: ``course.reading.READ_TIMEOUT`` as ``leo grade --help`` shows it without importing nbformat
#: (tests/test_cli_startup.py checks it still says so).
READ_TIMEOUT_SHOWN = "60 s"


def _cmd_build_students(args: argparse.Namespace) -> int:
    from leo_tutorial.course.build import build_students

    for path in build_students(args.solutions, args.out):
        print(path)
    return 0


def _cmd_grade(args: argparse.Namespace) -> int:
    """``leo grade``: grade, then one summary line per student and where the CSV and JSON went; 0.

    Where the sandbox cannot start (and ``--unsafe-no-sandbox`` was not given) it grades
    nothing, writes no CSV, says why on stderr and returns 3.
    """
    from leo_tutorial.course.grade import SandboxRefused

    try:
        summary = _grade_from_args(args)
    except SandboxRefused as exc:
        print(f"leo grade: refused: {exc}", file=sys.stderr)
        return 3
    return _print_summary(summary, args)


def _grade_from_args(args: argparse.Namespace) -> dict:
    from leo_tutorial.course import sandbox
    from leo_tutorial.course.grade import grade

    for flag in ("memory_limit", "sandbox_memory", "scratch"):
        value = getattr(args, flag)
        if not math.isfinite(value) or value <= 0:
            raise ValueError(f"--{flag.replace('_', '-')} {value!r}: give a size in GiB > 0, e.g. "
                             f"--{flag.replace('_', '-')} {_GIB_DEFAULTS[flag]:g}")
    return grade(
        args.submissions, args.out, solutions_dir=args.solutions, timeout_per_notebook=args.timeout,
        cell_timeout=args.cell_timeout, jobs=args.jobs, max_output_bytes=args.max_output,
        feedback_dir=args.feedback, progress=not args.no_progress, unsafe_no_sandbox=args.unsafe_no_sandbox,
        limits=sandbox.Limits(memory_bytes=int(args.memory_limit * (1 << 30)),
                              sandbox_memory_bytes=int(args.sandbox_memory * (1 << 30)),
                              scratch_bytes=int(args.scratch * (1 << 30))), judges_file=args.judges,
        seed=args.seed, quick=not args.full, roster=args.roster,
        **({} if args.read_timeout is None else {"read_timeout": args.read_timeout}),
    )


def _print_summary(summary: dict, args: argparse.Namespace) -> int:
    """One line per student on stdout, warnings on stderr; every student-made text through :func:`printable`."""
    from leo_tutorial.course.submissions import printable as p

    for student, info in summary["students"].items():
        print(f"{p(student)}: {info['total']}/{info['max_total']}")
    for student, info in summary["students"].items():
        for nb, rep in info["notebooks"].items():
            if rep["status"].startswith(("grader error", "refused")):
                print(f"warning: {p(student)}/{nb}: {p(rep['status'])}", file=sys.stderr)
            if rep.get("left_behind"):
                print(f"warning: {p(student)}/{nb}: scratch files left behind: {p(rep['left_behind'])}",
                      file=sys.stderr)
    if summary["settings"].get("sandbox_cgroup", "").startswith("none"):
        why = summary["settings"]["sandbox_cgroup"]
        print(f"warning: sandbox memory and processes are limited per process only ({why}); grade as root "
              "on a machine with cgroups to limit each sandbox as a whole", file=sys.stderr)
    unjudged = [c for c, e in summary["exercises"].items() if not e["judged"]]
    if unjudged:
        print(f"warning: no judge for {unjudged}: these score on the check cell's clean run alone, which a "
              "submission can fake; add them to judges.py", file=sys.stderr)
    for group in summary["identical_answers"]:
        print(f"warning: identical answers in {group['notebook']}: {', '.join(map(p, group['students']))} (review)",
              file=sys.stderr)
    for group in summary.get("same_agent", []):
        print(f"warning: the same trained agent in {group['notebook']}: {', '.join(map(p, group['students']))} "
              "(review)", file=sys.stderr)
    for names in summary.get("look_alike_ids", []):
        print(f"warning: folders whose names look alike: {', '.join(map(p, names))} (each graded on its own "
              "work as a student of its own)", file=sys.stderr)
    for item in summary["ignored"]:
        print(f"ignored {p(item['path'])}: {p(item['why'])}", file=sys.stderr)
    print(f"wrote {args.out} and {Path(args.out).with_suffix('.json')}")
    return 0


def _add_grade_arguments(p: argparse.ArgumentParser) -> None:
    """The ``leo grade`` arguments (no library import: ``leo grade --help`` stays fast)."""
    p.add_argument("submissions", help="folder of one folder per student, STUDENT/NN_name.ipynb")
    p.add_argument("--out", default="grades.csv", help="CSV to write; the JSON report goes next to it")
    p.add_argument("--solutions", default="solutions", help="instructor notebooks (with hidden tests)")
    p.add_argument("--timeout", type=float, default=120, help="seconds per notebook (wall clock)")
    p.add_argument("--cell-timeout", type=float, default=None, help="seconds per cell (default: half of --timeout)")
    p.add_argument("--jobs", type=int, default=2, help="notebooks graded at the same time")
    p.add_argument("--max-output", type=int, default=100_000, help="characters of output kept per cell")
    p.add_argument("--feedback", default=None, help="folder to keep each executed notebook in")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--unsafe-no-sandbox", action="store_true",
                   help="run kernels without the sandbox (limits only): only for notebooks you trust")
    p.add_argument("--memory-limit", type=float, default=_GIB_DEFAULTS["memory_limit"],
                   help="GiB of address space per sandboxed process")
    p.add_argument("--sandbox-memory", type=float, default=_GIB_DEFAULTS["sandbox_memory"],
                   help="GiB of memory for all of one sandbox's processes and in-memory files (its cgroup)")
    p.add_argument("--scratch", type=float, default=_GIB_DEFAULTS["scratch"],
                   help="GiB of each of the sandbox's writable file systems (/submission, /tmp, /dev/shm)")
    p.add_argument("--judges", default=None, help="grader-only hidden tests (default: SOLUTIONS/judges.py)")
    p.add_argument("--seed", type=int, default=None, help="seed of the judges' inputs (default: fresh)")
    p.add_argument("--full", action="store_true", help="run notebooks in full mode (default: LEO_QUICK=1 for all)")
    p.add_argument("--roster", default=None,
                   help="CSV of the student ids to grade (a column 'id', or one per line): other folders are "
                        "reported and left alone, an id without a folder gets a row saying 'no submission'")
    p.add_argument("--read-timeout", type=float, default=None,
                   help="seconds for the grader's own reading of one submission (parse, static checks); default: "
                        f"leo_tutorial.course.reading.READ_TIMEOUT, {READ_TIMEOUT_SHOWN}")


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``leo build-students`` and ``leo grade``."""
    s = sub.add_parser("build-students", help="write notebooks/ from solutions/")
    s.add_argument("--solutions", default="solutions", help="the instructor notebooks (with solutions)")
    s.add_argument("--out", default="notebooks", help="folder for the student notebooks (solutions taken out)")
    s.set_defaults(func=_cmd_build_students)

    g = sub.add_parser("grade", help="grade a folder of student submissions into a CSV")
    _add_grade_arguments(g)
    g.set_defaults(func=_cmd_grade)
