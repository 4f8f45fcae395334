"""The course notebooks: solutions run (quick mode), student versions run up to their
exercises (only NotImplementedError allowed), student versions are up to date."""
import json
import os
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from leo_tutorial.course.build import is_up_to_date

ROOT = Path(__file__).resolve().parents[1]
SOLUTIONS = sorted((ROOT / "solutions").glob("[0-9][0-9]_*.ipynb"))
STUDENTS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
QUICK_ENV = {**os.environ, "LEO_QUICK": "1", "MPLBACKEND": "agg", "PYTHONWARNINGS": "ignore"}


def test_student_versions_are_up_to_date():
    stale = is_up_to_date(ROOT / "solutions", ROOT / "notebooks")
    assert not stale, f"notebooks/ is out of date for {stale}: run `leo build-students` and commit"


def test_every_solution_has_a_student_version():
    assert [p.name for p in SOLUTIONS] == [p.name for p in STUDENTS]
    assert len(SOLUTIONS) >= 3


@pytest.mark.parametrize("path", SOLUTIONS + STUDENTS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_saved_without_widget_state(path):
    nb = json.loads(path.read_text())
    assert "widgets" not in nb.get("metadata", {}), f"{path.name} carries widget state; clear it before saving"


def test_solutions_run_under_nbval_lax():
    """Every solution notebook runs top to bottom in a fresh kernel (quick mode)."""
    cmd = [sys.executable, "-m", "pytest", "--nbval-lax", "-p", "no:cacheprovider", "-q", "-o", "addopts=",
           "--nbval-cell-timeout=600", *map(str, SOLUTIONS)]
    res = subprocess.run(cmd, cwd=ROOT, env=QUICK_ENV, capture_output=True, text=True, timeout=1800)
    assert res.returncode == 0, res.stdout[-6000:] + res.stderr[-2000:]


@pytest.mark.parametrize("path", STUDENTS, ids=lambda p: p.name)
def test_student_version_runs_to_its_exercises(path, tmp_path):
    """A fresh student notebook runs; the only errors are the unfinished exercises'."""
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=600, kernel_name="python3", allow_errors=True,
                            resources={"metadata": {"path": str(tmp_path)}})
    old = dict(os.environ)
    os.environ.update(LEO_QUICK="1", MPLBACKEND="agg")
    try:
        client.execute()
    finally:
        os.environ.clear()
        os.environ.update(old)
    errors = [(i, o.get("ename")) for i, c in enumerate(nb.cells) if c.cell_type == "code"
              for o in c.get("outputs", []) if o.get("output_type") == "error"]
    bad = [(i, e) for i, e in errors if e != "NotImplementedError"]
    assert not bad, f"{path.name}: unexpected errors in cells {bad}"
    exercises = [c for c in nb.cells if c.get("metadata", {}).get("nbgrader", {}).get("solution")]
    if not exercises:
        return
    texts = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    html = json.dumps([o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])])
    assert "not done yet" in (texts + html).lower()
