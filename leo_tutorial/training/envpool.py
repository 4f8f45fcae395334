"""The training envs, stepped in this process or in a worker process while the learner updates.

A laptop has (at least) two cores and the training loop has two kinds of work: the gradient
update (torch) and the simulation (pybullet: the action, 100+ settle steps, a heightmap
render per env). Run one after the other, a core idles. :class:`EnvPool` with
``in_worker=True`` moves the envs into one child process and splits the step in two, as the
authors' code does (``envs.stepAsync(...)``, train, ``envs.stepWait()``):

    pool.step_async(actions)      # the worker starts stepping every env ...
    agent.update(batch)           # ... while the learner updates here
    results = pool.step_wait()    # (obs, reward, terminated, truncated, info) per env

The batch of that update is drawn *before* this step's transitions are stored, so the update
at step t learns from transitions up to step t - 1 (the authors' order too). Everything stays
deterministic: the worker runs the same :class:`EnvSlot` code on the same
seeds, so a given seed gives the same run in the worker or in this process -- but not the same
run as ``in_worker=False``, whose update at step t also sees step t's transitions.

Each env is an :class:`EnvSlot`: the env, the seed of its running episode and the actions
taken since its reset, which is what a checkpoint stores and what ``restore`` replays.
"""
from __future__ import annotations

import multiprocessing as mp
from collections.abc import Iterable

import numpy as np


def episode_seed(seed: int, env_index: int, episode_index: int) -> int:
    """Env seed of training episode ``episode_index`` on env ``env_index`` (deterministic)."""
    return int(np.random.SeedSequence([seed, env_index, episode_index]).generate_state(1)[0])


class EnvSlot:
    """One training env plus what it takes to rebuild its running episode: the episode's
    seed and the actions taken since the reset (replayed on resume)."""

    def __init__(self, env, seed: int, index: int):
        self.env, self.seed, self.index = env, seed, index
        self.episode = -1  # index of the running episode
        self.actions: list = []
        self.env_return = 0.0  # env reward collected in the running episode

    def reset(self) -> tuple[dict, dict]:
        self.episode += 1
        self.actions, self.env_return = [], 0.0
        return self.env.reset(seed=episode_seed(self.seed, self.index, self.episode))

    def step(self, action: np.ndarray) -> tuple:
        self.actions.append([int(a) for a in action])
        result = self.env.step(np.asarray(action, dtype=np.int64))
        self.env_return += float(result[1])
        return result

    def state(self) -> dict:
        return {"episode": self.episode, "actions": list(self.actions), "env_return": self.env_return}

    def restore(self, state: dict) -> tuple[dict, dict]:
        """Reset to the saved episode's seed and replay its actions; returns (obs, info)."""
        self.episode = state["episode"]
        obs, info = self.env.reset(seed=episode_seed(self.seed, self.index, self.episode))
        for action in state["actions"]:
            obs, _, _, _, info = self.env.step(np.asarray(action, dtype=np.int64))
        self.actions, self.env_return = list(state["actions"]), float(state["env_return"])
        return obs, info


def _make_slots(task: str, n_envs: int, env_kwargs: dict, seed: int):
    from leo_tutorial.env import make_env

    return [EnvSlot(make_env(task, **env_kwargs), seed, k) for k in range(n_envs)]


def _serve(connection, task: str, n_envs: int, env_kwargs: dict, seed: int) -> None:
    """The worker's loop: build the envs, then answer (command, argument) messages."""
    slots = _make_slots(task, n_envs, env_kwargs, seed)
    try:
        while True:
            command, argument = connection.recv()
            if command == "close":
                break
            try:
                connection.send(("ok", _apply(slots, command, argument)))
            except Exception as error:  # report, keep serving: the main process raises it
                connection.send(("error", f"{type(error).__name__}: {error}"))
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        for slot in slots:
            slot.env.close()
        connection.close()


