"""Moved: this is now ``leo select`` (``leo_tutorial.selection``), with the same options and record.

    .venv/bin/leo select RUN_DIR [--from 4000] [--val-episodes 50] [--test-episodes 100] \\
        [--abstractor-path A.pt] --out results/hb4/select_NAME.json

Kept so that the commands written in earlier notes still run.
"""
import sys

from leo_tutorial.cli import main

if __name__ == "__main__":
    sys.exit(main(["select", *sys.argv[1:]]))
