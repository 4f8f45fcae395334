"""Batch grading: run every student's notebooks with the hidden tests back in, score, write CSV.

``grade(submissions_dir, out_csv)`` (CLI: ``leo grade SUBMISSIONS --out grades.csv``, in
:mod:`leo_tutorial.cli.course`). This module runs the batch; the steps live in

* :mod:`~leo_tutorial.course.submissions` -- the layout of SUBMISSIONS (one folder per student;
  anything else is reported and left alone), the optional roster, which file is graded, student ids;
* :mod:`~leo_tutorial.course.reading` -- the grader's own reading of a submission, in a child
  process with a time and memory budget;
* :mod:`~leo_tutorial.course.execute` -- the run in a sandboxed kernel, with its time limits;
* :mod:`~leo_tutorial.course.score` -- the course's exercises, the judges' probes, the points;
* :mod:`~leo_tutorial.course.report` -- ``grades.csv``, ``grades.json``, the feedback notebooks.

For each student and course notebook:

1. the submission is read (a regular file, no links) into a fresh scratch folder (the
   instructor's files are never written by a submission) -- by a child process with a time
   and memory budget (:mod:`leo_tutorial.course.reading`), never in this process;
2. every graded cell (nbgrader ``grade: true``, ``solution: false``) is overwritten,
   matched by ``grade_id``, with the cell from the solutions notebook -- hidden tests
   included, points taken from the solutions notebook (as ``nbgrader autograde`` does);
3. it runs in a fresh ``python3`` kernel (this interpreter's ipykernel) in a sandbox, with
   ``LEO_CHECKS_STRICT=1`` so checks raise, ``LEO_QUICK=1`` unless ``quick=False``,
   ``allow_errors=True``, a per-cell timeout and a wall-clock limit for the whole notebook
   (the runner is killed when it is reached, and the sandbox with it), and each cell's
   output capped; right after each graded cell that ran cleanly, that exercise's judge
   probes the student's function -- except for the exercises with a library twin, which are
   probed in a second kernel, in a fresh sandbox that never had the twins' code, once the
   first sandbox is confirmed gone (:mod:`~leo_tutorial.course.twin_kernel`);
4. each graded cell scores full points when it ran without error and its judge (if any)
   agreed, 0 otherwise, with a short reason: ``not done yet (NotImplementedError)``,
   ``timeout``, ``kernel died``, ``missing notebook``, ``check cell deleted``,
   ``hidden test: ...``, or the error name and the first line of its message.

Output: ``out_csv`` with one row per student and ``grades.json`` next to it (same stem,
``.json``) with every detail (:mod:`leo_tutorial.course.report`). ``feedback_dir``
optionally keeps each executed notebook.

Each kernel runs in a bubblewrap sandbox (:mod:`leo_tutorial.course.sandbox`) that sees only
its scratch copy and the Python environment, with resource limits; exercises with a judge
in the grader-only ``solutions/judges.py`` are scored on the student's function's answers to
inputs drawn at grading time, compared here with references computed in this process
(:mod:`leo_tutorial.course.judge`). Without the sandbox ``grade`` refuses to run unless
``unsafe_no_sandbox=True`` (``--unsafe-no-sandbox``).
"""
from __future__ import annotations

import math
import os
import secrets
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from leo_tutorial.course import agent_grade
from leo_tutorial.course import judge as judge_mod
from leo_tutorial.course import reading, sandbox
from leo_tutorial.course import twins as twins_mod
from leo_tutorial.course.execute import RunSettings, execute, first_line, progress_entries
from leo_tutorial.course.reading import prepare
from leo_tutorial.course.report import build_summary, identical_answers, record_run, save_feedback, write_grades
from leo_tutorial.course.sandbox import remove_tree
from leo_tutorial.course.score import (NOT_DONE, Exercise, course_exercises, draw_probes, failed, refuse_twin_uses,
                                       score_agents, score_notebook, twin_checks)
