"""Train one agent on one task: the loop a reader holds in one screen, CleanRL-style.

    leo train --task HB1 --agent leo-sdqfd --demos 5 --seed 0 --preset cpu --updates 2000 --out runs/hb1
    leo train --resume runs/hb1          # after a crash / kill -9: continues where the checkpoint is
    leo train --resume runs/hb1 --updates 4000   # the same run, trained on to 4000 updates in all

The loop (:func:`_loop`; one *update* = one step as the paper counts training steps):

1. every env of ``n_envs`` (stepped in lockstep) gets an epsilon-greedy action for its goal;
2. each env steps; the learner's reward is the env reward (DQN / SDQfD) or the goal reward
   (LEO, h-DQN); the transitions go into the replay buffer; LEO resets an env whose goal
   was missed, every agent resets an env whose episode ended (:func:`_step_envs`);
3. one gradient update on a batch that is half expert, half online (``agent.update``, in
   :mod:`leo_tutorial.agent.asr`);
4. every ``target_update`` updates: hard target update; every ``eval_every``: greedy
   evaluation on separate seeds and one log row; every ``checkpoint_every``: a checkpoint.

Run directory: ``config.json``, ``log.csv`` + ``log.jsonl`` (one row per evaluation: step,
env_steps, eval_success, eval_mean_steps, train_return, loss, goal_success_<g>, wall_time;
:mod:`~leo_tutorial.training.runlog`), ``checkpoints/step_<N>/{state.pt, replay.npz}`` and
``checkpoints/latest.json`` (:mod:`~leo_tutorial.training.checkpoints`).

A checkpoint holds the networks, optimiser, replay buffer, the RNG states of python / numpy /
torch / the exploration generator, the step counters, the log's byte offsets and, per env, the
seed of its running episode plus the actions taken so far: resuming replays them (same seed,
same physics) and continues exactly there. Log rows written after the checkpoint are cut off on
resume, so the log has no duplicate and no missing step.
"""
from __future__ import annotations

import dataclasses
import json
import random
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from leo_tutorial.atomic import atomic_write_text
from leo_tutorial.training.checkpoints import (RunLock, load_checkpoint, rng_states, save_checkpoint, save_snapshot,
                                               set_rng_states, updates_done)
from leo_tutorial.training.config import DEMO_SEED_OFFSET, TrainConfig, agent_from_config, load_config
from leo_tutorial.training.envpool import EnvPool
from leo_tutorial.training.evaluate import evaluate, make_envs
from leo_tutorial.training.runlog import RunLog

__all__ = ["extend", "is_finished", "resume", "train"]

#: The keys of one batch of transitions the loop adds to the replay buffer per vector step.
TRANSITION_KEYS = ("heightmap", "in_hand", "holding", "action", "reward", "next_heightmap", "next_in_hand",
                   "next_holding", "done", "abstract_state", "next_abstract_state", "goal")


def train(config: TrainConfig, report: Callable[[dict], None] | None = None, leo_step_fn: Callable | None = None,
          top_reward_fn: Callable | None = None, top_update_fn: Callable | None = None) -> Path:
    """Start a fresh run in ``config.out`` (refuses a folder that already has a run:
    ``resume`` it instead). Returns the run directory. ``report``, if given, is called with
    every log row (a dict, plus ``updates``: the planned total) right after it is written.
    ``leo_step_fn``: LEO agents only, a replacement for ``agent.goals.leo_step`` (a student's,
    notebook 07) used for every env step and expert transition (``Agent.learning_step``); it is
    not saved, so a resumed run uses the library's. ``top_reward_fn`` / ``top_update_fn``: h-DQN
    and h-SDQfD only, the top level's reward and Q-learning step (a student's, notebook 08;
    :class:`~leo_tutorial.agent.TabularTopLevel`'s ``reward_fn`` / ``update_fn``), not saved either."""
    config.validate()
    config = config.resolved()  # config.json says what exploration the run had, whatever later defaults say
    run_dir = Path(config.out)
    if (run_dir / "config.json").exists():
        raise ValueError(f"{run_dir} already holds a run: resume it with `leo train --resume {run_dir}` "
                         "or choose another --out")
    run_dir.mkdir(parents=True, exist_ok=True)
    with RunLock(run_dir):
        atomic_write_text(run_dir / "config.json", json.dumps(dataclasses.asdict(config), indent=2))
        return _run(config, run_dir, None, report, leo_step_fn, (top_reward_fn, top_update_fn))


