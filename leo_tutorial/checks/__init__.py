"""Exercise checks, one module per notebook: ``checks.nb01``, ``checks.nb02``, ...

In a notebook: ``from leo_tutorial import checks`` then, after an exercise,
``checks.nb01.check_pixel_to_world(pixel_to_world)``. The per-notebook modules are
imported on first use (so ``import leo_tutorial.checks`` stays cheap); the framework they
are written with lives in :mod:`leo_tutorial.checks._core` (see its docstring).
"""
from __future__ import annotations

import importlib
import re

from leo_tutorial.checks._core import (  # noqa: F401  (re-exported for check modules)
    STRICT_ENV,
    CheckFailure,
    CheckResult,
    call,
    check,
    compare_on_cases,
    expect,
    expect_close,
    fail,
    for_all,
    is_strict,
)

_NOTEBOOK_MODULE = re.compile(r"nb\d\d\w*")


def __getattr__(name: str):
    """Import ``checks.nbNN`` lazily, so ``checks.nb01.check_x(...)`` works without an import."""
    if _NOTEBOOK_MODULE.fullmatch(name):
        try:
            return importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__name__}.{name}":
                raise AttributeError(
                    f"leo_tutorial.checks has no module {name!r} (no file leo_tutorial/checks/{name}.py)"
                ) from None
            raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
