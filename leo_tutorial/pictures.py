"""Pictures of what an agent does: one greedy episode, step by step.

    from leo_tutorial.pictures import agent_strip
    fig = agent_strip(agent, "HB1", seed=1_000_000, max_steps=10)

The episode is played by :func:`leo_tutorial.training.evaluate.evaluate` (one episode, one env, greedy,
the same scene as episode 0 of an evaluation with that seed), which hands each step to the strip
through its ``on_step`` hook, so the picture shows exactly what an evaluation measures.

Trained agents to draw, without training one first:

    agent, config = load_shipped_agent("HB1_leo-sdqfd-5_cpu-film_step500")   # results/checkpoints/
    agent, config = load_repo_agent("results/runs/<run>/run/checkpoints/step_00001000")

Both work from any working directory (a notebook's, a test's temporary one): the paths in the
run's ``config.json`` (its abstractor checkpoints) are read relative to the repository root.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from leo_tutorial.plots import plt, show_heightmap

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from leo_tutorial.agent import Agent
    from leo_tutorial.training.config import TrainConfig
    from leo_tutorial.widgets import QMapViewer

ROOT = Path(__file__).resolve().parents[1]
#: Small trained agents shipped with the course: one folder each, laid out like a run directory
#: (``config.json``, ``snapshots/step_<N>.pt.xz``: the run's weights-only snapshot, xz-compressed,
#: 9.3 MB -> 0.4 MB, since escnn's sampled filter bases are most of it) plus ``README.md`` and
#: ``record.json`` (the command that trained it, its wall time and evaluations).
SHIPPED = ROOT / "results" / "checkpoints"


def load_repo_agent(checkpoint: str | Path) -> tuple[Agent, TrainConfig]:
    """``(agent, config)`` from a checkpoint inside this repository, as
    :func:`leo_tutorial.training.load_agent` reads it (a run directory, a ``checkpoints/step_N``
    folder or a ``snapshots/step_N.pt`` file), with relative paths (``checkpoint`` itself when
    it is not found from the working directory, and the run's ``abstractor_path``) taken
    relative to the repository root."""
    from leo_tutorial.training.checkpoints import load_agent

    path = Path(checkpoint)
    if not path.is_absolute() and not path.exists():
        path = ROOT / path
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint at {checkpoint!s} (nor at {path})")
    here = os.getcwd()
    os.chdir(ROOT)  # load_agent opens config.json's relative abstractor paths from the working directory
    try:
        return load_agent(path.resolve())
    finally:
        os.chdir(here)


def shipped_names() -> list[str]:
    """The names :func:`load_shipped_agent` accepts (folders under ``results/checkpoints/``)."""
    return sorted(p.name for p in SHIPPED.glob("*") if (p / "config.json").exists())


def load_shipped_agent(name: str = "HB1_leo-sdqfd-5_cpu-film_step500") -> tuple[Agent, TrainConfig]:
    """``(agent, config)``: the shipped trained agent ``results/checkpoints/<name>/``, ready to
    act greedily (its weights ``snapshots/step_<N>.pt.xz``, its run's settings ``config.json``).
    The snapshot is unpacked into a temporary run directory that ``train.load_agent`` reads
    (so ``leo eval`` reads the same after ``xz -dk``). FileNotFoundError names what is missing."""
    import lzma
    import shutil
    import tempfile

    folder = SHIPPED / str(name)
    if not folder.is_dir():
        raise FileNotFoundError(f"no shipped checkpoint {name!r}: {folder} is missing; "
                                f"shipped: {shipped_names() or 'none'}")
    if not (folder / "config.json").is_file():
        raise FileNotFoundError(f"shipped checkpoint {name!r} lacks its run settings {folder / 'config.json'}")
    packed = sorted((folder / "snapshots").glob("step_*.pt.xz"))
    if len(packed) != 1:
        raise FileNotFoundError(f"shipped checkpoint {name!r} needs exactly one weights file "
                                f"{folder / 'snapshots' / 'step_<N>.pt.xz'}; found {[p.name for p in packed]}")
    with tempfile.TemporaryDirectory(prefix="leo_shipped_") as tmp:
        run_dir = Path(tmp)
        shutil.copy(folder / "config.json", run_dir / "config.json")
        (run_dir / "snapshots").mkdir()
        weights = run_dir / "snapshots" / packed[0].name[: -len(".xz")]
        weights.write_bytes(lzma.decompress(packed[0].read_bytes()))
        return load_repo_agent(weights)


def q_map_viewer(agent: Agent, obs: dict, abstract_state: int | None = None, goal: int | None = None) -> QMapViewer:
    """A :class:`~leo_tutorial.widgets.QMapViewer` on ``agent``'s online networks at ``obs``
    (an observation dict of the block world). A goal-conditioned agent (LEO, h-DQN) is asked
    about the goal ``goal`` from the abstract state ``abstract_state`` (ints, both needed); a
    flat agent takes neither. ``viewer.figure()`` is the same picture as a static Figure."""
    from leo_tutorial.agent import goal_vectors
    from leo_tutorial.widgets import QMapViewer

    if getattr(agent, "uses_goals", False):
        if abstract_state is None or goal is None:
            raise ValueError(f"{agent.name} is goal-conditioned: pass abstract_state= and goal= (ints)")
        vector = goal_vectors([int(abstract_state)], [int(goal)], agent.n_classes)[0]
    elif abstract_state is not None or goal is not None:
        raise ValueError(f"{agent.name} takes no goal: leave abstract_state and goal out")
    else:
        vector = None
    return QMapViewer(agent.learner.q_xy, agent.learner.q_theta, obs, goal=vector,
                      patch_size=agent.preset.patch_size)


def greedy_episode(agent: Agent, task: str | None = None, seed: int = 1_000_000, max_steps: int | None = None) -> dict:
    """One greedy episode of ``agent``: ``{"steps": [one dict per action, see evaluate's
    on_step], "result": evaluate's result for this one episode}``."""
    from leo_tutorial.training.evaluate import evaluate

    if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer))
                                  or max_steps < 1):
        raise ValueError(f"max_steps={max_steps!r}: give a positive int (actions at most) or None for the task's limit")
    steps: list[dict] = []
    result = evaluate(agent, task, episodes=1, seed=seed, n_envs=1, max_steps=max_steps, on_step=steps.append)
    return {"steps": steps, "result": result}


