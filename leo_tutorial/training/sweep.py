"""``leo sweep SPEC --out DIR``: a grid of ``leo train`` runs on Ray Tune, resumable and fault tolerant.

A sweep file (TOML) lists blocks of trials; each block is a grid of tasks x agents x seeds x
every option given as a list. ``[defaults]`` holds options for every trial; an option is any
``TrainConfig`` field (``leo train --help``) but ``out`` and ``progress``::

    [defaults]
    preset = "cpu"
    updates = 10000
    threads = 1                  # one torch thread per trial (the sweep's default too)

    [[trials]]
    tasks = ["BS", "HB1", "HB2"]
    agents = ["leo-sdqfd", "sdqfd"]
    seeds = [0, 1]
    demos = 5
    abstractor = "invariant"

    [[trials]]
    tasks = ["HB1"]
    agents = ["hsdqfd"]
    seeds = [0]
    hdqn_reward = ["original", "modified"]   # a list: one more axis of the grid

Each trial is an ordinary run directory ``DIR/<trial name>/`` (``leo plot``, ``leo summary``,
``leo eval`` read it unchanged). The name is readable (task, agent, demos, seed) plus a short
hash of the trial's options as the sweep file gives them (leaving out ``updates`` and
``threads``): the same sweep file gives the same names on any day and machine, whatever
defaults later versions of ``TrainConfig`` add.

Engine: Ray Tune (``ray[tune]``, the ``sweep`` extra). By default the command starts a local Ray
with ``--max-concurrent`` CPUs (default: all cores) and runs one trial per CPU; ``--address``
joins a running Ray cluster instead (``scripts/sweep.sbatch`` starts one on SLURM). No dashboard,
no usage statistics, nothing on the network but the cluster.

Fault tolerance comes from the trainer's own atomic checkpoints, not Tune's: a trial whose
worker dies is restarted by Tune (``--max-failures``) and resumes from its run directory's
newest readable checkpoint (log rows after it are cut off, so none is duplicated). Running the
same command again -- after the whole sweep was killed, on another day, on another machine
sharing DIR -- skips the finished trials (checkpoint at the planned ``updates``) without
starting Ray, resumes the partial ones and starts the rest. A trial whose planned ``updates``
grew in the sweep file is extended (``leo train --resume DIR --updates N``). A run directory
is locked while a process trains it (``train._RunLock``), so no run is ever trained twice at
once. Every attempt appends one line to ``DIR/<trial>/sweep_attempts.jsonl`` (pid, host, the
update it started from).

Held-out test: a ``[test]`` table (``episodes = 100``, ``seed = 2000000``) makes every trial, once
it has reached its planned ``updates``, play that many greedy episodes of its final checkpoint on
the test seeds (``seed + i``, never used for choices) and write them to ``DIR/<trial>/test_eval.json``
(``leo eval``'s JSON plus the update it is of). A finished trial without it counts as partial: a
re-run evaluates it and trains nothing. ``leo figure`` reads the file.

Progress: one line per trial and event (state, update, last eval, ETA) and an overall bar of
updates done over all trials.
"""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path

from leo_tutorial.atomic import atomic_write_text
from leo_tutorial.training.checkpoints import updates_done
from leo_tutorial.training.config import TrainConfig, load_config
from leo_tutorial.training.loop import is_finished, resume, train
from leo_tutorial.training.runlog import read_log

GRID_KEYS = {"tasks": "task", "agents": "agent", "seeds": "seed"}  # block key -> TrainConfig field
NOT_OPTIONS = {"out", "progress"}  # set by the sweep itself
NOT_IN_NAME = {"updates", "threads"}  # may change without making another trial
WORKER_START_S = 900  # how long a Ray worker may take to start (its imports) on a loaded machine


@dataclasses.dataclass(frozen=True)
class Trial:
    """One run of the sweep: its directory name and its full config."""

    name: str
    config: TrainConfig
    options: dict  # the options the sweep file gives it (what the name's hash is made of)


def _load_toml(path: Path) -> dict:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None


def _check_options(options: dict, where: str) -> None:
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    for key in options:
        if key in NOT_OPTIONS:
            raise ValueError(f"{where}: {key!r} is set by the sweep (the trial's folder under --out); remove it")
        if key not in fields:
            raise ValueError(f"{where}: unknown option {key!r}; options are TrainConfig fields: {sorted(fields - NOT_OPTIONS)}")


