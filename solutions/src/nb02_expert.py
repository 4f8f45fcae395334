"""Source of solutions/02_expert_observations.ipynb."""
from leo_tutorial.course.authoring import check, code, md, new_notebook, solution, write_notebook

cells = [
    md("""
    # 02 · Expert observations: the deconstruction planner

    Where do expert episodes come from? Writing a planner that *builds* a house is hard: it must
    know the order, the positions, the angles. Taking a house *apart* is easy: pick the highest
    object, put it anywhere free on the ground, repeat. So the expert

    1. builds the finished structure directly (objects teleported into place, physics settles),
    2. deconstructs it: the highest object to free ground, N − 1 times (2N − 2 actions),
    3. **reverses** the trajectory: read backwards, a place becomes a pick at the same pixel and
       angle, and a pick becomes a place. That is a construction episode.

    Every state of the construction gets a label: its index from the end, the number of optimal
    steps still needed. That label is the **abstract state** s̄ the rest of the course relies on.
    """),
    code("""
    import numpy as np
    import matplotlib.pyplot as plt
    from leo_tutorial import checks, planner, plots, quick
    from leo_tutorial.env import make_env

    env = make_env("HB2")
    rng = np.random.default_rng(0)
    observations, actions, final_poses = planner.deconstruct(env, rng)
    print(len(observations), "states,", len(actions), "actions:", actions)
    """),
    md("The deconstruction, as it happened (roof off first, then a cube moved away):"),
    code("""
    fig, axes = plt.subplots(1, len(observations), figsize=(2.2 * len(observations), 2.4))
    for k, (ax, o) in enumerate(zip(axes, observations)):
        plots.show_heightmap(o["heightmap"], ax=ax, action=actions[k] if k < len(actions) else None,
                             title=f"step {k}")
    fig.suptitle("HB2 deconstruction"); fig.tight_layout()
    """),
    md("""
    ## Exercise 1 · reverse the trajectory

    Given the deconstruction's `states` (T + 1 of them) and `actions` (T), return the
    construction: the states in reverse order, and the actions in reverse order (each one then
    undoes what it did: the pixel and angle stay, pick ↔ place follows from the holding flag).
    Return new lists; leave the inputs unchanged.
    """),
    solution("""
    def reverse_trajectory(states, actions):
        \"\"\"(construction states, construction actions) from a deconstruction.\"\"\"
        ### BEGIN SOLUTION
        return list(states)[::-1], list(actions)[::-1]
        ### END SOLUTION
    """, grade_id="reverse_trajectory"),
    check("checks.nb02.check_reverse_trajectory(reverse_trajectory)", grade_id="check_reverse_trajectory",
          points=3, hidden="""
          s, a = reverse_trajectory([1, 2, 3], ["x", "y"])
          assert list(s) == [3, 2, 1] and list(a) == ["y", "x"]
          """),
    md("""
    ## Exercise 2 · label the states

    A construction of `n_actions` optimal steps has `n_actions + 1` states. Label each with the
    number of steps still needed: the first (everything on the ground) gets `n_actions`, the
    last (the finished structure) gets 0.
    """),
    solution("""
    def abstract_labels(n_actions):
        \"\"\"Abstract states of the n_actions + 1 states of a construction episode.\"\"\"
        ### BEGIN SOLUTION
        return list(range(n_actions, -1, -1))
        ### END SOLUTION
    """, grade_id="abstract_labels"),
    check("checks.nb02.check_abstract_labels(abstract_labels)", grade_id="check_abstract_labels", points=2,
          hidden="assert list(abstract_labels(10)) == list(range(10, -1, -1))"),
    md("""
    ## The library's expert

    `planner.expert_episode` does all of this (and one more detail: in a reversed holding state,
    the in-hand image must be what a *forward* pick would see, so it is cut from the previous
    construction state's heightmap). Your two functions agree with it:
    """),
    code("""
    (episode,) = planner.generate("HB2", episodes=1, seed=0, progress=False)
    states, acts = reverse_trajectory(observations, actions)
    print("labels:", episode.abstract_states.tolist(), "| yours:", abstract_labels(len(acts)))
    print("same first heightmap:", np.allclose(states[0]["heightmap"], episode.heightmaps[0]))
    fig = plots.episode_strip(episode)
    """),
    md("""
    ## Does the reversed episode really build the house?

    `planner.verify` restores each episode's first scene in a fresh simulator, replays the
    construction actions and compares the labels with the environment's own hand-coded
    abstract state (`info["abstract_state"]`, computed from contacts and poses).
    """),
    code("""
    n = quick.pick(full=50, quick=3)
    for task in ["BS", "HB1", "HB2", "HB3", "HB4"]:
        report = planner.verify(task, episodes=n, seed=1, progress=False)
        print(f"{task}: replay success {report['replay_success']:.2f}, label agreement "
              f"{report['label_agreement']:.3f}, {report['expert_episode_s'] * 1000:.0f} ms per expert episode")
    """),
    md("""
    ## Datasets

    The agents and the state abstractor read expert data from files written by `leo expert`
    (or `planner.write_dataset`): episodes, and for the abstractor a set of samples per class.
    """),
    code("""
    import tempfile, pathlib
    out = pathlib.Path(tempfile.mkdtemp()) / "hb2.npz"
    info = planner.write_dataset("HB2", episodes=3, out=out, samples_per_class=quick.pick(20, 3), progress=False)
    print(info)
    data = np.load(info["classes_out"])
    print("labels per class:", np.bincount(data["labels"]))
    env.close()
    """),
    md("Next: **03 · Symmetry**."),
]

if __name__ == "__main__":
    write_notebook(new_notebook(cells), "solutions/02_expert_observations.ipynb")
