"""Batch grading: run every student's notebooks with the hidden tests back in, score, write CSV.

``grade(submissions_dir, out_csv)`` (CLI: ``leo grade SUBMISSIONS --out grades.csv``).

Layout of SUBMISSIONS -- either or both of:

* one folder per student: ``SUBMISSIONS/<student>/.../NN_name.ipynb`` (searched
  recursively, so nbgrader's ``submitted/<student>/<assignment>/`` layout works as is);
* notebooks directly: ``SUBMISSIONS/<student>__NN_name.ipynb`` -- the student id is the
  file stem before the first ``__``. A file without ``__`` is taken as ``<student>.ipynb``
  only when the course has a single notebook.

Notebooks are matched to ``solutions/NN_name.ipynb`` by file name (copies such as
``NN_name (1).ipynb`` count, see :func:`find_submissions`); skipped files are listed under
``"ignored"`` in the JSON report, and every student found gets a row. Files for one student
and notebook from two sources (a flat file next to the student's folder, two flat files) are
refused for both, never chosen by file time. For each student and course notebook:

1. the submission is read (a regular file, no links) into a fresh scratch folder (the
   instructor's files are never written by a submission) -- by a child process with a time
   and memory budget (:mod:`leo_tutorial.course._inspect`), never in this process;
2. every graded cell (nbgrader ``grade: true``, ``solution: false``) is overwritten,
   matched by ``grade_id``, with the cell from the solutions notebook -- hidden tests
   included, points taken from the solutions notebook (as ``nbgrader autograde`` does);
3. it runs in a fresh ``python3`` kernel (this interpreter's ipykernel) in a sandbox, with
   ``LEO_CHECKS_STRICT=1`` so checks raise, ``LEO_QUICK=1`` unless ``quick=False``,
   ``allow_errors=True``, a per-cell timeout and a wall-clock limit for the whole notebook
   (the runner is killed when it is reached, and the sandbox with it), and each cell's
   output capped; right after each graded cell that ran cleanly, that exercise's judge
   probes the student's function;
4. each graded cell scores full points when it ran without error and its judge (if any)
   agreed, 0 otherwise, with a short reason: ``not done yet (NotImplementedError)``,
   ``timeout``, ``kernel died``, ``missing notebook``, ``check cell deleted``,
   ``hidden test: ...``, or the error name and the first line of its message.

Output: ``out_csv`` with one row per student -- ``student``, one column per exercise
(``NN_name:grade_id``), ``total``, ``max_total``, ``reasons`` (``;``-joined, one per exercise
that lost points), ``review`` (``;``-joined: notebooks whose answer cells are identical to
another student's, with whose; the points stand, the instructor decides) -- and ``grades.json`` next to it (same stem, ``.json``) with every
detail: per exercise the reason and the error's traceback tail, per notebook the run time
and what happened. ``feedback_dir`` optionally keeps each executed notebook.

Each kernel runs in a bubblewrap sandbox (:mod:`leo_tutorial.course.sandbox`) that sees only
its scratch copy and the Python environment, with resource limits; exercises with a judge
in the grader-only ``solutions/judges.py`` are scored on the student's function's answers to
inputs drawn at grading time, compared here with references computed in this process
(:mod:`leo_tutorial.course.judge`). Without the sandbox ``grade`` refuses to run unless
``unsafe_no_sandbox=True`` (``--unsafe-no-sandbox``).
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import re
import secrets
import signal
import stat
import subprocess
import sys
import tempfile
import threading
import time
import unicodedata
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import nbformat
from nbformat import NotebookNode

from leo_tutorial.course import _inspect
from leo_tutorial.course import agent_grade
from leo_tutorial.course import judge as judge_mod
from leo_tutorial.course import sandbox
from leo_tutorial.course.sandbox import remove_tree  # noqa: F401 - its old home; the tests and agent_grade use it
from leo_tutorial.course import twins as twins_mod
from leo_tutorial.course._inspect import MAX_NOTEBOOK_BYTES
from leo_tutorial.course._inspect import prepare as _prepare  # noqa: F401 - used by the tests
from leo_tutorial.course.build import solution_notebooks, validate_source

__all__ = ["Exercise", "course_exercises", "find_submissions", "grade", "main_cli"]

_RUNNER = Path(__file__).with_name("_runner.py")
_TIMEOUT_ENAME = "LeoCellTimeout"  # written by _runner.py for an interrupted cell
NOT_DONE = "not done yet (NotImplementedError)"
_READ_SETTINGS = ("read_timeout", "read_memory_bytes", "agent_judges", "submissions_root")  # not for the run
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


_COPY_SUFFIX = re.compile(r"^(?P<stem>.+?)(?:-checkpoint|\s*\(\d+\)|-Copy\d*|[ _-]copy(?:[ _-]?\d+)?)+$", re.IGNORECASE)


def _course_stem(name: str, known: set[str]) -> str | None:
    """The course notebook a file name stands for: exact, or a copy (``X (1)``, ``X-Copy1``, ``X-checkpoint``)."""
    stem = name[: -len(".ipynb")] if name.lower().endswith(".ipynb") else name
    stem = unicodedata.normalize("NFC", stem)
    if stem in known:
        return stem
    match = _COPY_SUFFIX.match(stem)
    return match.group("stem") if match and match.group("stem") in known else None


_ESCAPES = re.compile(r"\x1b(?:\[[0-?]*[ -/]*[@-~]|\][^\x07\x1b]*(?:\x07|\x1b\\)?|[PX^_][^\x1b]*(?:\x1b\\)?|.?)")


def printable(text) -> str:
    """``text`` safe to print on a terminal or put in one CSV cell: one line, no escapes.

    Terminal escape sequences (ANSI CSI, OSC, DCS ...) are removed; every other character that
    is not printable -- newlines, carriage returns, tabs, other control characters, Unicode
    line/paragraph separators and format characters such as right-to-left overrides -- becomes
    U+FFFD. Applied to student ids, file names and reasons wherever ``leo grade`` prints them
    or writes them into ``grades.csv``.
    """
    text = _ESCAPES.sub("", unicodedata.normalize("NFC", str(text)))
    return "".join(ch if ch.isprintable() else "\ufffd" for ch in text)


def _student_id(raw: str) -> str:
    """A student id as it goes into the CSV: NFC-normalised, escapes removed, control characters replaced."""
    return printable(raw)


MAX_FOLDER_DEPTH = 16  # folder levels searched below a student's folder
MAX_FOLDER_ENTRIES = 20_000  # files and folders looked at in one student's folder


def _walk(top: Path, skip) -> list[tuple[Path, list[str], list[str]]]:
    """``os.walk(top)`` without recursion, links or hidden folders (but ``.ipynb_checkpoints``), bounded.

    Returns (folder, sub-folder names, file names) for every folder searched, in name order.
    Folders deeper than :data:`MAX_FOLDER_DEPTH` and everything past
    :data:`MAX_FOLDER_ENTRIES` names are not searched; ``skip(path, why)`` is told, once each.
    A folder named like a notebook is listed with the files (so it can be refused by name).
    """
    out, stack, seen = [], [top], 0
    while stack:
        folder = stack.pop()
        try:
            with os.scandir(folder) as it:
                entries = sorted(it, key=lambda e: e.name)
        except OSError as exc:
            skip(folder, f"folder cannot be read ({type(exc).__name__})")
            continue
        seen += len(entries)
        if seen > MAX_FOLDER_ENTRIES:
            skip(top, f"more than {MAX_FOLDER_ENTRIES} files and folders: the rest is not searched")
            break
        dirs, files = [], []
        for e in entries:
            is_dir = e.is_dir(follow_symlinks=False)
            (dirs if is_dir else files).append(e.name)
        dirs = [d for d in dirs if not d.startswith(".") or d == ".ipynb_checkpoints"]
        out.append((Path(folder), dirs, files))
        below = [d for d in dirs if not d.lower().endswith(".ipynb")]
        if below and len(Path(folder).relative_to(top).parts) >= MAX_FOLDER_DEPTH:
            skip(Path(folder), f"folders nested deeper than {MAX_FOLDER_DEPTH} levels are not searched")
            continue
        stack.extend(Path(folder) / d for d in reversed(below))
    return out


def find_submissions(
    submissions_dir: str | Path, notebooks: list[str]
) -> tuple[dict[str, dict[str, Path]], list[dict]]:
    """Map student -> {notebook stem -> submitted file}; also the files that were skipped.

    See the module docstring for the two layouts. Every student found (a folder, or a flat
    ``STUDENT__...`` file) is a key, even one with no gradable notebook (then ``{}``; the
    reasons are in ``ignored``, each with its ``student``). Only regular files are graded:
    symbolic links (to a classmate's work, to ``/etc/passwd``), folders, FIFOs and devices
    with a notebook's name are skipped with the reason. ``NAME (1).ipynb``, ``NAME-Copy1``
    and ``.ipynb_checkpoints/NAME-checkpoint.ipynb`` count as ``NAME``.

    Each student folder is one *source*, and so is each flat file. Within one folder (the
    student's own files) the most recently modified file for a notebook is graded (a
    checkpoint only when there is nothing else), the others are listed. When one student
    and notebook have files from two sources -- a flat ``victim__01_x.ipynb`` next to the
    folder ``victim/``, or two flat files -- *none* of them is graded, whatever their times:
    each is listed in ``ignored`` with ``"refused": stem`` and a reason naming the other files
    and what to do. Student ids are NFC-normalised, with terminal escapes removed and control
    characters replaced (:func:`printable`); two folders whose names give the same id are
    both refused (``ignored`` says so) and the id gets a row with no grade. Raises
    FileNotFoundError when the folder does not exist and ValueError when it holds no
    student at all.
    """
    root = Path(submissions_dir)
    if not root.is_dir():
        raise FileNotFoundError(
            f"submissions folder {str(root)!r} does not exist; pass the folder holding one "
            "folder per student (or STUDENT__NN_name.ipynb files)"
        )
    known = set(notebooks)
    candidates: dict[str, dict[str, list[tuple]]] = {}
    folders: dict[str, set[str]] = {}
    ignored: list[dict] = []

    def skip(student: str | None, path: Path, why: str, **extra) -> None:
        ignored.append({"student": student, "path": str(path), "why": why, **extra})

    def consider(student: str, path: Path, name: str, checkpoint: bool, source: str) -> None:
        try:
            st = os.lstat(path)
        except OSError as exc:
            skip(student, path, f"cannot be read ({type(exc).__name__})")
            return
        stem = _course_stem(name, known)
        if stem is None:
            if name.lower().endswith(".ipynb"):
                skip(student, path, f"no course notebook named {printable(name)}")
            return
        if stat.S_ISLNK(st.st_mode):
            skip(student, path, "symbolic link: not graded (submit the notebook file itself)")
        elif not stat.S_ISREG(st.st_mode):
            skip(student, path, "not a regular file: not graded")
        elif st.st_size > MAX_NOTEBOOK_BYTES:
            skip(student, path, f"larger than {MAX_NOTEBOOK_BYTES >> 20} MB: not graded")
        else:
            rank = (0 if checkpoint else 1, st.st_mtime, name == f"{stem}.ipynb", -len(path.parts))
            candidates.setdefault(student, {}).setdefault(stem, []).append((rank, path, source))

    for entry in sorted(root.iterdir()):
        if entry.name.startswith("."):
            continue
        if entry.is_symlink():
            student = _student_id(entry.name.partition("__")[0] if "__" in entry.name else Path(entry.name).stem)
            candidates.setdefault(student, {})
            skip(student, entry, "symbolic link: not graded (submit the files themselves)")
        elif entry.is_dir():
            student = _student_id(entry.name)
            folders.setdefault(student, set()).add(entry.name)
            candidates.setdefault(student, {})
            for here, dirs, files in _walk(entry, lambda path, why, s=student: skip(s, path, why)):
                in_checkpoints = ".ipynb_checkpoints" in here.relative_to(entry).parts
                for name in sorted(files + [d for d in dirs if d.lower().endswith(".ipynb")]):
                    consider(student, here / name, name, in_checkpoints, f"{entry.name}/")
        elif entry.name.lower().endswith(".ipynb"):
            stem_text = entry.name[: -len(".ipynb")]
            student_raw, sep, nb_name = stem_text.partition("__")
            if not sep:
                if len(known) != 1:
                    skip(None, entry, "flat file name must be STUDENT__NN_name.ipynb")
                    continue
                nb_name = next(iter(known))
            student = _student_id(student_raw)
            candidates.setdefault(student, {})
            consider(student, entry, f"{nb_name}.ipynb", False, entry.name)
    found: dict[str, dict[str, Path]] = {}
    for student, stems in candidates.items():
        found[student] = {}
        if len(folders.get(student, ())) > 1:
            names = sorted(printable(repr(n)) for n in folders[student])
            skip(student, root, f"student id collision: folders {', '.join(names)} all give the id {student!r}; "
                                "not graded, rename the folders so that ids differ")
            continue
        for stem, options in stems.items():
            sources = sorted({source for _, _, source in options})
            if len(sources) > 1:
                shown = ", ".join(printable(s) for s in sources)
                for _, path, _ in options:
                    skip(student, path, f"two submissions for {stem} ({shown}): neither is graded, whatever their "
                                        f"times; find out which one is {student}'s, remove the other and grade "
                                        "again", refused=stem)
                continue
            options.sort(key=lambda item: item[0], reverse=True)
            found[student][stem] = options[0][1]
            for _, other, _ in options[1:]:
                skip(student, other, f"another file for {stem} was graded: {options[0][1]} (the newest)")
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
    probes: dict[str, dict] = field(default_factory=dict)  # grade_id -> the probe's answer
    running: int | None = None  # index of the cell running when the run ended abnormally
    over_time: bool = False
    dead: bool = False
    failure: str = ""  # why the runner failed, when it did
    seconds: float = 0.0
    executed: Path | None = None
    left_alive: int = 0  # processes of the sandbox's uid still there after the run (killed)
    cgroup_why: str = ""  # why the sandbox had no cgroup of its own, when it had none
    oom_kills: int = 0  # processes its cgroup's memory limit killed
    cgroup_left: str = ""  # cgroups that could not be removed


def _kill_group(pid: int) -> None:
    """SIGKILL process group ``pid`` (a session leader we started); never 0, 1 or negative."""
    if pid <= 1:
        return
    try:
        os.killpg(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _read_pipe(fd: int, lines: list[str], cap: int = 64 << 20) -> None:
    """Collect JSON lines from the runner's pipe until it closes (at most ``cap`` bytes kept)."""
    buf, kept = b"", 0
    with os.fdopen(fd, "rb", buffering=0) as fh:
        while chunk := fh.read(1 << 16):
            buf += chunk
            *done, buf = buf.split(b"\n")
            for line in done:
                kept += len(line)
                if kept <= cap:
                    lines.append(line.decode("utf-8", "replace"))


def _entries(lines: list[str]):
    """The runner's progress entries; anything that is not a JSON object with the expected fields is skipped."""
    for line in lines:
        try:
            entry = json.loads(line)
        except (ValueError, RecursionError):
            continue
        if isinstance(entry, dict) and (isinstance(entry.get("index"), int) or entry.get("index") is None
                                        or isinstance(entry.get("probe"), str)):
            yield entry


def _execute(nb_path: Path, scratch: Path, *, cell_timeout: float, notebook_timeout: float,
             max_output_bytes: int, sandboxed: bool, limits: sandbox.Limits, uid: int | None,
             probes: list[dict], quick: bool) -> _Run:
    """Run the prepared notebook ``nb_path`` (then ``probes``) in a sandboxed kernel via ``_runner.py``.

    ``nb_path`` lies in ``scratch``, outside the sandbox's view (the kernel cannot change it);
    the runner is killed after ``notebook_timeout``.
    """
    work, ipc, runtime = scratch / "work", scratch / "ipc", scratch / "runtime"
    for folder in (work, ipc, runtime):
        folder.mkdir()
    if uid is not None:
        for folder in (work, ipc):
            os.chown(folder, uid, uid)
    run = _Run()
    cgroups, run.cgroup_why = sandbox.make_cgroup(f"leo-grade-{os.getpid()}-{secrets.token_hex(6)}", limits)
    try:
        _launch_and_wait(run, scratch, nb_path, cgroups, cell_timeout=cell_timeout, notebook_timeout=notebook_timeout,
                         max_output_bytes=max_output_bytes, sandboxed=sandboxed, limits=limits, uid=uid,
                         probes=probes, quick=quick)
    finally:
        run.oom_kills = sandbox.cgroup_oom_kills(cgroups)
        run.cgroup_left = sandbox.remove_cgroup(cgroups)
    return run


def _launch_and_wait(run: _Run, scratch: Path, nb_path: Path, cgroups: list[str], *, cell_timeout: float,
                     notebook_timeout: float, max_output_bytes: int, sandboxed: bool, limits: sandbox.Limits,
                     uid: int | None, probes: list[dict], quick: bool) -> None:
    """Start the runner on ``nb_path`` with the sandbox in ``cgroups``, wait, kill what is left; fill ``run``."""
    work, ipc, runtime = scratch / "work", scratch / "ipc", scratch / "runtime"
    config = {
        "cgroups": cgroups,
        "sandbox": sandboxed, "work_dir": str(work), "ipc_dir": str(ipc) if sandboxed else None,
        "uid": uid if sandboxed else None, "binds": sandbox.sandbox_binds() if sandboxed else [],
        "env": sandbox.kernel_env({"LEO_CHECKS_STRICT": "1", "LEO_QUICK": "1" if quick else "0"}),
        "limits": dataclasses.asdict(limits),
        "command": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "chown_connection_file": uid if sandboxed else None,
    }
    (scratch / "sandbox.json").write_text(json.dumps(config), encoding="utf-8")
    read_fd, write_fd = os.pipe()
    job = {
        "notebook": str(nb_path),
        "workdir": str(work),
        "progress_fd": write_fd,
        "executed": str(scratch / "executed.ipynb"),
        "cell_timeout": cell_timeout,
        "max_output_bytes": max_output_bytes,
        "kernel_name": "python3",
        "launcher_argv": sandbox.kernel_argv(scratch / "sandbox.json"),
        "ipc_path": str(ipc / "kernel") if sandboxed else None,
        "probes": probes,
        "memory_bytes": limits.memory_bytes,
    }
    (scratch / "job.json").write_text(json.dumps(job), encoding="utf-8")
    env = dict(os.environ)
    env.update({"JUPYTER_RUNTIME_DIR": str(runtime), "JUPYTER_PLATFORM_DIRS": "1",
                "PYDEVD_DISABLE_FILE_VALIDATION": "1"})
    lines: list[str] = []
    start = time.monotonic()
    with open(scratch / "runner.log", "wb") as log:
        try:
            proc = subprocess.Popen(
                [sys.executable, str(_RUNNER), str(scratch / "job.json")],
                cwd=scratch, env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                start_new_session=True, pass_fds=(write_fd,),
            )
        finally:
            os.close(write_fd)
        reader = threading.Thread(target=_read_pipe, args=(read_fd, lines), daemon=True)
        reader.start()
        try:
            code = proc.wait(timeout=notebook_timeout)
        except subprocess.TimeoutExpired:
            run.over_time = True
            code = None
        _kill_group(proc.pid)  # whatever of the runner's group is left (its kernel dies with it)
        proc.wait()
    if uid is not None:
        deadline = time.monotonic() + 5
        while (alive := sandbox.kill_uid(uid)) and time.monotonic() < deadline:
            run.left_alive = max(run.left_alive, alive)
            time.sleep(0.05)
    reader.join(timeout=10)
    run.seconds = time.monotonic() - start
    for entry in _entries(lines):
        if "probe" in entry:
            run.probes[entry["probe"]] = entry
        elif entry.get("status") == "started":
            run.running = entry.get("index")
        elif entry.get("status") == "dead":
            run.dead, run.running = True, entry.get("index")
        elif entry.get("status") == "runner_error":
            run.failure = f"{entry.get('ename', '')}: {_first_line(entry.get('evalue', ''))}"
            run.running = entry.get("index")
        elif entry.get("status") in ("ok", "error") and isinstance(entry.get("index"), int):
            run.cells[entry["index"]] = entry
            run.running = None
    if code not in (0, None) and not run.failure:
        run.failure = f"runner exited with code {code}"
        run.dead = True
    if (scratch / "executed.ipynb").is_file():
        run.executed = scratch / "executed.ipynb"


def _first_line(text) -> str:
    text = _ANSI.sub("", str(text or "")).strip()
    line = text.splitlines()[0] if text else ""
    return "".join(ch if ch.isprintable() else " " for ch in line)[:200]


def _reason(entry: dict) -> str:
    ename = _first_line(entry.get("ename", ""))
    if ename == _TIMEOUT_ENAME:
        return "timeout"
    if ename == "NotImplementedError":
        return NOT_DONE
    first = _first_line(entry.get("evalue", ""))
    return f"{ename}: {first}" if first else ename


def _score_notebook(where: dict[str, int], exercises: list[Exercise], run: _Run, judged: dict[str, tuple]) -> dict:
    """Per-exercise points, reasons and error details for one executed submission.

    An exercise with a judge scores only when its graded cell ran cleanly *and* the judge's
    answers, computed by the student's function on grader-chosen inputs, match the
    references computed here.
    """
    results: dict[str, dict] = {}
    graded = sorted(where.values())
    for ex in exercises:
        res = {"points": 0, "max_points": ex.points, "reason": "", "judged": ex.grade_id in judged}
        i = where.get(ex.grade_id)
        if i is None:
            res["reason"] = "check cell deleted"
        elif i in run.cells and run.cells[i].get("status") == "ok":
            if ex.grade_id in judged:
                judge, cases, nonce = judged[ex.grade_id]
                answer = run.probes.get(ex.grade_id)
                try:
                    ok, why = judge_mod.verdict(judge, cases, (answer or {}).get("reply"), nonce)
                except Exception as exc:  # noqa: BLE001 - a bug in judges.py must not stop the batch
                    ok, why = False, f"grader error in the judge ({type(exc).__name__}: {_first_line(exc)})"
                if not ok and answer is None:
                    why = ("timeout" if run.over_time else "kernel died" if run.dead
                           else "hidden test: the probe did not run")
                res["points"], res["reason"] = (ex.points, "") if ok else (0, why[:500])
                if not ok and isinstance((answer or {}).get("reply"), dict) and answer["reply"].get("twin"):
                    res["library_twin"] = True
            else:
                res["points"] = ex.points
        elif i in run.cells:
            entry = run.cells[i]
            res["reason"] = _reason(entry)
            res["error"] = {
                "ename": _first_line(entry.get("ename", "")),
                "evalue": _ANSI.sub("", str(entry.get("evalue", "")))[:1000],
                "traceback": _ANSI.sub("", "\n".join(map(str, entry.get("traceback", []) or [])))[-3000:],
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


def _zero(exercises: list[Exercise], why: str) -> dict:
    return {e.grade_id: {"points": 0, "max_points": e.points, "reason": why, "judged": False} for e in exercises}


def _failed(path: Path | None, exercises: list[Exercise], why: str) -> dict:
    """The report of a notebook that could not be graded at all: every exercise 0, for ``why``."""
    return {"path": str(path) if path else None, "status": why, "seconds": 0.0, "exercises": _zero(exercises, why)}


def _grade_one(student: str, stem: str, path: Path | None, exercises: list[Exercise], settings: dict,
               feedback_dir: Path | None, judges: dict, seed: tuple[int, ...], uid: int | None,
               twins: tuple[dict, set, dict] | None = None) -> dict:
    """Grade one student's notebook; never raises for anything the submission does."""
    if path is None:
        return _failed(None, exercises, "missing notebook")
    scratch = Path(tempfile.mkdtemp(prefix="leo-grade-"))
    report: dict = {"path": str(path), "status": "graded", "seconds": 0.0}
    try:
        nb_path = scratch / "submission.ipynb"
        # read, prepared and statically checked in a child under a time and memory budget: the
        # twins are looked for in the file read here (never in what the kernel reports)
        found = _inspect.inspect_submission(path, exercises, nb_path, twins, timeout=settings["read_timeout"],
                                            memory_bytes=settings["read_memory_bytes"])
        if "error" in found:
            report = _failed(path, exercises, f"unreadable notebook ({_first_line(found['error'])})")
        else:
            report["answers_sha256"] = found["digest"]
            _run_and_score(report, student, stem, nb_path, found, exercises, settings, feedback_dir, judges, seed,
                           uid, twins[0] if twins else {})
            _grade_agents(report, path, exercises, settings, seed, uid)
    finally:
        left = remove_tree(scratch)
        if left:  # the grade stands; the instructor is told what is left on the disk
            report["left_behind"] = f"{scratch}: {left}"
    return report


def _run_and_score(report: dict, student: str, stem: str, nb_path: Path, found: dict, exercises: list[Exercise],
                   settings: dict, feedback_dir: Path | None, judges: dict, seed: tuple[int, ...],
                   uid: int | None, twin_names: dict[str, tuple[str, ...]]) -> None:
    """Run the prepared notebook and fill ``report`` with its scores.

    ``found``: what the reading found. ``twin_names``: exercise column -> the library's twins,
    poisoned while that exercise's probe calls the student's function.
    """
    where = {str(k): int(v) for k, v in found["where"].items()}
    twin_uses = {str(k): str(v) for k, v in found["twin_uses"].items()}
    import numpy as np

    rng = np.random.default_rng(list(seed))
    judged, probes = {}, []
    for ex in exercises:
        judge = judges.get(ex.column)
        if judge is None or ex.grade_id not in where:
            continue
        cases = judge.draw(rng, settings["quick"])
        code, nonce = judge_mod.probe_source(judge, cases, poison=tuple(twin_names.get(ex.column, ())))
        judged[ex.grade_id] = (judge, cases, nonce)
        probes.append({"key": ex.grade_id, "after": where[ex.grade_id], "code": code})
    run = _execute(nb_path, nb_path.parent, probes=probes, uid=uid,
                   **{k: v for k, v in settings.items() if k not in _READ_SETTINGS})
    report["seconds"] = round(run.seconds, 2)
    if run.over_time:
        report["status"] = f"timeout (notebook ran over {settings['notebook_timeout']:g} s)"
    elif run.dead and run.oom_kills:
        report["status"] = (f"kernel died (out of memory: the sandbox's limit is "
                            f"{settings['limits'].sandbox_memory_bytes / (1 << 30):g} GiB)")
    elif run.dead:
        report["status"] = f"kernel died ({run.failure})" if run.failure else "kernel died"
    elif run.failure:
        report["status"] = f"grader error ({run.failure})"
    if run.left_alive:
        report["killed_after_run"] = run.left_alive
    if run.oom_kills:
        report["out_of_memory_kills"] = run.oom_kills
    if run.cgroup_why:
        report["no_cgroup"] = run.cgroup_why
    if run.cgroup_left:
        report["left_behind"] = f"cgroups {run.cgroup_left}"
    report["exercises"] = _score_notebook(where, exercises, run, judged)
    for ex in exercises:
        if ex.column in twin_uses:
            res = report["exercises"][ex.grade_id]
            res.update(points=0, reason=twin_uses[ex.column], library_twin=True)
    if feedback_dir is not None and run.executed is not None:
        target = feedback_dir / student / f"{stem}.ipynb"
        target.parent.mkdir(parents=True, exist_ok=True)
        size = run.executed.stat().st_size
        if size <= 4 * MAX_NOTEBOOK_BYTES:
            target.write_bytes(run.executed.read_bytes())


def _student_folder(path: Path, root: Path) -> Path | None:
    """The student's own submission folder holding ``path`` (None for a flat file in ``root``)."""
    try:
        parts = path.relative_to(root).parts
    except ValueError:
        return None
    return root / parts[0] if len(parts) > 1 else None


def _grade_agents(report: dict, path: Path, exercises: list[Exercise], settings: dict, seed: tuple[int, ...],
                  uid: int | None) -> None:
    """Score the exercises graded on a trained agent (``AGENT_JUDGES``) from the run folders handed
    in beside the notebook (:mod:`leo_tutorial.course.agent_grade`), whatever the check cell did."""
    agent_judges = settings.get("agent_judges") or {}
    for ex in exercises:
        judge = agent_judges.get(ex.column)
        if judge is None or ex.grade_id not in report.get("exercises", {}):
            continue
        folder = _student_folder(path, settings["submissions_root"])
        try:
            result = agent_grade.grade_agent(judge, path, folder, ex.points, seed[0],  # one set of scenes for the class
                                             sandboxed=settings["sandboxed"], limits=settings["limits"], uid=uid)
        except Exception as exc:  # noqa: BLE001 - a grader bug must not stop the batch
            result = {"points": 0, "max_points": ex.points, "judged": True,
                      "reason": f"grader error in the agent judge ({type(exc).__name__}: {_first_line(exc)})"}
        result["reason"] = printable(result.get("reason", ""))[:800]
        report.setdefault("agent_sha256", []).extend(result.pop("digests", []))
        report["exercises"][ex.grade_id] = result


def _safe_grade_one(*args) -> dict:
    """:func:`_grade_one`, with any grader failure turned into a report (the batch always completes)."""
    exercises = args[3]
    try:
        return _grade_one(*args)
    except Exception as exc:  # noqa: BLE001
        return _failed(args[2], exercises, f"grader error ({type(exc).__name__}: {_first_line(exc)})")


def _twin_checks(solutions_dir, course: dict[str, list[Exercise]], twins: dict[str, tuple[str, ...]],
                 judges: dict) -> dict[str, tuple[dict, set, dict]]:
    """Per notebook stem: (its exercises' twins, its given code cells, names the given code binds to a twin)."""
    out = {}
    for path in solution_notebooks(solutions_dir):
        mine = {e.column: twins[e.column] for e in course.get(path.stem, []) if e.column in twins}
        if not mine:
            continue
        nb = nbformat.read(path, as_version=4)
        given = [c.source for c in nb.cells if c.get("cell_type") == "code"
                 and not c.get("metadata", {}).get("nbgrader", {}).get("grade")
                 and not c.get("metadata", {}).get("nbgrader", {}).get("solution")]
        own = {judges[e.column].function for e in course[path.stem] if e.column in judges}
        aliases = {k: v for k, v in twins_mod.aliases_in(given, {n for t in mine.values() for n in t}).items()
                   if k not in own}
        out[path.stem] = (mine, {g.strip() for g in given}, aliases)
    return out


def identical_answers(digests: dict[tuple[str, str], str | None]) -> list[dict]:
    """Groups of students whose answer cells in one notebook are identical (copied work, for review).

    ``digests``: (student, notebook stem) -> the answers' digest the reading of that submission
    found (:func:`leo_tutorial.course._inspect.answers_digest`; None for untouched stubs, which
    are not compared). Who copied from whom cannot be told from the files, so nobody loses
    points for it here.
    """
    groups: dict[tuple[str, str], list[str]] = {}
    for (student, stem), digest in digests.items():
        if isinstance(digest, str):
            groups.setdefault((stem, digest), []).append(student)
    return [{"notebook": stem, "students": sorted(names)} for (stem, _), names in sorted(groups.items())
            if len(names) > 1]


# --------------------------------------------------------------------------- the batch
def _num(x: float) -> int | float:
    return int(x) if float(x).is_integer() else round(float(x), 4)


def _positive(name: str, value, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name}={value!r}: must be a number of seconds > 0")


def _csv_cell(value):
    """A CSV cell a spreadsheet shows as text, on one line: :func:`printable`, and one starting
    with = + - @ gets a leading '."""
    if isinstance(value, str):
        value = printable(value)
        if value[:1] in ("=", "+", "-", "@"):
            return "'" + value
    return value


class SandboxRefused(RuntimeError):
    """``leo grade`` will not run student code without its sandbox (unless told to)."""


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
    read_timeout: float = _inspect.READ_TIMEOUT,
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

    Returns the JSON report (also written next to ``out_csv``).
    """
    _positive("timeout_per_notebook", timeout_per_notebook)
    _positive("cell_timeout", cell_timeout, allow_none=True)
    _positive("read_timeout", read_timeout)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs={jobs!r}: must be a whole number >= 1")
    if isinstance(max_output_bytes, bool) or not isinstance(max_output_bytes, int) or max_output_bytes < 1:
        raise ValueError(f"max_output_bytes={max_output_bytes!r}: must be a whole number >= 1")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ValueError(f"seed={seed!r}: must be a whole number >= 0 (or None for a fresh one)")
    limits = (limits or sandbox.Limits()).validate()
    course = course_exercises(solutions_dir)
    if not any(course.values()):
        raise ValueError(f"solutions folder {str(solutions_dir)!r} has no graded cells (nbgrader grade: true)")
    judges = judge_mod.load_judges(judges_file if judges_file is not None else Path(solutions_dir) / "judges.py")
    columns_known = {e.column for nb in course for e in course[nb]}
    unknown = sorted(set(judges) - columns_known)
    if unknown:
        raise ValueError(f"judges for exercises the solutions do not have: {unknown}; "
                         f"use NN_name:grade_id keys from {sorted(columns_known)}")
    twins = twins_mod.load_twins(judges_file if judges_file is not None else Path(solutions_dir) / "judges.py",
                                 columns_known)
    statics = _twin_checks(solutions_dir, course, twins, judges)
    agent_judges = agent_grade.load_agent_judges(judges_file if judges_file is not None
                                                 else Path(solutions_dir) / "judges.py")
    unknown = sorted(set(agent_judges) - columns_known)
    if unknown:
        raise ValueError(f"agent judges for exercises the solutions do not have: {unknown}")
    students, ignored = find_submissions(submissions_dir, list(course))
    if not unsafe_no_sandbox:
        ok, why = sandbox.available()
        if not ok:
            raise SandboxRefused(f"cannot start the grading sandbox: {why}. Install/enable it, or pass "
                                 "--unsafe-no-sandbox (unsafe_no_sandbox=True) to run student code unconfined")
    out_csv = Path(out_csv)
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    feedback = Path(feedback_dir) if feedback_dir is not None else None
    settings = {
        "cell_timeout": float(cell_timeout if cell_timeout is not None else timeout_per_notebook / 2),
        "notebook_timeout": float(timeout_per_notebook),
        "max_output_bytes": max_output_bytes,
        "sandboxed": not unsafe_no_sandbox,
        "limits": limits,
        "quick": bool(quick),
        "read_timeout": float(read_timeout),
        "read_memory_bytes": _inspect.READ_MEMORY_BYTES,
        "agent_judges": agent_judges,
        "submissions_root": Path(submissions_dir),
    }
    probe_cgroup, no_cgroup = sandbox.make_cgroup(f"leo-grade-{os.getpid()}-probe", limits)
    sandbox.remove_cgroup(probe_cgroup)
    run_seed = secrets.randbits(63) if seed is None else seed
    tasks = [(s, nb) for s in sorted(students) for nb in course if course[nb]]
    uid_base = 300_000 + (os.getpid() % 1000) * 10_000 if os.geteuid() == 0 and not unsafe_no_sandbox else None
    reports: dict[tuple[str, str], dict] = {}
    refused = {(item["student"], item["refused"]): item["why"] for item in ignored if item.get("refused")}

    from tqdm.auto import tqdm

    try:
        with ThreadPoolExecutor(max_workers=jobs) as pool, tqdm(
            total=len(tasks), desc="grading", unit="notebook", disable=not progress, file=sys.stderr
        ) as bar:
            futures = {
                pool.submit(_safe_grade_one, s, nb, students[s].get(nb), course[nb], settings, feedback, judges,
                            (run_seed, k), None if uid_base is None else uid_base + k % 10_000,
                            statics.get(nb)): (s, nb)
                for k, (s, nb) in enumerate(tasks) if (s, nb) not in refused
            }
            for s, nb in tasks:
                if (s, nb) in refused:
                    reports[(s, nb)] = _failed(None, course[nb], f"refused: {refused[(s, nb)]}")
                    bar.update(1)
            for fut in as_completed(futures):
                student, stem = futures[fut]
                try:
                    reports[(student, stem)] = fut.result()
                except Exception as exc:  # noqa: BLE001 - _safe_grade_one raised after all: still a row
                    reports[(student, stem)] = _failed(None, course[stem], f"grader error ({type(exc).__name__})")
                bar.update(1)
    finally:
        _inspect.shutdown()  # the reading servers of the grading threads

    columns = [e.column for nb in course for e in course[nb]]
    max_total = sum(e.points for nb in course for e in course[nb])
    summary: dict = {
        "solutions": str(solutions_dir),
        "submissions": str(submissions_dir),
        "settings": {**{k: v for k, v in settings.items() if k not in ("limits", "agent_judges", "submissions_root")},
                     "agent_judged": sorted(agent_judges), "jobs": jobs,
                     "limits": dataclasses.asdict(limits), "seed": run_seed,
                     "sandbox_cgroup": f"none: {no_cgroup}" if no_cgroup else "memory and processes limited"},
        "exercises": {e.column: {"points": _num(e.points), "judged": e.column in judges or e.column in agent_judges}
                      for nb in course for e in course[nb]},
        "ignored": ignored,
        "identical_answers": identical_answers({key: rep.pop("answers_sha256", None)
                                                for key, rep in sorted(reports.items())}),
        "same_agent": identical_answers({key: ",".join(sorted(set(d))) if (d := rep.pop("agent_sha256", None))
                                         else None for key, rep in sorted(reports.items())}),
        "students": {},
    }
    rows = []
    notes = {}
    review: dict[str, list[str]] = {}
    for group in summary["identical_answers"]:
        for student in group["students"]:
            others = ", ".join(o for o in group["students"] if o != student)
            review.setdefault(student, []).append(f"{group['notebook']}: identical answers to {others}")
    for group in summary["same_agent"]:
        for student in group["students"]:
            others = ", ".join(o for o in group["students"] if o != student)
            review.setdefault(student, []).append(f"{group['notebook']}: the same trained agent as {others}")
    for item in ignored:
        if item.get("student") is not None:
            notes.setdefault(item["student"], []).append(printable(f"{Path(item['path']).name}: {item['why']}"))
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
        if not students[student]:
            reasons.insert(0, "nothing graded: " + ("; ".join(notes.get(student, [])) or "no course notebook found"))
        row.update(total=_num(total), max_total=_num(max_total), reasons="; ".join(reasons),
                   review="; ".join(review.get(student, [])))
        rows.append(row)
        summary["students"][student] = {"total": _num(total), "max_total": _num(max_total), "notebooks": notebooks,
                                        "notes": notes.get(student, []), "review": review.get(student, [])}
    tmp_csv = out_csv.with_name(out_csv.name + ".tmp")
    with tmp_csv.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=["student", *columns, "total", "max_total", "reasons", "review"])
        writer.writeheader()
        writer.writerows({k: _csv_cell(v) for k, v in row.items()} for row in rows)
    os.replace(tmp_csv, out_csv)
    out_csv.with_suffix(".json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return summary


_GIB_DEFAULTS = {"memory_limit": 6.0, "sandbox_memory": 8.0, "scratch": 2.0}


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
    p.add_argument("--read-timeout", type=float, default=_inspect.READ_TIMEOUT,
                   help="seconds for the grader's own reading of one submission (parse, static checks)")
    return p


def main_cli(args: argparse.Namespace | list[str] | None = None) -> int:
    """Run ``leo grade`` from parsed ``args`` (see :func:`build_parser`) or an argv list.

    Prints one summary line per student and where the CSV and JSON went; returns 0. Where the
    sandbox cannot start (and ``--unsafe-no-sandbox`` was not given) it grades nothing, writes
    no CSV, says why on stderr and returns 3.
    """
    if not isinstance(args, argparse.Namespace):
        args = build_parser().parse_args(args)
    try:
        summary = _grade_from_args(args)
    except SandboxRefused as exc:
        print(f"leo grade: refused: {exc}", file=sys.stderr)
        return 3
    return _print_summary(summary, args)


def _grade_from_args(args: argparse.Namespace) -> dict:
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
        seed=args.seed, quick=not args.full, read_timeout=args.read_timeout,
    )


def _print_summary(summary: dict, args: argparse.Namespace) -> int:
    """One line per student on stdout, warnings on stderr; every student-made text through :func:`printable`."""
    p = printable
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
    for item in summary["ignored"]:
        print(f"ignored {p(item['path'])}: {p(item['why'])}", file=sys.stderr)
    print(f"wrote {args.out} and {Path(args.out).with_suffix('.json')}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main_cli(sys.argv[1:]))
