"""Batch grading end to end: made-up course + submissions in tmp_path, real kernels.

One module-scoped grading run (9 notebooks, 2 at a time, one folder per student) covers: complete, empty (student
version unchanged), half done, raising, looping forever, printing megabytes, deleting the
files in its working folder + importing a missing module, killing its kernel, and a
missing notebook; another run covers a loop that ignores interrupts (killed at the
notebook limit). The rest are quick checks of input validation that start no kernel.
"""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import nbformat
import pytest

from leo_tutorial.course.authoring import check, code, md, new_notebook, solution, write_notebook
from leo_tutorial.course.build import build_students
from leo_tutorial import cli
from leo_tutorial.course.grade import NOT_DONE, find_submissions, grade

pytestmark = pytest.mark.slow  # the slow tier (tests/conftest.py, README: Contributing)

ADD = "def add(a, b):\n    ### BEGIN SOLUTION\n    return a + b\n    ### END SOLUTION"
SQUARE = "def square(x):\n    ### BEGIN SOLUTION\n    return x * x\n    ### END SOLUTION"
MEAN = "def mean(xs):\n    ### BEGIN SOLUTION\n    return sum(xs) / len(xs)\n    ### END SOLUTION"
# the square check uses the checks framework: it prints in a notebook and must raise under grading
CHECK_SQUARE = """
from leo_tutorial.checks import _core

@_core.check(points=2)
def check_square(fn):
    _core.compare_on_cases(fn, lambda x: x * x, [3, 0, 1, -4])

check_square(square)
"""


# the grader-only hidden tests of the made-up course: fresh inputs per run, references in the grader
JUDGES_PY = """
from leo_tutorial.course.judge import Judge


JUDGES = {
    "01_basics:check_add": Judge("add", lambda rng: [tuple(int(v) for v in rng.integers(-10**6, 10**6, 2))
                                                     for _ in range(5)], lambda a, b: a + b),
    "01_basics:check_square": Judge("square", lambda rng: [float(v) for v in rng.normal(size=4)], lambda x: x * x),
    "01_basics:check_mean": Judge("mean", lambda rng: [[float(v) for v in rng.normal(size=int(rng.integers(1, 6)))]
                                                       for _ in range(4)], lambda xs: sum(xs) / len(xs), rtol=1e-9),
    "02_more:check_one": Judge("one", lambda rng: [()], lambda: 1),
}
"""


def write_solutions(root: Path) -> Path:
    sol = root / "solutions"
    write_notebook(new_notebook([
        md("# Basics"),
        code("import math"),
        solution(ADD, grade_id="add"),
        check("assert add(1, 2) == 3", grade_id="check_add", points=1, hidden="assert add(-1, 1) == 0"),
        solution(SQUARE, grade_id="square"),
        check(CHECK_SQUARE, grade_id="check_square", points=2),
        solution(MEAN, grade_id="mean"),
        check("assert mean([1, 3]) == 2", grade_id="check_mean", points=2, hidden="assert mean([5]) == 5"),
    ]), sol / "01_basics.ipynb")
    (sol / "judges.py").write_text(JUDGES_PY, encoding="utf-8")
    write_notebook(new_notebook([
        solution("def one():\n    ### BEGIN SOLUTION\n    return 1\n    ### END SOLUTION", grade_id="one"),
        check("assert one() == 1", grade_id="check_one", points=1),
    ]), sol / "02_more.ipynb")
    return sol


def made_course(root: Path) -> tuple[Path, Path, Path]:
    """The made-up course under ``root``: (solutions, student 01_basics, student 02_more)."""
    sol = write_solutions(root)
    student = root / "notebooks"
    build_students(sol, student)
    return sol, student / "01_basics.ipynb", student / "02_more.ipynb"


def alive_with(marker: str) -> list[str]:
    """Pids of the processes whose command line contains ``marker``."""
    alive = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and marker.encode() in (entry / "cmdline").read_bytes():
                alive.append(entry.name)
        except OSError:
            pass
    return alive


def submit(student_nb: Path, target: Path, answers: dict[str, str], extra_after: dict[str, str] | None = None):
    """Fill the student version: grade_id -> new source; extra code cells after some cells."""
    nb = nbformat.read(student_nb, as_version=4)
    cells = []
    for cell in nb.cells:
        gid = cell.metadata.get("nbgrader", {}).get("grade_id")
        if gid in answers:
            cell.source = answers[gid]
        cells.append(cell)
        if extra_after and gid in extra_after:
            cells.append(nbformat.v4.new_code_cell(extra_after[gid]))
    nb.cells = cells
    target.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, target)