def is_finished(run_dir: str | Path) -> bool:
    """True when the run's latest checkpoint is at its planned ``updates`` (it ends with one)."""
    run_dir = Path(run_dir)
    return (run_dir / "config.json").exists() and updates_done(run_dir) >= load_config(run_dir).updates


def extend(run_dir: str | Path, updates: int) -> TrainConfig:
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


def resume(run_dir: str | Path, updates: int | None = None, report: Callable[[dict], None] | None = None,
           threads: int | None = None) -> Path:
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
    with RunLock(run_dir):
        config = extend(run_dir, updates) if updates is not None else load_config(run_dir)
        if threads is not None:
            config = dataclasses.replace(config, threads=threads)
        loaded = load_checkpoint(run_dir)
        if loaded is None:  # killed before the first checkpoint: start over, same seed
            for name in ("log.csv", "log.jsonl"):
                (run_dir / name).unlink(missing_ok=True)
        return _run(config, run_dir, loaded, report)


@dataclasses.dataclass
class _Run:
    """Everything one training process holds: what it trains, what it steps, where it stands.

    ``obs`` / ``infos`` / ``abstract``: each env's current observation (dict of heightmap,
    in_hand, holding), info dict and abstract state; ``returns`` / ``losses``: since the last
    log row; ``wall_time``: seconds of training before this process (resumes add up)."""

    config: TrainConfig
    run_dir: Path
    agent: object
    buffer: object
    pool: EnvPool
    eval_envs: list
    log: RunLog
    rng: np.random.Generator
    report: object = None
    leo_step_fn: object = None
    step: int = 0
    env_steps: int = 0
    episodes: int = 0
    wall_time: float = 0.0
    returns: list = dataclasses.field(default_factory=list)
    losses: list = dataclasses.field(default_factory=list)
    obs: list = dataclasses.field(default_factory=list)
    infos: list = dataclasses.field(default_factory=list)
    abstract: list = dataclasses.field(default_factory=list)
    last_eval: dict = dataclasses.field(default_factory=dict)
    started: float = dataclasses.field(default_factory=time.perf_counter)

    def stack(self, key: str) -> np.ndarray:
        """The envs' current ``key`` (heightmap, in_hand, holding) as one array, env first."""
        return np.stack([o[key] for o in self.obs])

    def elapsed(self) -> float:
        """Seconds of training in all, this process's included."""
        return self.wall_time + time.perf_counter() - self.started


def _run(config: TrainConfig, run_dir: Path, loaded, report = None, leo_step_fn=None, top_fns=(None, None)) -> Path:
    """Set a run up (fresh, or from the checkpoint ``loaded``), train it to ``config.updates``, clean up."""
    run = _set_up(config, run_dir, report, leo_step_fn, top_fns)
    if loaded is None:
        _start(run)
    else:
        _restore(run, loaded)
    run.abstract = run.agent.abstract_state(run.stack("heightmap"), run.stack("in_hand"), run.infos)
    run.started = time.perf_counter()
    if run.step == 0 and loaded is None:
        _evaluate_and_log(run)  # the curve starts at the untrained agent
    _loop(run)
    run.pool.close()
    for env in run.eval_envs:
        env.close()
    return run_dir


def _set_up(config: TrainConfig, run_dir: Path, report, leo_step_fn, top_fns) -> _Run:
    """Seed everything, build the agent, its replay buffer, the envs and the log."""
    from leo_tutorial.agent import ReplayBuffer

    random.seed(config.seed)
    np.random.seed(config.seed)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)  # exploration and replay sampling
    preset = config.network_preset()
    preset.apply_threads()
    agent = agent_from_config(config, preset)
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
    log = RunLog(run_dir, ["step", "env_steps", "eval_success", "eval_mean_steps", "train_return", "train_episodes",
                           "loss"] + [f"goal_success_{g}" for g in range(agent.n_classes - 1)]
                 + ["abstractor_agreement", "wall_time"])
    return _Run(config, run_dir, agent, buffer, pool, eval_envs, log, rng, report, leo_step_fn)


