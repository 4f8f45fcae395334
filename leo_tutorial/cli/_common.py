"""Small helpers the command groups share: output, argument types and checks that run before
any library module is imported (so a mistyped argument is answered at once)."""
from __future__ import annotations

import argparse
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


def positive_int(text: str) -> int:
    """argparse type: an int >= 1 (episodes, envs, steps), refused at parse time otherwise."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give a whole number >= 1") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give a whole number >= 1")
    return value


def flag(name: str) -> str:
    """The command-line spelling of an option's name: ``eval_every`` -> ``--eval-every``."""
    return "--" + name.replace("_", "-")


def check_exists(option: str, value: str | Path | None, what: str, commas: bool = False) -> None:
    """FileNotFoundError ``PATH does not exist (OPTION: WHAT)`` unless ``value`` (None: not
    given) names an existing path; ``commas``: several paths separated by commas. ``option``
    may be empty (a positional argument)."""
    if value is None:
        return
    for part in str(value).split(",") if commas else [str(value)]:
        if not Path(part.strip()).exists():
            raise FileNotFoundError(f"{part.strip()} does not exist ({option + ': ' if option else ''}{what})")
