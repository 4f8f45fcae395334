"""Source of solutions/01_block_world.ipynb (run: python solutions/src/nb01_block_world.py)."""
from leo_tutorial.course.authoring import check, code, md, new_notebook, solution, write_notebook

cells = [
    md("""
    # 01 · The block world

    Our robot is a floating parallel-jaw gripper above a 0.3 m × 0.3 m workspace. It sees the
    scene through a camera looking straight down. In this notebook you meet the state, the
    action and the reward of the tasks, and drive the gripper yourself.

    **State** s = (I, H, k):
    * I — the **heightmap**, 128 × 128 pixels, each the height above the table in metres;
    * H — the **in-hand image**, 24 × 24: what the gripper picked, seen from above in the
      gripper's own frame (zeros when empty);
    * k — the **holding** flag (0 empty, 1 holding).

    **Action** a = (row, col, rotation): a pixel of I and one of 16 gripper angles over [0, π)
    (a parallel-jaw gripper looks the same turned by π, so 16 angles over π are the paper's 32
    over 2π). The primitive is not chosen: the gripper **picks** when empty and **places** when
    holding.

    **Reward** 1 when the structure is finished, 0 otherwise — sparse.

    **Learning goals.** After this notebook you can name the three parts of a state and of an
    action and say what each means physically; step the simulator through a pick and a place
    and read its `info`; and convert between pixels and metres in both directions, including
    points outside the workspace (exercises 1 and 2).

    **Time:** about 30 minutes with the widget. Running every cell: 4–6 s (three runs in both
    modes; the notebook has no training, and both modes run the same cells). Measured with one torch thread per process on the course's 2-core machine (an Intel Xeon at 2.0 GHz, no bf16)
    while a second job kept the other core busy
    (`python benchmarks/course_quick.py`).
    """),
    code("""
    import numpy as np
    import matplotlib.pyplot as plt
    import gymnasium as gym
    import leo_tutorial
    from leo_tutorial import checks, plots
    from leo_tutorial.env import make_env

    env = gym.make("leo_tutorial/HB1-v0")
    obs, info = env.reset(seed=0)
    print({k: (v.shape, v.dtype) if hasattr(v, "shape") else v for k, v in obs.items()})
    print("action space:", env.action_space, "| info:", info)
    """),
    md("The heightmap is a picture of heights: the three cubes are 0.03 m high, the triangle 0.025 m."),
    code("""
    fig = plt.figure(figsize=(4, 4))
    plots.show_heightmap(obs["heightmap"], ax=fig.gca(), vmax=0.05, title="HB1 heightmap (m)")
    print("highest point:", obs["heightmap"].max(), "m")
    """),
    md("""
    ## Pick, then place

    `env.unwrapped` gives the raw environment with its helpers. We find the first cube and pick
    it up: its centre pixel, and the angle of its sides.
    """),
    code("""
    raw = env.unwrapped
    cube = raw.scene.object_states()[0]
    row, col = raw.camera.world_to_pixel(cube.position[0], cube.position[1])
    rotation = raw.angle_to_rotation(cube.yaw % (np.pi / 2))
    obs, reward, terminated, truncated, info = env.step(np.array([row, col, rotation]))
    print("grasped:", info["grasped"], "| holding:", obs["holding"], "| abstract state:", info["abstract_state"])
    fig, axes = plt.subplots(1, 2, figsize=(6, 3))
    plots.show_heightmap(obs["heightmap"], ax=axes[0], vmax=0.05, title="after the pick")
    plots.show_heightmap(obs["in_hand"], ax=axes[1], vmax=0.05, title="in-hand image H")
    plt.show()
    """),
    md("""
    Now place it on the second cube. The place height is decided for you (just above the
    highest point under the carried object); physics decides whether it stays. The abstract
    state — the number of optimal steps still needed — drops from 6 to 4.
    """),
    code("""
    other = raw.scene.object_states()[0]          # the held cube is no longer in the scene
    row, col = raw.camera.world_to_pixel(other.position[0], other.position[1])
    obs, reward, terminated, truncated, info = env.step(np.array([row, col, rotation]))
    print("reward:", reward, "| abstract state:", info["abstract_state"], "| heights:",
          sorted(round(o.position[2], 3) for o in raw.scene.object_states()))
    """),
    md("""
    ## Your turn: play

    Move the cross with the sliders, choose an angle, press the button: it is named for what it
    does, **pick** while the gripper is empty, **place** while it holds a block. Try to
    build the HB1 house: three cubes in a stack, the triangle on top. (Bad grasp angles miss;
    a block placed off-centre topples.)
    """),
    code("""
    from leo_tutorial.widgets import BlockWorldPlayer

    player = BlockWorldPlayer(make_env("HB1"), seed=1)
    player
    """),
    md("""
    ## Exercise 1 · pixel → world

    Every action names a pixel; the gripper needs metres. The workspace is a square of side
    `workspace_size` centred at `center = (x, y)`. Row indices follow world **x**, columns world
    **y**; pixel (0, 0) is the corner with the smallest x and y. A pixel is a small square of
    side `workspace_size / size`; return the world coordinates of its **centre**.
    """),
    solution("""
    def pixel_to_world(row, col, size=128, workspace_size=0.3, center=(0.5, 0.0)):
        \"\"\"World (x, y) in metres of the centre of pixel (row, col).\"\"\"
        ### BEGIN SOLUTION
        pixel = workspace_size / size
        x = center[0] - workspace_size / 2 + (row + 0.5) * pixel
        y = center[1] - workspace_size / 2 + (col + 0.5) * pixel
        return x, y
        ### END SOLUTION
    """, grade_id="pixel_to_world"),
    check("checks.nb01.check_pixel_to_world(pixel_to_world)", grade_id="check_pixel_to_world", points=2,
          hidden="""
          _x = pixel_to_world(127, 0)[0]
          assert abs(_x - 0.6488281) < 1e-6, \\
              f"pixel_to_world(127, 0) should have x = 0.6488281 (the centre of the last row's pixels), got {_x!r}"
          _y = pixel_to_world(0, 127, size=128)[1]
          assert abs(_y - 0.1488281) < 1e-6, \\
              f"pixel_to_world(0, 127) should have y = 0.1488281 (the centre of the last column's pixels), got {_y!r}"
          """),
    md("""
    ## Exercise 2 · world → pixel

    The inverse: which pixel's square contains the world point (x, y)? Return integers.
    (Use `np.floor`, not `round`: a point in the left half of a pixel belongs to that pixel.)
    """),
    solution("""
    def world_to_pixel(x, y, size=128, workspace_size=0.3, center=(0.5, 0.0)):
        \"\"\"The pixel (row, col) whose square contains world point (x, y).\"\"\"
        ### BEGIN SOLUTION
        pixel = workspace_size / size
        row = int(np.floor((x - center[0] + workspace_size / 2) / pixel))
        col = int(np.floor((y - center[1] + workspace_size / 2) / pixel))
        return row, col
        ### END SOLUTION
    """, grade_id="world_to_pixel"),
    check("checks.nb01.check_world_to_pixel(world_to_pixel)", grade_id="check_world_to_pixel", points=2,
          hidden="""
          _pixel = tuple(world_to_pixel(0.5, 0.0))
          assert _pixel == (64, 64), f"world_to_pixel(0.5, 0.0), the workspace's centre, should be (64, 64), got {_pixel}"
          _pixel = tuple(world_to_pixel(0.3501, -0.1499))
          assert _pixel == (0, 0), \\
              f"world_to_pixel(0.3501, -0.1499), just inside the corner with the smallest x and y, should be (0, 0), got {_pixel}"
          """),
    md("""
    ## Your conversions drive the gripper

    The environment turns every action's pixel into metres with its camera, and places on the
    highest point around the world position it finds. Hand the camera your two functions and
    let the expert of notebook 02 build the HB1 house, action by action, through them: the
    house stands only if your conversions send the gripper where the pixels say. (Measured on
    this episode: with x and y swapped in `pixel_to_world` the second action already goes wrong;
    with rows and columns swapped in `world_to_pixel` the last place lands beside the house; a
    gripper 6 pixels (14 mm) off misses, while 4 pixels off still builds it: the blocks are 3 cm
    wide. So this is a test of your conversions' shape, and the checks above are the test of
    their exact values.)
    """),
    code("""
    from leo_tutorial import planner

    print("the camera's own:", raw.camera.pixel_to_world(10, 20), "| yours:", pixel_to_world(10, 20))
    demo = planner.generate("HB1", 1, seed=3, progress=False)[0]          # an expert episode, as pixel actions
    with raw.camera.conversions(pixel_to_world, world_to_pixel):            # the env now converts with yours
        replayed = planner.replay(raw, demo)
    print(f"expert's {len(demo.actions)} actions executed through your conversions: "
          f"{'the house stands' if replayed['success'] else 'the house was NOT built'}; "
          f"abstract states as the expert's at {sum(replayed['agree'])} of {len(replayed['agree'])} steps")
    env.close()
    """),
    md("""
    ## Paper vs this course

    | | the paper | this course | why |
    |---|---|---|---|
    | robot | a robot arm in BulletArm (PyBullet) | a floating parallel-jaw gripper in PyBullet, no arm | the arm's kinematics play no part in the tasks; the gripper alone is faster to simulate |
    | workspace | not stated in the text | 0.3 m × 0.3 m, as the authors' code (BulletArm's own baselines use 0.4 m) | to match the authors' runs |
    | heightmap I, in-hand H | 128 × 128, 24 × 24 | the same in the environment; the `cpu` network preset later works on 64 × 64 (notebook 05) | CPU cost |
    | gripper angle θ | 32 angles over [0, 2π) | 16 over [0, π) | a parallel-jaw gripper turned by π is the same grasp: the same 16 distinct grasps (the authors' code does the same) |
    | primitive p | chosen by the holding flag k | the same | — |
    | pick and place height | not stated | local maximum of the heightmap minus / plus half a block, as BulletArm | the paper builds on BulletArm |
    | episode end | success, or the step limit (Table I) | also when the scene is invalid (an object out of the workspace, a roof or triangle toppled), as BulletArm | a toppled roof cannot be built on |
    | reward | 1 on success, else 0 | the same | — |

    ## Questions

    1. Why does `world_to_pixel` need `np.floor` rather than `int()` once points can lie
       outside the workspace? Give a point where the two differ.
    2. The heightmap stores heights in metres, not normalised. What would a network have to
       learn differently if every scene were rescaled to [0, 1] per image?
    3. The gripper has 16 angles over [0, π). Which objects of the five tasks would need more
       than a quarter turn of range to grasp well, and why is π enough for all of them?

    Next: **02 · Expert observations**.
    """),
]

if __name__ == "__main__":
    write_notebook(new_notebook(cells), "solutions/01_block_world.ipynb")
