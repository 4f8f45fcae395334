"""The deconstruction expert: expert episodes without an expert who knows how to build.

Building a structure is hard; taking one apart is easy. So the expert

1. builds the finished structure (teleports its objects into place at a random position and
   yaw, and lets physics settle),
2. takes it apart: picks the highest object and places it on free ground at a random pose, until
   the scene is fully deconstructed (N - 1 objects moved: 2N - 2 actions),
3. reverses the trajectory. Read backwards, a place becomes a pick at the same pixel and angle
   and a pick becomes a place: a construction episode from "all on the ground" to "done".

Each state of the reversed episode is labelled with its index from the end: the abstract state,
the number of optimal steps still needed (2N - 2, ..., 1, 0). Only episodes of exactly 2N - 2
successful steps are kept.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from leo_tutorial.atomic import atomic_write
from leo_tutorial.env import BlockConstructionEnv, make_env, rotated_crop
from leo_tutorial.env.scene import quaternion_from_yaw
from leo_tutorial.env.tasks import CUBE, HALF_EXTENTS, SIDE_BY_SIDE


@dataclass
class Episode:
    """One expert construction episode of T = 2N - 2 steps.

    heightmaps (T+1, 1, H, W) float32 metres; in_hands (T+1, 1, h, h) float32; holding (T+1,) int;
    abstract_states (T+1,) int, T .. 0; actions (T, 3) int (row, col, rotation);
    rewards (T,) float; start_poses: the poses [(position, quaternion)] of the first scene, for
    ``env.reset(options={"poses": start_poses})``.
    """

    task: str
    heightmaps: np.ndarray
    in_hands: np.ndarray
    holding: np.ndarray
    abstract_states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    start_poses: list = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.actions)


#: the paper's samples per class for training the state abstractor
PAPER_SAMPLES_PER_CLASS = {"BS": 250, "HB1": 250, "HB2": 500, "HB3": 500, "HB4": 1000}


class ExpertFailure(RuntimeError):
    """The deconstruction did not go as planned (a missed grasp, a toppled place)."""


def reverse_episode(observations: list[dict], actions: list, start_poses: list[tuple[tuple, tuple]]) -> dict:
    """Reverse a deconstruction into a construction episode.

    ``observations`` has T + 1 entries (state before each action, then the last), ``actions`` T
    entries (row, col, rotation). In the construction the states come in reverse order, action k
    is deconstruction action T - 1 - k with the primitive flipped (same pixel and angle), and
    state k is labelled T - k. Returns arrays keyed like :class:`Episode`'s fields.
    """
    T = len(actions)
    if len(observations) != T + 1:
        raise ValueError(f"need len(observations) == len(actions) + 1, got {len(observations)} and {T}")
    obs = observations[::-1]
    return {
        "heightmaps": np.stack([o["heightmap"] for o in obs]),
        "in_hands": np.stack([o["in_hand"] for o in obs]),
        "holding": np.array([o["holding"] for o in obs], dtype=np.int64),
        "abstract_states": np.arange(T, -1, -1, dtype=np.int64),
        "actions": np.array(actions[::-1], dtype=np.int64).reshape(T, 3),
        "rewards": np.array([0.0] * (T - 1) + [1.0], dtype=np.float32),
        "start_poses": start_poses,
    }


def _grasp_rotation(env: BlockConstructionEnv, kind: str, x: float, y: float, yaw: float) -> int:
    """Rotation index that closes the jaws across an object's narrow side. A cube is the same
    every quarter turn: of its two grasps take the one whose fingers come down on free space."""
    if kind != CUBE:
        return env.angle_to_rotation(yaw)
    options = [env.angle_to_rotation(yaw + k * math.pi / 2) for k in (0, 1)]
    return min(options, key=lambda r: env._finger_floor(x, y, env.rotation_angle(r)))


def structure_poses(env: BlockConstructionEnv, rng: np.random.Generator) -> list:
    """Poses of the finished structure at a random centre and yaw inside the workspace, plus
    which object index plays each role of the layout."""
    task = env.task
    layout = task.layout()
    reach = max(math.hypot(abs(dx) + HALF_EXTENTS[k][0], abs(dy) + HALF_EXTENTS[k][1]) for k, dx, dy, _ in layout)
    half = env.workspace_size / 2 - reach - 0.01
    cx = env.camera.center[0] + rng.uniform(-half, half)
    cy = env.camera.center[1] + rng.uniform(-half, half)
    yaw = rng.uniform(0, 2 * math.pi)
    c, s = math.cos(yaw), math.sin(yaw)
    free = {k: [i for i, kk in enumerate(task.objects) if kk == k] for k in set(task.objects)}
    poses = [None] * task.n_objects
    for kind, dx, dy, z in layout:
        i = free[kind].pop(0)
        poses[i] = ((cx + c * dx - s * dy, cy + s * dx + c * dy, z + 5e-4), quaternion_from_yaw(yaw))
    return poses


def _clearance(a: str, b: str) -> float:
    """Centre distance (m) that keeps two objects apart at any yaws; two cubes also stay further
    apart than "side by side" (0.07 m), so a scattered scene never looks half built."""
    reach = {k: math.hypot(*HALF_EXTENTS[k][:2]) for k in HALF_EXTENTS}
    gap = reach[a] + reach[b] + 0.01
    return max(gap, SIDE_BY_SIDE[1] + 0.005) if a == b == CUBE else gap


def _free_ground_place(env: BlockConstructionEnv, kind: str, rng: np.random.Generator):
    """A random place action (row, col, rotation) on free ground for the carried object of
    ``kind``: clear of every other object, and with room for the open fingers at that angle,
    so that the reversed episode can pick it there again."""
    objs = env.scene.object_states()
    margin = math.hypot(*HALF_EXTENTS[kind][:2]) + 0.005
    for _ in range(500):
        row, col = (int(v) for v in rng.integers(0, env.heightmap_size, size=2))
        rot = int(rng.integers(env.n_rotations))
        x, y = env.camera.pixel_to_world(row, col)
        if not env.camera.in_workspace(x, y, margin=margin):
            continue
        if any(math.hypot(x - o.position[0], y - o.position[1]) < _clearance(kind, o.kind) for o in objs):
            continue
        if env._finger_floor(x, y, env.rotation_angle(rot)) < 0.002:
            return row, col, rot
    raise ExpertFailure("no free ground left for the object")


def deconstruct(env: BlockConstructionEnv, rng: np.random.Generator
                ) -> tuple[list[dict], list[tuple[int, int, int]], list[tuple[tuple, tuple]]]:
    """Build the structure, take it apart. Returns (observations, actions, final poses)."""
    start = structure_poses(env, rng)
    obs, info = env.reset(seed=int(rng.integers(2**31)), options={"poses": start})
    if info["abstract_state"] != 0:
        raise ExpertFailure(f"built structure not complete (abstract state {info['abstract_state']})")
    observations, actions, moved = [obs], [], set()
    for _ in range(env.task.n_objects - 1):
        objs = [o for o in env.scene.object_states() if o.index not in moved]
        top = max(objs, key=lambda o: (o.position[2], -o.index))  # highest object of the structure
        moved.add(top.index)
        row, col = env.camera.world_to_pixel(top.position[0], top.position[1])
        x, y = env.camera.pixel_to_world(row, col)
        pick = (row, col, _grasp_rotation(env, top.kind, x, y, top.yaw))
        obs, _, term, _, info = env.step(np.array(pick))
        if not info["grasped"] or term:
            raise ExpertFailure("the expert missed a grasp")
        observations.append(obs)
        actions.append(pick)
        place = _free_ground_place(env, top.kind, rng)
        obs, _, term, _, info = env.step(np.array(place))
        if term:
            raise ExpertFailure("the scene became invalid during the deconstruction")
        observations.append(obs)
        actions.append(place)
    if info["abstract_state"] != env.task.optimal_steps:
        raise ExpertFailure(f"deconstruction ended in abstract state {info['abstract_state']}")
    return observations, actions, env.scene.poses()


def expert_episode(env: BlockConstructionEnv, rng: np.random.Generator, max_tries: int = 20) -> Episode:
    """One reversed expert episode of exactly 2N - 2 steps (retries failed deconstructions)."""
    for _ in range(max_tries):
        try:
            observations, actions, final = deconstruct(env, rng)
        except ExpertFailure:
            continue
        ep = reverse_episode(observations, actions, final)
        # a holding state's in-hand image is what a forward pick would see: the crop of the
        # previous construction state's heightmap at the pick pixel, in the gripper frame
        for k in range(1, len(actions) + 1, 2):
            r, c, rot = ep["actions"][k - 1]
            ep["in_hands"][k, 0] = rotated_crop(ep["heightmaps"][k - 1, 0], r, c, env.in_hand_size,
                                                env.rotation_angle(rot))
        return Episode(task=env.task.name, **ep)
    raise ExpertFailure(f"{max_tries} deconstructions in a row failed")


def generate(task: str, episodes: int, seed: int = 0, progress: bool = True, **env_kwargs: Any) -> list[Episode]:
    """``episodes`` expert episodes of ``task``; the same seed gives the same episodes."""
    if not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes={episodes!r}: use a positive integer")
    env = make_env(task, **env_kwargs)
    rng = np.random.default_rng(seed)
    try:
        return [expert_episode(env, rng) for _ in tqdm(range(episodes), desc=f"expert {task}", disable=not progress)]
    finally:
        env.close()


def replay_to(env: BlockConstructionEnv, episode: Episode, t: int) -> tuple[dict, dict]:
    """``(obs, info)`` of the expert's state ``t`` of ``episode`` in ``env``: its first scene
    restored from the recorded poses, then its first ``t`` actions replayed (0 <= t <= len)."""
    if isinstance(t, bool) or not isinstance(t, (int, np.integer)) or not 0 <= t <= len(episode.actions):
        raise ValueError(f"t={t!r}: give a step of the episode, an int in [0, {len(episode.actions)}]")
    obs, info = env.reset(options={"poses": episode.start_poses})
    for action in episode.actions[:t]:
        obs, _, _, _, info = env.step(np.asarray(action))
    return obs, info


def replay(env: BlockConstructionEnv, episode: Episode) -> dict:
    """Restore an episode's first scene, replay its actions; success and label agreement."""
    obs, info = env.reset(options={"poses": episode.start_poses})
    agree = [info["abstract_state"] == episode.abstract_states[0]]
    reward = 0.0
    done_at = None
    for k, action in enumerate(episode.actions):
        obs, reward, term, trunc, info = env.step(action)
        agree.append(info["abstract_state"] == episode.abstract_states[k + 1])
        if term or trunc:
            done_at = k + 1
            break
    success = bool(reward > 0 and done_at == len(episode))
    return {"success": success, "agree": agree}


