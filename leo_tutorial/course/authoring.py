"""Author a solutions notebook from Python, with nbgrader metadata set for you.

The committed source of truth is ``solutions/NN_name.ipynb`` (edit it in JupyterLab or
regenerate it with these helpers, whichever is handier); ``leo build-students`` makes the
student versions from it. Example::

    from leo_tutorial.course.authoring import new_notebook, md, code, solution, check, write_notebook

    nb = new_notebook([
        md("# 01 - Pixels to world"),
        code("from leo_tutorial import checks"),
        solution('''
            def pixel_to_world(u, v):
                ### BEGIN SOLUTION
                return 0.5 * u - 40.0, 0.5 * v - 40.0
                ### END SOLUTION
        ''', grade_id="pixel_to_world"),
        check("checks.nb01.check_pixel_to_world(pixel_to_world)",
              grade_id="check_pixel_to_world", points=2,
              hidden="assert pixel_to_world(0, 0) == (-40.0, -40.0)"),
    ])
    write_notebook(nb, "solutions/01_pixels.ipynb")

Sources are dedented and stripped, so triple-quoted blocks can be indented with the
script. A figure that comes from a run is written into the prose with :func:`recorded` (read
from the run's result file when the lesson is authored), never typed by hand:
``tests/test_course.py`` renders every ``solutions/src/`` script again and fails when a lesson
no longer says what its result files hold. Cell ids are derived from the grade_id (or the cell's position), so regenerating a
notebook from the same script gives the same file.
"""
from __future__ import annotations

import re
import textwrap
from pathlib import Path

import nbformat
from nbformat import NotebookNode
from nbformat.v4 import new_code_cell, new_markdown_cell
from nbformat.v4 import new_notebook as _nbformat_new_notebook

__all__ = ["check", "code", "md", "new_notebook", "recorded", "solution", "write_notebook"]

_SCHEMA_VERSION = 3
_ID_OK = re.compile(r"[A-Za-z0-9_-]{1,64}")


def _clean(source: str) -> str:
    return textwrap.dedent(source).strip("\n").rstrip()


def _grade_id(grade_id: str) -> str:
    if not isinstance(grade_id, str) or not _ID_OK.fullmatch(grade_id):
        raise ValueError(
            f"grade_id {grade_id!r}: use 1-64 letters, digits, '_' or '-' (it names the exercise "
            "column in grades.csv and the cell id)"
        )
    return grade_id


REPO = Path(__file__).resolve().parents[2]


def recorded(path: str, key: str, fmt: str = "{:.2f}") -> str:
    """A recorded figure for a lesson's prose, formatted with ``fmt``.

    ``path``: a result file, relative to the repository: JSON (``test_eval.json``,
    ``eval100_*.json``, a study's record) or a run's ``log.jsonl`` (a list of rows). ``key``: a
    dotted path into it, with integers indexing lists (``"success_rate"``,
    ``"selected.success_rate"``, ``"-1.wall_time"`` for the log's last row). Raises a
    FileNotFoundError or KeyError that names the file and the key."""
    import json

    file = REPO / path
    if not file.is_file():
        raise FileNotFoundError(f"recorded({path!r}, {key!r}): no such result file in the repository")
    text = file.read_text(encoding="utf-8")
    value = [json.loads(line) for line in text.splitlines() if line.strip()] if file.suffix == ".jsonl" \
        else json.loads(text)
    for part in key.split("."):
        try:
            value = value[int(part)] if isinstance(value, list) else value[part]
        except (KeyError, IndexError, ValueError, TypeError):
            raise KeyError(f"recorded({path!r}, {key!r}): {part!r} is not in the file") from None
    return fmt.format(value)


def md(text: str) -> NotebookNode:
    """A markdown cell."""
    return new_markdown_cell(_clean(text))


def code(source: str) -> NotebookNode:
    """A plain code cell (setup, demos): kept as is in the student version."""
    return new_code_cell(_clean(source))


def solution(source: str, grade_id: str) -> NotebookNode:
    """A code cell the student completes.

    Put the answer between ``### BEGIN SOLUTION`` and ``### END SOLUTION``; the student
    version replaces that region with ``# YOUR CODE HERE`` / ``raise NotImplementedError()``
    (indented like the marker). Without markers nbgrader replaces the whole cell.
    """
    cell = new_code_cell(_clean(source))
    cell.metadata["nbgrader"] = {
        "grade": False,
        "grade_id": _grade_id(grade_id),
        "locked": False,
        "schema_version": _SCHEMA_VERSION,
        "solution": True,
    }
    return cell


def check(source: str, grade_id: str, points: float = 1, hidden: str | None = None) -> NotebookNode:
    """A graded check cell worth ``points``: full points when it runs without error.

    ``source`` is what students see and run (usually a ``checks.nbNN.check_...`` call);
    ``hidden`` is appended between ``### BEGIN HIDDEN TESTS`` / ``### END HIDDEN TESTS``:
    removed from the student version and put back by ``leo grade``.
    """
    if isinstance(points, bool) or not isinstance(points, (int, float)) or points < 0:
        raise ValueError(f"check(grade_id={grade_id!r}): points must be a number >= 0, got {points!r}")
    text = _clean(source)
    if hidden is not None and _clean(hidden):
        text += "\n### BEGIN HIDDEN TESTS\n" + _clean(hidden) + "\n### END HIDDEN TESTS"
    cell = new_code_cell(text)
    cell.metadata["nbgrader"] = {
        "grade": True,
        "grade_id": _grade_id(grade_id),
        "locked": True,
        "points": points,
        "schema_version": _SCHEMA_VERSION,
        "solution": False,
    }
    return cell


def new_notebook(cells: list[NotebookNode], *, kernel_name: str = "python3") -> NotebookNode:
    """A v4 notebook of ``cells`` with a Python kernelspec and deterministic cell ids.

    Raises ValueError when two cells share a grade_id.
    """
    nb = _nbformat_new_notebook(
        cells=list(cells),
        metadata={
            "kernelspec": {"display_name": "Python 3 (ipykernel)", "language": "python", "name": kernel_name},
            "language_info": {"name": "python"},
        },
    )
    seen: set[str] = set()
    for i, cell in enumerate(nb.cells):
        gid = cell.get("metadata", {}).get("nbgrader", {}).get("grade_id")
        if gid:
            if gid in seen:
                raise ValueError(f"new_notebook: grade_id {gid!r} is used by two cells; make them unique")
            seen.add(gid)
        cell["id"] = gid if gid else f"cell-{i:03d}"
    nbformat.validate(nb)
    return nb


def write_notebook(nb: NotebookNode, path: str | Path) -> Path:
    """Validate ``nb`` (nbformat and nbgrader metadata) and write it to ``path``."""
    from leo_tutorial.course.build import validate_source

    target = Path(path)
    validate_source(nb, where=str(target))
    nbformat.validate(nb)
    target.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, target)
    return target
