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


def _zip_problem(path: Path) -> str | None:
    """None when ``path`` is a complete zip archive whose members all match their CRC (read
    once), else what is wrong with it, in a few words."""
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (OSError, zipfile.BadZipFile, EOFError, ValueError) as exc:
        return f"{type(exc).__name__}: {exc}"
    return None if bad is None else f"member {bad!r} fails its CRC check"


def _corrupt(path: Path, why: BaseException | str) -> str:
    """``corrupt checkpoint PATH (why)``: the words every reader of a bad checkpoint file uses."""
    text = str(why).splitlines()[0] if str(why) else type(why).__name__
    return f"corrupt checkpoint {path} ({text})"


def verify_file(path: Path) -> None:
    """Raise :class:`CheckpointError` ``corrupt checkpoint PATH (...)`` unless ``path`` (a
    ``state.pt`` or a snapshot) is a complete zip archive whose members match their CRC."""
    problem = _zip_problem(Path(path))
    if problem is not None:
        raise CheckpointError(_corrupt(path, problem))


def verify_checkpoint(folder: Path) -> None:
    """Raise :class:`CheckpointError` naming the file unless every checkpoint file of ``folder``
    is a complete zip archive whose members all match their CRC (reads the files once)."""
    for name in CHECKPOINT_FILES:
        path = Path(folder) / name
        if not path.is_file():
            raise CheckpointError(f"incomplete checkpoint {folder}: {name} is missing")
        verify_file(path)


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
    """Write the agent's weights (``Agent.weights``) to ``snapshots/step_<step>.pt`` atomically,
    with the run's ``config.json`` inside (``config``), so that the file loads wherever it is
    copied to; ``leo eval`` and :func:`load_agent` read it like a checkpoint folder."""
    path = Path(run_dir) / "snapshots" / f"step_{step:08d}.pt"
    config_file = Path(run_dir) / "config.json"
    state = {"agent": agent.weights(), "step": step}
    if config_file.is_file():
        state["config"] = json.loads(config_file.read_text())
    return atomic_write(path, lambda tmp: torch.save(state, tmp))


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
            reason = str(exc) if isinstance(exc, CheckpointError) else _corrupt(folder, exc)
            problems.append(reason)
            fallback = candidates[len(problems)].name if len(problems) < len(candidates) else None
            print(f"leo train: {reason}; " + (f"falling back to {fallback}" if fallback else "no older checkpoint"),
                  file=sys.stderr)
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


WHAT_LOADS = "a run directory, a checkpoints/step_N folder or a snapshots/step_N.pt file"


def _state_file(checkpoint: str | Path) -> tuple[Path, Path | None]:
    """``(the file holding the weights, the run's config.json when given a run directory)`` of
    what :func:`load_agent` was given; FileNotFoundError saying what to give otherwise."""
    path = Path(checkpoint)
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist: give {WHAT_LOADS}")
    if (path / "config.json").is_file():
        folder = latest_checkpoint(path)
        if folder is None:
            raise FileNotFoundError(f"{path} has no checkpoint yet")
        return folder / "state.pt", path / "config.json"
    if path.is_dir() and not (path / "state.pt").is_file():
        raise FileNotFoundError(f"{path} is a folder with neither config.json (a run directory) nor state.pt (a "
                                f"checkpoint folder): give {WHAT_LOADS}")
    return (path / "state.pt" if path.is_dir() else path), None


def _read_state(state_file: Path, safe: bool) -> dict:
    """The dict saved in a checkpoint's ``state.pt`` or a snapshot (``safe``: :func:`load_weights`),
    with its ``agent`` weights. Raises :class:`CheckpointError` ``corrupt checkpoint FILE (...)``
    for a truncated or corrupted file, naming the newest older checkpoint beside it that reads."""
    if not state_file.is_file():
        raise FileNotFoundError(f"{state_file} does not exist: the checkpoint is incomplete")
    problem = _zip_problem(state_file)
    if problem is not None and zipfile.is_zipfile(state_file):  # complete, but a member fails its CRC
        raise CheckpointError(_corrupt(state_file, problem) + _fallback_words(state_file))
    try:
        state = _torch_load(state_file, safe)
    except Exception as exc:  # noqa: BLE001 -- a damaged file (below), or a sound one torch refuses
        if problem is None:
            raise  # a sound archive (e.g. code that safe=True refuses): not a damaged file
        raise CheckpointError(_corrupt(state_file, exc) + _fallback_words(state_file)) from None
    if not isinstance(state, dict) or not isinstance(state.get("agent"), dict):
        raise ValueError(f"{state_file} holds no agent weights (a dict under 'agent')")
    return state


