"""Train one agent on one task: the whole loop in one file, CleanRL-style.

    leo train --task HB1 --agent leo-sdqfd --demos 5 --seed 0 --preset cpu --updates 2000 --out runs/hb1
    leo train --resume runs/hb1          # after a crash / kill -9: continues where the checkpoint is
    leo train --resume runs/hb1 --updates 4000   # the same run, trained on to 4000 updates in all

The loop (one *update* = one step as the paper counts training steps):

1. every env of ``n_envs`` (stepped in lockstep) gets an epsilon-greedy action for its goal;
2. each env steps; the learner's reward is the env reward (DQN / SDQfD) or the goal reward
   (LEO, h-DQN); the transitions go into the replay buffer; LEO resets an env whose goal
   was missed, every agent resets an env whose episode ended;
3. one gradient update on a batch that is half expert, half online;
4. every ``target_update`` updates: hard target update; every ``eval_every``: greedy
   evaluation on separate seeds and one log row; every ``checkpoint_every``: a checkpoint.

Run directory: ``config.json``, ``log.csv`` + ``log.jsonl`` (one row per evaluation: step,
env_steps, eval_success, eval_mean_steps, train_return, loss, goal_success_<g>, wall_time),
``checkpoints/step_<N>/{state.pt, replay.npz}`` and ``checkpoints/latest.json``.

Checkpoints are written to a temporary folder, moved into place with ``os.replace``, read back
(both zip archives' CRCs checked) and only then named in ``latest.json`` (itself replaced
atomically); the last two are kept, so a kill at any moment leaves the previous checkpoint
intact, and a checkpoint that cannot be read on resume (a truncated or corrupted file) is
reported in one line and the run resumes from the one before it. A checkpoint holds the networks, optimiser, replay buffer, the RNG
states of python / numpy / torch / the exploration generator, the step counters, the log's byte
offsets and, per env, the seed of its running episode plus the actions taken so far: resuming
replays them (same seed, same physics) and continues exactly there. Log rows written after the
checkpoint are cut off on resume, so the log has no duplicate and no missing step.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import random
import shutil
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from leo_tutorial.atomic import atomic_write_text
from leo_tutorial.envpool import EnvPool


FP32_WORDS = ("fp32", "none")  #: values of ``TrainConfig.autocast`` that mean no autocast (fp32)


@dataclasses.dataclass
class TrainConfig:
    """Every hyperparameter of a run (defaults: the paper's, at the ``cpu`` network preset)."""

    task: str = "HB1"
    agent: str = "leo-sdqfd"  # dqn | sdqfd | leo-dqn | leo-sdqfd | hdqn | hsdqfd
    demos: int | None = None  # expert episodes; None = paper (LEO 5/15/25, baselines 100)
    abstractor: str = "true"  # invariant | cnn | true (perfect classifier)
    abstractor_path: str | None = None  # checkpoint for invariant / cnn
    outlier_detector: str | None = None  # detector file (outliers.py) for the learned abstractor, or None
    hdqn_reward: str = "modified"  # original | modified (h-DQN top-level reward)
    pretrain_updates: int = 1000  # h-DQN: updates of the bottom on random goals first
    seed: int = 0
    preset: str = "cpu-film"  # network preset (networks.DEFAULT_PRESET: sizes, lr, gamma 0.95, batch 16)
    heightmap_size: int | None = None  # overrides of the preset's image sizes (pixels)
    patch_size: int | None = None
    in_hand_size: int | None = None
    equivariant: bool = True
    autocast: str | None = dataclasses.field(  # "bfloat16" | "fp32" (or "none"); None = the preset's
        default=None, metadata={"flag_type": str})  # on the CLI "none" means fp32, not "the preset's"
    threads: int | None = None  # torch threads; None = the preset's (cpu: 2). Use 1 per run when
    #                             several runs share the cores: oversubscribed threads spin and crawl
    updates: int = 10_000  # training steps as the paper counts them (one per vector step)
    n_envs: int = 5
    max_steps: int | None = None  # actions per episode; None = the task's (10 or 20)
    target_update: int = 100
    eval_every: int = 500
    eval_episodes: int = 100
    eval_seed: int = 1_000_000  # eval episode i uses env seed eval_seed + i
    epsilon_start: float = 0.5  # exploration: linear from start to end ...
    epsilon_end: float = 0.0
    epsilon_decay_updates: int | None = None  # ... over this many updates (None: half the run)
    lr_end: float | None = None  # Adam's lr falls linearly from the preset's lr to this ...
    lr_decay_start: int | None = None  # ... from this update to the last one (None: half the run).
    #                                    None = constant lr, the paper's and the authors' (1e-4 there)
    buffer_size: int = 100_000
    checkpoint_every: int = 500
    snapshot_every: int | None = None  # also keep the agent's weights (no replay, no optimiser; about
    #                                    a quarter of state.pt) every N updates in snapshots/step_<N>.pt,
    #                                    never deleted: for evaluating several points of a run later
    async_envs: bool = False  # step the envs in a worker process while the update runs (envpool.py);
    #                           the update then learns from transitions up to the previous step
    out: str = "runs/run"
    progress: bool = True

    def validate(self) -> None:
        from leo_tutorial.agent import AGENT_NAMES, HDQN_REWARDS
        from leo_tutorial.agent.goals import ABSTRACTOR_KINDS
        from leo_tutorial.env import TASK_NAMES

        if self.task.upper() not in TASK_NAMES:
            raise ValueError(f"task={self.task!r}: choose one of {list(TASK_NAMES)}")
        if self.agent not in AGENT_NAMES:
            raise ValueError(f"unknown agent {self.agent!r}; choose one of {list(AGENT_NAMES)}")
        if self.abstractor not in ABSTRACTOR_KINDS:
            raise ValueError(f"abstractor={self.abstractor!r}: choose one of {list(ABSTRACTOR_KINDS)}")
        if self.hdqn_reward not in HDQN_REWARDS:
            raise ValueError(f"hdqn_reward={self.hdqn_reward!r}: choose one of {list(HDQN_REWARDS)}")
        for name in ("updates", "n_envs", "target_update", "eval_every", "eval_episodes", "buffer_size",
                     "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}={value!r} must be a positive int")
        if self.lr_end is not None and (isinstance(self.lr_end, bool) or not isinstance(self.lr_end, (int, float))
                                        or not self.lr_end > 0):
            raise ValueError(f"lr_end={self.lr_end!r} must be a positive float (Adam's final learning rate), "
                             "or None for a constant one")
        if self.lr_decay_start is not None and (isinstance(self.lr_decay_start, bool)
                                                or not isinstance(self.lr_decay_start, int)
                                                or not 0 <= self.lr_decay_start < self.updates):
            raise ValueError(f"lr_decay_start={self.lr_decay_start!r} must be an int in [0, updates={self.updates})"
                             " (the update where the lr starts to fall), or None for half the run")
        if self.snapshot_every is not None and (isinstance(self.snapshot_every, bool)
                                                or not isinstance(self.snapshot_every, int) or self.snapshot_every < 1):
            raise ValueError(f"snapshot_every={self.snapshot_every!r} must be a positive int (updates), or None")
        if not 0.0 <= self.epsilon_end <= self.epsilon_start <= 1.0:
            raise ValueError(f"need 0 <= epsilon_end ({self.epsilon_end}) <= epsilon_start "
                             f"({self.epsilon_start}) <= 1")

    def network_preset(self):
        """The network preset with this config's image-size overrides applied."""
        from leo_tutorial.networks import get_preset

        preset = get_preset(self.preset)
        overrides = {k: getattr(self, k) for k in ("heightmap_size", "patch_size", "in_hand_size")
                     if getattr(self, k) is not None}
        if self.threads is not None:
            overrides["torch_threads"] = self.threads
        if self.autocast is not None:
            if self.autocast not in ("bfloat16", *FP32_WORDS):
                raise ValueError(f"autocast={self.autocast!r}: use 'bfloat16', or 'fp32' (also 'none': no "
                                 "autocast), or leave it None for the preset's")
            overrides["autocast_dtype"] = None if self.autocast in FP32_WORDS else self.autocast
        return dataclasses.replace(preset, **overrides) if overrides else preset

    def learning_rate(self, step: int) -> float:
        """Adam's lr for update ``step``: the preset's lr, constant without ``lr_end``; with it,
        constant until ``lr_decay_start`` (default: half the run), then linear to ``lr_end`` at
        the last update. A course choice against the late wobble of HB4's success with our
        lr 1e-3 (the authors keep 1e-4 constant, for networks ~250x larger)."""
        lr = self.network_preset().lr
        if self.lr_end is None:
            return lr
        start = self.updates // 2 if self.lr_decay_start is None else self.lr_decay_start
        fraction = min(max(step - start, 0) / max(self.updates - start, 1), 1.0)
        return lr + fraction * (self.lr_end - lr)

    def epsilon(self, step: int, start_at: int = 0) -> float:
        """Exploration rate at update ``step``: linear decay beginning at ``start_at``."""
        decay = self.epsilon_decay_updates or max(self.updates // 2, 1)
        fraction = min(max(step - start_at, 0) / decay, 1.0)
        return self.epsilon_start + fraction * (self.epsilon_end - self.epsilon_start)


DEMO_SEED_OFFSET = 777  # expert episodes use planner seed = seed + this (never an env seed)


# EnvSlot and episode_seed live in leo_tutorial.envpool (its worker builds them); the old names stay here
from leo_tutorial.envpool import EnvSlot, episode_seed  # noqa: E402,F401


class RunLog:
    """log.csv + log.jsonl, one row per evaluation; ``offsets()`` / ``truncate()`` give a
    resume the exact position of the last checkpointed row."""

    def __init__(self, run_dir: Path, columns: list[str]):
        self.csv_path, self.jsonl_path = run_dir / "log.csv", run_dir / "log.jsonl"
        self.columns = columns
        if not self.csv_path.exists():
            with open(self.csv_path, "w", newline="") as f:
                csv.writer(f).writerow(columns)
            self.jsonl_path.write_text("")
        else:  # a run started by an older version keeps its header; new fields go to log.jsonl only
            with open(self.csv_path, newline="") as f:
                self.columns = next(csv.reader(f), columns)

    def write(self, row: dict) -> None:
        with open(self.csv_path, "a", newline="") as f:
            csv.writer(f).writerow(["" if row.get(c) is None else row.get(c) for c in self.columns])
        with open(self.jsonl_path, "a") as f:
            f.write(json.dumps(row) + "\n")

    def offsets(self) -> dict:
        return {"csv": self.csv_path.stat().st_size, "jsonl": self.jsonl_path.stat().st_size}

    def truncate(self, offsets: dict) -> None:
        for path, key in ((self.csv_path, "csv"), (self.jsonl_path, "jsonl")):
            with open(path, "r+b") as f:
                f.truncate(offsets[key])


def read_log(run_dir) -> list[dict]:
    """The rows of a run's log.jsonl."""
    path = Path(run_dir) / "log.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


# --------------------------------------------------------------------------- checkpoints
CHECKPOINT_FILES = ("state.pt", "replay.npz")  # both zip archives (torch.save, np.savez)
KEEP_CHECKPOINTS = 2  # the newest and the one before it, the fallback when the newest cannot be read


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read (missing, truncated, corrupted)."""


def latest_checkpoint(run_dir) -> Path | None:
    """The folder named by ``checkpoints/latest.json``, or None before the first checkpoint."""
    pointer = Path(run_dir) / "checkpoints" / "latest.json"
    if not pointer.exists():
        return None
    return Path(run_dir) / "checkpoints" / json.loads(pointer.read_text())["name"]


def checkpoint_candidates(run_dir) -> list[Path]:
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


def save_checkpoint(run_dir: Path, step: int, state: dict, buffer) -> Path:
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


def save_snapshot(run_dir: Path, step: int, agent) -> Path:
    """Write the agent's weights (``Agent.weights``) to ``snapshots/step_<step>.pt`` atomically;
    ``leo eval`` and :func:`load_agent` read it like a checkpoint folder."""
    from leo_tutorial.atomic import atomic_write

    path = Path(run_dir) / "snapshots" / f"step_{step:08d}.pt"
    return atomic_write(path, lambda tmp: torch.save({"agent": agent.weights(), "step": step}, tmp))


def load_checkpoint(run_dir) -> tuple[Path, dict, "object"] | None:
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


def load_config(run_dir) -> TrainConfig:
    data = json.loads((Path(run_dir) / "config.json").read_text())
    return TrainConfig(**data)


def _rng_states(rng: np.random.Generator) -> dict:
    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
            "explore": rng.bit_generator.state}


def _set_rng_states(states: dict, rng: np.random.Generator) -> None:
    random.setstate(states["python"])
    np.random.set_state(states["numpy"])
    torch.set_rng_state(states["torch"])
    rng.bit_generator.state = states["explore"]


# --------------------------------------------------------------------------- the loop
class RunBusyError(ValueError):
    """The run directory is being trained by another live process."""


class _RunLock:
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


def train(config: TrainConfig, report=None, leo_step_fn=None, top_reward_fn=None, top_update_fn=None) -> Path:
    """Start a fresh run in ``config.out`` (refuses a folder that already has a run:
    ``resume`` it instead). Returns the run directory. ``report``, if given, is called with
    every log row (a dict, plus ``updates``: the planned total) right after it is written.
    ``leo_step_fn``: LEO agents only, a replacement for ``agent.goals.leo_step`` (a student's,
    notebook 07) used for every env step and expert transition (``Agent.learning_step``); it is
    not saved, so a resumed run uses the library's. ``top_reward_fn`` / ``top_update_fn``: h-DQN
    and h-SDQfD only, the top level's reward and Q-learning step (a student's, notebook 08;
    :class:`~leo_tutorial.agent.TabularTopLevel`'s ``reward_fn`` / ``update_fn``), not saved either."""
    config.validate()
    run_dir = Path(config.out)
    if (run_dir / "config.json").exists():
        raise ValueError(f"{run_dir} already holds a run: resume it with `leo train --resume {run_dir}` "
                         "or choose another --out")
    run_dir.mkdir(parents=True, exist_ok=True)
    with _RunLock(run_dir):
        atomic_write_text(run_dir / "config.json", json.dumps(dataclasses.asdict(config), indent=2))
        return _run(config, run_dir, None, report, leo_step_fn, (top_reward_fn, top_update_fn))


def updates_done(run_dir) -> int:
    """Updates a run has behind it for good: the step of its latest checkpoint (0 if none)."""
    pointer = Path(run_dir) / "checkpoints" / "latest.json"
    return int(json.loads(pointer.read_text())["step"]) if pointer.exists() else 0


def is_finished(run_dir) -> bool:
    """True when the run's latest checkpoint is at its planned ``updates`` (it ends with one)."""
    run_dir = Path(run_dir)
    return (run_dir / "config.json").exists() and updates_done(run_dir) >= load_config(run_dir).updates


def extend(run_dir, updates: int) -> TrainConfig:
    """Set the run's planned total to ``updates`` in its ``config.json`` (atomically) and return
    the new config; ``resume`` then trains it there. The exploration schedule stays the one the
    run was trained with: when ``epsilon_decay_updates`` was None (half the run), it is fixed at
    half the *old* total, so the updates already done keep their meaning. Refuses a total below
    the updates already done."""
    run_dir = Path(run_dir)
    if isinstance(updates, bool) or not isinstance(updates, int) or updates < 1:
        raise ValueError(f"updates={updates!r} must be a positive int (the new total number of updates)")
    config = load_config(run_dir)
    done = updates_done(run_dir)
    if updates < done:
        raise ValueError(f"updates={updates}: {run_dir} has done {done} updates already; give a total >= {done}")
    if updates == config.updates:
        return config
    decay = config.epsilon_decay_updates or max(config.updates // 2, 1)
    config = dataclasses.replace(config, updates=updates, epsilon_decay_updates=decay)
    if config.lr_end is not None and config.lr_decay_start is None:  # the lr falls from where it did
        config = dataclasses.replace(config, lr_decay_start=load_config(run_dir).updates // 2)
    atomic_write_text(run_dir / "config.json", json.dumps(dataclasses.asdict(config), indent=2))
    return config


def resume(run_dir, updates: int | None = None, report=None, threads: int | None = None) -> Path:
    """Continue the run in ``run_dir`` from its newest readable checkpoint (from scratch if it
    has none) to its planned ``updates``; with ``updates``, first :func:`extend` the run to that
    total (a finished run trains on). ``report`` as in :func:`train`.

    ``threads``: torch CPU threads for this process only (config.json keeps the run's own
    value): 2 threads on an otherwise idle 2-core machine are about 2x faster than 1. The
    updates are the same computation; only float summation order inside torch may differ, so
    a resumed run is not bit-identical to one that kept its thread count."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").exists():
        raise FileNotFoundError(f"{run_dir}/config.json not found: not a run directory")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ValueError(f"threads={threads!r}: use a positive int (torch CPU threads), e.g. 1 or 2")
    with _RunLock(run_dir):
        config = extend(run_dir, updates) if updates is not None else load_config(run_dir)
        if threads is not None:
            config = dataclasses.replace(config, threads=threads)
        loaded = load_checkpoint(run_dir)
        if loaded is None:  # killed before the first checkpoint: start over, same seed
            for name in ("log.csv", "log.jsonl"):
                (run_dir / name).unlink(missing_ok=True)
        return _run(config, run_dir, loaded, report)


def _run(config: TrainConfig, run_dir: Path, loaded, report=None, leo_step_fn=None, top_fns=(None, None)) -> Path:
    from leo_tutorial import planner
    from leo_tutorial.agent import ReplayBuffer, make_agent
    from leo_tutorial.evaluate import evaluate, make_envs

    random.seed(config.seed)
    np.random.seed(config.seed)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)  # exploration and replay sampling
    preset = config.network_preset()
    preset.apply_threads()
    agent = make_agent(config.agent, config.task, preset, config.demos, config.abstractor,
                       config.abstractor_path, config.hdqn_reward, config.equivariant,
                       outlier_detector=config.outlier_detector)
    if any(fn is not None for fn in top_fns):
        if agent.top is None:
            raise ValueError(f"top_reward_fn / top_update_fn replace the top level of h-DQN / h-SDQfD; agent "
                             f"{config.agent!r} has none (use hdqn or hsdqfd, or leave them None)")
        agent.top.reward_fn, agent.top.update_fn = top_fns
    buffer = ReplayBuffer(preset.heightmap_size, preset.in_hand_size, config.buffer_size)
    pool = EnvPool(config.task, config.n_envs, {"heightmap_size": preset.heightmap_size,
                                                "in_hand_size": preset.in_hand_size,
                                                "n_rotations": preset.n_rotations, "max_steps": config.max_steps},
                   config.seed, in_worker=config.async_envs)
    eval_envs = make_envs(config.task, min(config.n_envs, config.eval_episodes), preset, config.max_steps)
    n_goals = agent.n_classes - 1
    log = RunLog(run_dir, ["step", "env_steps", "eval_success", "eval_mean_steps", "train_return", "train_episodes",
                           "loss"] + [f"goal_success_{g}" for g in range(n_goals)]
                 + ["abstractor_agreement", "wall_time"])

    if loaded is None:
        step, env_steps, wall_time = 0, 0, 0.0
        if agent.demos > 0:
            episodes = planner.generate(config.task, agent.demos, seed=config.seed + DEMO_SEED_OFFSET,
                                        progress=False, heightmap_size=preset.heightmap_size,
                                        in_hand_size=preset.in_hand_size)
            buffer.add_expert(agent.expert_transitions(episodes, leo_step_fn=leo_step_fn))
        observations = [(o, i) for o, i, _ in pool.reset(range(config.n_envs))]
        returns, losses = [], []  # since the last log row
    else:
        _, state, buffer = loaded
        agent.load_state_dict(state["agent"])
        step, env_steps, wall_time = state["step"], state["env_steps"], state["wall_time"]
        returns, losses = state["returns"], state["losses"]
        observations = pool.restore(state["slots"])
        _set_rng_states(state["rng"], rng)
        log.truncate(state["log_offsets"])
    obs = [o for o, _ in observations]
    infos = [i for _, i in observations]

    def stack(key):
        return np.stack([o[key] for o in obs])

    abstract = agent.abstract_state(stack("heightmap"), stack("in_hand"), infos)
    last_eval = {}

    def evaluate_and_log():
        nonlocal last_eval
        result = evaluate(agent, config.task, config.eval_episodes, config.eval_seed, envs=eval_envs)
        row = {"step": step, "env_steps": env_steps, "eval_success": result["success_rate"],
               "eval_mean_steps": result["mean_steps"],
               "train_return": float(np.mean(returns)) if returns else None, "train_episodes": len(returns),
               "loss": float(np.mean(losses)) if losses else None,
               **{f"goal_success_{g}": v for g, v in result["goal_success"].items()},
               "abstractor_agreement": result["abstractor_agreement"],
               "wall_time": round(wall_time + time.perf_counter() - started, 2)}
        log.write(row)
        returns.clear(), losses.clear()
        last_eval = row
        if report is not None:
            report(dict(row, updates=config.updates))

    started = time.perf_counter()
    if step == 0 and loaded is None:
        evaluate_and_log()  # the curve starts at the untrained agent
    bar = tqdm(total=config.updates, initial=step, desc=f"{config.agent} {config.task}", disable=not config.progress)
    while step < config.updates:
        pretraining = agent.family == "hier" and step < config.pretrain_updates
        epsilon = config.epsilon(step)
        top_epsilon = config.epsilon(step, start_at=config.pretrain_updates)
        # 1. goals and epsilon-greedy actions for all envs at once
        agent.learner.set_learning_rate(config.learning_rate(step))
        goals = agent.choose_goals(abstract, top_epsilon, rng, random_goals=pretraining)
        actions = agent.act(stack("heightmap"), stack("in_hand"), stack("holding"), abstract, goals, epsilon, rng)
        # 2. step every env (in the worker process with async_envs, while 3. runs here); learning
        #    rewards; resets
        pool.step_async(actions)
        if config.async_envs:  # 3. (async) the update overlaps the env step: its batch lacks this step's
            losses.append(agent.update(buffer.sample(preset.batch_size, rng))["loss"])
        results = pool.step_wait()
        env_steps += config.n_envs
        next_obs = [r[0] for r in results]
        next_infos = [r[4] for r in results]
        next_abstract = agent.abstract_state(np.stack([o["heightmap"] for o in next_obs]),
                                             np.stack([o["in_hand"] for o in next_obs]), next_infos)
        batch = {k: [] for k in ("heightmap", "in_hand", "holding", "action", "reward", "next_heightmap",
                                 "next_in_hand", "next_holding", "done", "abstract_state", "next_abstract_state",
                                 "goal")}
        to_reset = []
        for k in range(config.n_envs):
            _, env_reward, terminated, truncated, _ = results[k]
            # goal reward, done, reset and the transition's labels (LEO: agent.goals.leo_step or leo_step_fn)
            learned = agent.learning_step(abstract[k], goals[k], next_abstract[k], env_reward, terminated, truncated,
                                          leo_step_fn)
            episode_over = terminated or truncated
            if agent.top is not None and not pretraining:
                agent.top.learn(abstract[k], goals[k], env_reward, learned["achieved"], next_abstract[k],
                                episode_over)
            for key, value in (("heightmap", obs[k]["heightmap"]), ("in_hand", obs[k]["in_hand"]),
                               ("holding", obs[k]["holding"]), ("action", actions[k]),
                               ("next_heightmap", next_obs[k]["heightmap"]),
                               ("next_in_hand", next_obs[k]["in_hand"]), ("next_holding", next_obs[k]["holding"])):
                batch[key].append(value)
            for key in ("reward", "done", "abstract_state", "next_abstract_state", "goal"):
                batch[key].append(learned[key])
            if learned["reset"]:
                to_reset.append(k)
        if to_reset:
            for k, (o, i, finished_return) in zip(to_reset, pool.reset(to_reset)):
                returns.append(finished_return)
                next_obs[k], next_infos[k] = o, i
            fresh = agent.abstract_state(np.stack([next_obs[k]["heightmap"] for k in to_reset]),
                                         np.stack([next_obs[k]["in_hand"] for k in to_reset]),
                                         [next_infos[k] for k in to_reset])
            for k, value in zip(to_reset, fresh):
                next_abstract[k] = value
        buffer.add({k: np.asarray(v) for k, v in batch.items()})
        obs, infos, abstract = next_obs, next_infos, next_abstract
        # 3. one update on a half-expert, half-online batch
        if not config.async_envs:
            losses.append(agent.update(buffer.sample(preset.batch_size, rng))["loss"])
        step += 1
        # 4. target network, evaluation + log row, checkpoint
        if step % config.target_update == 0:
            agent.sync_target()
        if step % config.eval_every == 0 or step == config.updates:
            evaluate_and_log()
        if config.snapshot_every and (step % config.snapshot_every == 0 or step == config.updates):
            save_snapshot(run_dir, step, agent)
        if step % config.checkpoint_every == 0 or step == config.updates:
            save_checkpoint(run_dir, step, {
                "agent": agent.state_dict(), "step": step, "env_steps": env_steps,
                "wall_time": wall_time + time.perf_counter() - started, "returns": list(returns),
                "losses": list(losses), "slots": pool.states(), "rng": _rng_states(rng),
                "log_offsets": log.offsets(), "config": dataclasses.asdict(config)}, buffer)
        bar.update(1)
        bar.set_postfix(eval=last_eval.get("eval_success"), loss=round(losses[-1], 4) if losses else None,
                        eps=round(epsilon, 3))
    bar.close()
    pool.close()
    for env in eval_envs:
        env.close()
    return run_dir


# --------------------------------------------------------------------------- command line
def _flag_type(field: dataclasses.Field):
    if "flag_type" in field.metadata:  # a field that parses its own words (autocast: "none" = fp32)
        return field.metadata["flag_type"]
    kind = str(field.type)
    if "bool" in kind:
        return lambda text: {"1": True, "true": True, "yes": True, "0": False, "false": False,
                             "no": False}[text.lower()]
    if "int" in kind:
        return lambda text: None if text.lower() == "none" else int(text)
    if "float" in kind:
        return float
    return lambda text: None if text.lower() == "none" else text


def add_train_parsers(sub) -> None:
    """Add ``leo train``, ``leo eval`` and ``leo plot`` to the CLI's subparsers."""
    t = sub.add_parser("train", help="train an agent (every TrainConfig field is a flag), or --resume DIR")
    t.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the run in DIR from its checkpoint; with --updates N, to N updates in all")
    for field in dataclasses.fields(TrainConfig):
        t.add_argument("--" + field.name.replace("_", "-"), dest=field.name, type=_flag_type(field),
                       default=argparse.SUPPRESS, help=f"default {field.default!r}")
    t.set_defaults(func=_cmd_train)

    e = sub.add_parser("eval", help="evaluate a checkpoint (a run directory or a checkpoints/step_N folder)")
    e.add_argument("checkpoint")
    e.add_argument("--episodes", type=int, default=100)
    e.add_argument("--seed", type=int, default=2_000_000, help="eval episode i uses env seed SEED + i")
    e.add_argument("--n-envs", type=int, default=5)
    e.add_argument("--abstractor-path", default=None, metavar="A.pt[,B.pt,...]",
                   help="act with this abstractor (several comma-separated: a committee) instead of the run's own")
    e.set_defaults(func=_cmd_eval)

    p = sub.add_parser("plot", help="learning curves of runs: mean over seeds +- one standard error")
    p.add_argument("run_dirs", nargs="+")
    p.add_argument("--out", default="fig.png")
    p.set_defaults(func=_cmd_plot)

    s = sub.add_parser("summary", help="one JSON record per run: final/best success, updates, wall time")
    s.add_argument("run_dirs", nargs="+")
    s.add_argument("--out", default=None, help="also write the records to this JSON file")
    s.set_defaults(func=_cmd_summary)


def _cmd_train(args) -> int:
    options = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig) if hasattr(args, f.name)}
    if args.resume:
        refused = sorted(set(options) - {"updates", "threads"})
        if refused:
            raise ValueError(f"--resume takes the run's own config (only --updates N, a new total, and "
                             f"--threads N, for this process, may go with it); drop "
                             f"{', '.join('--' + k.replace('_', '-') for k in refused)}")
        run_dir = resume(args.resume, updates=options.get("updates"), threads=options.get("threads"))
    else:
        run_dir = train(TrainConfig(**options))
    rows = read_log(run_dir)
    print(json.dumps({"run_dir": str(run_dir), "last": rows[-1] if rows else None}, indent=2))
    return 0


def load_agent(checkpoint, abstractor_path=None):
    """``(agent, config)`` from a run directory (its latest checkpoint), a ``checkpoints/step_N``
    folder or a ``snapshots/step_N.pt`` file.

    ``abstractor_path`` (default None: the run's own) replaces the run's abstractor checkpoint
    (one path, or several comma-separated for a committee) for acting and evaluating: the same
    trained Q-networks, goals from another C(s). ``config.abstractor_path`` then names it."""
    from leo_tutorial.agent import make_agent

    path = Path(checkpoint)
    if (path / "config.json").exists():
        run_dir, folder = path, latest_checkpoint(path)
        if folder is None:
            raise FileNotFoundError(f"{path} has no checkpoint yet")
    elif (path / "state.pt").exists():
        folder, run_dir = path, path.parent.parent
    elif path.is_file() and path.parent.name == "snapshots":
        folder, run_dir = path, path.parent.parent
    else:
        raise FileNotFoundError(f"{path} is neither a run directory, a checkpoints/step_N folder nor a "
                                "snapshots/step_N.pt file")
    config = load_config(run_dir)
    if abstractor_path is not None:
        if config.agent not in ("leo-dqn", "leo-sdqfd", "hdqn", "hsdqfd") or config.abstractor == "true":
            raise ValueError(f"abstractor_path={abstractor_path!r}: the run {run_dir} is a {config.agent} agent "
                             f"with abstractor={config.abstractor!r}, which uses no learned abstractor checkpoint")
        config = dataclasses.replace(config, abstractor_path=abstractor_path)
    agent = make_agent(config.agent, config.task, config.network_preset(), config.demos, config.abstractor,
                       config.abstractor_path, config.hdqn_reward, config.equivariant,
                       outlier_detector=config.outlier_detector)
    state_file = folder if folder.is_file() else folder / "state.pt"
    agent.load_state_dict(torch.load(state_file, weights_only=False)["agent"])
    return agent, config


def _cmd_eval(args) -> int:
    from leo_tutorial.evaluate import evaluate

    agent, config = load_agent(args.checkpoint, args.abstractor_path)
    config.network_preset().apply_threads()
    result = evaluate(agent, config.task, args.episodes, args.seed, n_envs=args.n_envs, max_steps=config.max_steps)
    print(json.dumps(result, indent=2))
    return 0


def run_label(config: TrainConfig) -> str:
    """Paper-style curve label: ``LEO-SDQfD-5``, ``DQN-100``, ``h-DQN-100 (original)``, plus the
    abstractor of LEO / h-DQN agents when it is not the invariant one, and the networks when
    they are not the default preset's (``{cpu}``, ``{cpu-wide}``, ``{cpu-film, plain CNN, fp32}``), so
    that runs differing in any of these are never averaged into one curve."""
    names = {"dqn": "DQN", "sdqfd": "SDQfD", "leo-dqn": "LEO-DQN", "leo-sdqfd": "LEO-SDQfD", "hdqn": "h-DQN",
             "hsdqfd": "h-SDQfD"}
    from leo_tutorial.agent import default_demos

    demos = default_demos(config.agent, config.task) if config.demos is None else config.demos
    label = f"{names[config.agent]}-{demos}"
    if config.agent in ("hdqn", "hsdqfd"):
        label += f" ({config.hdqn_reward})"
    if config.agent not in ("dqn", "sdqfd") and config.abstractor != "invariant":
        label += f" [{config.abstractor} abstractor]"
    changes = [f"{config.heightmap_size} px"] if config.heightmap_size is not None else []
    changes += ["plain CNN"] if not config.equivariant else []
    changes += ["fp32"] if config.autocast in FP32_WORDS else []
    changes += ["outlier detector"] if config.outlier_detector else []
    changes += [kind for kind in [_off_path_kind(config.abstractor_path)] if kind]
    changes += [f"lr {config.network_preset().lr:g} to {config.lr_end:g}"] if config.lr_end is not None else []
    if config.preset != TrainConfig.preset or changes:
        label += " {" + ", ".join([config.preset, *changes]) + "}"
    return label


def _off_path_kind(abstractor_path) -> str | None:
    """"near-miss abstractor" / "off-path abstractor" when the abstractor at ``abstractor_path``
    was trained on near-miss scenes only / also on perturbed ones (its checkpoint's meta,
    ``leo abstractor train --near-miss/--perturbed``); "on-policy abstractor" when it was also
    trained on the states trained agents visited (``--visited``); "wrong-stack abstractor" when it was
    trained on expert states and wrong stacks only (``--wrong-stacks``, no task check: issue #21);
    "committee of N abstractors" for several
    paths; None for the paper's expert-states-only abstractor or when there is no readable
    checkpoint."""
    from leo_tutorial.agent.goals import abstractor_paths

    if abstractor_path and len(abstractor_paths(abstractor_path)) > 1:
        return f"committee of {len(abstractor_paths(abstractor_path))} abstractors"
    if not abstractor_path or not Path(abstractor_path).exists():
        return None
    try:
        meta = torch.load(abstractor_path, map_location="cpu", weights_only=False).get("meta", {})
    except Exception:  # a label must not fail on a damaged file; training would say why
        return None
    if meta.get("visited_states"):
        return "on-policy abstractor"
    if meta.get("wrong_stack_episodes"):
        return "wrong-stack abstractor"
    if meta.get("perturbed_episodes"):
        return "off-path abstractor"
    return "near-miss abstractor" if meta.get("near_miss_episodes") else None


def curves_of(run_dirs) -> dict:
    """``{label: [(steps, eval_success), ...one per run]}`` for ``plots.learning_curves``."""
    curves: dict = {}
    for run_dir in run_dirs:
        config = load_config(run_dir)
        rows = read_log(run_dir)
        steps = np.array([r["step"] for r in rows])
        success = np.array([r["eval_success"] for r in rows], dtype=float)
        curves.setdefault(run_label(config), []).append((steps, success))
    return curves


def run_summary(run_dir, threshold: float = 0.9) -> dict:
    """One record of a run for a table of runs: label, task, preset, how far it got, its
    final and best eval success, the first update at which success reached ``threshold``,
    and the run's wall time in seconds (the log's ``wall_time``: time in the training loop,
    summed over resumes; setup, time between resumes and work lost to a kill are left out)."""
    run_dir = Path(run_dir)
    config = load_config(run_dir)
    rows = read_log(run_dir)
    if not rows:
        raise ValueError(f"{run_dir}: the log has no rows yet")
    success = [float(r["eval_success"]) for r in rows]
    reached = [r["step"] for r, value in zip(rows, success) if value >= threshold]
    best = max(range(len(rows)), key=lambda i: success[i])
    return {
        "run": str(run_dir), "label": run_label(config), "task": config.task, "agent": config.agent,
        "abstractor": config.abstractor, "preset": config.preset, "equivariant": config.equivariant,
        "autocast": config.autocast or "preset", "seed": config.seed, "eval_episodes": config.eval_episodes,
        "updates_done": rows[-1]["step"], "updates_planned": config.updates, "env_steps": rows[-1]["env_steps"],
        "final_success": success[-1], "best_success": success[best], "best_at": rows[best]["step"],
        f"first_at_{threshold:g}": reached[0] if reached else None,
        "wall_time_s": round(float(rows[-1]["wall_time"]), 1),
    }


def _cmd_summary(args) -> int:
    records = [run_summary(d) for d in args.run_dirs]
    text = json.dumps(records, indent=2)
    if args.out:
        atomic_write_text(Path(args.out), text + "\n")
    print(text)
    return 0


def _cmd_plot(args) -> int:
    from leo_tutorial.plots import learning_curves

    curves = curves_of(args.run_dirs)
    tasks = sorted({load_config(d).task for d in args.run_dirs})
    figure = learning_curves(curves, title=", ".join(tasks))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.out, dpi=150, bbox_inches="tight")  # the legend may sit below the axes
    print(args.out)
    return 0