def _apply(slots, command: str, argument):
    if command == "step":
        return [slot.step(action) for slot, action in zip(slots, argument)]
    if command == "reset":
        finished = [slots[k].env_return for k in argument]
        return [(*slots[k].reset(), value) for k, value in zip(argument, finished)]
    if command == "restore":
        return [slot.restore(state) for slot, state in zip(slots, argument)]
    if command == "states":
        return [slot.state() for slot in slots]
    raise ValueError(f"unknown env pool command {command!r}")


class EnvPool:
    """``n_envs`` training envs of ``task`` (see the module docstring).

    env_kwargs: passed to ``make_env`` (heightmap_size, in_hand_size, n_rotations, max_steps).
    seed: the run's seed; env k's episode e starts from ``episode_seed(seed, k, e)``.
    in_worker: step the envs in one child process (``multiprocessing`` spawn) instead of here.
    """

    def __init__(self, task: str, n_envs: int, env_kwargs: dict, seed: int, in_worker: bool = False):
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs={n_envs!r} must be a positive int")
        self.n_envs, self.in_worker = int(n_envs), bool(in_worker)
        self._pending = False
        if self.in_worker:
            context = mp.get_context("spawn")  # a fresh interpreter: no torch threads inherited
            self._connection, child = context.Pipe()
            self._process = context.Process(target=_serve, args=(child, task, self.n_envs, env_kwargs, seed),
                                            daemon=True, name="leo-envs")
            self._process.start()
            child.close()
        else:
            self._slots = _make_slots(task, self.n_envs, env_kwargs, seed)

    def _call(self, command: str, argument=None):
        if not self.in_worker:
            return _apply(self._slots, command, argument)
        self._send(command, argument)
        return self._receive()

    def _send(self, command, argument):
        if self._pending:
            raise RuntimeError("step_wait() must follow step_async() before the next command")
        self._connection.send((command, argument))

    def _receive(self):
        try:
            status, value = self._connection.recv()
        except EOFError:
            raise RuntimeError(f"the env worker process died (exit code {self._process.exitcode})") from None
        if status == "error":
            raise RuntimeError(f"env worker: {value}")
        return value

    def reset(self, indices: Iterable[int]) -> list:
        """Start the next episode of each env in ``indices``; returns, in that order,
        [(obs, info, env return of the episode that ended)]."""
        return self._call("reset", [int(k) for k in indices])

    def restore(self, states: list) -> list:
        """Rebuild every env's running episode from :meth:`states` (a checkpoint); [(obs, info)]."""
        return self._call("restore", list(states))

    def states(self) -> list:
        """Per env: its running episode's index, actions so far and env return (for checkpoints)."""
        return self._call("states")

    def step_async(self, actions: np.ndarray) -> None:
        """Start stepping env k with ``actions[k]`` (B, 3); collect with :meth:`step_wait`."""
        actions = [np.asarray(a, dtype=np.int64) for a in actions]
        if len(actions) != self.n_envs:
            raise ValueError(f"got {len(actions)} actions for {self.n_envs} envs")
        if self.in_worker:
            self._send("step", actions)
            self._pending = True
        else:
            self._results = _apply(self._slots, "step", actions)

    def step_wait(self) -> list:
        """[(obs, reward, terminated, truncated, info)] per env, of the step :meth:`step_async` began."""
        if not self.in_worker:
            return self._results
        if not self._pending:
            raise RuntimeError("step_wait() without step_async()")
        self._pending = False
        return self._receive()

    def close(self) -> None:
        if self.in_worker:
            if self._process.is_alive():
                try:
                    if self._pending:
                        self._pending = False
                        self._receive()
                    self._connection.send(("close", None))
                except (BrokenPipeError, EOFError, RuntimeError):
                    pass
                self._process.join(timeout=10)
                if self._process.is_alive():
                    self._process.kill()
            self._connection.close()
        else:
            for slot in self._slots:
                slot.env.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
