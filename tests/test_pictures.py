"""The system diagram (leo_tutorial.diagram) and the greedy agent's strip (leo_tutorial.pictures)."""
from __future__ import annotations

import matplotlib

matplotlib.use("agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from leo_tutorial.diagram import BOXES, system_diagram  # noqa: E402

NAMES = ["state", "abstractor", "abstract_state", "goal", "q_xy", "argmax", "patch", "q_theta", "action"]


def test_system_diagram_draws_every_box_and_arrow():
    fig = system_diagram()
    ax = fig.axes[0]
    boxes = {t.get_gid(): t.get_text() for t in ax.texts if t.get_gid()}
    assert list(boxes) == NAMES == list(BOXES)
    assert "C(s)" in boxes["abstractor"] and "max(s̄ − 1, 0)" in boxes["goal"]
    assert "D4" in boxes["q_xy"] and "C_N" in boxes["q_theta"]
    arrows = [t for t in ax.texts if getattr(t, "arrow_patch", None) is not None]
    assert len(arrows) == len(NAMES)  # eight along the chain, one for the environment's loop back
    fig.canvas.draw()  # layout runs without error
    plt.close(fig)


def test_system_diagram_draws_into_given_axes_and_rejects_non_axes():
    fig, (left, right) = plt.subplots(1, 2)
    assert system_diagram(ax=right) is fig
    assert not right.axison and len(right.texts) > len(NAMES) and not left.texts
    plt.close(fig)
    with pytest.raises(TypeError, match="matplotlib Axes"):
        system_diagram(ax="axes")


def _tiny_agent(name="leo-sdqfd"):
    import dataclasses

    import torch

    from leo_tutorial.agent import make_agent
    from leo_tutorial.networks import get_preset

    torch.manual_seed(0)
    return make_agent(name, "HB1", dataclasses.replace(get_preset("cpu"), name="tiny", heightmap_size=32,
                                                       patch_size=8, in_hand_size=8), demos=1)


def test_agent_strip_draws_the_evaluated_episode_step_by_step():
    from leo_tutorial.training.evaluate import evaluate
    from leo_tutorial.pictures import agent_strip

    agent = _tiny_agent()
    fig = agent_strip(agent, "HB1", seed=7, max_steps=3)
    steps = fig.episode["steps"]
    assert 1 <= len(steps) <= 3 and len(fig.axes) == len(steps) + 1
    assert [s["step"] for s in steps] == list(range(len(steps)))
    # the strip's episode is exactly the one evaluate plays and scores for that seed
    again = evaluate(agent, "HB1", episodes=1, seed=7, n_envs=1, max_steps=3)
    assert fig.episode["result"] == again
    for ax, step in zip(fig.axes, steps):
        (cross,) = ax.lines  # the action's pixel, marked at (col, row)
        assert (cross.get_xdata()[0], cross.get_ydata()[0]) == (step["action"][1], step["action"][0])
        assert ("place" if step["obs"]["holding"] else "pick") in ax.get_title()
        assert f"s̄={step['info']['abstract_state']}" in ax.get_title() and f"g={step['goal']}" in ax.get_title()
    assert fig.axes[-1].get_title().startswith("end: ") and "HB1" in fig.get_suptitle()
    plt.close(fig)


def test_evaluate_on_step_hook_and_bad_arguments():
    from leo_tutorial.training.evaluate import evaluate
    from leo_tutorial.pictures import greedy_episode

    agent = _tiny_agent("dqn")
    seen = []
    result = evaluate(agent, "HB1", episodes=2, seed=3, n_envs=2, max_steps=2, on_step=seen.append)
    assert sorted({s["episode"] for s in seen}) == [0, 1] and result["mean_steps"] == len(seen) / 2
    for s in seen:
        assert s["next_obs"]["heightmap"].shape == (1, 32, 32) and len(s["action"]) == 3
    with pytest.raises(TypeError, match="on_step"):
        evaluate(agent, "HB1", episodes=1, n_envs=1, max_steps=1, on_step="print")
    with pytest.raises(ValueError, match="max_steps=0"):
        greedy_episode(agent, "HB1", max_steps=0)


# ---------------------------------------------------------------- the shipped trained agent
SHIPPED_HB1 = "HB1_leo-sdqfd-5_cpu-film_step500"


def test_shipped_hb1_agent_loads_from_any_directory_and_acts(tmp_path, monkeypatch):
    import numpy as np

    from leo_tutorial.env import make_env
    from leo_tutorial.pictures import SHIPPED, load_shipped_agent, q_map_viewer, shipped_names

    assert SHIPPED_HB1 in shipped_names()
    weights = list((SHIPPED / SHIPPED_HB1 / "snapshots").glob("step_*.pt.xz"))
    assert len(weights) == 1 and weights[0].stat().st_size < 6_000_000
    monkeypatch.chdir(tmp_path)  # a notebook's or a test's own folder: repo paths still resolve
    agent, config = load_shipped_agent(SHIPPED_HB1)
    assert (config.task, config.agent, config.demos, config.preset) == ("HB1", "leo-sdqfd", 5, "cpu-film")
    assert agent.abstractor_kind == "invariant" and agent.uses_goals
    env = make_env("HB1", heightmap_size=agent.preset.heightmap_size, in_hand_size=agent.preset.in_hand_size)
    try:
        obs, info = env.reset(seed=1_000_000)
    finally:
        env.close()
    s = int(agent.abstract_state(obs["heightmap"][None], obs["in_hand"][None], [info])[0])
    goal = int(agent.choose_goals(np.array([s]))[0])
    action = agent.act(obs["heightmap"][None], obs["in_hand"][None], np.array([obs["holding"]]), np.array([s]),
                       np.array([goal]))[0]
    size = agent.preset.heightmap_size
    assert 0 <= action[0] < size and 0 <= action[1] < size and 0 <= action[2] < agent.preset.n_rotations
    # the Q-map viewer on the trained nets (fp32): its best pixel is the greedy action's pixel
    # wherever acting runs in fp32 too (a CPU without fast bf16, as here)
    from leo_tutorial.networks.presets import cpu_has_fast_bf16

    viewer = q_map_viewer(agent, obs, s, goal)
    if agent.preset.autocast_dtype is None or not cpu_has_fast_bf16():
        assert viewer.best_pixel() == (action[0], action[1])
    fig = viewer.figure()
    assert len(fig.axes) == 3  # map, its colour bar, the Q_theta bars
    plt.close(fig)
    with pytest.raises(ValueError, match="abstract_state= and goal="):
        q_map_viewer(agent, obs)


def test_shipped_agent_errors_name_the_missing_file(tmp_path, monkeypatch):
    import leo_tutorial.pictures as pictures

    monkeypatch.setattr(pictures, "SHIPPED", tmp_path)
    with pytest.raises(FileNotFoundError, match="no shipped checkpoint 'nothing'"):
        pictures.load_shipped_agent("nothing")
    (tmp_path / "half").mkdir()
    with pytest.raises(FileNotFoundError, match=r"half.config\.json"):
        pictures.load_shipped_agent("half")
    (tmp_path / "half" / "config.json").write_text("{}")
    with pytest.raises(FileNotFoundError, match=r"exactly one weights file .*snapshots.step_<N>\.pt\.xz"):
        pictures.load_shipped_agent("half")
    with pytest.raises(FileNotFoundError, match="no checkpoint at"):
        pictures.load_repo_agent("results/no/such/run")


def test_committed_hb4_checkpoint_loads_from_any_directory(tmp_path, monkeypatch):
    """The HB4 strip's agent (studies/pictures/make_strips.py): a committed compressed checkpoint
    whose config names a committee of three abstractors by repo-relative paths."""
    from leo_tutorial.pictures import load_repo_agent

    monkeypatch.chdir(tmp_path)
    agent, config = load_repo_agent("results/runs/hb4-leo-sdqfd-25-committee-s0-filmwide/run/checkpoints/step_00001000")
    assert (config.task, config.agent, config.preset, config.demos) == ("HB4", "leo-sdqfd", "cpu-film-wide", 25)
    assert type(agent.abstract_state).__name__ == "CommitteeAbstractState" and len(agent.abstract_state.members) == 3
