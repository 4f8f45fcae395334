"""Source of solutions/03_symmetry.ipynb (run: python solutions/src/nb03_symmetry.py)."""
from leo_tutorial.course.authoring import check, code, md, new_notebook, solution, write_notebook

cells = [
    md("""
    # 03 · Symmetry

    Look at a block-world scene from above, then turn the whole table by 90°. Nothing about the
    task has changed: the same blocks, the same house to build, and the grasp that worked before
    still works — provided you turn the grasp with the table. LEO's networks are built so that
    they *know* this in advance instead of learning it from data. In this notebook you

    1. see how a rotation acts on a state and on an action,
    2. check with the simulator that rewards and transitions do not care about the rotation,
       so the optimal Q-function does not either,
    3. meet `escnn`, the library that builds networks with this symmetry,
    4. write the two tools the rest of the course leans on: rotating a (state, action) pair,
       and measuring how equivariant a function really is.

    **Learning goals.** After this notebook you can say how a rotation acts on a state and an
    action (and what it leaves alone); argue from reward and transition invariance that the
    optimal Q-function is invariant, also with a goal; turn a (state, action) pair correctly
    (exercise 1); and measure whether a layer is equivariant (exercise 2).

    **Time:** about 60 minutes of reading and the two exercises. Running every cell: 11–12 s
    (three runs in both modes; both modes run the same cells). Measured with one torch thread per process on the course's 2-core machine (an Intel Xeon at 2.0 GHz, no bf16)
    while a second job kept the other core busy
    (`python benchmarks/course_quick.py`).
    """),
    code("""
    import math
    import numpy as np
    import matplotlib.pyplot as plt
    import pybullet as pb
    import torch
    from leo_tutorial import checks, plots
    from leo_tutorial.env import make_env
    from leo_tutorial.env.scene import quaternion_from_yaw
    from leo_tutorial.networks import d4_transform_image, d4_transform_pixel, rotate_rotation_index
    """),
    md("""
    ## Groups, equivariance, invariance

    A **symmetry group** G is a set of transformations you can compose and undo. The one that
    matters here is **SE(2)**: every rotation and translation of the table plane. An element α
    acts on a state s = (I, H, k) and an action a = (p, x, y, θ) like this (paper, §IV):

    * α s = (α I, H, k) — the heightmap I turns and moves; the in-hand image H does **not**
      (it is drawn in the gripper's own frame, so it looks the same however the table is
      turned), nor does the holding flag k;
    * α a = (p, α x, α y, α θ) — the pixel moves with the heightmap and the gripper angle turns
      by the same amount; pick/place p is unchanged.

    A function f is **equivariant** when f(α x) = α f(x) (turn the input, the output turns the
    same way — a map of grasp values over the heightmap should do that) and **invariant** when
    f(α x) = f(x) (turn the input, the output stays — the value of a state should do that).

    A pixel grid cannot turn by any angle exactly. Two finite groups can:

    | group | elements | acts on |
    |---|---|---|
    | **C_N** | N rotations by multiples of 2π/N | exact on the grid for N = 4; C_{2R} = C32 acts on the gripper angle |
    | **D4** | the 4 quarter turns, each with or without a mirror flip (8 elements) | exact on a square heightmap |

    `Q_xy`, the network that chooses the pixel, is D4-equivariant; `Q_θ`, which chooses the
    angle, is C_{2R}-equivariant (notebook 05).

    ### Conventions of this library

    Rows of the heightmap follow world **x**, columns world **y** (notebook 01). Turning the
    world by +90° about the workspace centre (the x axis onto the y axis) is then exactly
    `np.rot90(I, 1)` (the array turned counter-clockwise as `imshow` draws it), which the library
    calls `d4_transform_image(I, 1)` (D4 element g = 4·flip + quarter_turns). A pixel
    (row, col) of an H × W map lands at `(W − 1 − col, row)`: that is `d4_transform_pixel`.
    The gripper angle θ = i·π/R grows by π/2, so the rotation index i becomes
    `(i + R/2) mod R` — `rotate_rotation_index(i, R // 2, R)`.

    Let us check all of this against the simulator rather than believe it.
    """),
    md("""
    ## Turning a real scene

    `env.reset(options={"poses": ...})` restores a scene from object poses (position in metres,
    orientation as a quaternion). We turn every pose by a quarter turn about the workspace
    centre and render both scenes.
    """),
    code("""
    env = make_env("HB1")                       # 128 x 128 heightmap, R = 16 angles over [0, pi)
    R, size = env.n_rotations, env.heightmap_size
    obs, info = env.reset(seed=3)
    poses = env.scene.poses()
    cx, cy = env.camera.center

    def turn_poses(poses, quarter_turns):
        \"\"\"Every object turned by quarter_turns * 90 degrees about the workspace centre.\"\"\"
        a = quarter_turns * math.pi / 2
        c, s = math.cos(a), math.sin(a)
        spin = quaternion_from_yaw(a)
        out = []
        for (x, y, z), q in poses:
            dx, dy = x - cx, y - cy
            _, q2 = pb.multiplyTransforms([0, 0, 0], spin, [0, 0, 0], q)
            out.append(((cx + c * dx - s * dy, cy + s * dx + c * dy, z), tuple(q2)))
        return out

    I = obs["heightmap"][0]                      # (128, 128) metres
    obs_turned, _ = env.reset(options={"poses": turn_poses(poses, 1)})
    I_turned = obs_turned["heightmap"][0]

    fig, axes = plt.subplots(1, 4, figsize=(12, 3.2))
    plots.show_heightmap(I, ax=axes[0], vmax=0.05, title="scene I")
    plots.show_heightmap(I_turned, ax=axes[1], vmax=0.05, title="scene turned +90° (rendered)")
    plots.show_heightmap(np.rot90(I, 1), ax=axes[2], vmax=0.05, title="np.rot90(I, 1)")
    im = axes[3].imshow(np.abs(I_turned - np.rot90(I, 1)), vmin=0, vmax=0.03, cmap="magma")
    axes[3].set_title("|difference| (m)", fontsize=9); axes[3].set_xticks([]); axes[3].set_yticks([])
    fig.tight_layout()

    def agreement(a, b):
        \"\"\"Share of the block pixels (higher than 1 mm in a or b) where a and b agree within 1 mm.\"\"\"
        blocks = (a > 1e-3) | (b > 1e-3)
        return float(np.mean(np.abs(a - b)[blocks] < 1e-3))

    def best_agreement(a, b):
        \"\"\"(agreement, shift): the best agreement of a with b moved by at most one pixel per axis.\"\"\"
        return max((agreement(a, np.roll(b, (dr, dc), axis=(0, 1))), (dr, dc)) for dr in (-1, 0, 1) for dc in (-1, 0, 1))

    for name, guess in [("np.rot90(I, 1)  (right way)", np.rot90(I, 1)), ("np.rot90(I, -1) (wrong way)", np.rot90(I, -1))]:
        best, shift = best_agreement(I_turned, guess)
        print(f"{name}: agrees with the rendered turned scene on {100 * agreement(I_turned, guess):.1f}% of the "
              f"block pixels; moved by {shift} pixels, on {100 * best:.1f}%")
    print("d4_transform_image(I, 1) is np.rot90(I, 1):",
          np.array_equal(d4_transform_image(torch.from_numpy(I), 1).numpy(), np.rot90(I, 1)))
    """),
    md("""
    Turned the wrong way, almost nothing matches. Turned the right way, nearly every block
    pixel matches — possibly after moving the image by one pixel. That shift, when the line
    above shows one, comes from the renderer: it samples each pixel about half a pixel away from
    the centre that `camera.pixel_to_world` assigns to it, so the turn happens about a point
    half a pixel off the image centre. A one-pixel shift is a translation, also an element of
    SE(2), and convolutions are translation-equivariant anyway; below we compare "up to one
    pixel". The few pixels that still differ lie on block edges (a pixel centre right on an
    edge can be rendered either way; blocks settle a fraction of a millimetre differently).
    So: **α I is the heightmap of the turned scene.**

    ## Reward and transition invariance

    The paper asks the MDP to satisfy, for every α,

    * R(s, a, s') = R(α s, α a, α s') and
    * T(s, a, s') = T(α s, α a, α s').

    Test it: pick the first cube and put it on the second, in the original scene and — with the
    action turned by the group — in the turned scene.
    """),
    code("""
    def top_down_action(obj):
        \"\"\"(row, col, rotation) at an object's centre, gripper aligned with its sides.\"\"\"
        row, col = env.camera.world_to_pixel(obj.position[0], obj.position[1])
        return row, col, env.angle_to_rotation(obj.yaw % (np.pi / 2))

    def turn_action(action, quarter_turns):
        row, col, rot = action
        r2, c2 = d4_transform_pixel(torch.tensor([row, col]), quarter_turns % 4, size, size).tolist()
        return r2, c2, rotate_rotation_index(rot, quarter_turns * R // 2, R)

    # the two actions, computed once in the ORIGINAL scene: pick cube 0, put it on cube 1
    env.reset(options={"poses": poses})
    pick, place = (top_down_action(o) for o in env.scene.object_states()[:2])

    def pick_and_stack(quarter_turns):
        \"\"\"Both actions turned by the group element, executed in the turned scene.\"\"\"
        env.reset(options={"poses": turn_poses(poses, quarter_turns)})
        o1, r1, *_, i1 = env.step(np.array(turn_action(pick, quarter_turns)))
        o2, r2, *_, i2 = env.step(np.array(turn_action(place, quarter_turns)))
        return dict(pick=turn_action(pick, quarter_turns), grasped=i1["grasped"], in_hand=o1["in_hand"][0],
                    abstract_state=i2["abstract_state"], reward=r2, heightmap=o2["heightmap"][0])

    runs = [pick_and_stack(k) for k in range(4)]
    for k, run in enumerate(runs):
        same_next, _ = best_agreement(run["heightmap"], np.rot90(runs[0]["heightmap"], k))
        same_hand, _ = best_agreement(run["in_hand"], runs[0]["in_hand"])
        print(f"turned {90 * k:3d}°: pick {run['pick']}, grasped {run['grasped']}, abstract state after the "
              f"place {run['abstract_state']}, reward {run['reward']}, next heightmap = rot90 of the original's "
              f"on {100 * same_next:.1f}% of the block pixels, in-hand image unchanged on {100 * same_hand:.1f}% "
              "(up to one pixel)")
    """),
    md("""
    The same outcome every time: the grasp holds, the cube lands on the cube (abstract state
    6 → 4), the next state is the turned next state (up to the edge pixels the cell counts), and
    the in-hand image H does not turn with the table: it agrees with the unturned one on most of
    its block pixels, but not all (the cell prints how many: the grasp can land a pixel off in a
    turned scene, so the object sits a little differently in the hand).

    ## Why the optimal Q-function is invariant

    Q* is the fixed point of the Bellman equation

    Q*(s, a) = Σ_{s'} T(s, a, s') [R(s, a, s') + γ max_{a'} Q*(s', a')].

    Put α s and α a on the left. Transition and reward invariance turn T and R back into the
    unturned ones; and since α only relabels the actions, max_{a'} Q*(α s', a') is a maximum
    over the same set of values as max_{a'} Q*(s', α⁻¹ a'). The turned function Q*(α ·, α ·)
    satisfies the same equation, whose solution is unique, so

    **Q*(α s, α a) = Q*(s, a)**, and the greedy policy is equivariant: π*(α s) = α π*(s).

    For the networks that means: the map of pick values over the pixels must *turn with the
    heightmap* (equivariance of `Q_xy`), and the values over the gripper angles must *shift* by
    the turn (equivariance of `Q_θ`). A network that has this built in learns from one
    demonstrated grasp the grasp in all turned scenes at once.

    **With a goal.** LEO's Q-function is Q(s, a, ḡ). Read (s, ḡ) as one *augmented state* in
    which α turns s and leaves the goal alone: α(s, ḡ) = (α s, ḡ). LEO's reward depends on the
    scene only through the abstract state s̄′ of the next scene, and an invariant abstractor
    gives C(α s′) = C(s′); so the reward and the transitions of the augmented MDP are invariant,
    and by the argument above Q*(α s, α a, ḡ) = Q*(s, a, ḡ). Notebook 05 takes the last step:
    it splits each transition s → s′ into s → s̃ (choose the pixel, angle 0) and s̃ → s′ (choose
    the angle), and the same argument applied to each half makes Q_xy and Q_θ invariant on
    their own (the paper's *transition division*).

    ## Exercise 1 · turn a (state, action) pair

    Write `rotate_state_action(heightmap, action, quarter_turns, n_rotations=16)`:

    * `heightmap`: a NumPy array (H, W) of heights in metres (H and W may differ);
    * `action`: `(row, col, rot)`, a pixel of the heightmap and a rotation index
      (angle rot·π/R, R = `n_rotations`, even);
    * `quarter_turns`: any integer k; the world turns by k·90° (k = 1 is `np.rot90(I, 1)`,
      negative k turns the other way).

    Return `(turned_heightmap, (row', col', rot'))` with the turned heightmap as an (H, W) or
    (W, H) array and the turned action as three ints (notebook 00's rule: Python ints in a tuple
    or a list, or an integer array) such that `turned_heightmap[row', col'] ==
    heightmap[row, col]`, and `rot'` the rotation index turned by the same angle. Use NumPy
    only (no library helpers, and not `turn_action` above, which calls them: the grader scores an
    answer that reaches them 0): work out where a pixel goes under one quarter turn first.
    """),
    solution("""
    def rotate_state_action(heightmap, action, quarter_turns, n_rotations=16):
        \"\"\"The heightmap and the action (row, col, rot), both turned by quarter_turns * 90 degrees.\"\"\"
        ### BEGIN SOLUTION
        k = quarter_turns % 4
        turned = np.rot90(heightmap, k)
        row, col, rot = (int(v) for v in action)
        height, width = heightmap.shape
        for _ in range(k):
            # one counter-clockwise quarter turn: (r, c) -> (W - 1 - c, r); the sides swap
            row, col = width - 1 - col, row
            height, width = width, height
        rot = (rot + k * (n_rotations // 2)) % n_rotations
        return turned, (row, col, rot)
        ### END SOLUTION
    """, grade_id="rotate_state_action"),
    check("checks.nb03.check_rotate_state_action(rotate_state_action)", grade_id="check_rotate_state_action",
          points=3, hidden="""
          _hm = np.arange(12.0).reshape(3, 4)
          _turned, _action = rotate_state_action(_hm, (0, 3, 1), 1, 16)
          assert np.array_equal(np.asarray(_turned), np.rot90(_hm)), \\
              "a quarter turn of a 3 x 4 heightmap should be np.rot90(heightmap), a 4 x 3 map"
          assert tuple(_action) == (0, 0, 9), \\
              f"a quarter turn of the 3 x 4 map should take action (0, 3, 1) to (0, 0, 9), got {tuple(_action)}"
          """),
    md("""
    Your function in the simulator: turn the expert-style pick of the first cube by each
    quarter turn and execute it in the turned scene.
    """),
    code("""
    env.reset(options={"poses": poses})
    pick = top_down_action(env.scene.object_states()[0])
    for k in range(4):
        turned_I, turned_pick = rotate_state_action(I, pick, k, R)
        o, _ = env.reset(options={"poses": turn_poses(poses, k)})
        agree, _ = best_agreement(o["heightmap"][0], turned_I)
        _, _, _, _, step_info = env.step(np.array(turned_pick))
        print(f"k={k}: your heightmap matches the rendered one on {100 * agree:.1f}% of the block pixels "
              f"(up to one pixel), "
              f"pick {tuple(turned_pick)} -> grasped {step_info['grasped']}")
    """),
    md("""
    Why does a quarter turn shift the rotation index by R/2 whichever way you turn? Because
    angles live modulo π: θ + π/2 and θ − π/2 differ by π, the same grasp for a symmetric
    parallel-jaw gripper. Turning by one step of π/R (not on the pixel grid) would tell the two
    directions apart: `rotate_rotation_index(i, k, R)` = (i + k) mod R.

    ## escnn in five minutes

    [escnn](https://github.com/QUVA-Lab/escnn) builds convolutions that are equivariant by
    construction. Its pieces:

    * a **gspace**: the group acting on the plane, e.g. `gspaces.rot2dOnR2(N=4)` (C4) or
      `gspaces.flipRot2dOnR2(N=4)` (D4);
    * a **field type**: how the channels of a feature map transform. A *trivial* field is one
      channel that just moves with the image (a heightmap, a value map); a *regular* field is
      |G| channels that the group also permutes (one channel per "orientation" of a feature);
    * a **GeometricTensor**: a plain tensor (B, C, H, W) together with its field type, so
      escnn knows how to transform it (`.transform(element)`);
    * an **R2Conv** between two field types: its kernels are constrained so that
      conv(α x) = α conv(x). ReLU and max pooling act channel by channel and keep the symmetry.
    """),
    code("""
    from escnn import gspaces
    from escnn import nn as enn

    d4 = gspaces.flipRot2dOnR2(N=4)
    print("D4 elements (flip, quarter turns):", d4.fibergroup.elements)
    scalar = enn.FieldType(d4, [d4.trivial_repr])                    # 1 channel: a heightmap
    hidden = enn.FieldType(d4, [d4.regular_repr] * 2)                # 2 regular fields = 16 channels
    torch.manual_seed(0)
    conv = enn.R2Conv(scalar, hidden, kernel_size=5, padding=2)
    print("weights:", sum(p.numel() for p in conv.parameters()),
          "free numbers, vs", 1 * 16 * 5 * 5 + 16, "for a plain 5x5 Conv2d with 16 outputs")

    x = enn.GeometricTensor(torch.from_numpy(I[None, None, ::4, ::4].copy()), scalar)   # (1, 1, 32, 32)
    g = d4.fibergroup.elements[1]                                    # one quarter turn, no flip
    with torch.no_grad():
        lhs = conv(x.transform(g)).tensor                            # turn the input, then convolve
        rhs = conv(x).transform(g).tensor                            # convolve, then turn the output
    print("input transform == d4_transform_image:", torch.equal(x.transform(g).tensor, d4_transform_image(x.tensor, 1)))
    print("max |conv(g x) - g conv(x)| =", float((lhs - rhs).abs().max()), "with outputs of size", float(rhs.abs().max()))
    """),
    md("""
    On a regular field the group does more than turn each channel: it also permutes the 8
    channels of each field. That is why `.transform` of the *output* is escnn's job — it knows
    the field type.

    ## Exercise 2 · is this layer equivariant?

    Write `equivariance_error(f, x, transform_in, transform_out)` that measures how far f is
    from satisfying f(α x) = α f(x), relative to the size of its output:

    error = max |f(transform_in(x)) − transform_out(f(x))| / max |f(x)|

    * `f`: a function of a tensor (a layer, a network, a lambda) returning a tensor;
    * `x`: a torch tensor, e.g. (B, C, H, W);
    * `transform_in`, `transform_out`: how α acts on the input and on the output (functions of
      a tensor); `transform_out = lambda y: y` tests **invariance**.

    Return a Python float. No gradients are needed (`torch.no_grad()`); if f(x) is zero
    everywhere, divide by 1e-12 instead of 0.
    """),
    solution("""
    def equivariance_error(f, x, transform_in, transform_out):
        \"\"\"max |f(transform_in(x)) - transform_out(f(x))| / max |f(x)|, as a float.\"\"\"
        ### BEGIN SOLUTION
        with torch.no_grad():
            y = f(x)
            diff = f(transform_in(x)) - transform_out(y)
            return float(diff.abs().max() / y.abs().max().clamp_min(1e-12))
        ### END SOLUTION
    """, grade_id="equivariance_error"),
    check("checks.nb03.check_equivariance_error(equivariance_error)", grade_id="check_equivariance_error",
          points=2, hidden="""
          _x = torch.arange(16.0).reshape(1, 1, 4, 4)
          _turn = lambda t: torch.rot90(t, 1, (-2, -1))
          _err = equivariance_error(lambda t: 2 * t, _x, _turn, _turn)
          assert abs(_err) < 1e-9, f"f(x) = 2x is equivariant to a quarter turn: its error should be 0, got {_err!r}"
          _err = equivariance_error(lambda t: t, _x, _turn, lambda t: t)
          assert _err > 0.1, ("f(x) = x with transform_out left out (the identity) is not equivariant to a quarter "
                              f"turn: its error should be over 0.1, got {_err!r}")
          """),
    md("""
    Now use it. Which of these layers commute with a quarter turn of a 32 × 32 heightmap?
    """),
    code("""
    def turn(k):
        return lambda t: d4_transform_image(t, k)

    def as_geometric(conv, in_type):
        \"\"\"An escnn layer as a function of plain tensors.\"\"\"
        return lambda t: conv(enn.GeometricTensor(t, in_type)).tensor

    def turn_fields(field_type, element):
        \"\"\"How a group element acts on a plain tensor with the given field type.\"\"\"
        return lambda t: enn.GeometricTensor(t, field_type).transform(element).tensor

    torch.manual_seed(1)
    plain = torch.nn.Conv2d(1, 16, 5, padding=2)
    c4 = gspaces.rot2dOnR2(N=4)
    c4_scalar = enn.FieldType(c4, [c4.trivial_repr])
    conv_c4_scalar = enn.R2Conv(c4_scalar, c4_scalar, kernel_size=5, padding=2)
    x = torch.from_numpy(I[None, None, ::4, ::4].copy())

    results = {
        "plain Conv2d (random 5x5 kernels)": equivariance_error(plain, x, turn(1), turn(1)),
        "escnn R2Conv, C4, scalar -> scalar": equivariance_error(as_geometric(conv_c4_scalar, c4_scalar), x, turn(1), turn(1)),
        "escnn R2Conv, D4, scalar -> regular (channels turned only)":
            equivariance_error(as_geometric(conv, scalar), x, turn(1), turn(1)),
        "escnn R2Conv, D4, scalar -> regular (escnn's output action)":
            equivariance_error(as_geometric(conv, scalar), x, turn(1), turn_fields(hidden, g)),
        "ReLU": equivariance_error(torch.relu, x - 0.01, turn(1), turn(1)),
        "2x2 max pooling": equivariance_error(lambda t: torch.nn.functional.max_pool2d(t, 2), x, turn(1), turn(1)),
        "sum over the image (invariance)": equivariance_error(lambda t: t.sum(dim=(-2, -1)), x, turn(1), lambda t: t),
        "mirror flip vs plain Conv2d": equivariance_error(plain, x, turn_fields(scalar, d4.fibergroup.elements[4]),
                                                          turn_fields(enn.FieldType(d4, [d4.trivial_repr] * 16),
                                                                      d4.fibergroup.elements[4])),
    }
    for name, err in results.items():
        print(f"{err:9.2e}  {name}")
    """),
    md("""
    Read the table:

    * the plain convolution is far from equivariant (an error of about 0.2, i.e. 20% of its
      output): turning its input does not simply turn its output — its kernels have a
      preferred direction;
    * the escnn convolutions are equivariant to rounding error (~1e-7), **provided** you turn the
      output the way its field type says: a regular output field also permutes its channels, so
      turning the channels alone shows a large error;
    * ReLU, 2 × 2 max pooling (on an even-sized map) and sums are equivariant or invariant for
      free; that is why a whole network of R2Conv + ReLU + pooling is equivariant, which is what
      `tests/test_networks.py` checks for `Q_xy` and `Q_θ` with this same measurement.
    """),
    code("env.close()"),
    md("""
    ## Paper vs this course

    | | the paper | this course | why |
    |---|---|---|---|
    | symmetry group | SE(2), approximated by the 128 × 128 pixel translations × C32 (*Implementation Details*) | the same idea: D4 for `Q_xy` and the state abstractor, C_{2R} = C32 on the gripper angle for `Q_θ` (R = 16) | — |
    | action of α on a state | α s = (α I, H, k) | the same, checked in the simulator above | — |
    | library | `e2cnn` | `escnn`, its maintained successor by the same authors | `e2cnn` is no longer developed |
    | invariance with a goal | the augmented state (s, ḡ) argument for `Q_xy` and `Q_θ` (*Invariant Factorial Q-functions*) | the same argument, here for Q(s, a, ḡ) and in 05 for each half of the transition division | — |
    | evidence | an argument | an argument plus a measurement: the simulator's rewards and transitions compared on turned scenes, and `equivariance_error` on every layer | a symmetry a network *should* have is a claim to test |
    | rotations checked | any rotation in SE(2) | quarter turns only (exact on the pixel grid); other angles move blocks between pixels | a grid turns exactly only by multiples of 90° |

    ## Questions

    1. The in-hand image H does not turn with the table. What would go wrong for `Q_θ` if it
       did, i.e. if H were drawn in the table's frame?
    2. Your `equivariance_error` divides by max |f(x)|. Why is an absolute error a bad test
       for a layer whose outputs are tiny (or huge)?
    3. 2 × 2 max pooling is equivariant to quarter turns on a map of even size. Find a map
       size where it is not, and say why.

    Next: **04**, and in **05** the two Q-networks built from these pieces.
    """),
]

if __name__ == "__main__":
    write_notebook(new_notebook(cells), "solutions/03_symmetry.ipynb")
