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
        imports = [node for node in tree.body if isinstance(node, (ast.Import, ast.ImportFrom))]
        exec(compile(ast.Module(imports, type_ignores=[]), f"<{notebook} imports>", "exec"), namespace)  # noqa: S102
    raise KeyError(f"solutions/{notebook}.ipynb has no solution cell with grade_id {name!r}")
