"""Batch grading: run every student's notebooks with the hidden tests back in, score, write CSV.

``grade(submissions_dir, out_csv)`` (CLI: ``leo grade SUBMISSIONS --out grades.csv``).

Layout of SUBMISSIONS -- either or both of:

* one folder per student: ``SUBMISSIONS/<student>/.../NN_name.ipynb`` (searched
  recursively, so nbgrader's ``submitted/<student>/<assignment>/`` layout works as is);
* notebooks directly: ``SUBMISSIONS/<student>__NN_name.ipynb`` -- the student id is the
  file stem before the first ``__``. A file without ``__`` is taken as ``<student>.ipynb``
  only when the course has a single notebook.

Notebooks are matched to ``solutions/NN_name.ipynb`` by file name; files that match no
course notebook (or duplicates) are skipped and listed under ``"ignored"`` in the JSON
report. For each student and course notebook:

1. the submission is copied into a fresh scratch folder (the instructor's files are
   never written by a submission; the kernel's working directory is that scratch folder);
2. every graded cell (nbgrader ``grade: true``, ``solution: false``) is overwritten,
   matched by ``grade_id``, with the cell from the solutions notebook -- hidden tests
   included, points taken from the solutions notebook (as ``nbgrader autograde`` does);
3. it runs in a fresh ``python3`` kernel (this interpreter) in its own process group,
   with ``LEO_CHECKS_STRICT=1`` so checks raise, ``allow_errors=True``, a per-cell timeout
   and a wall-clock limit for the whole notebook (the process group and the kernel are
   killed when it is reached), and each cell's output capped;
4. each graded cell scores full points when it ran without error and 0 otherwise, with
   a short reason: ``not done yet (NotImplementedError)``, ``timeout``, ``kernel died``,
   ``missing notebook``, ``check cell deleted``, or the error name and the first line of
   its message.

Output: ``out_csv`` with one row per student -- ``student``, one column per exercise
(``NN_name:grade_id``), ``total``, ``max_total``, ``reasons`` (``;``-joined, one per exercise
that lost points) -- and ``grades.json`` next to it (same stem, ``.json``) with every
detail: per exercise the reason and the error's traceback tail, per notebook the run time
and what happened. ``feedback_dir`` optionally keeps each executed notebook.

This isolates submissions from *each other* and from the instructor's working copy, not
from the machine: a submission runs with the grader's user rights. Grade untrusted work in
a container or a throwaway account.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import nbformat
from nbformat import NotebookNode

from leo_tutorial.course.build import solution_notebooks, validate_source

__all__ = ["Exercise", "course_exercises", "find_submissions", "grade", "main_cli"]

_RUNNER = Path(__file__).with_name("_runner.py")
_TIMEOUT_ENAME = "LeoCellTimeout"  # written by _runner.py for an interrupted cell
NOT_DONE = "not done yet (NotImplementedError)"
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


@dataclass(frozen=True)
class Exercise:
    """One graded cell of a course notebook."""

    notebook: str  # file stem, e.g. "01_pixels"
    grade_id: str
    points: float
    source: str  # the instructor's cell source, hidden tests included

    @property
    def column(self) -> str:
        return f"{self.notebook}:{self.grade_id}"


def _is_autograded(cell: NotebookNode) -> bool:
    meta = cell.get("metadata", {}).get("nbgrader", {})
    return cell.get("cell_type") == "code" and bool(meta.get("grade")) and not meta.get("solution")


def course_exercises(solutions_dir: str | Path = "solutions") -> dict[str, list[Exercise]]:
    """The graded cells of every ``solutions_dir/*.ipynb``, by notebook stem, in cell order.

    Cells that are both solution and graded (nbgrader's manually graded answers) are not
    auto-graded and so not listed.
    """
    course: dict[str, list[Exercise]] = {}
    for path in solution_notebooks(solutions_dir):
        nb = nbformat.read(path, as_version=4)
        validate_source(nb, where=str(path))
        course[path.stem] = [
            Exercise(path.stem, c.metadata.nbgrader.grade_id, c.metadata.nbgrader.points, c.source)
            for c in nb.cells
            if _is_autograded(c)
        ]
    return course


def _skip(path: Path) -> bool:
    return any(part.startswith(".") for part in path.parts)


def find_submissions(
    submissions_dir: str | Path, notebooks: list[str]
) -> tuple[dict[str, dict[str, Path]], list[dict]]:
    """Map student -> {notebook stem -> submitted file}; also the files that were skipped.

    See the module docstring for the two layouts. Raises FileNotFoundError when the folder
    does not exist and ValueError when no submission matches a course notebook.
    """
    root = Path(submissions_dir)
    if not root.is_dir():
        raise FileNotFoundError(
            f"submissions folder {str(root)!r} does not exist; pass the folder holding one "
            "folder per student (or STUDENT__NN_name.ipynb files)"
        )
    known = set(notebooks)
    found: dict[str, dict[str, Path]] = {}
    ignored: list[dict] = []

    def add(student: str, stem: str, path: Path) -> None:
        if stem not in known:
            ignored.append({"path": str(path), "why": f"no course notebook named {stem}.ipynb"})
        elif stem in found.setdefault(student, {}):
            ignored.append({"path": str(path), "why": f"duplicate of {found[student][stem]}"})
        else:
            found[student][stem] = path

    for entry in sorted(root.iterdir()):
        if entry.name.startswith("."):
            continue
        if entry.is_dir():
            files = [p for p in entry.rglob("*.ipynb") if p.is_file() and not _skip(p.relative_to(entry))]
            for path in sorted(files, key=lambda p: (len(p.relative_to(entry).parts), str(p))):
                add(entry.name, path.stem, path)
        elif entry.suffix == ".ipynb":
            student, sep, stem = entry.stem.partition("__")
            if not sep:
                if len(known) == 1:
                    stem = next(iter(known))
                else:
                    ignored.append({"path": str(entry), "why": "flat file name must be STUDENT__NN_name.ipynb"})
                    continue
            add(student, stem, entry)
    found = {s: nbs for s, nbs in found.items() if nbs}
    if not found:
        raise ValueError(
            f"no submissions found in {str(root)!r}: expected STUDENT/NN_name.ipynb or "
            f"STUDENT__NN_name.ipynb for course notebooks {sorted(known)}"
        )
    return found, ignored


# --------------------------------------------------------------------------- one notebook
@dataclass
class _Run:
    """What happened when one submission notebook was executed."""

    cells: dict[int, dict] = field(default_factory=dict)  # cell index -> last progress entry
    running: int | None = None  # index of the cell running when the run ended abnormally
    over_time: bool = False
    dead: bool = False
    failure: str = ""  # why the runner failed, when it did
    seconds: float = 0.0
    executed: Path | None = None


def _prepare(path: Path, exercises: list[Exercise]) -> tuple[NotebookNode, dict[str, int]]:
    """The submission with graded cells overwritten from the solutions; grade_id -> cell index."""
    nb = nbformat.read(path, as_version=4)
    by_id = {e.grade_id: e for e in exercises}
    where: dict[str, int] = {}
    for i, cell in enumerate(nb.cells):
        gid = cell.get("metadata", {}).get("nbgrader", {}).get("grade_id")
        if cell.get("cell_type") == "code":
            cell.outputs, cell.execution_count = [], None
        if gid in by_id and gid not in where and cell.get("cell_type") == "code":
            ex = by_id[gid]
            cell.source = ex.source
            cell.metadata["nbgrader"] = {
                "grade": True, "grade_id": gid, "locked": True, "points": ex.points,
                "schema_version": 3, "solution": False,
            }
            where[gid] = i
        elif gid in by_id and gid in where:
            cell.metadata.pop("nbgrader", None)  # a student's copy of a check cell: not graded
    nb.metadata["kernelspec"] = {"display_name": "Python 3 (ipykernel)", "language": "python", "name": "python3"}
    return nb, where


def _kill_group(pid: int) -> None:
    """SIGKILL process group ``pid`` (a session leader we started); never 0, 1 or negative."""
    if pid <= 1:
        return
    try:
        os.killpg(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _wait_gone(pid: int, seconds: float = 5.0) -> None:
    """Wait until process ``pid`` has exited (or is a zombie), so no killed kernel spins on."""
    deadline = time.monotonic() + seconds
    stat = Path(f"/proc/{pid}/stat")
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
            if stat.is_file() and stat.read_text().rsplit(")", 1)[-1].split()[0] == "Z":
                return
        except (ProcessLookupError, PermissionError, FileNotFoundError):
            return
        time.sleep(0.05)


def _execute(nb: NotebookNode, scratch: Path, *, cell_timeout: float, notebook_timeout: float,
             max_output_bytes: int) -> _Run:
    """Run ``nb`` in ``scratch/work`` via ``_runner.py``, killing it after ``notebook_timeout``."""
    work = scratch / "work"
    work.mkdir()
    nb_path = work / "submission.ipynb"
    nbformat.write(nb, nb_path)
    job = {
        "notebook": str(nb_path),
        "workdir": str(work),
        "progress": str(scratch / "progress.jsonl"),
        "executed": str(scratch / "executed.ipynb"),
        "kernel_pid": str(scratch / "kernel.pid"),
        "cell_timeout": cell_timeout,
        "max_output_bytes": max_output_bytes,
        "kernel_name": "python3",
    }
    (scratch / "job.json").write_text(json.dumps(job), encoding="utf-8")
    env = dict(os.environ)
    env.update({
        "LEO_CHECKS_STRICT": "1",
        "JUPYTER_RUNTIME_DIR": str(scratch / "runtime"),
        "JUPYTER_PLATFORM_DIRS": "1",
        "PYDEVD_DISABLE_FILE_VALIDATION": "1",
    })
    env.setdefault("MPLBACKEND", "Agg")
    run = _Run()
    start = time.monotonic()
    with open(scratch / "runner.log", "wb") as log:
        proc = subprocess.Popen(
            [sys.executable, str(_RUNNER), str(scratch / "job.json")],
            cwd=scratch, env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        try:
            code = proc.wait(timeout=notebook_timeout)
        except subprocess.TimeoutExpired:
            run.over_time = True
            code = None
            _kill_group(proc.pid)
            proc.wait()
    kernel_pid = scratch / "kernel.pid"
    if code != 0 and kernel_pid.is_file():
        text = kernel_pid.read_text().strip()
        if text.isdigit():
            _kill_group(int(text))
            _wait_gone(int(text))
    run.seconds = time.monotonic() - start
    progress = scratch / "progress.jsonl"
    for line in progress.read_text(encoding="utf-8").splitlines() if progress.is_file() else []:
        entry = json.loads(line)
        if entry["status"] == "started":
            run.running = entry["index"]
        elif entry["status"] == "dead":
            run.dead, run.running = True, entry.get("index")
        elif entry["status"] == "runner_error":
            run.failure = f"{entry.get('ename', '')}: {_first_line(entry.get('evalue', ''))}"
            run.running = entry.get("index")
        else:
            run.cells[entry["index"]] = entry
            run.running = None
    if code not in (0, None) and not run.failure:
        log_tail = (scratch / "runner.log").read_text(encoding="utf-8", errors="replace").strip()[-500:]
        run.failure = f"runner exited with code {code}: {log_tail}"
        run.dead = True
    if (scratch / "executed.ipynb").is_file():
        run.executed = scratch / "executed.ipynb"
    return run


def _first_line(text: str) -> str:
    text = _ANSI.sub("", text or "").strip()
    return text.splitlines()[0][:200] if text else ""


def _reason(entry: dict) -> str:
    ename = entry.get("ename", "")
    if ename == _TIMEOUT_ENAME:
        return "timeout"
    if ename == "NotImplementedError":
        return NOT_DONE
    first = _first_line(entry.get("evalue", ""))
    return f"{ename}: {first}" if first else ename


def _score_notebook(nb: NotebookNode, where: dict[str, int], exercises: list[Exercise], run: _Run) -> dict:
    """Per-exercise points, reasons and error details for one executed submission."""
    results: dict[str, dict] = {}
    graded = sorted(where.values())
    for ex in exercises:
        res = {"points": 0, "max_points": ex.points, "reason": ""}
        i = where.get(ex.grade_id)
        if i is None:
            res["reason"] = "check cell deleted"
        elif i in run.cells and run.cells[i]["status"] == "ok":
            res["points"] = ex.points
        elif i in run.cells:
            entry = run.cells[i]
            res["reason"] = _reason(entry)
            res["error"] = {
                "ename": entry.get("ename", ""),
                "evalue": _ANSI.sub("", entry.get("evalue", ""))[:1000],
                "traceback": _ANSI.sub("", "\n".join(entry.get("traceback", [])))[-3000:],
            }
            if res["reason"] != "timeout" and res["reason"] != NOT_DONE:
                # A check failing because an earlier exercise cell is still the stub
                # (e.g. NameError) is "not done yet", not a bug in the student's code.
                prev = max((g for g in graded if g < i), default=-1)
                if any(run.cells.get(j, {}).get("ename") == "NotImplementedError" for j in range(prev + 1, i)):
                    res["reason"] = NOT_DONE
        elif run.over_time:
            res["reason"] = "timeout"
        elif run.dead:
            res["reason"] = "kernel died"
        else:
            res["reason"] = f"not run ({run.failure or 'grader error'})"
        results[ex.grade_id] = res
    return results


def _grade_one(student: str, stem: str, path: Path | None, exercises: list[Exercise], settings: dict,
               feedback_dir: Path | None) -> dict:
    """Grade one student's notebook; never raises for anything the submission does."""
    report: dict = {"path": str(path) if path else None, "status": "graded", "seconds": 0.0}
    if path is None:
        report["status"] = "missing notebook"
        report["exercises"] = {e.grade_id: {"points": 0, "max_points": e.points, "reason": "missing notebook"}
                               for e in exercises}
        return report
    try:
        nb, where = _prepare(path, exercises)
    except Exception as exc:  # noqa: BLE001 - an unreadable notebook loses its points, nothing more
        why = f"unreadable notebook ({type(exc).__name__}: {_first_line(str(exc))})"
        report["status"] = why
        report["exercises"] = {e.grade_id: {"points": 0, "max_points": e.points, "reason": why} for e in exercises}
        return report
    with tempfile.TemporaryDirectory(prefix="leo-grade-") as tmp:
        run = _execute(nb, Path(tmp), **settings)
        report["seconds"] = round(run.seconds, 2)
        if run.over_time:
            report["status"] = f"timeout (notebook ran over {settings['notebook_timeout']:g} s)"
        elif run.dead:
            report["status"] = f"kernel died ({run.failure})" if run.failure else "kernel died"
        elif run.failure:
            report["status"] = f"grader error ({run.failure})"
        report["exercises"] = _score_notebook(nb, where, exercises, run)
        if feedback_dir is not None and run.executed is not None:
            target = feedback_dir / student / f"{stem}.ipynb"
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(run.executed.read_bytes())
    return report


# --------------------------------------------------------------------------- the batch
def _num(x: float) -> int | float:
    return int(x) if float(x).is_integer() else round(float(x), 4)


def _positive(name: str, value, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name}={value!r}: must be a number of seconds > 0")


def grade(
    submissions_dir: str | Path,
    out_csv: str | Path = "grades.csv",
    solutions_dir: str | Path = "solutions",
    timeout_per_notebook: float = 120,
    cell_timeout: float | None = None,
    jobs: int = 2,
    max_output_bytes: int = 100_000,
    feedback_dir: str | Path | None = None,
    progress: bool = True,
) -> dict:
    """Grade every submission in ``submissions_dir``; write ``out_csv`` and its ``.json`` report.

    ``timeout_per_notebook``: wall-clock seconds for one whole notebook, kernel start
    included; past it the notebook's process group and kernel are killed and every graded
    cell not yet finished scores 0 ("timeout"). ``cell_timeout``: seconds for one cell before
    it is interrupted (default: half of ``timeout_per_notebook``, so one endless loop still
    leaves time for the remaining cells; rounded up to whole seconds). ``jobs``: notebooks run at the same time.
    ``max_output_bytes``: output kept per cell. ``feedback_dir``: if given, each executed
    notebook is saved as ``feedback_dir/<student>/NN_name.ipynb``.

    Returns the JSON report (also written next to ``out_csv``).
    """
    _positive("timeout_per_notebook", timeout_per_notebook)
    _positive("cell_timeout", cell_timeout, allow_none=True)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs={jobs!r}: must be a whole number >= 1")
    if isinstance(max_output_bytes, bool) or not isinstance(max_output_bytes, int) or max_output_bytes < 1:
        raise ValueError(f"max_output_bytes={max_output_bytes!r}: must be a whole number >= 1")
    course = course_exercises(solutions_dir)
    if not any(course.values()):
        raise ValueError(f"solutions folder {str(solutions_dir)!r} has no graded cells (nbgrader grade: true)")
    students, ignored = find_submissions(submissions_dir, list(course))
    out_csv = Path(out_csv)
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    feedback = Path(feedback_dir) if feedback_dir is not None else None
    settings = {
        "cell_timeout": float(cell_timeout if cell_timeout is not None else timeout_per_notebook / 2),
        "notebook_timeout": float(timeout_per_notebook),
        "max_output_bytes": max_output_bytes,
    }
    tasks = [(s, nb) for s in sorted(students) for nb in course if course[nb]]
    reports: dict[tuple[str, str], dict] = {}

    from tqdm.auto import tqdm

    with ThreadPoolExecutor(max_workers=jobs) as pool, tqdm(
        total=len(tasks), desc="grading", unit="notebook", disable=not progress, file=sys.stderr
    ) as bar:
        futures = {
            pool.submit(_grade_one, s, nb, students[s].get(nb), course[nb], settings, feedback): (s, nb)
            for s, nb in tasks
        }
        for fut in as_completed(futures):
            reports[futures[fut]] = fut.result()
            bar.update(1)

    columns = [e.column for nb in course for e in course[nb]]
    max_total = sum(e.points for nb in course for e in course[nb])
    summary: dict = {
        "solutions": str(solutions_dir),
        "submissions": str(submissions_dir),
        "settings": {**settings, "jobs": jobs},
        "exercises": {e.column: {"points": _num(e.points)} for nb in course for e in course[nb]},
        "ignored": ignored,
        "students": {},
    }
    rows = []
    for student in sorted(students):
        row: dict = {"student": student}
        reasons, total, notebooks = [], 0.0, {}
        for nb in course:
            if not course[nb]:
                continue
            rep = reports[(student, nb)]
            notebooks[nb] = rep
            for ex in course[nb]:
                res = rep["exercises"][ex.grade_id]
                row[ex.column] = _num(res["points"])
                total += res["points"]
                if res["points"] < ex.points:
                    reasons.append(f"{ex.column}: {res['reason']}")
        row.update(total=_num(total), max_total=_num(max_total), reasons="; ".join(reasons))
        rows.append(row)
        summary["students"][student] = {"total": _num(total), "max_total": _num(max_total), "notebooks": notebooks}
    with out_csv.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=["student", *columns, "total", "max_total", "reasons"])
        writer.writeheader()
        writer.writerows(rows)
    out_csv.with_suffix(".json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return summary


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """The ``leo grade`` arguments, added to ``parser`` (a subparser) or a new parser."""
    p = parser or argparse.ArgumentParser(prog="leo grade", description="grade student submissions in batch")
    p.add_argument("submissions", help="folder of STUDENT/ folders or STUDENT__NN_name.ipynb files")
    p.add_argument("--out", default="grades.csv", help="CSV to write; the JSON report goes next to it")
    p.add_argument("--solutions", default="solutions", help="instructor notebooks (with hidden tests)")
    p.add_argument("--timeout", type=float, default=120, help="seconds per notebook (wall clock)")
    p.add_argument("--cell-timeout", type=float, default=None, help="seconds per cell (default: half of --timeout)")
    p.add_argument("--jobs", type=int, default=2, help="notebooks graded at the same time")
    p.add_argument("--max-output", type=int, default=100_000, help="characters of output kept per cell")
    p.add_argument("--feedback", default=None, help="folder to keep each executed notebook in")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main_cli(args: argparse.Namespace | list[str] | None = None) -> int:
    """Run ``leo grade`` from parsed ``args`` (see :func:`build_parser`) or an argv list.

    Prints one summary line per student and where the CSV and JSON went; returns 0.
    """
    if not isinstance(args, argparse.Namespace):
        args = build_parser().parse_args(args)
    summary = grade(
        args.submissions, args.out, solutions_dir=args.solutions, timeout_per_notebook=args.timeout,
        cell_timeout=args.cell_timeout, jobs=args.jobs, max_output_bytes=args.max_output,
        feedback_dir=args.feedback, progress=not args.no_progress,
    )
    for student, info in summary["students"].items():
        print(f"{student}: {info['total']}/{info['max_total']}")
    for student, info in summary["students"].items():
        for nb, rep in info["notebooks"].items():
            if rep["status"].startswith("grader error"):
                print(f"warning: {student}/{nb}: {rep['status']}", file=sys.stderr)
    for item in summary["ignored"]:
        print(f"ignored {item['path']}: {item['why']}", file=sys.stderr)
    print(f"wrote {args.out} and {Path(args.out).with_suffix('.json')}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main_cli(sys.argv[1:]))
