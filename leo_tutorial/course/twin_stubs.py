"""The library as a graded kernel's other processes see it: every twin of the notebook's exercises stubbed on disk.

Why: the probe (:func:`leo_tutorial.course.judge.probe_source`) poisons the twins inside the
student's kernel while it calls the student's function, but a *new process* the function
starts (``subprocess``, ``multiprocessing`` with ``spawn``, ``os.system``) imports the library
afresh from disk and would find the real twin there. So for a notebook with twins, the
sandbox sees a copy of the package in which the body of each twin (``strict_margin_loss``,
``Camera.pixel_to_world``, ...; every module- or class-level function of that name, the same
set the probe poisons) is one ``raise`` (:data:`STUB_MESSAGE`), bound over the real package's
path (:func:`stub_package`). Any process in the sandbox that imports the library from disk
gets the stubs, whatever route it took to the name.

Only the kernel itself needs the real code -- the notebook's given cells and the checks run
the library -- and it gets the real source of the stubbed modules through a file descriptor
that its launcher opens outside the sandbox (:data:`KERNEL_BOOT`, ``LEO_TWIN_FD``): before
any cell runs, the kernel reads it, closes it, and puts an importer first in ``sys.meta_path``
that compiles those modules from that text. Nothing of it is on the sandbox's disk, and a
process started later does not inherit the descriptor. A process *forked* from the kernel
(without ``exec``) would hold the real code in its copy of the kernel's memory, so before a
probe calls the student's function every other process of the sandbox is killed
(``_KILL_OTHERS`` in :mod:`leo_tutorial.course.judge`), and one forked during the call copies
the poisoned twins.

The exercises with a twin are not judged in that kernel: once it has run the notebook, its whole
sandbox is killed, and their probes run in a second kernel, in a fresh sandbox with this stubbed
copy and without the real source (``real_twins=False`` of
:func:`leo_tutorial.course.execute.execute`; :mod:`leo_tutorial.course.twin_kernel`).

Line numbers are kept (a stubbed body's other lines are left blank), so tracebacks through
the library's other functions read the same in the kernel and in its children.
"""
from __future__ import annotations

import ast
import compileall
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from leo_tutorial.course.sandbox import PACKAGE_DIR

__all__ = ["KERNEL_BOOT", "REAL_IMPORTER", "STUB_MESSAGE", "TwinStub", "make_twin_stub", "stub_package", "stub_source"]


#: What a stubbed twin raises (``{name}``: the twin's name).
STUB_MESSAGE = ("leo grade: the library's own {name} is not available to an answer in a process the "
                "notebook started; write it yourself")

#: Read the real source of the stubbed modules from descriptor ``LEO_TWIN_FD``, close it, and
#: import those modules from that text from now on (a finder first in ``sys.meta_path``).
REAL_IMPORTER = r'''
import json as _j, os as _o, sys as _s, importlib.machinery as _m, importlib.util as _u
_fd = int(_o.environ.pop("LEO_TWIN_FD"))
with _o.fdopen(_fd, "rb") as _fh:
    _real = _j.loads(_fh.read().decode("utf-8"))
class _RealLoader(_m.SourceFileLoader):
    def get_code(self, fullname):
        return compile(_real[fullname], self.path, "exec", dont_inherit=True)
    def get_source(self, fullname):
        return _real[fullname]
class _RealFinder:
    @staticmethod
    def find_spec(name, path=None, target=None):
        if name not in _real:
            return None
        spec = _m.PathFinder.find_spec(name, path)
        if spec is None or not spec.origin:
            return None
        return _u.spec_from_file_location(name, spec.origin, loader=_RealLoader(name, spec.origin),
                                          submodule_search_locations=spec.submodule_search_locations)
_s.meta_path.insert(0, _RealFinder())
del _j, _fd, _fh
'''

#: The kernel's first code (``python -c KERNEL_BOOT -f CONNECTION_FILE``): :data:`REAL_IMPORTER`,
#: then ipykernel's own launcher module, run as ``python -m ipykernel_launcher`` runs it.
KERNEL_BOOT = REAL_IMPORTER + r'''
import runpy as _runpy
_runpy.run_module("ipykernel_launcher", run_name="__main__", alter_sys=True)
'''