def _torch_load(state_file: Path, safe: bool) -> object:
    """``torch.load`` of a checkpoint file; ``safe``: with ``weights_only=True`` (numpy arrays allowed)."""
    if not safe:
        return torch.load(state_file, weights_only=False)
    allowed = [np.core.multiarray._reconstruct, np.ndarray, np.dtype]
    allowed += [type(np.dtype(t)) for t in (np.uint8, np.uint32, np.int64, np.float32, np.float64, np.bool_)]
    with torch.serialization.safe_globals(allowed):
        return torch.load(state_file, map_location="cpu", weights_only=True)


def _fallback_words(state_file: Path) -> str:
    """``; the checkpoint before it reads: PATH`` naming the newest older checkpoint in the same
    place whose weights file is sound (the ``step_<N>`` folder before a checkpoint's, the
    snapshot before a snapshot), or words saying there is none."""
    if state_file.name == "state.pt":
        here = state_file.parent
        older = sorted((p for p in here.parent.glob("step_*") if p.is_dir() and p.name < here.name), reverse=True)
        found = next((p for p in older if _zip_problem(p / "state.pt") is None), None)
    else:
        older = sorted((p for p in state_file.parent.glob("step_*.pt") if p.name < state_file.name), reverse=True)
        found = next((p for p in older if _zip_problem(p) is None), None)
    return f"; the checkpoint before it reads: {found}" if found else "; no older checkpoint beside it reads"


def load_weights(state_file: str | Path, safe: bool = False) -> dict:
    """The ``agent`` weights of a checkpoint's ``state.pt`` (or a snapshot file).

    ``safe=True`` reads the file without unpickling code (``torch.load(weights_only=True)``,
    numpy arrays allowed): for files from someone else, such as a student's hand-in. A
    truncated or corrupted file raises :class:`CheckpointError` (``corrupt checkpoint FILE``)."""
    return _read_state(Path(state_file), safe)["agent"]


def _config_of(state: dict, state_file: Path, run_config: Path | None) -> TrainConfig:
    """The run config for the weights ``state`` read from ``state_file``, the first there is of:
    ``run_config``; the config.json of the run the file lies in (``RUN/checkpoints/step_N/``,
    ``RUN/snapshots/``); the config the file carries (checkpoints and snapshots save it); a
    config.json copied next to the file. FileNotFoundError saying what is needed otherwise."""
    from leo_tutorial.training.config import LEGACY_DEFAULTS, TrainConfig

    if run_config is not None:
        return load_config(run_config.parent)
    folder = state_file.parent if state_file.name == "state.pt" else state_file
    if folder.parent.name in ("checkpoints", "snapshots") and (folder.parent.parent / "config.json").is_file():
        return load_config(folder.parent.parent)
    if isinstance(state.get("config"), dict):
        return TrainConfig(**{**LEGACY_DEFAULTS, **state["config"]})
    if (state_file.parent / "config.json").is_file():
        return load_config(state_file.parent)
    raise FileNotFoundError(f"{state_file} carries no run config, and no config.json lies where its run's would "
                            "be: copy the run's config.json next to it, or load it from inside its run folder "
                            "(RUN/snapshots/step_N.pt, RUN/checkpoints/step_N)")


def load_agent(checkpoint: str | Path, abstractor_path: str | None = None,
               safe: bool = False) -> tuple[Agent, TrainConfig]:
    """``(agent, config)`` from a run directory (its latest checkpoint), a ``checkpoints/step_N``
    folder or a ``snapshots/step_N.pt`` file, wherever it lies: a folder or snapshot copied out
    of its run is read with the config it carries (or a ``config.json`` beside it).

    ``abstractor_path`` (default None: the run's own) replaces the run's abstractor checkpoint
    (one path, or several comma-separated for a committee) for acting and evaluating: the same
    trained Q-networks, goals from another C(s). ``config.abstractor_path`` then names it.
    ``safe``: read the weights without unpickling code (:func:`load_weights`). The weights are
    read before the agent is built, so a missing, truncated or corrupted file is reported at once:
    FileNotFoundError, or :class:`CheckpointError` ``corrupt checkpoint FILE``."""
    state_file, run_config = _state_file(checkpoint)
    state = _read_state(state_file, safe)
    config = _config_of(state, state_file, run_config)
    if abstractor_path is not None:
        if config.agent not in ("leo-dqn", "leo-sdqfd", "hdqn", "hsdqfd") or config.abstractor == "true":
            raise ValueError(f"abstractor_path={abstractor_path!r}: the run {checkpoint} is a {config.agent} agent "
                             f"with abstractor={config.abstractor!r}, which uses no learned abstractor checkpoint")
        config = dataclasses.replace(config, abstractor_path=abstractor_path)
    agent = agent_from_config(config)
    agent.load_state_dict(state["agent"])
    return agent, config
