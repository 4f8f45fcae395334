"""`leo sweep` on a local Ray: 2 tiny trials (LEO-SDQfD and SDQfD) on 2 workers, one worker SIGKILLed
mid-trial; the sweep ends with 2 complete runs whose logs equal the same trials run one by one with `leo train`
(wall_time, the one column that measures time, left out); a re-run does nothing and says so.

Tiny configs as in test_train (32 px heightmaps, 4-step episodes, 2 envs)."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from leo_tutorial.training.sweep import expand, load_spec, plan
from leo_tutorial.training import is_finished, read_log

REPO = Path(__file__).resolve().parents[1]
SPEC = """
[defaults]
preset = "cpu"
heightmap_size = 32
patch_size = 8
in_hand_size = 8
n_envs = 2
max_steps = 4
eval_episodes = 2
demos = 1
updates = 16
eval_every = 2
checkpoint_every = 4
target_update = 3

[[trials]]
tasks = ["HB1"]
agents = ["leo-sdqfd", "sdqfd"]
seeds = [0]
"""


def _rows(run_dir):
    return [{k: v for k, v in row.items() if k != "wall_time"} for row in read_log(run_dir)]


def _leo(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "leo_tutorial.cli", *map(str, args)], cwd=REPO, text=True,
                          capture_output=True, **kwargs)


def _is_ray_worker(pid: int) -> bool:
    try:
        return b"default_worker" in Path(f"/proc/{pid}/cmdline").read_bytes() or \
            Path(f"/proc/{pid}/comm").read_text().startswith("ray::")
    except OSError:
        return False


@pytest.mark.slow
def test_sweep_survives_a_killed_worker_and_equals_one_by_one_runs(tmp_path):
    spec, out = tmp_path / "tiny.toml", tmp_path / "sweep"
    spec.write_text(SPEC)
    trials = load_spec(spec)
    assert len(trials) == 2
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    log = open(tmp_path / "sweep.out", "w")
    sweep = subprocess.Popen([sys.executable, "-m", "leo_tutorial.cli", "sweep", str(spec), "--out", str(out),
                              "--max-concurrent", "2", "--no-progress"], cwd=REPO, stdout=log,
                             stderr=subprocess.STDOUT, env=env)
    killed = None
    try:
        deadline = time.time() + 900  # Ray's start and escnn's import are slow on a loaded 2-core machine
        while killed is None:
            assert sweep.poll() is None, (tmp_path / "sweep.out").read_text()[-3000:]
            assert time.time() < deadline, "no trial reached a checkpoint in 900 s"
            for trial in trials:
                run_dir = out / trial.name
                pointer, attempts = run_dir / "checkpoints" / "latest.json", run_dir / "sweep_attempts.jsonl"
                if not (pointer.exists() and attempts.exists()):
                    continue
                step = json.loads(pointer.read_text())["step"]
                pid = json.loads(attempts.read_text().splitlines()[-1])["pid"]
                if 4 <= step < 16 and _is_ray_worker(pid):
                    os.kill(pid, signal.SIGKILL)
                    killed = (trial, step)
                    break
            time.sleep(0.05)
        assert sweep.wait(timeout=1200) == 0, (tmp_path / "sweep.out").read_text()[-3000:]
    finally:
        if sweep.poll() is None:
            sweep.kill()
        log.close()
    output = (tmp_path / "sweep.out").read_text()
    trial, step = killed
    assert "RETRYING" in output or "ERROR" in output, output[-3000:]

    # the killed trial resumed from its own checkpoint (not from scratch), in a new worker
    attempts = [json.loads(line) for line in (out / trial.name / "sweep_attempts.jsonl").read_text().splitlines()]
    assert len(attempts) == 2 and attempts[1]["from_update"] >= step >= 4
    assert attempts[1]["pid"] != attempts[0]["pid"]
    for other in trials:
        if other != trial:
            assert len((out / other.name / "sweep_attempts.jsonl").read_text().splitlines()) == 1
    # 2 complete runs, each log equal to the same trial run alone with `leo train`
    reference = tmp_path / "one_by_one"
    for pair in (trials,):  # both at once: one per core, as in the sweep
        runs = []
        for t in pair:
            assert is_finished(out / t.name)
            flags = [str(item) for key, value in t.options.items() for item in ("--" + key.replace("_", "-"), value)]
            runs.append(subprocess.Popen([sys.executable, "-m", "leo_tutorial.cli", "train", *flags, "--progress",
                                          "false", "--out", str(reference / t.name)], cwd=REPO,
                                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        for run in runs:
            _, err = run.communicate(timeout=900)
            assert run.returncode == 0, err[-2000:]
    for t in trials:
        ours, alone = _rows(out / t.name), _rows(reference / t.name)
        assert [r["step"] for r in ours] == list(range(0, 17, 2))
        assert ours == alone, t.name

    # a re-run of the finished sweep does nothing and says so, without starting Ray
    before = {t.name: (out / t.name / "log.jsonl").read_bytes() for t in trials}
    experiments = sorted((out / ".tune").iterdir())
    again = _leo("sweep", spec, "--out", out, "--max-concurrent", "2", timeout=300, env=env)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "all 2 trials are finished; nothing to do" in again.stdout
    assert {t.name: (out / t.name / "log.jsonl").read_bytes() for t in trials} == before
    assert sorted((out / ".tune").iterdir()) == experiments


def test_sweep_file_errors_and_names():
    base = {"defaults": {"updates": 100}, "trials": [{"tasks": ["HB1"], "agents": ["dqn"], "seeds": [0]}]}
    (trial,) = expand(base)
    # names are stable: the same sweep file names the same folders on any day (a re-run finds them)
    assert trial.name == "HB1_dqn-100_s0_cde75d" and trial.config.threads == 1
    # the name does not depend on updates / threads (a sweep file may raise its budget)
    assert expand({"defaults": {"updates": 500, "threads": 2}, "trials": base["trials"]})[0].name == trial.name
    two = expand({"trials": [{"tasks": ["HB1"], "agents": ["hsdqfd"], "seeds": [0, 1],
                              "hdqn_reward": ["original", "modified"]}]})
    assert len(two) == 4 and len({t.name for t in two}) == 4
    for spec, message in (
            ({"trials": [{"tasks": ["HB1"], "agents": ["dqn"]}]}, "missing \\['seeds'\\]"),
            ({"trials": [{"tasks": ["HB1"], "agents": ["dqn"], "seeds": [0], "learning_rate": 1}]}, "unknown option 'learning_rate'"),
            ({"trials": [{"tasks": ["HB1"], "agents": ["dqn"], "seeds": [0], "out": "x"}]}, "'out' is set by the sweep"),
            ({"trials": [{"tasks": ["HB9"], "agents": ["dqn"], "seeds": [0]}]}, "task='HB9'"),
            ({"trials": [{"tasks": ["HB1"], "agents": ["dqn"], "seeds": []}]}, "seeds is an empty list"),
            ({"trials": base["trials"] * 2}, "already in block #1"),
            ({"defaults": {}}, "no \\[\\[trials\\]\\] block"),
            ({"trial": []}, "unknown top-level key")):
        with pytest.raises(ValueError, match=message):
            expand(spec)


def test_sweep_refuses_a_folder_with_another_run(tmp_path):
    import dataclasses

    (trial,) = expand({"trials": [{"tasks": ["HB1"], "agents": ["dqn"], "seeds": [0], "updates": 10}]})
    (tmp_path / trial.name).mkdir()
    other = dataclasses.replace(trial.config, target_update=7)
    (tmp_path / trial.name / "config.json").write_text(json.dumps(dataclasses.asdict(other)))
    with pytest.raises(ValueError, match="other settings \\(target_update\\)"):
        plan([trial], tmp_path)
    assert plan(expand({"trials": [{"tasks": ["HB2"], "agents": ["dqn"], "seeds": [0]}]}), tmp_path) == \
        {expand({"trials": [{"tasks": ["HB2"], "agents": ["dqn"], "seeds": [0]}]})[0].name: "new"}


@pytest.mark.slow
def test_sweep_test_table_evaluates_finished_trials_on_held_out_seeds(tmp_path):
    """A ``[test]`` table: a trial that reached its updates plays that many greedy episodes of its final
    checkpoint on the test seeds and writes test_eval.json; until then plan() calls it partial, and a
    re-run of a finished trial evaluates it without training anything."""
    import dataclasses

    from leo_tutorial.training import sweep

    spec = tmp_path / "tiny.toml"
    spec.write_text(SPEC.replace('agents = ["leo-sdqfd", "sdqfd"]', 'agents = ["sdqfd"]')
                    + "\n[test]\nepisodes = 2\nseed = 2000000\n")
    (trial,) = load_spec(spec)
    test = sweep.load_test_spec(spec)
    assert test == {"episodes": 2, "seed": 2_000_000}
    reported = []
    out = tmp_path / "sweep"
    params = {"run_dir": str(out / trial.name), "config": dict(dataclasses.asdict(trial.config),
                                                               out=str(out / trial.name)),
              "cwd": str(REPO), "test": test}
    sweep.train_trial(params, reported.append)
    run_dir = out / trial.name
    saved = json.loads((run_dir / "test_eval.json").read_text())
    assert saved["episodes"] == 2 and saved["seed"] == 2_000_000 and saved["update"] == 16
    assert 0.0 <= saved["success_rate"] <= 1.0
    assert plan([trial], out, test) == {trial.name: "finished"}
    assert plan([trial], out) == {trial.name: "finished"}
    log = (run_dir / "log.jsonl").read_bytes()
    (run_dir / "test_eval.json").unlink()
    assert plan([trial], out, test) == {trial.name: "partial"}
    sweep.train_trial(params, reported.append)  # finished: evaluates only
    assert (run_dir / "log.jsonl").read_bytes() == log
    assert json.loads((run_dir / "test_eval.json").read_text()) == saved  # same seeds, same greedy agent
    assert reported and reported[-1]["update"] == 16
    for bad, message in (("[test]\nepisodes = 0\n", "episodes=0 must be a positive int"),
                         ("[test]\nseeds = 3\n", "give only episodes = N and seed = S"),
                         ('[test]\nseed = "x"\n', "seed='x' must be a non-negative int")):
        spec.write_text(SPEC + "\n" + bad)
        with pytest.raises(ValueError, match=message):
            sweep.load_test_spec(spec)


@pytest.mark.slow
def test_a_finished_trial_copied_without_its_weights_stays_finished(tmp_path):
    """A clean clone holds a trial's record (config, logs, test_eval.json) but not its checkpoints:
    plan() must still call it finished, or a re-run would train it again from update 0 over its
    logs. A copy stopped midway without weights has nothing to resume from (partial, 0 updates)."""
    import dataclasses
    import shutil

    from leo_tutorial.training import sweep

    spec = tmp_path / "tiny.toml"
    spec.write_text(SPEC.replace('agents = ["leo-sdqfd", "sdqfd"]', 'agents = ["sdqfd"]')
                    + "\n[test]\nepisodes = 2\nseed = 2000000\n")
    (trial,) = load_spec(spec)
    test = sweep.load_test_spec(spec)
    out = tmp_path / "sweep"
    params = {"run_dir": str(out / trial.name), "config": dict(dataclasses.asdict(trial.config),
                                                               out=str(out / trial.name)),
              "cwd": str(REPO), "test": test}
    reported = []
    sweep.train_trial(params, reported.append)
    assert plan([trial], out, test) == {trial.name: "finished"}
    clone = tmp_path / "clone"
    (clone / trial.name).mkdir(parents=True)
    for name in ("config.json", "log.jsonl", "log.csv", "test_eval.json"):
        shutil.copy(out / trial.name / name, clone / trial.name / name)
    assert sweep.trial_updates(clone / trial.name) == 16
    assert plan([trial], clone, test) == {trial.name: "finished"}
    log = (clone / trial.name / "log.jsonl").read_bytes()
    sweep.train_trial(dict(params, run_dir=str(clone / trial.name)), reported.append)  # only reports; trains nothing
    assert (clone / trial.name / "log.jsonl").read_bytes() == log
    # without its test evaluation and without weights it cannot be tested here: a clear refusal
    (clone / trial.name / "test_eval.json").unlink()
    assert plan([trial], clone, test) == {trial.name: "partial"}
    with pytest.raises(ValueError, match="weights are not here"):
        sweep.train_trial(dict(params, run_dir=str(clone / trial.name)), reported.append)
    # a record stopped midway (the log's last update short of the plan) counts 0 updates
    rows = (clone / trial.name / "log.jsonl").read_text().splitlines()
    (clone / trial.name / "log.jsonl").write_text("\n".join(rows[:-1]) + "\n")
    assert sweep.trial_updates(clone / trial.name) == 0
