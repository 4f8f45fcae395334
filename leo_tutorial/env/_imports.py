"""How the package imports its heavy dependencies: quietly, and only when they are used.

* **pybullet's banner.** pybullet's C module writes ``pybullet build time: ...`` when it is
  first imported (pybullet 3.2.7 here: on stderr; other builds: stdout), in front of every
  command's output and in every notebook's first cell. :func:`quiet_pybullet` puts a finder on
  ``sys.meta_path`` (``leo_tutorial.env`` does, before any of its modules imports pybullet)
  that loads pybullet inside :func:`banner_dropped`: descriptors 1 and 2 point at a temporary
  file while the module initialises, and everything in it but the banner is written on after.
  So every later ``import pybullet`` in the process, the library's or a notebook's, is quiet,
  and nothing else pybullet says is lost.
* **Lazy package names.** :class:`LazyPackage` lets a package ``__init__`` re-export names from
  its submodules without importing them (PEP 562): ``import leo_tutorial`` and ``leo --help``
  then cost no torch, escnn or pybullet; the first use of a name imports its submodule.
"""
from __future__ import annotations

import contextlib
import importlib
import importlib.abc
import os
import sys
import tempfile
import types
from collections.abc import Iterator

__all__ = ["BANNER", "LazyPackage", "banner_dropped", "lazy_package", "quiet_pybullet"]


def _flush_all() -> None:
    """Flush Python's standard streams and every C stdio stream of this process (``fflush(NULL)``),
    so that what was printed so far lands where descriptors 1 and 2 point now."""
    for stream in (sys.stdout, sys.stderr, sys.__stdout__, sys.__stderr__):
        with contextlib.suppress(Exception):
            stream.flush()
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


BANNER = b"pybullet build time:"  #: how the line pybullet prints on import begins


@contextlib.contextmanager
def banner_dropped(prefix: bytes = BANNER, descriptors: tuple[int, ...] = (1, 2)) -> Iterator[None]:
    """Inside the block, what is written to ``descriptors`` (stdout and stderr, at the level of
    file descriptors, so C's ``printf`` too) goes to a temporary file; on the way out every line
    but those starting with ``prefix`` is written on to where it was going. Python's and C's
    buffers are flushed on the way in and out. Descriptors the process lacks are left alone."""
    held = []
    _flush_all()
    try:
        for fd in descriptors:
            try:
                saved = os.dup(fd)
            except OSError:
                continue
            sink = tempfile.TemporaryFile()
            os.dup2(sink.fileno(), fd)
            held.append((fd, saved, sink))
        yield
    finally:
        _flush_all()
        for fd, saved, sink in held:
            os.dup2(saved, fd)
            os.close(saved)
            sink.seek(0)
            kept = b"".join(line for line in sink.read().splitlines(keepends=True) if not line.startswith(prefix))
            sink.close()
            if kept:
                with contextlib.suppress(OSError):
                    os.write(fd, kept)


class _QuietLoader(importlib.abc.Loader):
    """Wraps pybullet's own loader: its C initialiser (which prints the banner) runs silenced."""

    def __init__(self, loader: importlib.abc.Loader):
        self.loader = loader

    def create_module(self, spec):  # an extension module runs its PyInit_ here
        with banner_dropped():
            return self.loader.create_module(spec)

    def exec_module(self, module: types.ModuleType) -> None:
        with banner_dropped():
            self.loader.exec_module(module)


class _QuietPybulletFinder(importlib.abc.MetaPathFinder):
    """Finds ``pybullet`` with the finders after it on ``sys.meta_path`` and hands back its spec
    with the loader wrapped in :class:`_QuietLoader`; every other module it leaves alone."""

    def find_spec(self, fullname, path, target=None):
        if fullname != "pybullet":
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(fullname, path, target)
            if spec is not None:
                if spec.loader is not None:
                    spec.loader = _QuietLoader(spec.loader)
                return spec
        return None


def quiet_pybullet() -> None:
    """Make every later first import of pybullet in this process silent (module docstring).
    Idempotent; too late (and harmless) once pybullet is imported."""
    if "pybullet" in sys.modules or any(isinstance(f, _QuietPybulletFinder) for f in sys.meta_path):
        return
    sys.meta_path.insert(0, _QuietPybulletFinder())


class LazyPackage(types.ModuleType):
    """A package module whose names in ``_lazy_names`` (name -> submodule) are imported on first use.

    It behaves as if its ``__init__`` had run ``from <submodule> import <name>`` for each: a name
    is the submodule's object (cached once read), ``dir()`` and ``__all__``-driven ``import *``
    see them, and a submodule that shares a name with what it exports (``training.evaluate``
    and its function ``evaluate``) does not replace that name when it is imported."""

    def __getattr__(self, name: str) -> object:
        table = self.__dict__.get("_lazy_names", {})
        if name not in table:
            raise AttributeError(f"module {self.__name__!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(table[name]), name)
        self.__dict__[name] = value
        return value

    def __setattr__(self, name: str, value: object) -> None:
        table = self.__dict__.get("_lazy_names", {})
        if isinstance(value, types.ModuleType) and table.get(name) == value.__name__:
            value = getattr(value, name, value)  # the import system binds the submodule: keep the name's object
        super().__setattr__(name, value)

    def __dir__(self) -> list[str]:
        return sorted(set(super().__dir__()) | set(self.__dict__.get("_lazy_names", {})))


def lazy_package(package: str, exports: dict[str, tuple[str, ...]]) -> None:
    """Turn the (already imported) module ``package`` into a :class:`LazyPackage` whose names
    ``exports[submodule]`` come from ``package.submodule`` on first use."""
    module = sys.modules[package]
    module.__dict__["_lazy_names"] = {name: f"{package}.{sub}" for sub, names in exports.items() for name in names}
    module.__class__ = LazyPackage