def _start(run: _Run) -> None:
    """A fresh run: the expert's demonstrations into the buffer, every env reset."""
    from leo_tutorial import planner

    config, preset = run.config, run.config.network_preset()
    if run.agent.demos > 0:
        episodes = planner.generate(config.task, run.agent.demos, seed=config.seed + DEMO_SEED_OFFSET,
                                    progress=False, heightmap_size=preset.heightmap_size,
                                    in_hand_size=preset.in_hand_size)
        run.buffer.add_expert(run.agent.expert_transitions(episodes, leo_step_fn=run.leo_step_fn))
    observations = [(o, i) for o, i, _ in run.pool.reset(range(config.n_envs))]
    run.obs, run.infos = [o for o, _ in observations], [i for _, i in observations]


def _restore(run: _Run, loaded) -> None:
    """A resumed run: networks, buffer, counters, RNGs, envs (replayed) and the log as checkpointed."""
    _, state, run.buffer = loaded
    run.agent.load_state_dict(state["agent"])
    run.step, run.env_steps, run.wall_time = state["step"], state["env_steps"], state["wall_time"]
    run.episodes = state.get("episodes", 0)  # checkpoints before the episode count: 0
    run.returns, run.losses = state["returns"], state["losses"]
    observations = run.pool.restore(state["slots"])
    set_rng_states(state["rng"], run.rng)
    run.log.truncate(state["log_offsets"])
    run.obs, run.infos = [o for o, _ in observations], [i for _, i in observations]


def _loop(run: _Run) -> None:
    """Train from ``run.step`` to the planned updates: act, step the envs, update, keep records."""
    config, agent = run.config, run.agent
    batch_size = config.network_preset().batch_size
    bar = tqdm(total=config.updates, initial=run.step, desc=f"{config.agent} {config.task}",
               disable=not config.progress)
    while run.step < config.updates:
        pretraining = agent.family == "hier" and run.step < config.pretrain_updates
        epsilon = config.epsilon(run.step, episodes=run.episodes)
        # 1. goals and epsilon-greedy actions for all envs at once
        agent.learner.set_learning_rate(config.learning_rate(run.step))
        goals = agent.choose_goals(run.abstract, config.epsilon(run.step, start_at=config.pretrain_updates,
                                                                episodes=run.episodes),
                                   run.rng, random_goals=pretraining)
        actions = agent.act(run.stack("heightmap"), run.stack("in_hand"), run.stack("holding"), run.abstract,
                            goals, epsilon, run.rng)
        # 2. step every env (in the worker process with async_envs, while 3. runs here)
        run.pool.step_async(actions)
        if config.async_envs:  # 3. (async) the update overlaps the env step: its batch lacks this step's
            run.losses.append(agent.update(run.buffer.sample(batch_size, run.rng))["loss"])
        _step_envs(run, goals, actions, pretraining)
        # 3. one update on a half-expert, half-online batch
        if not config.async_envs:
            run.losses.append(agent.update(run.buffer.sample(batch_size, run.rng))["loss"])
        run.step += 1
        # 4. target network, evaluation + log row, snapshot, checkpoint
        _keep_records(run)
        bar.update(1)
        bar.set_postfix(eval=run.last_eval.get("eval_success"),
                        loss=round(run.losses[-1], 4) if run.losses else None, eps=round(epsilon, 3))
    bar.close()