from leo_tutorial.course.twin_stubs import TwinStub, make_twin_stub
from leo_tutorial.course.twin_kernel import judge_twins
from leo_tutorial.course.submissions import (MAX_FOLDER_DEPTH, MAX_FOLDER_ENTRIES, find_submissions, look_alike_ids,
                                             printable, read_roster, student_label)

# grade() and SandboxRefused live here; the other names are re-exported from their modules for the callers
# that import them from here (the tests, the instructor guide).
__all__ = ["MAX_FOLDER_DEPTH", "MAX_FOLDER_ENTRIES", "NOT_DONE", "Exercise", "SandboxRefused", "course_exercises",
           "find_submissions", "grade", "identical_answers", "prepare", "printable", "progress_entries",
           "remove_tree", "twin_checks"]


class SandboxRefused(RuntimeError):
    """``leo grade`` will not run student code without its sandbox (unless told to)."""


def _positive(name: str, value, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name}={value!r}: must be a number of seconds > 0")


def _whole(value, minimum: int) -> bool:
    return not isinstance(value, bool) and isinstance(value, int) and value >= minimum


@dataclass(frozen=True)
class _Options:
    """The arguments of :func:`grade` but the two paths (see its docstring)."""

    solutions_dir: str | Path
    timeout_per_notebook: float
    cell_timeout: float | None
    jobs: int
    max_output_bytes: int
    feedback_dir: str | Path | None
    progress: bool
    unsafe_no_sandbox: bool
    limits: sandbox.Limits | None
    judges_file: str | Path | None
    seed: int | None
    quick: bool
    read_timeout: float

    def checked_limits(self) -> sandbox.Limits:
        """Raise ValueError for a bad option; return the sandbox's limits, checked."""
        _positive("timeout_per_notebook", self.timeout_per_notebook)
        _positive("cell_timeout", self.cell_timeout, allow_none=True)
        _positive("read_timeout", self.read_timeout)
        if not _whole(self.jobs, 1):
            raise ValueError(f"jobs={self.jobs!r}: must be a whole number >= 1")
        if not _whole(self.max_output_bytes, 1):
            raise ValueError(f"max_output_bytes={self.max_output_bytes!r}: must be a whole number >= 1")
        if self.seed is not None and not _whole(self.seed, 0):
            raise ValueError(f"seed={self.seed!r}: must be a whole number >= 0 (or None for a fresh one)")
        return (self.limits or sandbox.Limits()).validate()

    @property
    def judges_path(self) -> str | Path:
        return self.judges_file if self.judges_file is not None else Path(self.solutions_dir) / "judges.py"

    def run_settings(self, limits: sandbox.Limits) -> RunSettings:
        cell_timeout = self.cell_timeout if self.cell_timeout is not None else self.timeout_per_notebook / 2
        return RunSettings(cell_timeout=float(cell_timeout), notebook_timeout=float(self.timeout_per_notebook),
                           max_output_bytes=self.max_output_bytes, sandboxed=not self.unsafe_no_sandbox,
                           limits=limits, quick=bool(self.quick), read_timeout=float(self.read_timeout),
                           read_memory_bytes=reading.READ_MEMORY_BYTES)


@dataclass(frozen=True)
class _Course:
    """What the solutions folder gives the batch: exercises, judges, agent judges, static twin checks."""

    exercises: dict[str, list[Exercise]]
    judges: dict[str, judge_mod.Judge]
    agent_judges: dict[str, agent_grade.AgentJudge]
    statics: dict[str, tuple[dict, set, dict]]


