"""Training: a kill -9 mid-run then resume gives a continuous log; h-DQN path; config checks.

Tiny configs: 32 x 32 heightmaps, 8 x 8 patches and in-hand images, 4-step episodes."""
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from leo_tutorial.training import TrainConfig, latest_checkpoint, read_log, resume, train

TINY = dict(task="HB1", preset="cpu", heightmap_size=32, patch_size=8, in_hand_size=8, n_envs=2, max_steps=4,
            eval_episodes=2, progress=False)
REPO = Path(__file__).resolve().parents[1]


def _flags(options: dict) -> list[str]:
    return [item for key, value in options.items() for item in ("--" + key.replace("_", "-"), str(value))]


@pytest.mark.slow
def test_kill_9_then_resume_gives_continuous_log(tmp_path):
    run_dir = tmp_path / "run"
    options = dict(TINY, agent="leo-sdqfd", demos=1, updates=16, eval_every=2, checkpoint_every=4,
                   target_update=3, out=run_dir)
    command = [sys.executable, "-m", "leo_tutorial.cli", "train", *_flags(options)]
    process = subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 400  # a loaded 2-core machine starts escnn and pybullet slowly
        while latest_checkpoint(run_dir) is None:
            assert process.poll() is None, process.stderr.read().decode()[-2000:]
            assert time.time() < deadline, "no checkpoint within 400 s"
            time.sleep(0.05)
        time.sleep(0.3)  # run a little past the checkpoint, so the log may have rows to cut off
        os.kill(process.pid, signal.SIGKILL)
        process.wait()
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    killed_at = json.loads((run_dir / "checkpoints" / "latest.json").read_text())["step"]
    assert 4 <= killed_at < 16

    resume(run_dir)
    rows = read_log(run_dir)
    steps = [row["step"] for row in rows]
    assert steps == list(range(0, 17, 2))  # continuous, unique, to the same final step
    assert [r["env_steps"] for r in rows] == [2 * s for s in steps]
    with open(run_dir / "log.csv") as f:
        assert [int(r["step"]) for r in csv.DictReader(f)] == steps
    assert json.loads((run_dir / "checkpoints" / "latest.json").read_text())["step"] == 16
    assert rows[-1]["wall_time"] >= rows[1]["wall_time"]
    with pytest.raises(ValueError, match="resume"):
        train(TrainConfig(**dict(options, out=str(run_dir))))


@pytest.mark.slow
def test_hierarchical_agent_trains_and_evaluates(tmp_path):
    from leo_tutorial.training import load_agent

    run_dir = train(TrainConfig(**dict(TINY, agent="hsdqfd", demos=1, hdqn_reward="original", updates=3,
                                       pretrain_updates=1, eval_every=3, checkpoint_every=3, target_update=2,
                                       eval_episodes=1, out=str(tmp_path / "h"))))
    rows = read_log(run_dir)
    assert [r["step"] for r in rows] == [0, 3]
    assert set(rows[-1]) >= {"eval_success", "loss", "train_return", "goal_success_5", "wall_time"}
    agent, config = load_agent(run_dir)
    assert config.agent == "hsdqfd" and agent.top.q.shape == (7, 7)


def test_config_checks_and_epsilon():
    with pytest.raises(ValueError, match="leo-sdqfd"):
        TrainConfig(agent="leo").validate()
    with pytest.raises(ValueError, match="updates"):
        TrainConfig(updates=0).validate()
    with pytest.raises(ValueError, match="abstractor"):
        TrainConfig(abstractor="oracle").validate()
    config = TrainConfig(updates=100, epsilon_start=0.5, epsilon_end=0.1)
    assert [round(config.epsilon(s), 3) for s in (0, 25, 50, 90)] == [0.5, 0.3, 0.1, 0.1]
    assert config.epsilon(10, start_at=20) == 0.5
    preset = TrainConfig(**TINY).network_preset()
    assert (preset.heightmap_size, preset.patch_size, preset.in_hand_size) == (32, 8, 8)