def _step_envs(run: _Run, goals, actions, pretraining: bool) -> None:
    """Wait for the envs' step, label each transition (goal reward, done), reset the envs that
    are done (LEO: also those that missed their goal), teach the top level, fill the buffer."""
    agent, n_envs = run.agent, run.config.n_envs
    results = run.pool.step_wait()
    run.env_steps += n_envs
    next_obs, next_infos = [r[0] for r in results], [r[4] for r in results]
    next_abstract = agent.abstract_state(np.stack([o["heightmap"] for o in next_obs]),
                                         np.stack([o["in_hand"] for o in next_obs]), next_infos)
    batch = {k: [] for k in TRANSITION_KEYS}
    to_reset, missed = [], []
    for k in range(n_envs):
        _, env_reward, terminated, truncated, _ = results[k]
        # goal reward, done, reset and the transition's labels (LEO: agent.goals.leo_step or leo_step_fn)
        learned = agent.learning_step(run.abstract[k], goals[k], next_abstract[k], env_reward, terminated,
                                      truncated, run.leo_step_fn)
        if agent.top is not None and not pretraining:
            agent.top.learn(run.abstract[k], goals[k], env_reward, learned["achieved"], next_abstract[k],
                            terminated or truncated)
        for key in ("heightmap", "in_hand", "holding"):
            batch[key].append(run.obs[k][key])
            batch["next_" + key].append(next_obs[k][key])
        batch["action"].append(actions[k])
        for key in ("reward", "done", "abstract_state", "next_abstract_state", "goal"):
            batch[key].append(learned[key])
        if learned["reset"]:
            to_reset.append(k)
        if agent.family == "leo" and run.config.leo_miss == "bootstrap" and not learned["achieved"]:
            missed.append(k)
    if to_reset:
        for k, (o, i, finished_return) in zip(to_reset, run.pool.reset(to_reset)):
            run.returns.append(finished_return)
            run.episodes += 1
            next_obs[k], next_infos[k] = o, i
        fresh = agent.abstract_state(np.stack([next_obs[k]["heightmap"] for k in to_reset]),
                                     np.stack([next_obs[k]["in_hand"] for k in to_reset]),
                                     [next_infos[k] for k in to_reset])
        for k, value in zip(to_reset, fresh):
            next_abstract[k] = value
    for k in missed:  # leo_miss="bootstrap": the miss bootstraps from the reset observation
        _bootstrap_from_reset(batch, k, next_obs[k], next_abstract[k])
    run.buffer.add({k: np.asarray(v) for k, v in batch.items()})
    run.obs, run.infos, run.abstract = next_obs, next_infos, next_abstract


def _bootstrap_from_reset(batch: dict, k: int, reset_obs: dict, reset_abstract: int) -> None:
    """Rewrite env ``k``'s transition of ``batch`` as the authors' code stores a missed goal:
    not terminal (done 0), its next state the observation after LEO's reset, labelled with that
    state's abstract state; the TD target then bootstraps with LEO's goal for it. (The authors'
    code pairs the reset image with the labels of the state before the reset; ours labels the
    image it stores.)"""
    for key in ("heightmap", "in_hand", "holding"):
        batch["next_" + key][k] = reset_obs[key]
    batch["next_abstract_state"][k] = int(reset_abstract)
    batch["done"][k] = 0.0


def _keep_records(run: _Run) -> None:
    """After an update: the target network, an evaluation + log row, a snapshot, a checkpoint, when due."""
    config, step = run.config, run.step
    if step % config.target_update == 0:
        run.agent.sync_target()
    if step % config.eval_every == 0 or step == config.updates:
        _evaluate_and_log(run)
    if config.snapshot_every and (step % config.snapshot_every == 0 or step == config.updates):
        save_snapshot(run.run_dir, step, run.agent)
    if step % config.checkpoint_every == 0 or step == config.updates:
        save_checkpoint(run.run_dir, step, {
            "agent": run.agent.state_dict(), "step": step, "env_steps": run.env_steps,
            "wall_time": run.elapsed(), "returns": list(run.returns), "episodes": run.episodes,
            "losses": list(run.losses), "slots": run.pool.states(), "rng": rng_states(run.rng),
            "log_offsets": run.log.offsets(), "config": dataclasses.asdict(config)}, run.buffer)


def _evaluate_and_log(run: _Run) -> None:
    """Greedy evaluation on the eval seeds, one log row (then ``report`` gets it)."""
    config = run.config
    result = evaluate(run.agent, config.task, config.eval_episodes, config.eval_seed, envs=run.eval_envs)
    row = {"step": run.step, "env_steps": run.env_steps, "eval_success": result["success_rate"],
           "eval_mean_steps": result["mean_steps"],
           "train_return": float(np.mean(run.returns)) if run.returns else None, "train_episodes": len(run.returns),
           "loss": float(np.mean(run.losses)) if run.losses else None,
           **{f"goal_success_{g}": v for g, v in result["goal_success"].items()},
           "abstractor_agreement": result["abstractor_agreement"],
           "wall_time": round(run.elapsed(), 2)}
    run.log.write(row)
    run.returns.clear(), run.losses.clear()
    run.last_eval = row
    if run.report is not None:
        run.report(dict(row, updates=config.updates))