def _load_course(options: _Options) -> _Course:
    """The course's exercises and grader-only tests, checked against each other (ValueError if not)."""
    course = course_exercises(options.solutions_dir)
    if not any(course.values()):
        raise ValueError(f"solutions folder {str(options.solutions_dir)!r} has no graded cells (nbgrader grade: true)")
    judges = judge_mod.load_judges(options.judges_path)
    columns_known = {e.column for nb in course for e in course[nb]}
    unknown = sorted(set(judges) - columns_known)
    if unknown:
        raise ValueError(f"judges for exercises the solutions do not have: {unknown}; "
                         f"use NN_name:grade_id keys from {sorted(columns_known)}")
    twins = twins_mod.load_twins(options.judges_path, columns_known)
    statics = twin_checks(options.solutions_dir, course, twins, judges)
    agent_judges = agent_grade.load_agent_judges(options.judges_path)
    unknown = sorted(set(agent_judges) - columns_known)
    if unknown:
        raise ValueError(f"agent judges for exercises the solutions do not have: {unknown}")
    return _Course(course, judges, agent_judges, statics)


@dataclass(frozen=True)
class _Batch:
    """What the grading of every notebook of one batch shares."""

    course: _Course
    settings: RunSettings
    feedback_dir: Path | None
    submissions_root: Path
    seed: int  # of the judges' inputs and the agents' held-out scenes
    twin_stubs: dict[str, TwinStub] = field(default_factory=dict)  # notebook stem -> its stubbed library


# --------------------------------------------------------------------------- one notebook
def _grade_one(batch: _Batch, student: str, stem: str, path: Path | None, k: int, uid: int | None) -> dict:
    """Grade one student's notebook (the batch's ``k``-th); never raises for anything the submission does."""
    exercises = batch.course.exercises[stem]
    if path is None:
        return failed(None, exercises, "missing notebook")
    scratch = Path(tempfile.mkdtemp(prefix="leo-grade-"))
    report: dict = {"path": str(path), "status": "graded", "seconds": 0.0}
    try:
        nb_path = scratch / "submission.ipynb"
        twins = batch.course.statics.get(stem)
        # read, prepared and statically checked in a child under a time and memory budget: the
        # twins are looked for in the file read here (never in what the kernel reports)
        found = reading.inspect_submission(path, exercises, nb_path, twins, timeout=batch.settings.read_timeout,
                                           memory_bytes=batch.settings.read_memory_bytes)
        if "error" in found:
            report = failed(path, exercises, f"unreadable notebook ({first_line(found['error'])})")
        else:
            report["answers_sha256"] = found["digest"]
            _run_and_score(report, batch, student, stem, nb_path, found, (batch.seed, k), uid,
                           twins[0] if twins else {})
            score_agents(report, path, exercises, batch.course.agent_judges, batch.submissions_root, batch.seed,
                         batch.settings, uid)
    finally:
        left = remove_tree(scratch)
        if left:  # the grade stands; the instructor is told what is left on the disk
            report["left_behind"] = f"{scratch}: {left}"
    return report


def _run_and_score(report: dict, batch: _Batch, student: str, stem: str, nb_path: Path, found: dict,
                   seed: tuple[int, ...], uid: int | None, twin_names: dict[str, tuple[str, ...]]) -> None:
    """Run the prepared notebook and fill ``report`` with its scores.

    ``found``: what the reading found. ``twin_names``: exercise column -> the library's twins,
    poisoned while that exercise's probe calls the student's function.
    """
    where = {str(k): int(v) for k, v in found["where"].items()}
    twin_uses = {str(k): str(v) for k, v in found["twin_uses"].items()}
    exercises = batch.course.exercises[stem]
    judged, probes = draw_probes(exercises, batch.course.judges, where, twin_names, seed, batch.settings.quick,
                                 kill_others=batch.settings.sandboxed)
    stub = batch.twin_stubs.get(stem)
    # with the twins stubbed (the sandbox), the exercises that have one are judged in a second kernel
    twinned = {e.grade_id for e in exercises if twin_names.get(e.column)} if stub is not None else set()
    run = execute(nb_path, nb_path.parent, batch.settings, uid=uid,
                  probes=[p for p in probes if p["key"] not in twinned], twin_stub=stub)
    if twinned:
        statics = batch.course.statics[stem]
        report["twin_kernel"] = judge_twins(
            run, nb_path, where, [p for p in probes if p["key"] in twinned],
            {e.grade_id: batch.course.judges[e.column] for e in exercises if e.grade_id in judged},
            statics[1], {n for names in twin_names.values() for n in names}, statics[2], batch.settings, uid, stub)
    record_run(report, run, batch.settings)
    report["exercises"] = score_notebook(where, exercises, run, judged)
    refuse_twin_uses(report["exercises"], exercises, twin_uses)
    if batch.feedback_dir is not None and run.executed is not None:
        save_feedback(batch.feedback_dir, student, stem, run.executed)