def agent_strip(agent: Agent, task: str | None = None, seed: int = 1_000_000, max_steps: int | None = None,
                title: str | None = None, vmax: float = 0.15) -> Figure:
    """Draw one greedy episode of ``agent`` as a strip of heightmaps and return the Figure.

    agent: an :class:`~leo_tutorial.agent.Agent` (trained or not); task: defaults to
    ``agent.task``; seed: the scene (``env.reset(seed=seed)``); max_steps: cap on actions (None:
    the task's limit). Panel t is the heightmap (metres, colour scale 0..``vmax``) before action t,
    the action's pixel marked with a red cross, titled with pick/place, the true abstract state
    s̄ (steps still needed), the agent's own s̄ where it differs (its abstractor) and the goal it
    chose; the last panel is the final scene, titled with the outcome. The Figure carries the
    episode as ``fig.episode`` (the dict of :func:`greedy_episode`).
    """
    episode = greedy_episode(agent, task, seed, max_steps)
    steps = episode["steps"]
    n = len(steps) + 1
    fig, axes = plt.subplots(1, n, figsize=(1.9 * n, 2.5), squeeze=False)
    for ax, step in zip(axes[0], steps):
        verb = "place" if int(step["obs"]["holding"]) else "pick"
        true = int(step["info"]["abstract_state"])
        own = "" if step["abstract_state"] == true else f" (agent: {step['abstract_state']})"
        goal = "" if getattr(agent, "uses_goals", True) is False else f", g={step['goal']}"
        show_heightmap(step["obs"]["heightmap"], ax=ax, vmax=vmax, action=step["action"],
                       title=f"t={step['step']} {verb}\ns̄={true}{own}{goal}")
    last = steps[-1] if steps else None
    final_obs = last["next_obs"] if last else None
    if last is not None:
        outcome = ("built" if last["next_info"].get("success") else
                   "invalid scene" if last["terminated"] else "step limit")
        show_heightmap(final_obs["heightmap"], ax=axes[0][-1], vmax=vmax,
                       title=f"end: {outcome}\ns̄={int(last['next_info']['abstract_state'])}")
    label = title or (f"{getattr(agent, 'family', type(agent).__name__)} on {task or agent.task}, greedy, "
                      f"scene seed {seed}: {'success' if episode['result']['success_rate'] else 'no success'} "
                      f"in {len(steps)} actions")
    fig.suptitle(label, fontsize=10)
    fig.tight_layout()
    fig.episode = episode
    return fig
