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

    **Learning goals.** After this notebook you can explain why the expert deconstructs rather
    than constructs; turn a deconstruction into the (s, a, r, s′) transitions a learner stores,
    with each state's label (the exercise); say how the labels are checked against the
    simulator; and find the expert datasets the later notebooks read.

    **Time:** about 30 minutes of reading and the exercise. Running every cell: 11–12 s in
    quick mode (`LEO_QUICK=1`, 3 replayed episodes per task), 103 s in full mode (50 per task).
    Measured with one torch thread per process on the course's 2-core machine (an Intel Xeon at 2.0 GHz, no bf16)
    while a second job kept the other core busy
    (`python benchmarks/course_quick.py [--full]`).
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
    ## Exercise · from a deconstruction to construction transitions

    A learner does not learn from a list of pictures but from **transitions** (s, a, r, s′):
    in state s, action a was taken, reward r came, the scene became s′. Write the function
    that turns the deconstruction above into the transitions of the construction.

    `deconstruction` is a dict: `"observations"`, the T + 1 states o₀ … o_T in the order they
    happened (o₀ is the built structure), and `"actions"`, the T actions (row, col, rotation),
    action t taken in o_t. Return a **list of T dicts**, in **construction** order, each with
    the keys

    | key | value |
    |---|---|
    | `state`, `next_state` | the scene before and after the step (the observation objects themselves) |
    | `action` | the (row, col, rotation) that takes `state` to `next_state` |
    | `steps_left`, `next_steps_left` | the abstract state (int) of `state` and of `next_state` |
    | `reward` | the task's reward for that step (1.0 when it finishes the structure, else 0.0) |
    | `done` | `True` on the step that finishes the structure, else `False` |

    Think before you index: which deconstruction action moves the scene between the same two
    states, in the other direction? How many steps does the very first construction state
    need? And leave the `deconstruction` you are given unchanged: the cells below still use it.
    """),
    solution("""
    def construction_transitions(deconstruction):
        \"\"\"The construction's T transitions (list of dicts, construction order) from a deconstruction
        {"observations": T + 1 states (o_0 = built), "actions": T actions (row, col, rotation)}.\"\"\"
        ### BEGIN SOLUTION
        observations, actions = deconstruction["observations"], deconstruction["actions"]
        T = len(actions)
        states, moves = list(observations)[::-1], list(actions)[::-1]  # new lists: the input stays as it was
        transitions = []
        for k in range(T):
            last = k == T - 1  # the step into o_0 finishes the structure
            transitions.append({"state": states[k], "steps_left": T - k, "action": tuple(moves[k]),
                                "reward": 1.0 if last else 0.0, "next_state": states[k + 1],
                                "next_steps_left": T - k - 1, "done": last})
        return transitions
        ### END SOLUTION
    """, grade_id="construction_transitions"),
    check("checks.nb02.check_construction_transitions(construction_transitions)",
          grade_id="check_construction_transitions", points=4, hidden="""
          _got = construction_transitions({"observations": ["a", "b", "c"], "actions": [(1, 2, 3), (4, 5, 6)]})
          _seen = ([t["state"] for t in _got], [t["next_state"] for t in _got])
          assert _seen == (["c", "b"], ["b", "a"]), ("for observations ['a', 'b', 'c'] the states should be "
                                                     f"['c', 'b'] and the next states ['b', 'a'], got {_seen}")
          _seen = [tuple(t["action"]) for t in _got]
          assert _seen == [(4, 5, 6), (1, 2, 3)], \\
              f"for actions [(1, 2, 3), (4, 5, 6)] the transitions' actions should be [(4, 5, 6), (1, 2, 3)], got {_seen}"
          _seen = [(t["steps_left"], t["next_steps_left"]) for t in _got]
          assert _seen == [(2, 1), (1, 0)], f"(steps_left, next_steps_left) should be [(2, 1), (1, 0)], got {_seen}"
          _seen = ([float(t["reward"]) for t in _got], [t["done"] for t in _got])
          assert _seen == ([0.0, 1.0], [False, True]), \\
              f"the rewards should be [0.0, 1.0] and done [False, True], got {_seen}"
          """),
    md("""
    ## Your transitions, step by step

    The HB2 deconstruction above, read as a construction by your function. Each picture is a
    transition's `state` with its `action` marked (a pick when the gripper is empty, a place
    when it holds something); the title gives `steps_left` and the reward of the step.
    """),
    code("""
    transitions = construction_transitions({"observations": observations, "actions": actions})
    fig, axes = plt.subplots(1, len(transitions) + 1, figsize=(2.2 * (len(transitions) + 1), 2.5))
    for ax, t in zip(axes, transitions):
        verb = "place" if t["state"]["holding"] else "pick"
        plots.show_heightmap(t["state"]["heightmap"], ax=ax, action=t["action"],
                             title=f"s̄ = {t['steps_left']}: {verb}, r = {t['reward']:.0f}")
    plots.show_heightmap(transitions[-1]["next_state"]["heightmap"], ax=axes[-1],
                         title=f"s̄ = {transitions[-1]['next_steps_left']}: built")
    fig.suptitle("HB2 construction read off the deconstruction (your construction_transitions)"); fig.tight_layout()
    """),
    md("""
    ## The library's expert

    `planner.expert_episode` does the same reversal and labelling (`planner.reverse_episode`),
    with one more detail: in a reversed holding state, the in-hand image must be what a
    *forward* pick would see, so it is cut from the previous construction state's heightmap at
    the pick pixel. The agents' replay buffers are then filled from such episodes
    (`expert_transitions`, notebook 06). `planner.generate` with seed 0 makes the very
    deconstruction above (same simulator, same random numbers), so your transitions and the
    library's episode agree:
    """),
    code("""
    (episode,) = planner.generate("HB2", episodes=1, seed=0, progress=False)
    fig = plots.episode_strip(episode, title="the library's HB2 expert episode")
    transitions = construction_transitions({"observations": observations, "actions": actions})
    print("labels  library:", episode.abstract_states.tolist(),
          "| yours:", [t["steps_left"] for t in transitions] + [transitions[-1]["next_steps_left"]])
    print("actions library:", episode.actions.tolist(), "| yours:", [list(t["action"]) for t in transitions])
    print("rewards library:", episode.rewards.tolist(), "| yours:", [t["reward"] for t in transitions])
    print("same heightmaps:", all(np.allclose(t["state"]["heightmap"], episode.heightmaps[k])
                                  for k, t in enumerate(transitions)))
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
    md("""
    ## Paper vs this course

    | | the paper | this course | why |
    |---|---|---|---|
    | expert | deconstruction planner: highest block to random free ground, then reverse | the same (`planner.deconstruct`, `planner.reverse_episode`) | — |
    | failed deconstructions | not stated | retried; only episodes of exactly 2N − 2 steps are kept | a missed grasp or a toppled place would give wrong labels |
    | in-hand image of a reversed holding state | not stated | cut from the previous construction state's heightmap at the pick pixel, turned into the gripper frame | the deconstruction's in-hand image shows the object as it was grasped off the structure; the construction picks it where it lies on the ground, and a forward pick there would see this crop |
    | labels | the index of the state in the episode (Fig. 3) | the same: steps still needed, 2N − 2 … 0 | — |
    | checking the labels | not reported | every episode replayed in a fresh simulator and compared with the environment's hand-coded abstract state (`planner.verify`) | the labels are the abstractor's training data: a wrong one would teach it a wrong class |
    | samples per class for the abstractor | 250 (BS, HB1), 500 (HB2, HB3), 1000 (HB4) | the same in `PAPER_SAMPLES_PER_CLASS`; 3 or 20 in this notebook's toy dataset | — |

    ## Questions

    1. Your transitions give the last step reward 1 and every other 0. LEO's learner sees
       other rewards (notebook 07). Which parts of a transition does LEO relabel, and which
       must stay exactly as the expert recorded them?
    2. Why must the expert take the **highest** object first? What would go wrong in HB3 if it
       picked a cube from under the roof?
    3. The deconstruction places objects at random free poses. What does that randomness give
       the state abstractor that a fixed "tidy" layout would not?

    Next: **03 · Symmetry**.
    """),
]

if __name__ == "__main__":
    write_notebook(new_notebook(cells), "solutions/02_expert_observations.ipynb")