def _safe_grade_one(batch: _Batch, student: str, stem: str, path: Path | None, k: int, uid: int | None) -> dict:
    """:func:`_grade_one`, with any grader failure turned into a report (the batch always completes)."""
    try:
        return _grade_one(batch, student, stem, path, k, uid)
    except Exception as exc:  # noqa: BLE001
        return failed(path, batch.course.exercises[stem], f"grader error ({type(exc).__name__}: {first_line(exc)})")


# --------------------------------------------------------------------------- the batch
def _grade_all(batch: _Batch, students: dict[str, dict[str, Path]], jobs: int,
               progress: bool) -> dict[tuple[str, str], dict]:
    """(student, notebook stem) -> report, for every student and every notebook with exercises."""
    course = batch.course.exercises
    tasks = [(s, nb) for s in sorted(students) for nb in course if course[nb]]
    uid_base = 300_000 + (os.getpid() % 1000) * 10_000 if os.geteuid() == 0 and batch.settings.sandboxed else None
    reports: dict[tuple[str, str], dict] = {}

    from tqdm.auto import tqdm

    try:
        with ThreadPoolExecutor(max_workers=jobs) as pool, tqdm(
            total=len(tasks), desc="grading", unit="notebook", disable=not progress, file=sys.stderr
        ) as bar:
            futures = {
                pool.submit(_safe_grade_one, batch, s, nb, students[s].get(nb), k,
                            None if uid_base is None else uid_base + k % 10_000): (s, nb)
                for k, (s, nb) in enumerate(tasks)
            }
            for fut in as_completed(futures):
                student, stem = futures[fut]
                try:
                    reports[(student, stem)] = fut.result()
                except Exception as exc:  # noqa: BLE001 - _safe_grade_one raised after all: still a row
                    reports[(student, stem)] = failed(None, course[stem], f"grader error ({type(exc).__name__})")
                bar.update(1)
    finally:
        reading.shutdown()  # the reading servers of the grading threads
    return reports


def _twin_stubs(course: _Course, out_dir: Path) -> dict[str, TwinStub]:
    """Per notebook with twins, the library with those twins stubbed (what the sandbox's processes import)."""
    stubs = {}
    for stem, (twins, _given, _aliases) in course.statics.items():
        names = {n for column in twins.values() for n in column}
        if names:
            stubs[stem] = make_twin_stub(names, out_dir / stem)
    return stubs


