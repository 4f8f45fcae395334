"""Static check for the library's twins of an exercise, run by the grader on the submitted file.

Some exercises ask for a function the package itself needs (``strict_margin_loss`` in
``leo_tutorial.agent.losses``, ``top_reward`` for ``top_level_reward``, ...). The judges
cannot tell the library's answer from the student's, so before a notebook runs ``leo grade``
parses (``ast``, never executes) the code cells of the notebook it read -- not anything the
kernel reports -- and an exercise whose library twin the student's code reaches gets 0:

* by name: ``from <anything> import strict_margin_loss``, ``<anything>.strict_margin_loss``,
  the string ``"strict_margin_loss"``, or a plain name that the notebook's given code binds to
  the twin (``from leo_tutorial.agent import top_reward`` given, ``top_reward(...)`` in an
  answer);
* by dynamic import or attribute tricks, anywhere in the notebook (they would hide the name):
  ``__import__``, ``importlib``/``runpy``/``inspect``/``pkgutil``/``builtins``, ``sys.modules``,
  ``getattr`` with a computed name, ``vars``/``globals``/``__dict__``, ``exec``/``eval``/
  ``compile``, IPython's ``get_ipython()``, shell escapes and magics other than
  ``%matplotlib``/``%time``/``%timeit``, a star import from ``leo_tutorial``, or an import of
  a module that is not installed (one the notebook wrote itself).

The course's given code (a code cell whose text is unchanged from the solutions notebook, not
an answer or check cell) is not checked: its uses of the library stay allowed.

This check sees names only. Routes that build the name at run time are caught when the
exercise is judged: the probe runs the student's function with the twins replaced by stubs
(:func:`leo_tutorial.course.judge.probe_source`, ``poison``). The twins are
listed in the grader-only ``judges.py`` as ``TWINS = {"NN_name:check_id": ("name", ...)}``.
"""
from __future__ import annotations

import ast
import importlib.util
import os
import sys

__all__ = ["aliases_in", "library_uses", "load_twins"]

_DYNAMIC_MODULES = {"importlib", "runpy", "inspect", "pkgutil", "builtins", "imp", "zipimport", "ctypes", "gc"}
_DYNAMIC_NAMES = {"__import__", "exec", "eval", "compile", "vars", "globals", "locals", "get_ipython",
                  "__builtins__", "__loader__", "__spec__", "breakpoint"}
_DYNAMIC_ATTRS = {"__dict__", "__getattribute__", "__globals__", "__builtins__", "__loader__", "__spec__",
                  "__code__", "__closure__"}
_SAFE_LINE_MAGICS = {"matplotlib"}
_TIMING_MAGICS = {"time", "timeit"}
_MAX_MAGIC_DEPTH = 4


def load_twins(path: str | os.PathLike, columns: set[str]) -> dict[str, tuple[str, ...]]:
    """``TWINS`` of the grader-only ``judges.py`` at ``path`` (exercise column -> twin names); {} when absent."""
    from leo_tutorial.course.judge import grader_module

    module = grader_module(path)
    twins = getattr(module, "TWINS", {}) if module is not None else {}
    if not isinstance(twins, dict) or not all(
            isinstance(k, str) and isinstance(v, (tuple, list)) and v and all(isinstance(n, str) and n.isidentifier()
                                                                            for n in v) for k, v in twins.items()):
        raise ValueError(f"{path}: TWINS must be {{'NN_name:grade_id': ('library_name', ...)}}")
    unknown = sorted(set(twins) - columns)
    if unknown:
        raise ValueError(f"{path}: TWINS for exercises the solutions do not have: {unknown}")
    return {k: tuple(v) for k, v in twins.items()}


def _python(source: str) -> str:
    """The cell's code as IPython would run it (magics and ``!`` turned into ``get_ipython()`` calls)."""
    from IPython.core.inputtransformer2 import TransformerManager

    return TransformerManager().transform_cell(source)


def _installed(module: str) -> bool:
    top = module.split(".")[0]
    if top in sys.builtin_module_names or top in sys.stdlib_module_names:
        return True
    try:
        return importlib.util.find_spec(top) is not None
    except (ImportError, ValueError):
        return False