def _stub_line(name: str) -> str:
    """A stubbed twin's body, one line: note the call where a probe reads it (the builtins list the
    probe's poison writes to, so a call in the judged kernel reads as the twin called), then raise."""
    return (f"__import__('builtins').__dict__.setdefault('_leo_twin_reached', []).append({name!r}); "
            f"raise RuntimeError({STUB_MESSAGE.format(name=name)!r})")


def _twin_defs(tree: ast.Module, names: set[str]) -> list[ast.FunctionDef | ast.AsyncFunctionDef]:
    """The module- and class-level functions of ``tree`` named in ``names`` (what the probe poisons too)."""
    found = []
    for node in tree.body:
        members = node.body if isinstance(node, ast.ClassDef) else [node]
        found += [m for m in members if isinstance(m, (ast.FunctionDef, ast.AsyncFunctionDef)) and m.name in names]
    return found


def stub_source(source: str, names: set[str]) -> str | None:
    """``source`` with the body of every twin in ``names`` replaced by one ``raise``; None if it has none.

    The stubbed body keeps its line count (its other lines become blank), so every other line
    of the module keeps its number. A twin whose body starts on its ``def`` line (a one-line
    function) is rewritten with :func:`ast.unparse`, as the whole module then is.
    """
    tree = ast.parse(source)
    defs = _twin_defs(tree, names)
    if not defs:
        return None
    lines = source.splitlines(keepends=True)
    if any(d.body[0].lineno == d.lineno for d in defs):
        for d in defs:
            d.body = ast.parse(_stub_line(d.name)).body
        return ast.unparse(tree) + "\n"
    for d in sorted(defs, key=lambda d: d.lineno, reverse=True):
        first, last = d.body[0].lineno - 1, d.end_lineno  # 0-based first body line, 1-based last line
        indent = " " * d.body[0].col_offset
        stub = f"{indent}{_stub_line(d.name)}\n"
        lines[first:last] = [stub] + ["\n"] * (last - first - 1)
    return "".join(lines)


def _module_name(package_dir: Path, path: Path) -> str:
    parts = [package_dir.name, *path.relative_to(package_dir).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def stub_package(package_dir: str | os.PathLike, names: set[str] | frozenset[str] | tuple[str, ...],
                 out_dir: str | os.PathLike) -> tuple[Path, dict[str, str]]:
    """Copy the package ``package_dir`` into ``out_dir`` with the twins ``names`` stubbed; compile it.

    Returns (the copy's package folder, ``{module name: its real source}`` of every module that
    was stubbed). ``__pycache__`` folders are not copied: the copy's bytecode is compiled here
    from the stubbed text, so no cached real bytecode travels with it.
    """
    package_dir = Path(package_dir).resolve()
    if not (package_dir / "__init__.py").is_file():
        raise ValueError(f"{str(package_dir)!r} is not a Python package (no __init__.py): pass the folder of "
                         "leo_tutorial itself")
    names = {str(n) for n in names}
    if not names or not all(n.isidentifier() for n in names):
        raise ValueError(f"twin names must be Python identifiers, got {sorted(names)!r}")
    target = Path(out_dir) / package_dir.name
    shutil.copytree(package_dir, target, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    real: dict[str, str] = {}
    for path in sorted(target.rglob("*.py")):
        source = path.read_text(encoding="utf-8")
        stubbed = stub_source(source, names)
        if stubbed is not None:
            path.write_text(stubbed, encoding="utf-8")
            real[_module_name(target, path)] = source
    compileall.compile_dir(str(target), quiet=1, workers=1)
    return target, real


@dataclass(frozen=True)
class TwinStub:
    """One notebook's stubbed library: ``package`` (the copy) is bound over ``replaces`` (the real
    package's folder) in the sandbox; ``sources`` is a JSON file ``{module: real source}``, outside
    the sandbox, that only the kernel reads (through a descriptor its launcher opens)."""

    package: Path
    replaces: Path
    sources: Path


def make_twin_stub(names: set[str] | frozenset[str] | tuple[str, ...], out_dir: str | os.PathLike,
                   package_dir: str | os.PathLike = PACKAGE_DIR) -> TwinStub:
    """The stubbed copy of ``package_dir`` for the twins ``names``, made in the new folder ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True)
    package, real = stub_package(package_dir, names, out_dir / "library")
    sources = out_dir / "real_sources.json"
    sources.write_text(json.dumps(real), encoding="utf-8")
    os.chmod(sources, 0o600)
    return TwinStub(package, Path(package_dir).resolve(), sources)
