"""Checkpoints of a run, written so that a kill at any moment loses at most the work since the
last one: ``checkpoints/step_<N>/{state.pt, replay.npz}`` and ``checkpoints/latest.json``;
weight-only snapshots; the RNG states a resume restores; the lock that keeps two processes off
one run; and :func:`load_agent`, a trained agent back from any of them.

Checkpoints are written to a temporary folder, moved into place with ``os.replace``, read back
(both zip archives' CRCs checked) and only then named in ``latest.json`` (itself replaced
atomically); the last two are kept, so a checkpoint that cannot be read on resume (a truncated
or corrupted file) is reported in one line and the run resumes from the one before it.
"""
from __future__ import annotations

import dataclasses
import json
import os
import random
import shutil
import sys
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from leo_tutorial.atomic import atomic_write, atomic_write_text
from leo_tutorial.training.config import agent_from_config, load_config

if TYPE_CHECKING:
    from leo_tutorial.agent import Agent, ReplayBuffer
    from leo_tutorial.training.config import TrainConfig

CHECKPOINT_FILES = ("state.pt", "replay.npz")  # both zip archives (torch.save, np.savez)
KEEP_CHECKPOINTS = 2  # the newest and the one before it, the fallback when the newest cannot be read


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read (missing, truncated, corrupted)."""


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The folder named by ``checkpoints/latest.json``, or None before the first checkpoint."""
    pointer = Path(run_dir) / "checkpoints" / "latest.json"
    if not pointer.exists():
        return None
    return Path(run_dir) / "checkpoints" / json.loads(pointer.read_text())["name"]


def checkpoint_candidates(run_dir: str | Path) -> list[Path]:
    """The run's checkpoint folders, best first: the one ``latest.json`` names, then the other
    ``step_<N>`` folders, newest first (a run of the older one-checkpoint layout has just one)."""
    folder = Path(run_dir) / "checkpoints"
    latest = latest_checkpoint(run_dir)
    others = sorted((p for p in folder.glob("step_*") if p.is_dir() and p != latest), reverse=True) \
        if folder.is_dir() else []
    return ([latest] if latest is not None else []) + others


def verify_checkpoint(folder: Path) -> None:
    """Raise :class:`CheckpointError` naming the file unless every checkpoint file of ``folder``
    is a complete zip archive whose members all match their CRC (reads the files once)."""
    for name in CHECKPOINT_FILES:
        path = Path(folder) / name
        try:
            with zipfile.ZipFile(path) as archive:
                bad = archive.testzip()
        except (OSError, zipfile.BadZipFile, EOFError, ValueError) as exc:
            raise CheckpointError(f"{path}: {type(exc).__name__}: {exc}") from None
        if bad is not None:
            raise CheckpointError(f"{path}: member {bad!r} fails its CRC check")


def save_checkpoint(run_dir: Path, step: int, state: dict, buffer: ReplayBuffer) -> Path:
    """Write ``checkpoints/step_<step>/`` atomically, verify it, point ``latest.json`` at it,
    then drop all but it and the checkpoint before it (``KEEP_CHECKPOINTS``)."""
    folder = run_dir / "checkpoints"
    folder.mkdir(exist_ok=True)
    name = f"step_{step:08d}"
    previous = latest_checkpoint(run_dir)
    tmp = folder / f".tmp_{name}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    torch.save(state, tmp / "state.pt")
    buffer.save(tmp / "replay.npz")
    for path in tmp.iterdir():  # on disk before it is named anywhere
        with open(path, "rb") as f:
            os.fsync(f.fileno())
    final = folder / name
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    verify_checkpoint(final)  # raises (and keeps latest.json on the previous one) if it cannot be read
    atomic_write_text(folder / "latest.json", json.dumps({"name": name, "step": step}))
    keep = {name} | ({previous.name} if previous is not None and previous.name != name else set())
    for old in folder.iterdir():
        if old.is_dir() and old.name.startswith(("step_", ".tmp_")) and old.name not in keep:
            shutil.rmtree(old, ignore_errors=True)
    return final


def save_snapshot(run_dir: Path, step: int, agent: Agent) -> Path:
    """Write the agent's weights (``Agent.weights``) to ``snapshots/step_<step>.pt`` atomically;
    ``leo eval`` and :func:`load_agent` read it like a checkpoint folder."""
    path = Path(run_dir) / "snapshots" / f"step_{step:08d}.pt"
    return atomic_write(path, lambda tmp: torch.save({"agent": agent.weights(), "step": step}, tmp))


def load_checkpoint(run_dir: str | Path) -> tuple[Path, dict, "object"] | None:
    """``(folder, state, replay buffer)`` of the newest readable checkpoint of ``run_dir``, or
    None when it has none. An unreadable one is reported in one line on stderr and the one before
    it is tried; once one loads, the unreadable ones are renamed ``unreadable_step_<N>`` (kept
    for a look, never loaded again). Raises :class:`CheckpointError` (and renames nothing) when
    there are checkpoints but none can be read."""
    from leo_tutorial.agent import ReplayBuffer

    candidates = checkpoint_candidates(run_dir)
    problems = []
    for folder in candidates:
        try:
            verify_checkpoint(folder)
            state = torch.load(folder / "state.pt", weights_only=False)
            buffer = ReplayBuffer.load(folder / "replay.npz")
        except Exception as exc:  # noqa: BLE001 -- any failure to read it means: try the one before
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            problems.append(reason)
            fallback = candidates[len(problems)].name if len(problems) < len(candidates) else None
            print(f"leo train: unreadable checkpoint: {reason}; "
                  + (f"falling back to {fallback}" if fallback else "no older checkpoint"), file=sys.stderr)
            continue
        if problems:  # set the bad ones aside; latest.json names what was loaded (the next save keeps it)
            for bad in candidates[:len(problems)]:
                shutil.rmtree(bad.with_name("unreadable_" + bad.name), ignore_errors=True)
                os.replace(bad, bad.with_name("unreadable_" + bad.name))
            atomic_write_text(folder.parent / "latest.json", json.dumps({"name": folder.name, "step": state["step"]}))
        return folder, state, buffer
    if problems:
        raise CheckpointError(f"{run_dir}: no readable checkpoint ({'; '.join(problems)}); delete "
                              f"{Path(run_dir) / 'checkpoints'} to start the run over")
    return None