def trial_name(config: TrainConfig, options: dict) -> str:
    """``HB1_leo-sdqfd-5-invariant_s0_<hash>``: task, agent, demos (the paper's default
    resolved), the abstractor (LEO, h-DQN) and top-level reward (h-DQN), seed, and 6 hex digits
    of a hash of ``options`` (without ``updates`` / ``threads``)."""
    from leo_tutorial.agent import default_demos

    demos = default_demos(config.agent, config.task) if config.demos is None else config.demos
    words = [config.agent, str(demos)]
    if config.agent not in ("dqn", "sdqfd"):
        words.append(config.abstractor)
    if config.agent in ("hdqn", "hsdqfd"):
        words.append(config.hdqn_reward)
    key = json.dumps({k: v for k, v in sorted(options.items()) if k not in NOT_IN_NAME}, sort_keys=True)
    digest = hashlib.sha1(key.encode()).hexdigest()[:6]
    return f"{config.task.upper()}_{'-'.join(words)}_s{config.seed}_{digest}"


def expand(spec: dict, where: str = "sweep file") -> list[Trial]:
    """The trials of a parsed sweep file, in file order; raises ValueError naming the problem."""
    unknown = set(spec) - {"defaults", "trials", "test"}
    if unknown:
        raise ValueError(f"{where}: unknown top-level key(s) {sorted(unknown)}; use [defaults], [[trials]] "
                         "and [test]")
    defaults = dict(spec.get("defaults", {}))
    _check_options(defaults, f"{where} [defaults]")
    blocks = spec.get("trials")
    if not isinstance(blocks, list) or not blocks:
        raise ValueError(f"{where}: no [[trials]] block; each lists tasks, agents and seeds")
    defaults.setdefault("threads", 1)  # one trial per core, one torch thread each
    trials, seen = [], {}
    for number, block in enumerate(blocks, 1):
        here = f"{where} [[trials]] #{number}"
        block = dict(block)
        missing = [k for k in GRID_KEYS if k not in block]
        if missing:
            raise ValueError(f"{here}: missing {missing}; a block lists tasks = [...], agents = [...], seeds = [...]")
        for key, value in block.items():
            if isinstance(value, list) and not value:
                raise ValueError(f"{here}: {key} is an empty list")
        axes = {GRID_KEYS[k]: block.pop(k) for k in GRID_KEYS}
        _check_options(block, here)
        axes.update({k: v for k, v in block.items() if isinstance(v, list)})
        fixed = {**defaults, **{k: v for k, v in block.items() if not isinstance(v, list)}}
        names = list(axes)
        for values in itertools.product(*[v if isinstance(v, list) else [v] for v in axes.values()]):
            options = {**fixed, **dict(zip(names, values))}
            try:
                config = TrainConfig(**options, progress=False)
                config.validate()
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{here}: {options}: {exc}") from None
            trial = Trial(trial_name(config, options), config, options)
            if trial.name in seen:
                raise ValueError(f"{here}: the trial {options} is already in block #{seen[trial.name]}")
            seen[trial.name] = number
            trials.append(trial)
    return trials


