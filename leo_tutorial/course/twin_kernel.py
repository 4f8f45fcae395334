"""The exercises with a library twin, judged in a second kernel that never had the twins' code.

The kernel a notebook runs in holds the real code of its exercises' twins: the given cells need
it (:mod:`leo_tutorial.course.twin_stubs` hands it to that kernel alone). Whatever the probe does
there -- twins swapped for stubs, a profile hook, the other processes killed -- a kernel that
holds the code can hide a copy of it from the probe (a code object under another file name, a
thread started earlier, the hook switched off, the source kept by the importer, a forked child
that looks dead). So ``leo grade`` judges those exercises elsewhere:

1. the notebook runs in its sandbox as before, with the probes of the exercises *without* a twin;
   the exercises with a twin have their check cells run there, but not their probes;
2. that sandbox is then killed whole -- its cgroup, every process of its uid, and its PID
   namespace, whose init is killed so that the kernel kills everything left in it, zombies and
   their threads included -- and the grader checks that nothing of it is left
   (:attr:`leo_tutorial.course.execute.Run.sandbox_gone`); if it cannot, the twin exercises score 0;
3. a second kernel starts in a fresh sandbox (a new scratch folder, a new ``/submission``,
   ``/tmp`` and ``/dev/shm``) whose library has the twins stubbed on disk and which is never given
   their source: a plain ``ipykernel`` launch. It runs only the cells the judged functions need
   (:func:`needed_cells`), taken from the submission as it was read, before anything of the first
   kernel ran; then the probes, twins poisoned and other processes killed as in the first kernel
   (defence in depth). No process of the second sandbox has the twins' code on disk, in memory
   or in any reference, so an answer that calls them, by any route, gets the stub's error.

Which cells run in the second kernel: those that bind the names a judged function reads, and
then the names those cells read, until nothing new is needed (statically: the cells' code as
IPython would run it, parsed, never executed), among the code cells before the exercise's check
cell; the check cells themselves are not run (the first kernel ran them). A given cell (one the
course wrote, unchanged) that uses a twin runs there too: the twin's stub raises, so the names the
cell binds before that call are there (its imports, say) and the rest are missing; an answer that
needs a missing one fails its hidden test.
Cells run in notebook order, errors allowed, each probe right after the last cell its function
needs. A name bound only by a side effect the parser cannot see (``names.append(...)``,
``exec``) does not pull its cell in; an answer that relies on one fails its hidden test.
"""
from __future__ import annotations

import ast
import builtins
import re
import symtable
import tempfile
from pathlib import Path

import nbformat

from leo_tutorial.course import twins as twins_mod
from leo_tutorial.course.execute import Run, RunSettings, execute
from leo_tutorial.course.sandbox import remove_tree
from leo_tutorial.course.twin_stubs import TwinStub

__all__ = ["ANCHOR", "cell_names", "judge_twins", "needed_cells", "twin_notebook"]

#: The first cell of the second kernel's notebook: a probe whose function needs no cell runs after it.
ANCHOR = "pass  # leo grade: the hidden tests of the exercises with a library twin"
_BUILTINS = set(dir(builtins))
_ASSIGNMENTS = (ast.Assign, ast.AugAssign, ast.AnnAssign)


def _nested_names(table: symtable.SymbolTable, reads: set[str], binds: set[str]) -> None:
    """Module names the functions and classes under ``table`` read (and bind, with ``global``)."""
    for child in table.get_children():
        for sym in child.get_symbols():
            if sym.is_global() and sym.is_referenced():
                reads.add(sym.get_name())
            if sym.is_declared_global() and sym.is_assigned():
                binds.add(sym.get_name())
        _nested_names(child, reads, binds)


def _statement_names(stmt: ast.stmt) -> tuple[set[str], set[str]]:
    """(names one top-level statement binds, names it reads), functions' module reads included."""
    table = symtable.symtable(ast.unparse(ast.Module([stmt], type_ignores=[])), "<cell>", "exec")
    binds = {s.get_name() for s in table.get_symbols() if s.is_assigned() or s.is_imported()}
    reads = {s.get_name() for s in table.get_symbols() if s.is_referenced()}
    _nested_names(table, reads, binds)
    for node in ast.walk(stmt):  # obj.x = ..., obj[k] = ...: a change of obj
        if isinstance(node, (ast.Attribute, ast.Subscript)) and isinstance(node.ctx, (ast.Store, ast.Del)):
            base = node.value
            while isinstance(base, (ast.Attribute, ast.Subscript)):
                base = base.value
            if isinstance(base, ast.Name):
                binds.add(base.id)
                reads.add(base.id)
    return binds, reads


def cell_names(source: str) -> tuple[set[str], set[str]] | None:
    """(names a code cell binds, names it needs from earlier cells); None when it does not parse.

    The cell is read as IPython runs it (magics become calls). A name the cell reads after one of
    its own statements bound it is not needed from elsewhere; ``x = x + 1`` needs ``x``.
    """
    try:
        tree = ast.parse(twins_mod._python(source))
    except Exception:  # noqa: BLE001 - a cell that does not parse does not run either
        return None
    bound: set[str] = set()
    needs: set[str] = set()
    for stmt in tree.body:
        try:
            binds, reads = _statement_names(stmt)
        except (SyntaxError, ValueError, RecursionError):
            return None
        own = set() if isinstance(stmt, _ASSIGNMENTS) else binds
        needs |= reads - bound - own
        bound |= binds
    return bound, needs - _BUILTINS