def updates_done(run_dir: str | Path) -> int:
    """Updates a run has behind it for good: the step of its latest checkpoint (0 if none)."""
    pointer = Path(run_dir) / "checkpoints" / "latest.json"
    return int(json.loads(pointer.read_text())["step"]) if pointer.exists() else 0


def rng_states(rng: np.random.Generator) -> dict:
    """The RNG states a checkpoint keeps: python, numpy, torch and the run's exploration generator."""
    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
            "explore": rng.bit_generator.state}


def set_rng_states(states: dict, rng: np.random.Generator) -> None:
    """Restore what :func:`rng_states` returned (``rng``: the run's exploration generator)."""
    random.setstate(states["python"])
    np.random.set_state(states["numpy"])
    torch.set_rng_state(states["torch"])
    rng.bit_generator.state = states["explore"]


class RunBusyError(ValueError):
    """The run directory is being trained by another live process."""


class RunLock:
    """An exclusive ``fcntl.flock`` on ``<run_dir>/.lock`` for as long as a process trains the
    run, so that two processes (a second ``--resume``, a sweep started twice) never write one run.
    The kernel drops it when the process dies, even by SIGKILL, so a killed run can be resumed."""

    def __init__(self, run_dir: Path):
        self.path = Path(run_dir) / ".lock"

    def __enter__(self):
        import fcntl

        self.file = open(self.path, "a+")
        try:
            fcntl.flock(self.file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.file.seek(0)
            owner = self.file.read().strip() or "another process"
            self.file.close()
            raise RunBusyError(f"{self.path.parent} is being trained by {owner}; wait for it to end "
                               "(or stop it) and resume then") from None
        self.file.seek(0), self.file.truncate()
        self.file.write(f"pid {os.getpid()} on {os.uname().nodename}\n"), self.file.flush()
        return self

    def __exit__(self, *exc):
        self.file.close()  # releases the lock



def _run_and_folder(checkpoint) -> tuple[Path, Path]:
    """``(run directory, checkpoint folder or snapshot file)`` of what :func:`load_agent` was given."""
    path = Path(checkpoint)
    if (path / "config.json").exists():
        folder = latest_checkpoint(path)
        if folder is None:
            raise FileNotFoundError(f"{path} has no checkpoint yet")
        return path, folder
    if (path / "state.pt").exists() or (path.is_file() and path.parent.name == "snapshots"):
        return path.parent.parent, path
    raise FileNotFoundError(f"{path} is neither a run directory, a checkpoints/step_N folder nor a "
                            "snapshots/step_N.pt file")


def load_weights(state_file: str | Path, safe: bool = False) -> dict:
    """The ``agent`` weights of a checkpoint's ``state.pt`` (or a snapshot file).

    ``safe=True`` reads the file without unpickling code (``torch.load(weights_only=True)``,
    numpy arrays allowed): for files from someone else, such as a student's hand-in."""
    if not safe:
        return torch.load(state_file, weights_only=False)["agent"]
    allowed = [np.core.multiarray._reconstruct, np.ndarray, np.dtype]
    allowed += [type(np.dtype(t)) for t in (np.uint8, np.uint32, np.int64, np.float32, np.float64, np.bool_)]
    with torch.serialization.safe_globals(allowed):
        state = torch.load(state_file, map_location="cpu", weights_only=True)
    if not isinstance(state, dict) or not isinstance(state.get("agent"), dict):
        raise ValueError("the checkpoint holds no agent weights (a dict under 'agent')")
    return state["agent"]


def load_agent(checkpoint: str | Path, abstractor_path: str | None = None,
               safe: bool = False) -> tuple[Agent, TrainConfig]:
    """``(agent, config)`` from a run directory (its latest checkpoint), a ``checkpoints/step_N``
    folder or a ``snapshots/step_N.pt`` file.

    ``abstractor_path`` (default None: the run's own) replaces the run's abstractor checkpoint
    (one path, or several comma-separated for a committee) for acting and evaluating: the same
    trained Q-networks, goals from another C(s). ``config.abstractor_path`` then names it.
    ``safe``: read the weights without unpickling code (:func:`load_weights`)."""
    run_dir, folder = _run_and_folder(checkpoint)
    config = load_config(run_dir)
    if abstractor_path is not None:
        if config.agent not in ("leo-dqn", "leo-sdqfd", "hdqn", "hsdqfd") or config.abstractor == "true":
            raise ValueError(f"abstractor_path={abstractor_path!r}: the run {run_dir} is a {config.agent} agent "
                             f"with abstractor={config.abstractor!r}, which uses no learned abstractor checkpoint")
        config = dataclasses.replace(config, abstractor_path=abstractor_path)
    agent = agent_from_config(config)
    agent.load_state_dict(load_weights(folder if folder.is_file() else folder / "state.pt", safe=safe))
    return agent, config
