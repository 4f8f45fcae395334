"""``python -m leo_tutorial.cli ...``: the same as ``leo ...``."""
import sys

from leo_tutorial.cli import main

sys.exit(main())
