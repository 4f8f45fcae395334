"""Scenes off the expert's path, made from expert episodes: what an abstractor is trained or tested on
beyond the expert's own states (:mod:`leo_tutorial.abstractor.detector` grades abstractors on them).

* :func:`perturbed_scenes`: from a random state of an expert episode, a few random pick / place
  actions of the kind a learning agent takes, each scene with the true abstract state of the
  env's hand-coded label (to *measure*, or for a simulator-labelled abstractor).
* :func:`near_miss_scenes`: the expert's own action with a small error, then the expert's next
  action; labelled by the task's success checks. Not in the paper (its classifier sees expert
  states only).
* :func:`wrong_stack_scenes`: from an expert episode's first scene ("nothing built"), an object
  put on another in a relation the expert never builds (:func:`expert_supports`), labelled
  "nothing built" by construction: expert observations only, no task check (issue #21).

* :func:`wrong_pick_scenes`: at a stage where the expert picks, the gripper picks an object of
  another kind instead, one the expert has not moved yet (HB2: the roof before the cubes);
  labelled "nothing built" by construction, like the wrong stacks: the expert never holds it there.

Each returns a dict of arrays (``heightmaps``, ``in_hands``, ``labels``, ``episode``, ...) that
``abstractor.train_abstractor`` joins to its data (:func:`leo_tutorial.abstractor.data.prepare_training_data`).
They import nothing of the abstractor, so its data and its outlier grading (``detector``) both use them.
"""
from __future__ import annotations

import numpy as np

from leo_tutorial.planner import replay_to


def perturbed_scenes(task: str, episodes: int = 100, seed: int = 0, actions_per_scene: int = 3,
                     heightmap_size: int = 64, in_hand_size: int = 12, n_rotations: int = 16,
                     progress: bool = False) -> dict:
    """Off-path scenes of ``task`` made from ``episodes`` expert episodes (see the module docstring).

    For each expert episode: restore the scene at a random step t, then take
    ``actions_per_scene`` random actions -- empty gripper: pick at a random pixel at least 1 cm
    above the table; holding: place at a uniformly random pixel -- each with a random rotation,
    and record every scene reached (stopping early when the episode ends).

    Returns dict of arrays: heightmaps (M, 1, S, S) f32 m, in_hands (M, 1, h, h), holding (M,),
    true_states (M,) int (the env's hand-coded abstract state), expert_state (M,) the label of
    the expert state they started from, episode (M,).
    """
    from tqdm.auto import tqdm

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} must be a positive int")
    rng = np.random.default_rng(seed)
    expert, env, rows = _expert_and_env(task, episodes, seed, heightmap_size, in_hand_size, n_rotations, progress)
    try:
        for e, episode in enumerate(tqdm(expert, desc=f"perturbed {task}", disable=not progress)):
            t = int(rng.integers(0, len(episode.actions)))
            obs, info = replay_to(env, episode, t)
            for _ in range(actions_per_scene):
                if int(obs["holding"]):
                    row, col = rng.integers(0, heightmap_size, 2)
                else:
                    rows_on, cols_on = np.nonzero(obs["heightmap"][0] > 0.01)
                    if len(rows_on) == 0:
                        break
                    k = int(rng.integers(0, len(rows_on)))
                    row, col = rows_on[k], cols_on[k]
                action = np.array([row, col, rng.integers(0, n_rotations)], dtype=np.int64)
                obs, _, terminated, truncated, info = env.step(action)
                _record(rows, obs, info, episode.abstract_states[t], e)
                if terminated or truncated:
                    break
    finally:
        env.close()
    return _scene_arrays(rows, np.float32)


def _expert_and_env(task: str, episodes: int, seed: int, heightmap_size: int, in_hand_size: int, n_rotations: int,
                    progress: bool) -> tuple[list, object, dict]:
    """(expert episodes, an env of the same sizes, empty scene rows) for the scene makers."""
    from leo_tutorial import planner
    from leo_tutorial.env import make_env

    expert = planner.generate(task, episodes, seed=seed, progress=progress, heightmap_size=heightmap_size,
                              in_hand_size=in_hand_size)
    env = make_env(task, heightmap_size=heightmap_size, in_hand_size=in_hand_size, n_rotations=n_rotations)
    return expert, env, {k: [] for k in ("heightmaps", "in_hands", "holding", "true_states", "expert_state",
                                         "episode")}


