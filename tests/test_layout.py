"""The house rules a newcomer relies on (issue #23): no import circles inside the package, and
results/ holds data only (the code that made a record lives in studies/ or is a `leo` command)."""
from __future__ import annotations

import ast
import importlib.util
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports anywhere in its file (function-level imports included)."""
    modules = {}
    for path in (REPO / "leo_tutorial").rglob("*.py"):
        name = ".".join(path.relative_to(REPO).with_suffix("").parts)
        modules[name.removesuffix(".__init__")] = path
    graph = {}
    for name, path in modules.items():
        found = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found |= {node.module, *(f"{node.module}.{a.name}" for a in node.names)}
            elif isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
        graph[name] = {m for m in found if m in modules and m != name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root), on.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter[0]
                    counter[0] += 1
                    stack.append(child), on.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    out.append(sorted(component))
    return out


def test_the_package_has_no_import_circle():
    graph = _import_graph()
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]  # the finder finds one
    assert _cycles(graph) == [], "import circles (function-level imports count): " + str(_cycles(graph))


def test_results_holds_no_code():
    tracked = subprocess.run(["git", "ls-files", "results"], cwd=REPO, capture_output=True, text=True,
                             check=True).stdout.split()
    code = [p for p in tracked if p.endswith((".py", ".sh", ".ipynb"))]
    assert not code, f"scripts in results/ (move them to studies/ or make them leo commands): {code}"


#: What each part of the package may import (README, "Where things live"): a part below never
#: imports a part above it. ``env`` -> ``planner`` is env/bench.py only (``leo bench env`` also
#: times the expert).
LAYERS = {
    "atomic": set(),
    "names": set(),
    "env": {"atomic", "planner"},
    "planner": {"atomic", "env"},
    "networks": {"env"},
    "abstractor": {"atomic", "env", "planner", "networks"},
    "agent": {"atomic", "names", "env", "planner", "networks", "abstractor"},
    "training": {"atomic", "names", "env", "planner", "networks", "abstractor", "agent"},
}
COURSE_API = {"train", "probe", "figure", "plots", "pictures", "widgets", "diagram", "quick", "demo"}


def _part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "leo_tutorial"


def test_each_part_imports_only_the_parts_below_it():
    graph = _import_graph()
    env_bench = {m for m in graph if m == "leo_tutorial.env.bench"}
    crossings = {}
    for module, imported in graph.items():
        part = _part(module)
        for target in imported:
            other = _part(target)
            if other == part or other == "leo_tutorial":
                continue
            if part in LAYERS:
                allowed = LAYERS[part] - ({"planner"} if part == "env" and module not in env_bench else set())
            elif part in COURSE_API:
                allowed = set(LAYERS) | COURSE_API
            elif part in ("checks", "course"):
                allowed = set(LAYERS) | COURSE_API | {"checks"}
            else:  # cli, the package's __init__
                allowed = None
            if allowed is not None and other not in allowed:
                crossings.setdefault(module, set()).add(target)
    assert not crossings, f"imports against the layering (README, 'Where things live'): {crossings}"
    assert all(_part(m) in LAYERS or _part(m) in COURSE_API | {"checks", "course", "cli", "leo_tutorial", "__init__"}
               for m in graph), "a new part of the package: give it a row in LAYERS and in the README's table"


def _imports_argparse(path: Path) -> bool:
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] == "argparse" for a in node.names):
            return True
        if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "argparse":
            return True
    return False


def test_only_the_cli_parses_arguments(tmp_path):
    planted = tmp_path / "m.py"
    planted.write_text("def f():\n    from argparse import ArgumentParser\n")
    assert _imports_argparse(planted)  # the finder finds one inside a function
    users = sorted(str(p.relative_to(REPO)) for p in (REPO / "leo_tutorial").rglob("*.py") if _imports_argparse(p))
    assert users and all(u.startswith("leo_tutorial/cli/") for u in users), \
        f"argparse outside leo_tutorial/cli/ (the only package that parses arguments): {users}"


def _functions():
    """(path, class name or None, function node) of every function in leo_tutorial/, nested ones included."""
    for path in sorted((REPO / "leo_tutorial").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        classes = {id(m): n.name for n in tree.body if isinstance(n, ast.ClassDef) for m in n.body}  # module level
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield path, classes.get(id(node)), node


def test_no_function_is_longer_than_80_lines():
    long = [f"{p.relative_to(REPO)}:{n.lineno} {n.name} ({n.end_lineno - n.lineno + 1} lines)"
            for p, _, n in _functions() if n.end_lineno - n.lineno + 1 > 80]
    assert not long, f"split these into named steps: {long}"


def test_every_public_function_has_type_hints():
    """Public: a module-level function or a method of a public class, whose name has no leading _."""
    missing = []
    for path, cls, node in _functions():
        tree_level = cls is not None or node.col_offset == 0
        if node.name.startswith("_") or not tree_level or (cls or "").startswith("_"):
            continue
        args = node.args.posonlyargs + node.args.args + node.args.kwonlyargs
        args = [a for a in args if a.arg not in ("self", "cls")] + [a for a in (node.args.vararg, node.args.kwarg) if a]
        if node.returns is None or any(a.annotation is None for a in args):
            missing.append(f"{path.relative_to(REPO)}:{node.lineno} {cls + '.' if cls else ''}{node.name}")
    assert not missing, f"annotate every parameter and the return value: {missing}"


def _is_module(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except ModuleNotFoundError:  # a parent that is a module, not a package
        return False


def test_the_studies_and_benchmarks_import_names_the_package_has():
    """studies/ and benchmarks/ are scripts no test runs whole (hours of compute, recorded inputs): at least
    every package name they import must exist, so a rename in the library cannot leave them broken."""
    import importlib

    missing = []
    for path in sorted([*(REPO / "studies").rglob("*.py"), *(REPO / "benchmarks").rglob("*.py"),
                        *(REPO / "scripts").rglob("*.py")]):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("leo_tutorial"):
                module = importlib.import_module(node.module)
                missing += [f"{path.relative_to(REPO)}: {node.module}.{a.name}" for a in node.names
                            if not hasattr(module, a.name) and not _is_module(f"{node.module}.{a.name}")]
            elif isinstance(node, ast.Import):
                missing += [f"{path.relative_to(REPO)}: {a.name}" for a in node.names
                            if a.name.startswith("leo_tutorial") and not _is_module(a.name)]
    assert not missing, f"imports of names the package no longer has: {missing}"
