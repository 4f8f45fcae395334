"""The solutions' own exercise code, for tests: read from the rendered solution notebooks, never copied.

``solution_function("02_expert_observations", "construction_transitions")`` runs the import
statements of that notebook's code cells up to the solution cell whose nbgrader ``grade_id`` is
the name, then the cell itself, and returns the function it defines. So a test that checks "the
solution passes the check and the judge" tests the code a student is graded against, as it is now.
"""
from __future__ import annotations

import ast
from collections.abc import Callable
from pathlib import Path

import nbformat

SOLUTIONS = Path(__file__).resolve().parents[1] / "solutions"


def _imports(tree: ast.Module) -> ast.Module:
    return ast.Module([node for node in tree.body if isinstance(node, (ast.Import, ast.ImportFrom))], type_ignores=[])


def solution_function(notebook: str, name: str) -> Callable:
    """The function ``name`` that the solution cell ``grade_id == name`` of ``solutions/<notebook>.ipynb`` defines."""
    nb = nbformat.read(SOLUTIONS / f"{notebook}.ipynb", as_version=4)
    namespace: dict = {}
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        try:
            tree = ast.parse(cell.source)
        except SyntaxError:  # IPython magics: their imports are not needed here
            continue
        if cell.get("metadata", {}).get("nbgrader", {}).get("grade_id") == name:
            exec(compile(tree, f"<{notebook}:{name}>", "exec"), namespace)  # noqa: S102 - the course's own code
            return namespace[name]
        exec(compile(_imports(tree), f"<{notebook} imports>", "exec"), namespace)  # noqa: S102
    raise KeyError(f"solutions/{notebook}.ipynb has no solution cell with grade_id {name!r}")


def run_hidden_tests(notebook: str, grade_id: str, namespace: dict) -> bool:
    """Run the hidden tests of the check cell ``grade_id`` of ``solutions/<notebook>.ipynb`` (the lines between
    its ``### BEGIN HIDDEN TESTS`` and ``### END HIDDEN TESTS``, which the grader puts back into every
    submission) after the notebook's imports, with ``namespace`` (the student's functions) in scope. An
    AssertionError there costs the student the cell's points. False when the cell has no hidden tests."""
    nb = nbformat.read(SOLUTIONS / f"{notebook}.ipynb", as_version=4)
    scope: dict = {}
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        if cell.get("metadata", {}).get("nbgrader", {}).get("grade_id") == grade_id:
            source = cell.source
            if "### BEGIN HIDDEN TESTS" not in source:
                return False
            hidden = source.split("### BEGIN HIDDEN TESTS", 1)[1].split("### END HIDDEN TESTS", 1)[0]
            scope.update(namespace)
            exec(compile(hidden, f"<{notebook}:{grade_id} hidden tests>", "exec"), scope)  # noqa: S102
            return True
        try:
            exec(compile(_imports(ast.parse(cell.source)), f"<{notebook} imports>", "exec"), scope)  # noqa: S102
        except SyntaxError:  # IPython magics: their imports are not needed here
            continue
    raise KeyError(f"solutions/{notebook}.ipynb has no cell with grade_id {grade_id!r}")