def needed_cells(cells: dict[int, tuple[set[str], set[str]]], names: set[str], before: int) -> set[int]:
    """The cells (index -> :func:`cell_names`) before index ``before`` that ``names`` need, transitively."""
    chosen: set[int] = set()
    needed, frontier = set(names), list(names)
    while frontier:
        name = frontier.pop()
        for i, (binds, reads) in cells.items():
            if i < before and i not in chosen and name in binds:
                chosen.add(i)
                new = reads - needed
                needed |= new
                frontier.extend(new)
    return chosen


def _probe_names(judge) -> set[str]:
    """The notebook names a judge's probe reads: its function, and ``_ns`` entries its prelude or adapt names."""
    text = f"{judge.prelude}\n{judge.adapt}"
    return {judge.function, *re.findall(r"""_ns(?:\.get\(|\[)\s*['"]([A-Za-z_]\w*)['"]""", text)}


def twin_notebook(nb: nbformat.NotebookNode, where: dict[str, int], probes: list[dict], judges: dict,
                  given: set[str], twin_names: set[str], aliases: dict[str, str]
                  ) -> tuple[nbformat.NotebookNode, list[dict]]:
    """The second kernel's notebook and its probes, from the prepared submission ``nb``.

    ``where``: grade_id -> check cell index. ``probes``: the twin exercises' probes (``{"key",
    "after", "code"}``, ``after`` a check cell of ``nb``). ``judges``: grade_id -> its Judge.
    ``given``: the course's given code cells (stripped text). ``twin_names``: the notebook's twins;
    ``aliases``: names the given code binds to one. Returns (the notebook: :data:`ANCHOR`, then
    the cells needed, in order; the probes with ``after`` pointing into it and ``always`` set, so
    that each runs whether or not that cell raised).
    """
    checks = set(where.values())
    cells: dict[int, tuple[set[str], set[str]]] = {}
    for i, cell in enumerate(nb.cells):
        if cell.get("cell_type") != "code" or i in checks or not cell.source.strip():
            continue
        # a given cell that uses a twin runs too: what it binds before the stub raises is there
        names = cell_names(cell.source)
        if names is not None:
            cells[i] = names
    wanted = {p["key"]: needed_cells(cells, _probe_names(judges[p["key"]]), int(p["after"])) for p in probes}
    order = sorted(set().union(*wanted.values())) if wanted else []
    out = nbformat.v4.new_notebook(metadata=nb.get("metadata", {}))
    out.cells = [nbformat.v4.new_code_cell(ANCHOR)]
    position = {}
    for i in order:
        position[i] = len(out.cells)
        out.cells.append(nbformat.v4.new_code_cell(nb.cells[i].source))
    placed = []
    for probe in probes:
        earlier = [position[i] for i in order if i < int(probe["after"])]
        placed.append({**probe, "after": max(earlier, default=0), "always": True})
    return out, placed


def judge_twins(run: Run, nb_path: Path, where: dict[str, int], probes: list[dict], judges: dict, given: set[str],
                twin_names: set[str], aliases: dict[str, str], settings: RunSettings, uid: int | None,
                twin_stub: TwinStub) -> dict:
    """Run the twin exercises' ``probes`` in a second kernel; put their answers into ``run.probes``.

    ``run``: the first kernel's run of the prepared submission ``nb_path`` (whose sandbox
    :func:`~leo_tutorial.course.execute.execute` has killed). Only the exercises whose check
    cell ran cleanly there are probed. When the first sandbox could not be confirmed gone, none
    is: each gets a reason instead of an answer. The second kernel runs in a fresh scratch folder
    with ``twin_stub`` bound over the package and no real source (see the module's docstring).
    Returns what the report keeps of it: its seconds, the cells it ran, its status.
    """
    ready = [p for p in probes if run.cells.get(int(p["after"]), {}).get("status") == "ok"]
    if not ready:
        return {"status": "not needed"}
    if not run.sandbox_gone:
        why = "hidden test: not run (the notebook's first sandbox could not be confirmed gone)"
        run.probes.update({p["key"]: {"probe": p["key"], "status": "not run", "reply": None, "why": why}
                           for p in ready})
        return {"status": "first sandbox not confirmed gone"}
    nb = nbformat.read(nb_path, as_version=4)
    twin_nb, placed = twin_notebook(nb, where, ready, judges, given, twin_names, aliases)
    scratch = Path(tempfile.mkdtemp(prefix="leo-grade-twins-"))
    try:
        path = scratch / "twins.ipynb"
        nbformat.write(twin_nb, path)
        second = execute(path, scratch, settings, uid=uid, probes=placed, twin_stub=twin_stub, real_twins=False)
    finally:
        left = remove_tree(scratch)
    status = ("timeout" if second.over_time else "kernel died" if second.dead
              else f"grader error ({second.failure})" if second.failure else "ran")
    for p in ready:
        answer = second.probes.get(p["key"])
        if answer is None or answer.get("status") == "skipped":
            answer = {"probe": p["key"], "status": "no answer", "reply": None,
                      "why": f"hidden test: no answer from the second kernel ({status})"}
        run.probes[p["key"]] = answer
    out = {"status": status, "seconds": round(second.seconds, 2), "cells": len(twin_nb.cells) - 1}
    if left:
        out["left_behind"] = f"{scratch}: {left}"
    return out