def verify(task: str, episodes: int = 200, seed: int = 0, progress: bool = True, **env_kwargs: Any) -> dict:
    """Generate ``episodes`` expert episodes, replay each in a fresh scene restored from its
    recorded first poses. Returns replay success rate and the agreement of the expert labels
    (the index from the end) with the environment's true ``info["abstract_state"]``."""
    t0 = time.perf_counter()
    eps = generate(task, episodes, seed=seed, progress=progress, **env_kwargs)
    t_gen = time.perf_counter() - t0
    env = make_env(task, **env_kwargs)
    results = [replay(env, ep) for ep in tqdm(eps, desc=f"replay {task}", disable=not progress)]
    env.close()
    labels = [a for r in results for a in r["agree"]]
    return {"task": task, "episodes": episodes, "seed": seed,
            "replay_success": float(np.mean([r["success"] for r in results])),
            "label_agreement": float(np.mean(labels)),
            "expert_episode_s": t_gen / episodes, "env": env_kwargs}


# --------------------------------------------------------------------------- datasets
def episodes_to_arrays(episodes: list[Episode]) -> dict[str, np.ndarray]:
    """Stack episodes into flat arrays: states (M = sum T+1) and transitions (sum T)."""
    T = len(episodes[0])
    poses = np.array([[list(p) + list(q) for p, q in ep.start_poses] for ep in episodes], dtype=np.float64)
    return {
        "heightmaps": np.concatenate([ep.heightmaps for ep in episodes]).astype(np.float16),
        "in_hands": np.concatenate([ep.in_hands for ep in episodes]).astype(np.float16),
        "holding": np.concatenate([ep.holding for ep in episodes]),
        "abstract_states": np.concatenate([ep.abstract_states for ep in episodes]),
        "episode": np.repeat(np.arange(len(episodes)), T + 1),
        "actions": np.stack([ep.actions for ep in episodes]),
        "rewards": np.stack([ep.rewards for ep in episodes]),
        "start_poses": poses,
    }


