"""Checkpoints: an unreadable one falls back to the one before it; `--resume DIR --updates N`
extends a run; two processes never train one run. Tiny configs as in test_train (32 px, 4-step
episodes), one torch thread; wall_time is the one log column left out of every equality."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from leo_tutorial.training import (CheckpointError, RunBusyError, RunLock, TrainConfig, read_log, resume,
                                save_checkpoint, train)

pytestmark = pytest.mark.slow  # the slow tier (tests/conftest.py, README: Contributing)


TINY = dict(task="HB1", preset="cpu", heightmap_size=32, patch_size=8, in_hand_size=8, n_envs=2, max_steps=4,
            eval_episodes=2, progress=False, agent="leo-sdqfd", demos=1, eval_every=2, checkpoint_every=4,
            target_update=3, threads=1)
REPO = Path(__file__).resolve().parents[1]


def _rows(run_dir):
    return [{k: v for k, v in row.items() if k != "wall_time"} for row in read_log(run_dir)]


def _leo(*args):
    return subprocess.run([sys.executable, "-m", "leo_tutorial.cli", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished 8-update run (checkpoints at 4 and 8) and a copy of its log."""
    run_dir = train(TrainConfig(**TINY, updates=8, out=str(tmp_path_factory.mktemp("run") / "r")))
    return run_dir, _rows(run_dir)


def test_the_last_two_checkpoints_are_kept(finished):
    run_dir, rows = finished
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == ["latest.json", "step_00000004",
                                                                            "step_00000008"]
    assert [r["step"] for r in rows] == [0, 2, 4, 6, 8]
    assert len({r["loss"] for r in rows[1:]}) == 4  # real, changing numbers: the equalities below mean something


def test_truncated_checkpoint_is_reported_and_the_run_falls_back(finished, tmp_path):
    import shutil

    run_dir = Path(shutil.copytree(finished[0], tmp_path / "r"))
    state = run_dir / "checkpoints" / "step_00000008" / "state.pt"
    state.write_bytes(state.read_bytes()[: state.stat().st_size // 2])  # a write cut short

    result = _leo("train", "--resume", run_dir)
    assert result.returncode == 0, result.stderr[-2000:]
    lines = [line for line in result.stderr.splitlines() if "corrupt checkpoint" in line]
    assert len(lines) == 1 and str(state) in lines[0] and "falling back to step_00000004" in lines[0]
    assert "Traceback" not in result.stderr
    assert _rows(run_dir) == finished[1]  # retrained 4 -> 8 from the older checkpoint: the same log
    names = sorted(p.name for p in (run_dir / "checkpoints").iterdir())
    assert names == ["latest.json", "step_00000004", "step_00000008", "unreadable_step_00000008"]


def test_no_readable_checkpoint_is_a_clear_error(finished, tmp_path):
    import shutil

    run_dir = Path(shutil.copytree(finished[0], tmp_path / "r"))
    for step in ("step_00000004", "step_00000008"):
        (run_dir / "checkpoints" / step / "replay.npz").write_bytes(b"not a zip")
    result = _leo("train", "--resume", run_dir)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "no readable checkpoint" in result.stderr and "replay.npz" in result.stderr
    assert (run_dir / "checkpoints" / "step_00000008").is_dir()  # nothing renamed or deleted


def test_one_checkpoint_layout_still_resumes(finished, tmp_path):
    """Runs made before two were kept have one step folder; a fresh copy of it resumes as before."""
    import shutil

    run_dir = Path(shutil.copytree(finished[0], tmp_path / "r"))
    shutil.rmtree(run_dir / "checkpoints" / "step_00000004")
    resume(run_dir)
    assert _rows(run_dir) == finished[1]


def test_a_checkpoint_that_does_not_read_back_is_never_named_latest(tmp_path):
    class Garbage:
        def save(self, path):
            Path(path).write_bytes(b"PK\x03\x04 truncated")

    save_checkpoint(tmp_path, 4, {"step": 4}, type("Ok", (), {"save": lambda self, p: _npz(p)})())
    with pytest.raises(CheckpointError, match="replay.npz"):
        save_checkpoint(tmp_path, 8, {"step": 8}, Garbage())
    assert json.loads((tmp_path / "checkpoints" / "latest.json").read_text())["step"] == 4
    assert (tmp_path / "checkpoints" / "step_00000004").is_dir()


def _npz(path):
    import numpy as np

    with open(path, "wb") as f:
        np.savez(f, a=np.arange(3))


def test_resume_with_updates_extends_a_finished_run(finished, tmp_path):
    import shutil

    run_dir = Path(shutil.copytree(finished[0], tmp_path / "r"))
    for flags, message in ((["--updates", "6"], "done 8 updates already"), (["--seed", "3"], "drop --seed"),
                           (["--updates", "12", "--eval-every", "3"], "drop --eval-every"),
                           (["--updates", "12", "--threads", "0"], "threads=0")):
        result = _leo("train", "--resume", run_dir, *flags)
        assert result.returncode == 2 and message in result.stderr, result.stderr[-1000:]
    assert json.loads((run_dir / "config.json").read_text())["updates"] == 8  # refused: unchanged

    result = _leo("train", "--resume", run_dir, "--updates", "12", "--threads", "1")  # threads: this process only
    assert result.returncode == 0, result.stderr[-2000:]
    config = json.loads((run_dir / "config.json").read_text())
    assert config["threads"] == TINY["threads"]
    assert (config["updates"], config["epsilon_decay_updates"]) == (12, 4)  # the schedule it was trained with
    # the same as one run of 12 updates with that schedule
    straight = train(TrainConfig(**TINY, updates=12, epsilon_decay_updates=4, out=str(tmp_path / "straight")))
    assert _rows(run_dir) == _rows(straight)
    assert [r["step"] for r in read_log(run_dir)] == [0, 2, 4, 6, 8, 10, 12]


def test_a_run_being_trained_cannot_be_resumed_twice(finished):
    with RunLock(finished[0]):
        with pytest.raises(RunBusyError, match="being trained by pid"):
            resume(finished[0])
