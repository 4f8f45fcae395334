"""Quick mode: ``LEO_QUICK=1`` shrinks every long run in the notebooks (CI sets it).

Notebooks write ``n = quick.pick(full=200, quick=3)`` so that the full number is what a student
gets and CI runs the same cells in seconds.
"""
from __future__ import annotations

import os
from typing import TypeVar

QUICK_ENV = "LEO_QUICK"

_T = TypeVar("_T")


def is_quick() -> bool:
    """True when the environment variable LEO_QUICK is set to 1/true/yes."""
    return os.environ.get(QUICK_ENV, "").strip().lower() in ("1", "true", "yes")


def pick(full: _T, quick: _T) -> _T:
    """``quick`` in quick mode, else ``full``."""
    return quick if is_quick() else full
