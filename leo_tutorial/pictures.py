"""Pictures of what an agent does: one greedy episode, step by step.

    from leo_tutorial.pictures import agent_strip
    fig = agent_strip(agent, "HB1", seed=1_000_000, max_steps=10)

The episode is played by :func:`leo_tutorial.evaluate.evaluate` (one episode, one env, greedy,
the same scene as episode 0 of an evaluation with that seed), which hands each step to the strip
through its ``on_step`` hook, so the picture shows exactly what an evaluation measures.
"""
from __future__ import annotations

import numpy as np

from leo_tutorial.plots import plt, show_heightmap


def greedy_episode(agent, task: str | None = None, seed: int = 1_000_000, max_steps: int | None = None) -> dict:
    """One greedy episode of ``agent``: ``{"steps": [one dict per action, see evaluate's
    on_step], "result": evaluate's result for this one episode}``."""
    from leo_tutorial.evaluate import evaluate

    if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer))
                                  or max_steps < 1):
        raise ValueError(f"max_steps={max_steps!r}: give a positive int (actions at most) or None for the task's limit")
    steps: list[dict] = []
    result = evaluate(agent, task, episodes=1, seed=seed, n_envs=1, max_steps=max_steps, on_step=steps.append)
    return {"steps": steps, "result": result}


def agent_strip(agent, task: str | None = None, seed: int = 1_000_000, max_steps: int | None = None,
                title: str | None = None, vmax: float = 0.15):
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
