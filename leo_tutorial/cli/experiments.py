"""``leo sweep`` (grids of runs on Ray Tune, resumable) and ``leo figure`` (the paper's figure and table)."""
from __future__ import annotations

import argparse
import json


def _add_sweep_parser(sub) -> None:
    """``leo sweep``."""
    s = sub.add_parser("sweep", help="run a sweep file (TOML: tasks x agents x options x seeds) on Ray Tune; "
                                     "run it again to resume")
    s.add_argument("spec", help="sweep file (TOML), e.g. results/sweeps/paper_figure.toml")
    s.add_argument("--out", required=True, help="folder of the trials' run directories (shared by re-runs)")
    s.add_argument("--max-concurrent", type=int, default=None,
                   help="trials at once (local Ray: also its CPUs; default: all cores)")
    s.add_argument("--address", default=None, help="join this Ray cluster (e.g. 10.0.0.1:6379) instead of a local Ray")
    s.add_argument("--max-failures", type=int, default=3, help="restarts of a trial whose worker died (default 3)")
    s.add_argument("--no-progress", action="store_true", help="no overall bar (trial lines only)")
    s.set_defaults(func=_cmd_sweep)


def _cmd_sweep(args) -> int:
    from leo_tutorial.training.sweep import run_sweep

    summary = run_sweep(args.spec, args.out, max_concurrent=args.max_concurrent, address=args.address,
                        max_failures=args.max_failures, progress=not args.no_progress)
    return 1 if summary["failed"] or summary["unfinished"] else 0


def _add_figure_parser(sub) -> None:
    """``leo figure``."""
    p = sub.add_parser("figure", help="the paper's figure (one panel per task) and its table of success at "
                                      "updates 500, 1,000, 3,000 and on the test seeds, beside the authors' curves")
    p.add_argument("run_dirs", nargs="+", help="run directories, or folders of them (a sweep's --out)")
    p.add_argument("--out", default="fig.png", help="the figure (PNG)")
    p.add_argument("--table", default=None, help="also write the table as Markdown here")
    p.add_argument("--json", default=None, help="also write the table's rows as JSON here")
    p.add_argument("--authors", default=None,
                   help="the authors' curves CSV (default: the course's results/authors/authors_curves.csv)")
    p.set_defaults(func=_cmd_figure)


def _cmd_figure(args) -> int:
    from leo_tutorial.atomic import atomic_write, atomic_write_text
    from leo_tutorial.figure import load_authors, paper_figure, paper_table, run_dirs_of, table_markdown

    run_dirs = run_dirs_of(args.run_dirs)
    if not run_dirs:
        raise ValueError(f"no run with log rows in {args.run_dirs}: give run directories that have evaluated once")
    authors = load_authors(args.authors)
    figure = paper_figure(run_dirs, authors)
    atomic_write(args.out, lambda tmp: figure.savefig(tmp, dpi=110, format="png"), ".tmp.png")
    rows = paper_table(run_dirs, authors)
    text = table_markdown(rows)
    if args.table:
        atomic_write_text(args.table, text)
    if args.json:
        atomic_write_text(args.json, json.dumps(rows, indent=2) + "\n")
    print(text, end="")
    print(args.out)
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``leo sweep`` and ``leo figure``."""
    _add_sweep_parser(sub)
    _add_figure_parser(sub)