RIGHT = {"add": "def add(a, b):\n    return a + b",
         "square": "def square(x):\n    return x * x",
         "mean": "def mean(xs):\n    return sum(xs) / len(xs)"}


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    root = tmp_path_factory.mktemp("course")
    sol, nb1, nb2 = made_course(root)
    subs = root / "submissions"
    submit(nb1, subs / "alice" / "01_basics.ipynb", RIGHT)
    submit(nb2, subs / "alice" / "02_more.ipynb", {"one": "def one():\n    return 1"})
    submit(nb1, subs / "bob" / "01_basics.ipynb", {})  # the student version, unchanged
    submit(nb1, subs / "carol" / "work" / "01_basics.ipynb",  # nested folder, half done
           {"add": "def add(a, b):\n    return 3", "square": RIGHT["square"]})
    submit(nb1, subs / "dave" / "01_basics.ipynb",
           {**RIGHT, "add": "def add(a, b):\n    raise ValueError('boom')\n",
                 "square": "def square(x):\n    return 2 * x"})
    submit(nb1, subs / "erin" / "01_basics.ipynb",
           {**RIGHT, "mean": "def mean(xs):\n    while True:\n        pass"})
    submit(nb1, subs / "frank" / "01_basics.ipynb",
           {**RIGHT, "add": "print('x' * 10_000_000)\n" + RIGHT["add"]})
    submit(nb1, subs / "gina" / "01_basics.ipynb",
           {**RIGHT, "square": "def square(x):\n    import not_a_module_xyz\n    return x * x"},
           extra_after={"add": "import os\nfor name in os.listdir('.'):\n    os.remove(name)\nprint(os.listdir('.'))"})
    submit(nb1, subs / "hank" / "01_basics.ipynb",
           {**RIGHT, "mean": "import os\nos._exit(1)"})  # kills its own kernel
    before = {p: p.read_bytes() for p in [*sol.iterdir(), *subs.rglob("*.ipynb")]}
    out = root / "out" / "grades.csv"
    summary = grade(subs, out, solutions_dir=sol, timeout_per_notebook=150, cell_timeout=15, jobs=2,
                    feedback_dir=root / "feedback", progress=False)
    return {"root": root, "out": out, "summary": summary, "before": before, "subs": subs}


def _rows(out: Path) -> dict[str, dict]:
    with out.open(newline="") as fh:
        return {row["student"]: row for row in csv.DictReader(fh)}


EXPECTED = {  # student: (check_add, check_square, check_mean, check_one, total)
    "alice": ("1", "2", "2", "1", "6"),
    "bob": ("0", "0", "0", "0", "0"),
    "carol": ("0", "2", "0", "0", "2"),
    "dave": ("0", "0", "2", "0", "2"),
    "erin": ("1", "2", "0", "0", "3"),
    "frank": ("1", "2", "2", "0", "5"),
    "gina": ("1", "0", "2", "0", "3"),
    "hank": ("1", "2", "0", "0", "3"),
}
COLS = ["01_basics:check_add", "01_basics:check_square", "01_basics:check_mean", "02_more:check_one"]


def test_exact_scores(graded):
    rows = _rows(graded["out"])
    header = list(next(iter(rows.values())))
    assert header == ["student", *COLS, "total", "max_total", "reasons", "review"]
    assert {r["review"] for r in rows.values()} == {""}  # nobody's answers are a copy of another's
    got = {s: tuple(r[c] for c in COLS) + (r["total"],) for s, r in rows.items()}
    assert got == EXPECTED
    assert {r["max_total"] for r in rows.values()} == {"6"}


def test_reasons(graded):
    rows = _rows(graded["out"])
    reasons = {s: r["reasons"] for s, r in rows.items()}
    assert reasons["alice"] == ""
    assert reasons["bob"].count(NOT_DONE) == 3 and "02_more:check_one: missing notebook" in reasons["bob"]
    assert "01_basics:check_add: AssertionError" in reasons["carol"]  # the hidden test caught it
    assert f"01_basics:check_mean: {NOT_DONE}" in reasons["carol"]
    assert "01_basics:check_add: ValueError: boom" in reasons["dave"]
    assert "01_basics:check_square: AssertionError: [not right yet] check_square" in reasons["dave"]
    assert "01_basics:check_mean: timeout" in reasons["erin"]
    assert "ModuleNotFoundError: No module named 'not_a_module_xyz'" in reasons["gina"]
    assert "01_basics:check_mean: kernel died" in reasons["hank"]
    for student, row in rows.items():
        lost = sum(1 for c in COLS if row[c] == "0")
        assert len([r for r in row["reasons"].split("; ") if r]) == lost, student