def _refuse_without_sandbox() -> None:
    ok, why = sandbox.available()
    if not ok:
        raise SandboxRefused(f"cannot start the grading sandbox: {why}. Install/enable it, or pass "
                             "--unsafe-no-sandbox (unsafe_no_sandbox=True) to run student code unconfined")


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
    *,
    unsafe_no_sandbox: bool = False,
    limits: sandbox.Limits | None = None,
    judges_file: str | Path | None = None,
    seed: int | None = None,
    quick: bool = True,
    read_timeout: float = reading.READ_TIMEOUT,
    roster: str | Path | list[str] | None = None,
) -> dict:
    """Grade every submission in ``submissions_dir``; write ``out_csv`` and its ``.json`` report.

    ``timeout_per_notebook``: wall-clock seconds for one whole notebook, kernel start
    included; past it the notebook's sandbox is killed and every graded cell not yet
    finished scores 0 ("timeout"). ``cell_timeout``: seconds for one cell before it is
    interrupted (default: half of ``timeout_per_notebook``, so one endless loop still leaves
    time for the remaining cells; rounded up to whole seconds). ``jobs``: notebooks run at
    the same time. ``max_output_bytes``: output kept per cell. ``feedback_dir``: if given,
    each executed notebook is saved as ``feedback_dir/<student>/NN_name.ipynb``.

    ``unsafe_no_sandbox``: run kernels without the sandbox (resource limits only) -- only
    for trusted notebooks; without it, a machine where the sandbox cannot start raises
    :class:`SandboxRefused`. ``limits``: the sandbox's resource limits. ``judges_file``: the
    grader-only hidden tests (default ``solutions_dir/judges.py``). ``seed``: of the
    judges' inputs (default: fresh from the OS, written into the JSON report). ``quick``:
    run every notebook with ``LEO_QUICK=1`` (the same short runs for everyone).
    ``read_timeout``: seconds for the grader's own reading of one submission (parse, check
    cells put back, static twin check, copy fingerprint), done in a child process with a
    memory budget; a file that takes longer scores 0 for that notebook ("unreadable notebook").
    ``roster``: the instructor's student ids (a file for
    :func:`~leo_tutorial.course.submissions.read_roster`, or the ids): only the folders named
    like one are graded, the rest of ``submissions_dir`` is reported under ``"ignored"``, and an
    id without a folder gets a row saying "no submission".

    Returns the JSON report (also written next to ``out_csv``).
    """
    options = _Options(solutions_dir, timeout_per_notebook, cell_timeout, jobs, max_output_bytes, feedback_dir,
                       progress, unsafe_no_sandbox, limits, judges_file, seed, quick, read_timeout)
    checked = options.checked_limits()
    course = _load_course(options)
    ids = read_roster(roster) if isinstance(roster, (str, Path)) else None if roster is None else list(roster)
    students, ignored = find_submissions(submissions_dir, list(course.exercises), ids)
    if not options.unsafe_no_sandbox:
        _refuse_without_sandbox()
    out_csv = Path(out_csv)
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    settings = options.run_settings(checked)
    probe_cgroup, no_cgroup = sandbox.make_cgroup(f"leo-grade-{os.getpid()}-probe", checked)
    sandbox.remove_cgroup(probe_cgroup)
    stubs_dir = Path(tempfile.mkdtemp(prefix="leo-grade-twins-"))
    try:
        batch = _Batch(course, settings, None if options.feedback_dir is None else Path(options.feedback_dir),
                       Path(submissions_dir), secrets.randbits(63) if options.seed is None else options.seed,
                       _twin_stubs(course, stubs_dir) if settings.sandboxed else {})
        reports = _grade_all(batch, students, options.jobs, options.progress)
    finally:
        remove_tree(stubs_dir)
    summary, rows = build_summary(
        course.exercises, students, reports, ignored, solutions=str(solutions_dir), submissions=str(submissions_dir),
        settings={**settings.report(), "agent_judged": sorted(course.agent_judges), "jobs": options.jobs,
                  "seed": batch.seed,
                  "sandbox_cgroup": f"none: {no_cgroup}" if no_cgroup else "memory and processes limited"},
        judged=set(course.judges) | set(course.agent_judges))
    summary["roster"] = None if ids is None else str(roster) if isinstance(roster, (str, Path)) else len(ids)
    summary["look_alike_ids"] = look_alike_ids([p.name for p in Path(submissions_dir).iterdir()
                                                if p.is_dir() and not p.name.startswith(".")
                                                and student_label(p.name) in students])
    write_grades(out_csv, summary, rows, [e.column for nb in course.exercises for e in course.exercises[nb]])
    return summary