def load_spec(path: str | Path) -> list[Trial]:
    """The trials of the sweep file at ``path``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"sweep file {path} not found")
    return expand(_load_toml(path), str(path))


TEST_FILE = "test_eval.json"


def load_test_spec(path: str | Path) -> dict | None:
    """The sweep file's ``[test]`` table as ``{"episodes": int, "seed": int}``, or None when it
    has none. Raises ValueError naming a bad value."""
    path = Path(path)
    test = _load_toml(path).get("test") if path.is_file() else None
    if test is None:
        return None
    if not isinstance(test, dict) or set(test) - {"episodes", "seed"}:
        raise ValueError(f"{path} [test]: give only episodes = N and seed = S (the held-out test seeds), "
                         f"got {test!r}")
    spec = {"episodes": test.get("episodes", 100), "seed": test.get("seed", 2_000_000)}
    for key, value in spec.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < (1 if key == "episodes" else 0):
            kind = "positive" if key == "episodes" else "non-negative"
            raise ValueError(f"{path} [test]: {key}={value!r} must be a {kind} int")
    return spec


def trial_updates(run_dir: str | Path) -> int:
    """Updates the trial has behind it: its newest checkpoint's step, or, in a copy of the record
    without weights (checkpoints stay on the machine that trained: a clean clone holds only
    ``config.json``, the logs and ``test_eval.json``), the last logged update once that is the
    run's planned total. A copy of a trial stopped midway without its checkpoint counts 0: it has
    nothing to resume from."""
    run_dir = Path(run_dir)
    done = updates_done(run_dir)
    if done or (run_dir / "checkpoints" / "latest.json").exists() or not (run_dir / "config.json").exists():
        return done
    rows = read_log(run_dir) if (run_dir / "log.jsonl").exists() else []
    last = int(rows[-1]["step"]) if rows else 0
    return last if last >= load_config(run_dir).updates else 0


def trial_finished(run_dir: str | Path) -> bool:
    """True when the trial reached its planned ``updates`` (on its checkpoint, or on its record
    where the weights stayed elsewhere: ``trial_updates``)."""
    run_dir = Path(run_dir)
    return (run_dir / "config.json").exists() and trial_updates(run_dir) >= load_config(run_dir).updates


def has_test_eval(run_dir: str | Path, test: dict | None) -> bool:
    """True when ``test`` is None, or ``run_dir`` holds a test evaluation of its final update with
    that many episodes from that seed."""
    if test is None:
        return True
    path = Path(run_dir) / TEST_FILE
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return (saved.get("episodes") == test["episodes"] and saved.get("seed") == test["seed"]
            and saved.get("update") == trial_updates(run_dir))


def evaluate_on_test_seeds(run_dir: str | Path, test: dict) -> dict:
    """Play ``test["episodes"]`` greedy episodes of the run's final checkpoint on the held-out
    seeds ``test["seed"] + i`` and write them to ``run_dir/test_eval.json`` (atomically)."""
    from leo_tutorial.training.selection import play

    run_dir = Path(run_dir)
    result = play(run_dir, test["episodes"], test["seed"], n_envs=load_config(run_dir).n_envs)
    result.pop("seconds")  # the record is the episodes' outcome, the same on every re-run
    result["update"] = updates_done(run_dir)
    atomic_write_text(run_dir / TEST_FILE, json.dumps(result, indent=2))
    return result


def _differences(run_dir: Path, config: TrainConfig) -> list[str]:
    """The fields where the run in ``run_dir`` was trained otherwise than ``config`` says: its
    ``config.json`` holds the protocol written out (``TrainConfig.resolved``), so a field the
    sweep file leaves to the protocol matches either way."""
    old = dataclasses.asdict(load_config(run_dir))
    new, resolved = dataclasses.asdict(config), dataclasses.asdict(config.resolved())
    return [k for k in new if k not in NOT_IN_NAME | NOT_OPTIONS and old.get(k) not in (new[k], resolved[k])]


def plan(trials: list[Trial], out: Path, test: dict | None = None) -> dict:
    """``{name: "finished" | "partial" | "new"}``; refuses a run directory whose config is not
    the trial's (another sweep file wrote it). With ``test``, a trial is finished only once its
    held-out test evaluation is on disk too."""
    states = {}
    for trial in trials:
        run_dir = out / trial.name
        if not (run_dir / "config.json").exists():
            states[trial.name] = "new"
            continue
        differ = _differences(run_dir, trial.config)
        if differ:
            raise ValueError(f"{run_dir} holds a run with other settings ({', '.join(differ)}); "
                             "use another --out for this sweep file")
        planned = load_config(run_dir).updates
        done = trial_finished(run_dir) and planned >= trial.config.updates and has_test_eval(run_dir, test)
        states[trial.name] = "finished" if done else "partial"
    return states


# --------------------------------------------------------------------------- the trial (a Ray worker)
def run_trial(params: dict) -> None:
    """Tune's entry point of one trial (a Ray worker): :func:`train_trial`, reporting every log
    row to Tune (``tune.report``)."""
    train_trial(params, _tune_report)


def train_trial(params: dict, report_metrics: Callable[[dict], None]) -> None:
    """Train one trial in its run directory: start it, or resume it from its newest readable
    checkpoint (extending it to the sweep's ``updates``), or, if finished, only report; then, with
    a ``test`` table, evaluate the finished trial on the test seeds. ``params``: ``run_dir``,
    ``config`` (a TrainConfig's fields), ``cwd``, ``test``. ``report_metrics`` gets ``{update,
    updates, eval_success, wall_time}`` for every log row (and the last row of a finished trial)."""
    run_dir = Path(params["run_dir"])
    config = TrainConfig(**params["config"])
    if Path(params.get("cwd", ".")).is_dir():  # relative paths of the sweep file (abstractor_path) mean
        os.chdir(params["cwd"])                # what they mean where `leo sweep` was started; Tune moves workers
    test = params.get("test")
    run_dir.mkdir(parents=True, exist_ok=True)
    start = updates_done(run_dir) if (run_dir / "config.json").exists() else 0
    with open(run_dir / "sweep_attempts.jsonl", "a") as f:
        f.write(json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "started": round(time.time(), 3),
                            "from_update": start}) + "\n")

    def report(row):
        report_metrics({"update": row["step"], "updates": row["updates"], "eval_success": row["eval_success"],
                      "wall_time": row["wall_time"]})

    if not (run_dir / "config.json").exists():
        train(config, report=report)
    elif trial_finished(run_dir) and load_config(run_dir).updates >= config.updates:
        rows = read_log(run_dir)
        report(dict(rows[-1], updates=load_config(run_dir).updates))
        if not is_finished(run_dir) and test is not None and not has_test_eval(run_dir, test):
            raise ValueError(f"{run_dir} finished on another machine (its log reaches update "
                             f"{rows[-1]['step']}) but its weights are not here and it has no test "
                             f"evaluation; copy its checkpoints/ in, or delete the folder to train it again")
    else:
        resume(run_dir, updates=config.updates if load_config(run_dir).updates < config.updates else None,
               report=report)
    if test is not None and is_finished(run_dir) and not has_test_eval(run_dir, test):
        evaluate_on_test_seeds(run_dir, test)


def _tune_report(metrics: dict) -> None:
    from ray import tune

    tune.report(metrics)


# --------------------------------------------------------------------------- progress (the driver)
def _eta(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    seconds = int(seconds)
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m" if seconds >= 3600 else f"{seconds // 60}m{seconds % 60:02d}s"


def _progress_callback(trials: list[Trial], out: Path, show: bool):
    """A Tune callback printing one line per trial event and driving an overall tqdm bar."""
    from ray import tune
    from tqdm.auto import tqdm

    planned = {t.name: t.config.updates for t in trials}

    class Progress(tune.Callback):
        def __init__(self):
            self.done = {name: min(updates_done(out / name), planned[name]) for name in planned}
            self.seen: dict = {}  # name -> (update, wall_time) of this attempt's first report
            self.bar = tqdm(total=sum(planned.values()), initial=sum(self.done.values()), desc="sweep (updates)",
                            unit="upd", disable=not show, file=sys.stdout)

        def line(self, trial, state, result=None):
            name = trial.config["trial"]["name"]
            text = f"{name:<36} {state:<9}"
            if result is not None and "update" in result:
                update, wall = result["update"], result["wall_time"]
                first = self.seen.setdefault(name, (update, wall))
                rate = (wall - first[1]) / (update - first[0]) if update > first[0] else None
                eta = None if rate is None else rate * (planned[name] - update)
                text += (f" update {update:>6}/{planned[name]}  eval {result['eval_success']:.2f}  "
                         f"ETA {_eta(eta) if update < planned[name] else '-'}")
                self.bar.update(max(min(update, planned[name]) - self.done[name], 0))
                self.done[name] = max(self.done[name], min(update, planned[name]))
            (self.bar.write if show else print)(text)
            sys.stdout.flush()

        def on_trial_start(self, iteration, trials, trial, **info):
            self.seen.pop(trial.config["trial"]["name"], None)
            self.line(trial, "RUNNING")

        def on_trial_result(self, iteration, trials, trial, result, **info):
            self.line(trial, "RUNNING", result)

        def on_trial_complete(self, iteration, trials, trial, **info):
            self.line(trial, "DONE", trial.last_result or None)

        def on_trial_error(self, iteration, trials, trial, **info):
            self.line(trial, "ERROR")

        def on_trial_recover(self, iteration, trials, trial, **info):
            self.line(trial, "RETRYING")

        def on_experiment_end(self, trials, **info):
            self.bar.close()

    return Progress()


# --------------------------------------------------------------------------- the command
def run_sweep(spec: str | Path, out: str | Path, max_concurrent: int | None = None, address: str | None = None,
              max_failures: int = 3, progress: bool = True) -> dict:
    """Run the sweep file ``spec`` into ``out``; returns ``{"finished": [...], "failed": [...],
    "skipped": [...], "unfinished": [...]}`` (trial names; unfinished: the sweep was stopped).
    See the module docstring."""
    trials = load_spec(spec)
    test = load_test_spec(spec)
    out = Path(out).resolve()
    if max_concurrent is not None and (isinstance(max_concurrent, bool) or not isinstance(max_concurrent, int)
                                       or max_concurrent < 1):
        raise ValueError(f"--max-concurrent={max_concurrent!r}: give a positive number of trials at once")
    if isinstance(max_failures, bool) or not isinstance(max_failures, int) or max_failures < 0:
        raise ValueError(f"--max-failures={max_failures!r}: give a number of retries >= 0")
    out.mkdir(parents=True, exist_ok=True)
    states = plan(trials, out, test)
    atomic_write_text(out / "sweep.json", json.dumps(
        {"spec": str(Path(spec).resolve()), "trials": {t.name: t.options for t in trials}}, indent=2, sort_keys=True))
    skipped = [t.name for t in trials if states[t.name] == "finished"]
    todo = [t for t in trials if states[t.name] != "finished"]
    counts = {s: sum(v == s for v in states.values()) for s in ("finished", "partial", "new")}
    if not todo:
        print(f"sweep {out}: all {len(trials)} trials are finished; nothing to do")
        return {"finished": [], "failed": [], "skipped": skipped, "unfinished": []}
    print(f"sweep {out}: {len(trials)} trials: {counts['finished']} finished (skipped), "
          f"{counts['partial']} to resume, {counts['new']} to start")

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    import logging

    try:
        import ray
        from ray import tune
    except ImportError as exc:
        raise SystemExit(f"leo sweep: Ray Tune is not installed ({exc}); install the sweep extra: "
                         ".venv/bin/pip install -e '.[sweep]' (scripts/setup.sh does)") from None

    if address is None:
        cpus = max_concurrent or os.cpu_count() or 1
        # A worker has 60 s by default to start (import torch, escnn, pybullet) before Ray kills it and
        # starts another: on a busy laptop that never ends. And Ray starts workers 15 nice levels below
        # the driver; the trials are this command's work, so they run at its own priority (start it
        # with `nice` to yield to other work). On a cluster, give the head's `ray start` the same
        # --system-config (scripts/sweep.sbatch does).
        ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING,
                 configure_logging=True, _system_config={"worker_register_timeout_seconds": WORKER_START_S,
                                                         "worker_niceness": 0})
    else:
        ray.init(address=address, include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
    try:
        params = [{"name": t.name, "run_dir": str(out / t.name), "config": dataclasses.asdict(t.config),
                   "cwd": os.getcwd(), "test": test} for t in todo]
        for p in params:
            p["config"]["out"] = p["run_dir"]
        tuner = tune.Tuner(
            tune.with_resources(_tune_trainable, {"cpu": 1}),
            param_space={"trial": tune.grid_search(params)},
            tune_config=tune.TuneConfig(max_concurrent_trials=max_concurrent, reuse_actors=False,
                                        trial_name_creator=_tune_name, trial_dirname_creator=_tune_name),
            run_config=tune.RunConfig(
                name=f"sweep-{time.strftime('%Y%m%d-%H%M%S')}", storage_path=str(out / ".tune"), verbose=0,
                failure_config=tune.FailureConfig(max_failures=max_failures),
                callbacks=[_progress_callback(trials, out, progress)]))
        results = tuner.fit()
    finally:
        ray.shutdown()
    failed = sorted(r.config["trial"]["name"] for r in results if r.error is not None)
    for result in results:
        if result.error is not None:
            print(f"{result.config['trial']['name']}: failed after {max_failures} retries: "
                  f"{str(result.error).strip().splitlines()[-1]}", file=sys.stderr)
    finished = [t.name for t in todo if t.name not in failed and trial_finished(out / t.name)
                and has_test_eval(out / t.name, test)]
    unfinished = [t.name for t in todo if t.name not in failed and t.name not in finished]
    print(f"sweep {out}: {len(finished)} trials finished now, {len(skipped)} were already, {len(failed)} failed, "
          f"{len(unfinished)} unfinished" + ("; run the same command again to resume them" if failed or unfinished
                                             else ""))
    return {"finished": finished, "failed": failed, "skipped": skipped, "unfinished": unfinished}


def _tune_name(trial) -> str:
    return trial.config["trial"]["name"]


def _tune_trainable(config: dict) -> None:
    """Tune's entry point: ``config["trial"]`` is one trial's parameters (see ``run_trial``)."""
    run_trial(config["trial"])




