"""Source of solutions/00_welcome.ipynb (run: python solutions/src/nb00_welcome.py)."""
from leo_tutorial.course.authoring import recorded, code, md, new_notebook, write_notebook

H_ORIGINAL = "results/sweeps/course_recorded/HB1_hsdqfd-20-invariant-original_s0_9a00da/log.jsonl"
H_MODIFIED = "results/sweeps/course_recorded/HB1_hsdqfd-20-invariant-modified_s0_e9ef8a/log.jsonl"

cells = [
    md(f"""
    # 00 · Welcome: learning to build from expert *observations*

    A robot sees a table from above and must build a small house of blocks. It gets a reward
    only when the house is finished — one bit of feedback after many actions. Learning from
    that alone takes a long time. Experts help, but **expert actions** (where exactly to grasp,
    at what angle) are costly to record. **Expert observations** — pictures of the scene as an
    expert builds — are cheap.

    This course builds, piece by piece, the method of *Learning from Pixels with Expert
    Observations* (LEO, Hoang, Dinh & Nguyen): a state abstractor recognises which step of an
    expert episode a scene looks like, and a goal-conditioned Q-network learns to reach the
    next step. One sparse-reward task becomes a chain of one-step goals.

    | notebook | you build |
    |---|---|
    | 01 | the block world: state, action, reward |
    | 02 | the deconstruction expert and its labelled episodes |
    | 03 | symmetry: rotations, reflections, equivariant networks |
    | 04 | the state abstractor C(s) |
    | 05 | the ASR Q-networks Q_xy and Q_θ |
    | 06 | DQN and SDQfD |
    | 07 | LEO |
    | 08 | the hierarchical baseline h-DQN |
    | 09 | training HB4 end to end |

    Everything runs on a laptop CPU. Each exercise is followed by a check cell that tells you at
    once whether your code is right.

    **Learning goals of this notebook.** After it you can say in two sentences what LEO learns
    from and why expert observations are cheaper than expert actions; name the pieces of the
    system in the diagram below and the notebook that builds each; and check that your
    installation works.

    ## Time guide

    Reading and exercise times are estimates. Running times were **measured** by executing each
    notebook top to bottom in a fresh kernel with one torch thread (`OMP_NUM_THREADS=1`) on the
    course's 2-core CPU machine (an Intel Xeon at 2.0 GHz, no bf16), while a second job kept the other core
    busy (`python benchmarks/course_quick.py [--full]`; ranges are two or three runs). Quick mode
    is `LEO_QUICK=1` (what CI runs); full mode is the default. The whole course in quick mode:
    254–333 s.

    | notebook | reading and exercises | running, quick mode | running, full mode |
    |---|---|---|---|
    | 00 welcome | 15 min | 12–18 s (both modes run the same cells) | 16 s |
    | 01 block world | 30 min | 4–6 s (both modes run the same cells) | 4 s |
    | 02 expert observations | 30 min | 11–12 s | 103 s |
    | 03 symmetry | 60 min | 11–12 s (both modes run the same cells) | 12 s |
    | 04 state abstractor | 60 min | 30–34 s | 141–265 s |
    | 05 ASR Q-networks | 60 min | 24–34 s | 606 s (300 training updates) |
    | 06 DQN and SDQfD | 60 min | 22–28 s | 109 s |
    | 07 LEO | 45 min + its training run | 40–58 s | 432–613 s (two 300-update trainings; two runs, its header) |
    | 08 hierarchical baseline | 45 min | 43–60 s | about 17 min: its two 600-update trainings took {recorded(H_ORIGINAL, "-1.wall_time", "{:.0f}")} s and {recorded(H_MODIFIED, "-1.wall_time", "{:.0f}")} s of run time, plus setup |
    | 09 full HB4 training | (the run) | 52–71 s | 16–28 h for 25,000 updates on this CPU, 40–66 min for its 1,000-update class option (its header) |

    The reading times of 04–07 are those their headers state.
    """),
    md("""
    ## What your functions return

    Each exercise says what its function returns. One rule says which Python values count, the same in
    every check cell, in the grader and in the library cells that use your functions next:

    * **a single number or flag** is a Python `int`, `float` or `bool`, the kind the exercise names.
      NumPy's scalars (`np.int64`, `np.float32`, `np.bool_`), 0-d arrays and 0-d tensors are not: convert
      them with `int(...)`, `float(...)` or `bool(...)`. (`np.float64` is a Python float, so it counts.)
      A bool is not a number, and an int is not a float: a reward is `1.0`, not `1` or `True`;
    * **a fixed group of numbers** (a point, a pixel, an action) is a tuple, a list or a 1-d NumPy array
      of the stated length. In a tuple or a list each entry follows the first rule; an array's dtype is of
      the kind (an integer array for pixel indices, a float array for coordinates).

    Arrays and tensors an exercise asks for (a heightmap, a batch of maps, a loss to backpropagate) are as
    it states them: their shape, their dtype, and whether they stay connected to autograd. What a check
    accepts, the grader accepts and the cells after it can use: your functions drive the simulator and
    train the networks there.
    """),
    md("## Install check\nThe library, its simulator and its networks should import, and torch should be the CPU build pinned by the course."),
    code("""
    import platform
    import torch, escnn, pybullet, gymnasium, numpy as np
    import leo_tutorial
    from leo_tutorial import quick

    print("python", platform.python_version(), "| torch", torch.__version__, "| numpy", np.__version__,
          "| gymnasium", gymnasium.__version__, "| leo_tutorial", leo_tutorial.__version__)
    print("CPU threads:", torch.get_num_threads(), "| CUDA available:", torch.cuda.is_available(),
          "| quick mode:", quick.is_quick())
    """),
    md("""
    ## The idea in one picture

    The expert below builds the HB1 house (three cubes and a triangle roof). Each scene is
    numbered with its **abstract state**: how many steps are still needed. LEO's agent, standing
    in a scene numbered s̄, is given the goal s̄ − 1: reach the *next* expert picture. When it
    does, it gets the next goal; when it does not, the episode restarts.
    """),
    code("""
    from leo_tutorial import planner, plots

    (episode,) = planner.generate("HB1", episodes=1, seed=0, progress=False)
    fig = plots.episode_strip(episode, title="HB1: the expert's observations, labelled with steps left")
    """),
    md("""
    ## The system in one picture

    Every box below is a piece you build in one notebook. The state abstractor turns a scene into
    its step number s̄; the goal is the next step; the ASR Q-networks choose first *where* (a
    pixel, from a whole map of Q values) and then *at which angle* (from a patch cut around that
    pixel). The environment executes the action and returns the next scene.
    """),
    code("""
    from leo_tutorial.diagram import system_diagram

    fig = system_diagram()
    """),
    md("## The five tasks\nEach task's finished structure, built by the expert and seen by the top-down camera (colour picture and heightmap)."),
    code("""
    import matplotlib.pyplot as plt
    from leo_tutorial.env import TASKS, make_env

    fig, axes = plt.subplots(2, 5, figsize=(13, 5.4))
    rng = np.random.default_rng(1)
    for i, (name, task) in enumerate(TASKS.items()):
        env = make_env(name)
        obs, info = env.reset(options={"poses": planner.structure_poses(env, rng)})
        axes[0, i].imshow(env.render()); axes[0, i].set_title(f"{name}: {task.n_objects} objects, {task.optimal_steps} steps", fontsize=9)
        plots.show_heightmap(obs["heightmap"], ax=axes[1, i], title=f"max height {obs['heightmap'].max():.3f} m")
        axes[0, i].axis("off")
        env.close()
    fig.tight_layout()
    """),
    code("""
    for name, task in TASKS.items():
        print(f"{name:4s} {task.description:70s} max steps {task.max_steps}, abstract states 0..{task.optimal_steps}")
    """),
    md("""
    ## Paper vs this course

    The course follows the paper (Hoang, Dinh & Nguyen, *Learning from Pixels with Expert
    Observations*) and the authors' public code (`hmhuy2000/LEO`); where it differs, each
    notebook has a table like this one for its own part. The differences that run through the
    whole course:

    | | the paper | this course | why |
    |---|---|---|---|
    | simulator | BulletArm (PyBullet, a robot arm) | our own PyBullet block world with a floating gripper, the paper's five tasks and its HB3 structure (notebook 01) | small, readable, no arm to simulate |
    | gripper angles | 32 over [0, 2π) | 16 over [0, π): the same distinct grasps of a parallel-jaw gripper | half the outputs |
    | networks | equivariant ASR at 128 px, `e2cnn` | the same design at smaller sizes (`cpu` presets, 64 px) in `escnn` (notebooks 03–05) | a 2-core CPU instead of a GPU |
    | training budgets | 10 000 steps (25 000 on HB4), 4 seeds | short runs in the notebooks, one seed; the full HB4 run in notebook 09 | hours per run on this machine |
    | what is measured | learning curves | also: label checks of the expert, equivariance errors of every layer, the abstractor's accuracy on the agent's own states | claims in a course should be tested |

    ## Questions

    1. The expert here is a *deconstruction* planner. Why is it easier to write than a
       construction planner, and what does it still need to know about the task?
    2. In the diagram, which boxes must give the same answer when the table is turned by 90°,
       and which must turn their answer with it?
    3. LEO resets the episode when a goal is missed. What would a learner lose, and what
       would it gain, if it kept going instead?

    Next: **01 · The block world**, where you drive the gripper yourself.
    """),
]

if __name__ == "__main__":
    write_notebook(new_notebook(cells), "solutions/00_welcome.ipynb")
