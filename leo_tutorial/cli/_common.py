"""Small helpers the command groups share."""
from __future__ import annotations

import json
from pathlib import Path


def print_json(obj: object) -> None:
    """Print ``obj`` as indented, key-sorted JSON (the commands' machine-readable output)."""
    print(json.dumps(obj, indent=2, sort_keys=True))


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically, making its folder first."""
    from leo_tutorial.atomic import atomic_write_text

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(Path(path), text)