def save_episodes(episodes: list[Episode], path: str | Path, **meta: Any) -> Path:
    """Write episodes to a compressed ``.npz`` (heights stored as float16, ~0.1 mm steps)."""
    path = Path(path)
    arrays = episodes_to_arrays(episodes)
    arrays["meta"] = np.array(json.dumps({"task": episodes[0].task, **meta}))
    atomic_write(path, lambda tmp: np.savez_compressed(tmp, **arrays), ".tmp.npz")
    return path


def load_episodes(path: str | Path) -> list[Episode]:
    """Read episodes written by :func:`save_episodes`."""
    with np.load(path) as f:
        meta = json.loads(str(f["meta"]))
        n = len(f["actions"])
        T = f["actions"].shape[1]
        out = []
        for e in range(n):
            s = slice(e * (T + 1), (e + 1) * (T + 1))
            poses = [((tuple(p[:3])), tuple(p[3:])) for p in f["start_poses"][e]]
            out.append(Episode(meta["task"], f["heightmaps"][s].astype(np.float32), f["in_hands"][s].astype(np.float32),
                               f["holding"][s], f["abstract_states"][s], f["actions"][e], f["rewards"][e], poses))
    return out


def class_samples(episodes: list[Episode], samples_per_class: int) -> dict[str, np.ndarray]:
    """The state abstractor's data: ``samples_per_class`` states of every abstract state
    (each episode gives one state per class). Arrays heightmaps, in_hands, holding, labels."""
    if len(episodes) < samples_per_class:
        raise ValueError(f"{samples_per_class} samples per class need at least as many episodes, got {len(episodes)}")
    eps = episodes[:samples_per_class]
    return {"heightmaps": np.concatenate([e.heightmaps for e in eps]).astype(np.float16),
            "in_hands": np.concatenate([e.in_hands for e in eps]).astype(np.float16),
            "holding": np.concatenate([e.holding for e in eps]),
            "labels": np.concatenate([e.abstract_states for e in eps])}


def write_dataset(task: str, episodes: int, out: str | Path, seed: int = 0, samples_per_class: int | None = None,
                  progress: bool = True, **env_kwargs: Any) -> dict:
    """``leo expert``: write ``episodes`` expert episodes to ``out`` (.npz); with
    ``samples_per_class``, also ``<out stem>_classes.npz`` for the state abstractor."""
    n = max(episodes, samples_per_class or 0)
    t0 = time.perf_counter()
    eps = generate(task, n, seed=seed, progress=progress, **env_kwargs)
    elapsed = time.perf_counter() - t0
    out = Path(out)
    save_episodes(eps[:episodes], out, seed=seed, env=env_kwargs)
    info = {"task": task, "episodes": episodes, "out": str(out), "seconds": round(elapsed, 2)}
    if samples_per_class:
        cls_path = out.with_name(out.stem + "_classes.npz")
        arrays = dict(class_samples(eps, samples_per_class),
                      meta=np.array(json.dumps({"task": task, "seed": seed, "env": env_kwargs})))
        atomic_write(cls_path, lambda tmp: np.savez_compressed(tmp, **arrays), ".tmp.npz")
        info["classes_out"] = str(cls_path)
        info["samples_per_class"] = samples_per_class
    return info
