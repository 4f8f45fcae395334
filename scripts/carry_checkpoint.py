"""Make a run's newest checkpoint small enough to commit, so the next session can resume it.

    .venv/bin/python scripts/carry_checkpoint.py results/runs/NAME/run [--keep-older]

Checkpoints are git-ignored and a new session starts from a fresh clone, so a run killed at the
end of a session can only continue where its checkpoint was committed. The replay buffer is
most of a checkpoint and is mostly zeros (heightmaps of a few blocks on an empty table):
``np.savez_compressed`` makes it about 18 times smaller (HB4 at update 2500: 217 MB -> 11.7 MB).
This rewrites ``replay.npz`` of the checkpoint that ``latest.json`` names compressed (atomically:
written beside it, verified, then moved over it), removes the older checkpoints unless
``--keep-older``, and prints the sizes. ``leo train --resume`` reads both forms.
Then: ``git add -f results/runs/NAME/run/checkpoints``.
"""
import argparse
import json
import shutil
from pathlib import Path

import numpy as np

from leo_tutorial.atomic import atomic_write
from leo_tutorial.training import latest_checkpoint, verify_checkpoint

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("run_dir")
parser.add_argument("--keep-older", action="store_true")
args = parser.parse_args()
run_dir = Path(args.run_dir)
folder = latest_checkpoint(run_dir)
if folder is None:
    raise SystemExit(f"{run_dir} has no checkpoint")
verify_checkpoint(folder)
replay = folder / "replay.npz"
before = replay.stat().st_size
with np.load(replay) as f:
    arrays = {k: f[k] for k in f.files}
atomic_write(replay, lambda tmp: np.savez_compressed(tmp, **arrays), ".tmp.npz")
verify_checkpoint(folder)
if not args.keep_older:
    for old in folder.parent.iterdir():
        if old.is_dir() and old != folder:
            shutil.rmtree(old)
print(json.dumps({"checkpoint": str(folder), "replay_mb_before": round(before / 1e6, 1),
                  "replay_mb_after": round(replay.stat().st_size / 1e6, 1),
                  "state_mb": round((folder / "state.pt").stat().st_size / 1e6, 1)}))