def test_json_report_and_feedback(graded):
    report = json.loads(graded["out"].with_suffix(".json").read_text())
    assert report == graded["summary"]
    dave = report["students"]["dave"]["notebooks"]["01_basics"]["exercises"]["check_add"]
    assert dave["error"]["ename"] == "ValueError" and "boom" in dave["error"]["traceback"]
    assert report["students"]["bob"]["notebooks"]["02_more"]["status"] == "missing notebook"
    frank = graded["root"] / "feedback" / "frank" / "01_basics.ipynb"
    assert frank.stat().st_size < 500_000  # 10 MB of output was capped
    text = frank.read_text()
    assert "output truncated" in text
    assert (graded["root"] / "feedback" / "alice" / "02_more.ipynb").is_file()


def test_instructor_and_submission_files_untouched(graded):
    for path, data in graded["before"].items():
        assert path.read_bytes() == data, path


def test_leo_grade_and_bad_input(graded, tmp_path, capsys):
    sol = graded["root"] / "solutions"
    with pytest.raises(ValueError, match="timeout_per_notebook"):
        grade(graded["subs"], tmp_path / "g.csv", solutions_dir=sol, timeout_per_notebook=0)
    with pytest.raises(ValueError, match="jobs"):
        grade(graded["subs"], tmp_path / "g.csv", solutions_dir=sol, jobs=0)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        grade(tmp_path / "nowhere", tmp_path / "g.csv", solutions_dir=sol)
    with pytest.raises(FileNotFoundError, match="no-solutions"):
        grade(graded["subs"], tmp_path / "g.csv", solutions_dir=tmp_path / "no-solutions")
    (tmp_path / "empty").mkdir()
    assert cli.main(["grade", str(tmp_path / "empty"), "--solutions", str(sol), "--out", str(tmp_path / "g.csv")]) == 2
    assert "leo grade: error: no submissions found" in capsys.readouterr().err


def test_find_submissions_layout(tmp_path):
    """One folder per student (searched below it); files beside the folders are nobody's, listed and left alone."""
    (tmp_path / "ann" / "ps1").mkdir(parents=True)
    (tmp_path / "ann" / "ps1" / "01_a.ipynb").write_text("{}")
    (tmp_path / "ann" / ".ipynb_checkpoints").mkdir()
    (tmp_path / "ann" / ".ipynb_checkpoints" / "01_a-checkpoint.ipynb").write_text("{}")
    (tmp_path / "ben__02_b.ipynb").write_text("{}")
    (tmp_path / "loose.ipynb").write_text("{}")
    (tmp_path / "notes.txt").write_text("not a notebook: not listed")
    found, ignored = find_submissions(tmp_path, ["01_a", "02_b"])
    assert found == {"ann": {"01_a": tmp_path / "ann" / "ps1" / "01_a.ipynb"}}
    why = {Path(i["path"]).name: (i["student"], i["why"]) for i in ignored}
    assert sorted(why) == ["01_a-checkpoint.ipynb", "ben__02_b.ipynb", "loose.ipynb"]
    assert why["01_a-checkpoint.ipynb"][0] == "ann" and "another file for 01_a was graded" in why["01_a-checkpoint.ipynb"][1]
    for name in ("ben__02_b.ipynb", "loose.ipynb"):
        assert why[name][0] is None and "not in a student's folder: nobody's submission" in why[name][1]


def test_uninterruptible_loop_is_killed_at_the_notebook_limit(graded, tmp_path):
    """A cell that ignores interrupts runs into the wall-clock limit; its sandbox, child included, is killed."""
    marker = f"leo-stubborn-{os.getpid()}"
    stubborn = ("import os, signal, subprocess, sys\n"
                f"subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(600)', {marker!r}])\n"
                "signal.signal(signal.SIGINT, signal.SIG_IGN)\nwhile True:\n    pass")
    submit(graded["root"] / "notebooks" / "01_basics.ipynb", tmp_path / "subs" / "zed" / "01_basics.ipynb",
           {**RIGHT, "add": stubborn})
    summary = grade(tmp_path / "subs", tmp_path / "g.csv", solutions_dir=graded["root"] / "solutions",
                    timeout_per_notebook=8, cell_timeout=1.5, jobs=1, progress=False)
    zed = summary["students"]["zed"]["notebooks"]["01_basics"]
    assert zed["status"].startswith("timeout")
    assert {e["reason"] for e in zed["exercises"].values()} == {"timeout"}
    assert summary["students"]["zed"]["total"] == 0
    assert alive_with(marker) == []  # the kernel's child died with the sandbox