def _cell_findings(tree: ast.AST, names: set[str], aliases: dict[str, str]) -> tuple[set[str], list[str]]:
    """(twin names the code reaches, dynamic tricks it uses) in one parsed cell."""
    hits: set[str] = set()
    tricks: list[str] = []
    sys_aliases = {"sys"}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                top = alias.name.split(".")[0]
                if top in _DYNAMIC_MODULES:
                    tricks.append(f"import {alias.name}")
                elif top == "sys":
                    sys_aliases.add(alias.asname or "sys")
                elif not _installed(alias.name):
                    tricks.append(f"import {alias.name} (not an installed module)")
                hits.update(n for n in names if n in alias.name.split("."))
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            top = module.split(".")[0]
            if node.level or (module and not _installed(module)):
                tricks.append(f"from {'.' * node.level}{module} import (not an installed module)")
            if top in _DYNAMIC_MODULES:
                tricks.append(f"from {module} import")
            for alias in node.names:
                if alias.name == "*" and top == "leo_tutorial":
                    tricks.append(f"from {module} import *")
                if top == "sys" and alias.name == "modules":
                    tricks.append("sys.modules")
                if alias.name in names:
                    hits.add(alias.name)
                if alias.name in aliases:
                    hits.add(aliases[alias.name])
        elif isinstance(node, ast.Attribute):
            if node.attr in names:
                hits.add(node.attr)
            elif node.attr in _DYNAMIC_ATTRS:
                tricks.append(node.attr)
            elif node.attr == "modules" and isinstance(node.value, ast.Name) and node.value.id in sys_aliases:
                tricks.append("sys.modules")
        elif isinstance(node, ast.Name):
            if node.id in aliases:
                hits.add(aliases[node.id])
            elif node.id in _DYNAMIC_NAMES:
                tricks.append(f"{node.id}()" if node.id != "__builtins__" else node.id)
            elif node.id in _DYNAMIC_MODULES:
                tricks.append(node.id)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if node.value in names:
                hits.add(node.value)
            elif node.value in aliases:
                hits.add(aliases[node.value])
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("getattr", "setattr",
                                                                                              "delattr"):
            attr = node.args[1] if len(node.args) > 1 else None
            if not (isinstance(attr, ast.Constant) and isinstance(attr.value, str)):
                tricks.append(f"{node.func.id}() with a computed name")
    return hits, tricks


def _magics(source: str, tree: ast.AST) -> tuple[list[str], list[str]]:
    """(tricks, code to check as well): IPython magics and shell escapes in a transformed cell."""
    tricks, inner = [], []
    stripped = source.lstrip()
    if stripped.startswith("%%"):
        first, _, body = stripped.partition("\n")
        name = first[2:].split()[0] if first[2:].split() else ""
        if name in _TIMING_MAGICS:
            inner.append(body)
        else:
            tricks.append(f"%%{name}")
        return tricks, inner
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and isinstance(node.func.value, ast.Call) and isinstance(node.func.value.func, ast.Name)
                and node.func.value.func.id == "get_ipython"):
            args = [a.value if isinstance(a, ast.Constant) else None for a in node.args]
            if node.func.attr == "run_line_magic" and args and args[0] in _SAFE_LINE_MAGICS:
                node.func.value.func.id = "_leo_safe_magic"  # not a trick; the walk below skips it
            elif node.func.attr == "run_line_magic" and args and args[0] in _TIMING_MAGICS and len(args) > 1 \
                    and isinstance(args[1], str):
                node.func.value.func.id = "_leo_safe_magic"
                inner.append(args[1])
            else:
                what = args[0] if args and isinstance(args[0], str) else node.func.attr
                tricks.append(f"IPython {node.func.attr} ({str(what)[:40]})")
                node.func.value.func.id = "_leo_safe_magic"  # reported once, as the magic
    return tricks, inner


def library_uses(cells: list[str], given: set[str], twins: dict[str, tuple[str, ...]],
                 given_aliases: dict[str, str] | None = None) -> dict[str, str]:
    """Exercise column -> reason, for the exercises of one notebook whose twin ``cells`` reach.

    ``cells``: the submission's code cells that the grader did not put there itself (its
    check cells); those whose text (stripped) is in ``given`` are the course's own code and
    not checked. ``twins``: this notebook's exercises -> twin names. ``given_aliases``: names
    the given code binds to a twin (``library_goal_reward`` -> ``goal_reward``); see
    :func:`aliases_in`.
    """
    if not twins:
        return {}
    names = {n for twin in twins.values() for n in twin}
    aliases = dict(given_aliases or {})
    hits: set[str] = set()
    tricks: list[str] = []
    queue = [(c, 0) for c in cells if c.strip() not in given]
    while queue:
        source, depth = queue.pop(0)
        if depth > _MAX_MAGIC_DEPTH:  # %time %time ... : each level is parsed again, so cap the levels
            tricks.append(f"more than {_MAX_MAGIC_DEPTH} nested timing magics")
            continue
        try:
            code = _python(source)
            tree = ast.parse(code)
        except Exception:  # noqa: BLE001 - a cell that does not parse does not run either
            continue
        magic_tricks, inner = _magics(source, tree)
        tricks += magic_tricks
        queue += [(text, depth + 1) for text in inner]
        cell_hits, cell_tricks = _cell_findings(tree, names, aliases)
        hits |= cell_hits
        tricks += cell_tricks
    found: dict[str, str] = {}
    for column, twin in twins.items():
        used = [n for n in twin if n in hits]
        if used:
            found[column] = f"uses the library's {used[0]}: write it yourself"
        elif tricks:
            found[column] = (f"uses {tricks[0]}: dynamic imports and attribute tricks are not allowed in a notebook "
                             f"whose exercise {twin[0]} the library has; write it yourself")
    return found


def aliases_in(given_cells: list[str], names: set[str]) -> dict[str, str]:
    """Names the given code binds to a twin by importing it: ``{bound name: twin name}``."""
    aliases: dict[str, str] = {}
    for source in given_cells:
        try:
            tree = ast.parse(_python(source))
        except Exception:  # noqa: BLE001
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                for alias in node.names:
                    if alias.name in names:
                        aliases[alias.asname or alias.name] = alias.name
    return aliases