def test_run_summary_reads_a_log(tmp_path):
    import dataclasses

    from leo_tutorial.training import run_summary

    config = TrainConfig(task="HB4", agent="sdqfd", demos=100, updates=1500, out=str(tmp_path))
    (tmp_path / "config.json").write_text(json.dumps(dataclasses.asdict(config)))
    with pytest.raises(ValueError, match="no rows"):
        (tmp_path / "log.jsonl").write_text("")
        run_summary(tmp_path)
    rows = [dict(step=s, env_steps=5 * s, eval_success=v, wall_time=10.0 * s)
            for s, v in ((0, 0.0), (500, 0.95), (1000, 0.5))]
    (tmp_path / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    summary = run_summary(tmp_path)
    assert summary["label"] == "SDQfD-100" and summary["task"] == "HB4"
    assert (summary["updates_done"], summary["updates_planned"], summary["env_steps"]) == (1000, 1500, 5000)
    assert (summary["final_success"], summary["best_success"], summary["best_at"]) == (0.5, 0.95, 500)
    assert summary["first_at_0.9"] == 500 and summary["wall_time_s"] == 10000.0
    assert run_summary(tmp_path, threshold=0.99)["first_at_0.99"] is None


def test_cli_autocast_none_means_fp32_and_labels_say_so():
    """`leo train --autocast none` once parsed to None (= the preset's bf16): it must mean fp32."""
    import dataclasses

    from leo_tutorial.cli import build_parser
    from leo_tutorial.training import run_label

    fields = {f.name for f in dataclasses.fields(TrainConfig)}

    def config_of(*flags):
        args = build_parser().parse_args(["train", *flags])
        return TrainConfig(**{k: v for k, v in vars(args).items() if k in fields})

    for word in ("none", "fp32"):
        config = config_of("--autocast", word)
        assert config.network_preset().autocast_dtype is None
        assert run_label(config) == "LEO-SDQfD-5 [true abstractor] {cpu-film, fp32}"
    assert config_of().network_preset().autocast_dtype == "bfloat16"
    assert config_of("--autocast", "bfloat16").network_preset().autocast_dtype == "bfloat16"
    assert run_label(config_of("--preset", "cpu-wide", "--equivariant", "false")) == \
        "LEO-SDQfD-5 [true abstractor] {cpu-wide, plain CNN}"
    assert run_label(config_of()) == "LEO-SDQfD-5 [true abstractor]"  # the default preset is not named
    assert run_label(config_of("--preset", "cpu")) == "LEO-SDQfD-5 [true abstractor] {cpu}"
    assert run_label(config_of("--abstractor", "invariant", "--outlier-detector", "d.npz")) == \
        "LEO-SDQfD-5 {cpu-film, outlier detector}"
    from leo_tutorial.networks import DEFAULT_PRESET

    assert TrainConfig.preset == DEFAULT_PRESET
    with pytest.raises(ValueError, match="fp32"):
        config_of("--autocast", "half").network_preset()


def test_run_label_names_a_near_miss_abstractor(tmp_path):
    """Runs with an abstractor trained on near-miss scenes are never averaged with the paper's."""
    from leo_tutorial.abstractor import build_abstractor, save_abstractor
    from leo_tutorial.training import run_label

    tiny = {"heightmap": (1, 1, 1, 1, 1), "in_hand": (2, 2, 2), "fc": (4, 4)}
    model = build_abstractor("HB1", "cpu", True, tiny, 0)
    plain = save_abstractor(model, tmp_path / "plain.pt", task="HB1", preset="cpu", near_miss_episodes=0)
    near = save_abstractor(model, tmp_path / "near.pt", task="HB1", preset="cpu", near_miss_episodes=50)
    base = dict(task="HB1", abstractor="invariant", demos=5)
    assert run_label(TrainConfig(**base, abstractor_path=str(plain))) == "LEO-SDQfD-5"
    assert run_label(TrainConfig(**base, abstractor_path=str(near))) == "LEO-SDQfD-5 {cpu-film, near-miss abstractor}"
    both = save_abstractor(model, tmp_path / "both.pt", task="HB1", preset="cpu", near_miss_episodes=5,
                           perturbed_episodes=5)
    assert run_label(TrainConfig(**base, abstractor_path=str(both))) == "LEO-SDQfD-5 {cpu-film, off-path abstractor}"
    seen = save_abstractor(model, tmp_path / "seen.pt", task="HB1", preset="cpu", near_miss_episodes=5,
                           visited_states=300)
    assert run_label(TrainConfig(**base, abstractor_path=str(seen))) == "LEO-SDQfD-5 {cpu-film, on-policy abstractor}"


@pytest.mark.slow
def test_an_agent_can_be_evaluated_with_another_abstractor(tmp_path, capsys):
    """``load_agent(ckpt, abstractor_path=...)`` / ``leo eval --abstractor-path``: the same trained
    networks, goals from another C(s); runs without a learned abstractor refuse it by name."""
    import torch

    from leo_tutorial.abstractor import StateAbstractor, save_abstractor
    from leo_tutorial.cli import main
    from leo_tutorial.training import load_agent

    tiny = {"heightmap": (1, 1, 1, 1, 1), "in_hand": (2, 2, 2), "fc": (4, 4)}
    paths = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        model = StateAbstractor(3, 32, 8, True, tiny)
        paths.append(str(save_abstractor(model, tmp_path / f"c{seed}.pt", task="HB1", preset="cpu")))
    run_dir = train(TrainConfig(**dict(TINY, agent="leo-sdqfd", demos=1, updates=2, eval_every=2, eval_episodes=1,
                                       abstractor="invariant", abstractor_path=paths[0], out=str(tmp_path / "r"))))
    agent, config = load_agent(run_dir, abstractor_path=paths[1])
    assert config.abstractor_path == paths[1] and load_agent(run_dir)[1].abstractor_path == paths[0]
    capsys.readouterr()
    assert main(["eval", str(run_dir), "--episodes", "1", "--n-envs", "1", "--abstractor-path", paths[1]]) == 0
    printed = capsys.readouterr().out
    assert 0.0 <= json.loads(printed[printed.index("{"):])["success_rate"] <= 1.0
    true_run = train(TrainConfig(**dict(TINY, agent="leo-sdqfd", demos=1, updates=2, eval_every=2, eval_episodes=1,
                                        abstractor="true", out=str(tmp_path / "t"))))
    with pytest.raises(ValueError, match="abstractor_path=.*true"):
        load_agent(true_run, abstractor_path=paths[1])


def test_learning_rate_schedule_and_its_checks(tmp_path):
    import dataclasses

    from leo_tutorial.training import extend, run_label

    constant = TrainConfig(updates=100)
    lr = constant.network_preset().lr
    assert constant.learning_rate(0) == constant.learning_rate(99) == lr
    config = TrainConfig(updates=100, lr_end=lr / 10)
    assert config.learning_rate(50) == lr and config.learning_rate(100) == pytest.approx(lr / 10)
    assert config.learning_rate(75) == pytest.approx(lr * 0.55)
    early = TrainConfig(updates=100, lr_end=lr / 10, lr_decay_start=0)
    assert early.learning_rate(50) == pytest.approx(lr * 0.55)
    assert "to 0.0001" in run_label(TrainConfig(task="HB4", lr_end=1e-4)) and "lr" not in run_label(constant)
    for bad in (dict(lr_end=0.0), dict(lr_end=-1e-4), dict(lr_end="1e-4"), dict(lr_decay_start=100),
                dict(lr_decay_start=-1), dict(lr_decay_start=True)):
        with pytest.raises(ValueError, match="lr_"):
            TrainConfig(updates=100, **bad).validate()
    # extending a run keeps the decay's start where it was (half the old total), as epsilon's
    (tmp_path / "config.json").write_text(json.dumps(dataclasses.asdict(config)))
    assert extend(tmp_path, 200).lr_decay_start == 50


def test_learning_rate_reaches_the_optimiser(tmp_path):
    run_dir = train(TrainConfig(**dict(TINY, agent="sdqfd", demos=1, updates=4, eval_every=4, checkpoint_every=4,
                                       eval_episodes=1, lr_end=1e-6, lr_decay_start=0, out=str(tmp_path / "r"))))
    from leo_tutorial.training import load_agent

    agent, _ = load_agent(run_dir)
    # the last update (step 3 of 4) ran at 3/4 of the way down to lr_end
    expected = TrainConfig(**dict(TINY, updates=4, lr_end=1e-6, lr_decay_start=0)).learning_rate(3)
    assert agent.learner.optimizer.param_groups[0]["lr"] == pytest.approx(expected)


@pytest.mark.slow
def test_snapshots_are_kept_and_evaluate_like_the_checkpoint(tmp_path):
    from leo_tutorial.training.evaluate import evaluate
    from leo_tutorial.training import load_agent

    run_dir = train(TrainConfig(**dict(TINY, agent="leo-sdqfd", demos=1, updates=4, eval_every=2, checkpoint_every=2,
                                       snapshot_every=2, eval_episodes=1, out=str(tmp_path / "r"))))
    snaps = sorted((run_dir / "snapshots").glob("step_*.pt"))
    assert [p.name for p in snaps] == ["step_00000002.pt", "step_00000004.pt"]
    full, _ = load_agent(run_dir)  # the latest checkpoint: step 4
    light, config = load_agent(snaps[-1])
    assert snaps[-1].stat().st_size < 0.5 * (latest_checkpoint(run_dir) / "state.pt").stat().st_size
    results = [evaluate(a, config.task, 2, 123, n_envs=1, max_steps=config.max_steps) for a in (full, light)]
    assert results[0] == results[1]
    with pytest.raises(FileNotFoundError, match="snapshots"):
        load_agent(tmp_path / "nothing.pt")
    with pytest.raises(ValueError, match="snapshot_every"):
        TrainConfig(snapshot_every=0).validate()


@pytest.mark.slow
def test_leo_select_chooses_on_validation_seeds_and_tests_the_choice_and_the_last(tmp_path, monkeypatch):
    """`leo select` (was results/hb4/select_and_test.py): every snapshot from --from on plays the
    validation seeds; the best (the later on a tie) and the last play the test seeds."""
    import leo_tutorial.training.selection as selection
    from leo_tutorial.cli import main

    run_dir = train(TrainConfig(**dict(TINY, agent="sdqfd", demos=1, updates=4, eval_every=4, checkpoint_every=4,
                                       snapshot_every=2, out=str(tmp_path / "run"))))
    assert sorted(selection.snapshots_of(run_dir)) == [2, 4]
    played = []
    real_play = selection.play

    def fake_play(checkpoint, episodes, seed, abstractor_path=None):
        played.append((Path(checkpoint).name, episodes, seed))
        result = real_play(checkpoint, 1, seed, abstractor_path)  # a real greedy episode, scored as below
        result["success_rate"] = {"step_00000002.pt": 0.5, "step_00000004.pt": 0.25}[Path(checkpoint).name] \
            if seed == selection.VALIDATION_SEED else result["success_rate"]
        return result

    monkeypatch.setattr(selection, "play", fake_play)
    out = tmp_path / "select.json"
    assert main(["select", str(run_dir), "--val-episodes", "3", "--test-episodes", "2", "--out", str(out)]) == 0
    record = json.loads(out.read_text())
    assert played == [("step_00000002.pt", 3, 4_000_000), ("step_00000004.pt", 3, 4_000_000),
                      ("step_00000002.pt", 2, 2_000_000), ("step_00000004.pt", 2, 2_000_000)]
    assert record["selected"]["step"] == 2 and record["last"]["step"] == 4
    assert record["validation"]["2"]["success_rate"] == 0.5 and record["test_seed"] == 2_000_000
    played.clear()
    record = selection.select_and_test(run_dir, start=3, val_episodes=1, test_episodes=1, log=lambda line: None)
    assert record["selected"]["step"] == record["last"]["step"] == 4 and len(played) == 2  # chosen = last: once
    with pytest.raises(ValueError, match="no snapshots at or after update 5"):
        selection.select_and_test(run_dir, start=5)
    with pytest.raises(ValueError, match="val_episodes=0 must be a positive int"):
        selection.select_and_test(run_dir, val_episodes=0)


@pytest.mark.slow
def test_leo_visited_records_the_agents_states_with_their_true_labels(tmp_path, capsys):
    """`leo visited` (was results/hb4/visited.py): every state of the greedy episodes, with the env's
    true abstract state and the agent's, in an npz that `leo abstractor train --visited` reads."""
    import numpy as np

    from leo_tutorial.abstractor import visited_scenes
    from leo_tutorial.cli import main
    from leo_tutorial.training.visited import FIELDS

    run_dir = train(TrainConfig(**dict(TINY, agent="leo-sdqfd", demos=1, updates=2, eval_every=2, checkpoint_every=2,
                                       out=str(tmp_path / "run"))))
    out = tmp_path / "v" / "visited.npz"
    assert main(["visited", str(run_dir), "--episodes", "2", "--seed", "7", "--out", str(out)]) == 0
    data = np.load(out)
    assert set(data.files) == set(FIELDS)
    n = len(data["t"])
    assert n >= 2 and sorted(set(data["episode"].tolist())) == [0, 1] and data["heightmaps"].shape[0] == n
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["states"] == n and report["episodes"] == 2 and report["seed"] == 7
    assert report["agreement_agent"] == 1.0  # the true abstractor labels every state right
    scenes = visited_scenes(out, data["heightmaps"].shape[-1], data["in_hands"].shape[-1])
    assert len(scenes["labels"]) == n
    assert main(["visited", str(run_dir), "--out", str(tmp_path / "x.json")]) != 0
    assert "give a .npz file" in capsys.readouterr().err