def _record(rows: dict, obs: dict, info: dict, expert_state: int, episode: int) -> None:
    """Append one scene to ``rows`` (keys as :func:`perturbed_scenes` returns them)."""
    for key, value in (("heightmaps", obs["heightmap"]), ("in_hands", obs["in_hand"]),
                       ("holding", obs["holding"]), ("true_states", info["abstract_state"]),
                       ("expert_state", expert_state), ("episode", episode)):
        rows[key].append(value)


def _scene_arrays(rows: dict, image_dtype: type) -> dict:
    out = {k: np.asarray(v) for k, v in rows.items()}
    out["heightmaps"] = out["heightmaps"].astype(image_dtype)
    out["in_hands"] = out["in_hands"].astype(image_dtype)
    out["true_states"] = out["true_states"].astype(np.int64)
    return out


def near_miss_scenes(task: str, episodes: int = 500, seed: int = 0, branches: int = 2,
                     follow: int = 1, max_offset_px: int = 4, max_rotation_steps: int = 2,
                     heightmap_size: int = 64, in_hand_size: int = 12, n_rotations: int = 16,
                     progress: bool = False) -> dict:
    """Near-miss scenes of ``task``, labelled by the env's true abstract state (a course
    extension, see the module docstring).

    For each of ``episodes`` expert episodes (``planner.generate(task, episodes, seed)``) and
    each of ``branches`` random steps t: restore the scene before step t, take the expert's
    action t with an error (row and column offsets uniform in [-max_offset_px, max_offset_px],
    rotation offset uniform in [-max_rotation_steps, max_rotation_steps], not all zero; clipped
    to the image), then ``follow`` more expert actions as recorded (now possibly aimed at the
    wrong place), recording every scene reached until the episode ends.

    Returns dict of arrays: heightmaps (M, 1, S, S) float16 m, in_hands (M, 1, h, h) float16,
    holding (M,), labels (M,) int (true abstract state), expert_state (M,) (the label the
    expert's exact action would have reached), episode (M,) int (expert episode index, for
    splits). Same arguments, same scenes.
    """
    from tqdm.auto import tqdm

    for name, value, low in (("episodes", episodes, 1), ("branches", branches, 1), ("follow", follow, 0),
                             ("max_offset_px", max_offset_px, 0), ("max_rotation_steps", max_rotation_steps, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name}={value!r} must be an int >= {low}")
    if max_offset_px == 0 and max_rotation_steps == 0:
        raise ValueError("max_offset_px=0 and max_rotation_steps=0 leave no error to make; raise one of them")
    rng = np.random.default_rng(seed)
    expert, env, rows = _expert_and_env(task, episodes, seed, heightmap_size, in_hand_size, n_rotations, progress)
    try:
        for e, episode in enumerate(tqdm(expert, desc=f"near misses {task}", disable=not progress)):
            for t in rng.choice(len(episode.actions), min(branches, len(episode.actions)), replace=False):
                obs, info = replay_to(env, episode, int(t))
                while True:
                    dr, dc = rng.integers(-max_offset_px, max_offset_px + 1, 2)
                    dk = int(rng.integers(-max_rotation_steps, max_rotation_steps + 1))
                    if dr or dc or dk:
                        break
                row, col, rot = (int(v) for v in episode.actions[t])
                noisy = np.array([np.clip(row + dr, 0, heightmap_size - 1), np.clip(col + dc, 0, heightmap_size - 1),
                                  (rot + dk) % n_rotations], dtype=np.int64)
                for k, action in enumerate([noisy, *episode.actions[t + 1:t + 1 + follow]]):
                    obs, _, terminated, truncated, info = env.step(np.asarray(action, dtype=np.int64))
                    _record(rows, obs, info, episode.abstract_states[t + 1 + k], e)
                    if terminated or truncated:
                        break
    finally:
        env.close()
    out = _scene_arrays(rows, np.float16)
    out["labels"] = out.pop("true_states")
    return out


def expert_supports(task: str) -> set[tuple[str, str, bool]]:
    """The support relations the expert ever builds in ``task``: ``(top kind, support kind,
    support on the ground)`` for each object of the finished structure (``TaskSpec.layout``) and
    each object directly under it. Everything the expert builds is a prefix of the structure,
    so a scene in which an object rests on another in any *other* relation is, by construction,
    none of the expert's states. HB4: a brick on ground cubes, a cube on a raised brick, a roof
    on raised cubes."""
    from leo_tutorial.env import get_task
    from leo_tutorial.env.tasks import HALF_EXTENTS

    layout = get_task(task).layout()
    relations = set()
    for kind, dx, dy, z in layout:
        bottom = z - HALF_EXTENTS[kind][2]
        for other, ox, oy, oz in layout:
            top_of_other = oz + HALF_EXTENTS[other][2]
            if abs(top_of_other - bottom) < 1e-6:
                relations.add((kind, other, oz - HALF_EXTENTS[other][2] < 1e-6))
    return relations


def wrong_stack_scenes(task: str, episodes: int = 500, seed: int = 0, stacks_per_scene: int = 2,
                       heightmap_size: int = 64, in_hand_size: int = 12, n_rotations: int = 16,
                       progress: bool = False) -> dict:
    """Scenes none of the expert's by construction, labelled from the expert's own demonstration:
    a course extension for issue #21 (HB4 from expert observations alone).

    For each expert episode: restore its first scene (everything scattered, the expert's label
    2N - 2, "nothing built"), then up to ``stacks_per_scene`` times pick a random free object A
    (nothing on it) and place it on a random other free object B (at B's centre, a pixel or two
    off, a random rotation) such that "A on B" is not one of :func:`expert_supports` (a cube on
    a brick lying on the ground, a roof on a single ground cube, ...). A scene is kept only when
    A came to rest on B (the stack the construction meant held), and gets the expert's label of
    the first scene: no object the expert's structure needs was placed where the structure puts
    it, so nothing was built. Those are the scenes a learning agent builds to fool C(s)
    (``results/hb4/README.md``).

    No task check labels any scene: the label is the expert episode's, and the simulator only
    renders and tells whether the placed object stayed on its support. Same arguments, same scenes.

    Returns dict: heightmaps (M, 1, S, S) float16 m, in_hands (M, 1, h, h) float16, holding (M,),
    labels (M,) int (the expert's label, what training uses), expert_state (M,) (the same),
    true_states (M,) (the env's hand-coded abstract state: only to measure how often the
    construction's label is right), episode (M,) int (the expert episode, for splits).
    """
    from tqdm.auto import tqdm

    from leo_tutorial.env.tasks import on_ground, on_top

    for name, value in (("episodes", episodes), ("stacks_per_scene", stacks_per_scene)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name}={value!r} must be a positive int")
    allowed = expert_supports(task)
    rng = np.random.default_rng(seed)
    expert, env, rows = _expert_and_env(task, episodes, seed, heightmap_size, in_hand_size, n_rotations, progress)
    try:
        for e, episode in enumerate(tqdm(expert, desc=f"wrong stacks {task}", disable=not progress)):
            label = int(episode.abstract_states[0])
            obs, _ = replay_to(env, episode, 0)
            for _ in range(stacks_per_scene):
                objs = {o.index: o for o in env.scene.object_states()}
                free = [o for o in objs.values() if not any(on_top(p, o) for p in objs.values() if p is not o)]
                pairs = [(a, b) for a in free for b in free if a is not b
                         and (a.kind, b.kind, on_ground(b)) not in allowed]
                if not pairs:
                    break
                a, b = pairs[int(rng.integers(len(pairs)))]
                row, col = env.camera.world_to_pixel(a.position[0], a.position[1])
                obs, _, terminated, truncated, info = env.step(np.array([row, col, env.angle_to_rotation(a.yaw)]))
                if not obs["holding"] or terminated or truncated:
                    break
                row, col = env.camera.world_to_pixel(b.position[0], b.position[1])
                row, col = (int(np.clip(v + rng.integers(-1, 2), 0, heightmap_size - 1)) for v in (row, col))
                obs, _, terminated, truncated, info = env.step(np.array([row, col, rng.integers(n_rotations)]))
                after = {o.index: o for o in env.scene.object_states()}
                if a.index not in after or not on_top(after[a.index], after[b.index]):
                    break  # the stack did not hold: what the scene is now is not known by construction
                _record(rows, obs, info, label, e)  # true_states: the task check's, to measure only
                if terminated or truncated:
                    break
    finally:
        env.close()
    out = _scene_arrays(rows, np.float16)
    out["labels"] = out["expert_state"].astype(np.int64)
    return out


def wrong_pick_scenes(task: str, episodes: int = 500, seed: int = 0, picks_per_episode: int = 2,
                      heightmap_size: int = 64, in_hand_size: int = 12, n_rotations: int = 16,
                      progress: bool = False) -> dict:
    """Scenes in which the gripper holds an object the expert would not pick at that stage,
    labelled "nothing built" (the expert's label of the episode's first scene, 2N - 2) by
    construction: expert observations only, no task check.

    Why: an abstractor trained on expert states only has never seen the hand hold the wrong
    object; on HB2 the learned invariant abstractor reads "holding the roof, nothing built" as
    "holding a cube", so LEO rewards the agent for picking the roof first.

    The construction: replay the expert episode and note the kind it lifts at each of its picks
    k_0, k_1, ... At up to ``picks_per_episode`` random pick stages j (expert step t, hand
    empty), pick instead the centre of a free object (nothing on it) that the expert has not
    moved since the first scene (within 5 mm) and whose kind is none of k_0 .. k_j: the expert
    holds that kind only later, once more is built, so no expert state has it in the hand over
    this scene (another cube, or the base cube the expert built beside, could be one). A scene is
    kept when that object is in the hand.

    Returns dict: heightmaps (M, 1, S, S) float16 m, in_hands (M, 1, h, h) float16, holding (M,),
    labels (M,) int (2N - 2, what training uses), expert_state (M,) (the same), true_states (M,)
    (the env's hand-coded abstract state: only to measure the construction's label), episode
    (M,) int, step (M,) int (the expert step t), held_kind (M,) str. Same arguments, same scenes.
    """
    from tqdm.auto import tqdm

    for name, value in (("episodes", episodes), ("picks_per_episode", picks_per_episode)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name}={value!r} must be a positive int")
    rng = np.random.default_rng(seed)
    expert, env, rows = _expert_and_env(task, episodes, seed, heightmap_size, in_hand_size, n_rotations, progress)
    steps, kinds = [], []
    try:
        for e, episode in enumerate(tqdm(expert, desc=f"wrong picks {task}", disable=not progress)):
            lifted = _lifted_kinds(env, episode)  # expert step t -> the kind it picks there
            picks = sorted(lifted)
            for t in rng.permutation(picks)[:picks_per_episode]:
                held_so_far = {lifted[p] for p in picks if p <= t}
                scene = _wrong_pick(env, episode, int(t), held_so_far, rng)
                if scene is not None:
                    obs, info, kind = scene
                    _record(rows, obs, info, int(episode.abstract_states[0]), e)
                    steps.append(int(t)), kinds.append(kind)
    finally:
        env.close()
    out = _scene_arrays(rows, np.float16)
    out["labels"] = out["expert_state"].astype(np.int64)
    out["step"], out["held_kind"] = np.asarray(steps, dtype=np.int64), np.asarray(kinds, dtype=str)
    return out


def _lifted_kinds(env, episode) -> dict[int, str]:
    """``{t: kind}`` for each expert step t that picks an object (the kind in the hand after it)."""
    replay_to(env, episode, 0)
    lifted = {}
    for t, action in enumerate(episode.actions):
        was_empty = env.scene.held is None
        env.step(np.asarray(action, dtype=np.int64))
        if was_empty and env.scene.held_kind is not None:
            lifted[t] = env.scene.held_kind
    return lifted


def _wrong_pick(env, episode, t: int, held_so_far: set[str], rng: np.random.Generator
                ) -> tuple[dict, dict, str] | None:
    """``(obs, info, held kind)`` after a wrong pick at expert step ``t`` (see
    :func:`wrong_pick_scenes`), or None when there is no wrong object to pick or the pick failed."""
    from leo_tutorial.env.tasks import on_top

    replay_to(env, episode, 0)
    first = {o.index: np.asarray(o.position) for o in env.scene.object_states()}
    replay_to(env, episode, t)
    objs = {o.index: o for o in env.scene.object_states()}
    candidates = [o for o in objs.values() if o.kind not in held_so_far
                  and np.linalg.norm(np.asarray(o.position) - first[o.index]) < 0.005
                  and not any(on_top(p, o) for p in objs.values() if p is not o)]
    if not candidates:
        return None
    target = candidates[int(rng.integers(len(candidates)))]
    row, col = env.camera.world_to_pixel(target.position[0], target.position[1])
    obs, _, _, _, info = env.step(np.array([row, col, env.angle_to_rotation(target.yaw)], dtype=np.int64))
    if env.scene.held_kind != target.kind:
        return None
    return obs, info, target.kind
