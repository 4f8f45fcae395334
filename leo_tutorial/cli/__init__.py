"""The ``leo`` command line. The only package that parses arguments (argparse).

One module per command group, each with ``add_parsers(sub)`` that registers its subcommands
and the thin ``_cmd_*`` functions they call (parse, call the library, print):

* :mod:`~leo_tutorial.cli.tools`: ``leo demo`` (the main job), ``leo expert``, ``leo bench``;
* :mod:`~leo_tutorial.cli.abstractor`: ``leo abstractor train``;
* :mod:`~leo_tutorial.cli.training`: ``leo train`` / ``eval`` / ``plot`` / ``summary`` /
  ``select`` / ``visited`` / ``probe``;
* :mod:`~leo_tutorial.cli.experiments`: ``leo sweep`` and ``leo figure``;
* :mod:`~leo_tutorial.cli.course`: ``leo build-students`` and ``leo grade``.

The group modules import the library lazily, inside their ``_cmd_*`` functions, and check
paths and choices before they do, so that ``leo --help``, every subcommand's ``--help`` and a
mistyped argument are answered without importing torch, escnn or pybullet
(``benchmarks/cli_startup.py`` measures it). Add a subcommand to its group's ``add_parsers``.
"""
from __future__ import annotations

import argparse
import sys

from leo_tutorial.cli import abstractor, course, experiments, tools, training

__all__ = ["build_parser", "main"]

GROUPS = (tools, course, abstractor, training, experiments)


def build_parser() -> argparse.ArgumentParser:
    """The ``leo`` parser with every command group's subcommands."""
    parser = argparse.ArgumentParser(prog="leo", description="leo-tutorial: Learning from Expert Observations")
    sub = parser.add_subparsers(dest="command", required=True)
    for group in GROUPS:
        group.add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one ``leo`` command; bad input ends with ``leo CMD: error: ...`` (one line) and exit
    status 2, Ctrl-C with ``leo CMD: stopped`` and 130 (``leo train`` says where it stopped)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, TypeError, FileNotFoundError) as exc:
        print(f"leo {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"leo {args.command}: stopped", file=sys.stderr)
        return 130
