"""The errors a user meets on the command line are one line each, say what is wrong and what to
do: a path that does not exist, a truncated or corrupted checkpoint (naming the one before it
that reads), a snapshot copied out of its run (accepted: it carries its config), Ctrl-C in
``leo train`` (where it stopped, the last checkpoint, how to resume; exit 130).

Checkpoint files here are small dicts saved with torch and the agent is a stand-in, so no
network is built; only the Ctrl-C test trains (a tiny run, about 15 s)."""
from __future__ import annotations

import dataclasses
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from leo_tutorial.training.config import TrainConfig

REPO = Path(__file__).resolve().parents[1]
TINY = dict(task="HB1", preset="cpu", heightmap_size=32, patch_size=8, in_hand_size=8, n_envs=2, max_steps=4,
            eval_episodes=1, agent="dqn", demos=0, threads=1, buffer_size=100, target_update=3)


def _leo(*args: object, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "leo_tutorial.cli", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


def _one_error_line(result: subprocess.CompletedProcess | str) -> str:
    err = result if isinstance(result, str) else result.stderr
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err[-2000:]
    return lines[0]


class _StandIn:
    """What load_agent needs of an agent: its weights in, and out for save_snapshot."""

    def __init__(self, config=None):
        self.config, self.loaded = config, None

    def weights(self) -> dict:
        import torch

        return {"w": torch.arange(3.0)}

    def load_state_dict(self, state: dict) -> None:
        self.loaded = state


@pytest.fixture
def stand_in(monkeypatch):
    """``agent_from_config`` replaced by :class:`_StandIn` (no networks built)."""
    import leo_tutorial.training.checkpoints as checkpoints

    monkeypatch.setattr(checkpoints, "agent_from_config", lambda config: _StandIn(config))
    return checkpoints


def _run_dir(root: Path, steps=(2, 4)) -> Path:
    """A run folder: config.json and checkpoints/step_<N>/state.pt (small torch files), latest the last."""
    import torch

    run = root / "run"
    (run / "checkpoints").mkdir(parents=True)
    config = TrainConfig(**TINY, out=str(run))
    (run / "config.json").write_text(json.dumps(dataclasses.asdict(config)))
    for step in steps:
        folder = run / "checkpoints" / f"step_{step:08d}"
        folder.mkdir()
        torch.save({"agent": {"w": torch.arange(3.0)}, "step": step, "config": dataclasses.asdict(config)},
                   folder / "state.pt")
    (run / "checkpoints" / "latest.json").write_text(json.dumps({"name": f"step_{steps[-1]:08d}", "step": steps[-1]}))
    return run


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _flip_a_byte(path: Path) -> None:
    """Damage the stored data of the archive's largest member (the zip's directory stays intact)."""
    import zipfile

    with zipfile.ZipFile(path) as archive:
        info = max(archive.infolist(), key=lambda i: i.compress_size)
    data = bytearray(path.read_bytes())
    data[info.header_offset + 30 + len(info.filename) + len(info.extra) + info.compress_size // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def test_eval_select_and_visited_of_a_missing_path_say_it_does_not_exist(tmp_path):
    missing = tmp_path / "no_such_run"
    for args in (("eval", missing), ("select", missing, "--out", tmp_path / "s.json"),
                 ("visited", missing, "--out", tmp_path / "v.npz"), ("train", "--resume", missing)):
        result = _leo(*args)
        assert result.returncode == 2, result.stderr[-2000:]
        line = _one_error_line(result)
        assert f"{missing}" in line and "does not exist" in line, line
    line = _one_error_line(_leo("eval", tmp_path, "--abstractor-path", tmp_path / "c.pt"))
    assert f"{tmp_path / 'c.pt'} does not exist" in line


def test_a_truncated_checkpoint_is_one_line_naming_the_one_before_it(tmp_path, stand_in, capsys):
    from leo_tutorial.cli import main

    run = _run_dir(tmp_path)
    newest = run / "checkpoints" / "step_00000004" / "state.pt"
    _truncate(newest)
    assert main(["eval", str(run), "--episodes", "1"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert line.startswith(f"leo eval: error: corrupt checkpoint {newest} (")
    assert line.endswith(f"the checkpoint before it reads: {run / 'checkpoints' / 'step_00000002'}")
    agent, config = stand_in.load_agent(run / "checkpoints" / "step_00000002")  # the one it names loads
    assert agent.loaded["w"].tolist() == [0.0, 1.0, 2.0] and config.agent == "dqn"


def test_a_corrupted_snapshot_is_refused_by_load_agent_and_by_select_before_any_episode(tmp_path, stand_in,
                                                                                          monkeypatch):
    import leo_tutorial.training.selection as selection
    from leo_tutorial.training.checkpoints import CheckpointError, load_agent, save_snapshot

    run = _run_dir(tmp_path, steps=(4,))
    for step in (2, 4):
        save_snapshot(run, step, _StandIn())
    _flip_a_byte(run / "snapshots" / "step_00000004.pt")
    with pytest.raises(CheckpointError, match=r"corrupt checkpoint .*step_00000004\.pt \(member .* fails its CRC "
                                              r"check\); the checkpoint before it reads: .*step_00000002\.pt"):
        load_agent(run / "snapshots" / "step_00000004.pt")
    monkeypatch.setattr(selection, "play", lambda *a, **k: pytest.fail("played before checking the snapshots"))
    with pytest.raises(CheckpointError, match=r"corrupt checkpoint .*step_00000004\.pt.*move it out of"):
        selection.select_and_test(run, val_episodes=1, test_episodes=1, log=lambda line: None)
    _truncate(run / "snapshots" / "step_00000002.pt")
    with pytest.raises(CheckpointError, match="step_00000002.pt .*no older checkpoint beside it reads"):
        load_agent(run / "snapshots" / "step_00000002.pt", safe=True)


def test_a_snapshot_copied_out_of_its_run_loads_with_the_config_it_carries(tmp_path, stand_in):
    import torch

    from leo_tutorial.training.checkpoints import load_agent, save_snapshot

    run = _run_dir(tmp_path, steps=(4,))
    copy = tmp_path / "elsewhere" / "best.pt"
    copy.parent.mkdir()
    shutil.copy(save_snapshot(run, 4, _StandIn()), copy)
    shutil.rmtree(run)  # nothing of the run is left
    for safe in (False, True):
        agent, config = load_agent(copy, safe=safe)
        assert config == TrainConfig(**TINY, out=str(run)) and agent.loaded["w"].tolist() == [0.0, 1.0, 2.0]
    bare = tmp_path / "elsewhere" / "old.pt"  # a snapshot without its config
    torch.save({"agent": {"w": torch.zeros(1)}, "step": 2}, bare)
    with pytest.raises(FileNotFoundError, match="carries no run config.*copy the run's config.json next to it"):
        load_agent(bare)
    (bare.parent / "config.json").write_text(json.dumps(dataclasses.asdict(TrainConfig(**TINY))))
    assert load_agent(bare)[1].agent == "dqn"


def test_ctrl_c_line_names_the_update_the_checkpoint_and_the_resume_command(tmp_path):
    """The words of the line, from an interrupt raised inside a stand-in of the loop's frame."""
    from leo_tutorial.cli.training import _stopped_line

    run_dir = _run_dir(tmp_path, steps=(4,))

    def loop(run):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as stop:
        loop(type("Run", (), {"step": 7, "run_dir": run_dir})())
    assert _stopped_line(run_dir, stop.value, [{"step": 5}]) == \
        f"stopped at update 7; the last checkpoint is update 4; resume with `leo train --resume {run_dir}`"
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    (fresh / "config.json").write_text("{}")
    assert _stopped_line(fresh, KeyboardInterrupt(), []) == ("stopped before the first update; no checkpoint yet "
                                                            "(resuming starts the run over); resume with "
                                                            f"`leo train --resume {fresh}`")
    assert "nothing was written" in _stopped_line(tmp_path / "never", KeyboardInterrupt(), [])


def test_ctrl_c_in_leo_train_is_one_line_and_exit_130(tmp_path):
    """A real tiny run, interrupted after its first checkpoint (about 15 s on the 2 busy cores: the
    child starts torch, escnn and pybullet)."""
    run_dir = tmp_path / "run"
    flags = [item for k, v in dict(TINY, updates=100_000, eval_every=100_000, checkpoint_every=2, progress=True,
                                   out=run_dir).items() for item in ("--" + k.replace("_", "-"), str(v))]
    process = subprocess.Popen([sys.executable, "-m", "leo_tutorial.cli", "train", *flags], cwd=REPO, text=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.time() + 400
        while not (run_dir / "checkpoints" / "latest.json").exists():
            assert process.poll() is None, process.stderr.read()[-2000:]
            assert time.time() < deadline, "no checkpoint within 400 s"
            time.sleep(0.05)
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130, err[-2000:]
    assert "Traceback" not in err and out == ""
    last = err.strip().splitlines()[-1]
    done = json.loads((run_dir / "checkpoints" / "latest.json").read_text())["step"]
    assert last.startswith("leo train: stopped at update ") and last.endswith(
        f"; the last checkpoint is update {done}; resume with `leo train --resume {run_dir}`"), last
    assert int(last.split("stopped at update ")[1].split(";")[0]) >= done >= 2
