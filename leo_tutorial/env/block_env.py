"""The Gymnasium environment of the block world.

Observation (a dict):
    heightmap  float32 (1, H, W)   heights above the table (m), H = W = ``heightmap_size``
    in_hand    float32 (1, h, h)   the crop of the heightmap taken at the last successful pick,
                                    rotated into the gripper frame; zeros when nothing is held
    holding    int 0/1             the holding flag k
Action: ``MultiDiscrete([H, W, R])`` = (row, col, rotation index); the gripper angle is
``rotation * pi / R`` radians. The primitive is not chosen: pick when empty, place when holding.
Reward: 1 on success, else 0. ``info`` carries the true ``abstract_state`` (optimal steps still
needed, see :mod:`leo_tutorial.env.tasks`), ``success``, ``invalid`` and ``grasped``.

An episode ends (``terminated``) on success or when the scene becomes invalid (an object left
the workspace, a roof or triangle fell over), and is ``truncated`` after ``max_steps``.
"""
from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pybullet as pb
from gymnasium import spaces
from numpy.typing import ArrayLike

from leo_tutorial.env.camera import HeightmapCamera, rotated_crop
from leo_tutorial.env.scene import FINGER_HALF, MAX_OPENING, Scene, quaternion_from_yaw
from leo_tutorial.env.tasks import BLOCK, HALF_EXTENTS, MUST_STAY_UPRIGHT, SPACING, get_task, upright


def _check_int(name: str, value, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    if not lo <= int(value) <= hi:
        raise ValueError(f"{name}={value!r} is out of range: use an integer in [{lo}, {hi}]")
    return int(value)


class BlockConstructionEnv(gym.Env):
    """Build a block structure from a top-down heightmap (tasks BS, HB1, HB2, HB3, HB4).

    Args:
        task: "BS", "HB1", "HB2", "HB3" or "HB4".
        heightmap_size: pixels per side of the heightmap (paper 128; 16..512).
        in_hand_size: pixels per side of the in-hand image (paper 24; 4..heightmap_size).
        n_rotations: gripper angles over [0, pi) (paper code 16; 1..64).
        workspace_size: side of the workspace square in metres (paper code 0.3; 0.15..1.0).
        max_steps: actions per episode before truncation (default: the task's 10 or 20).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, task: str = "HB4", heightmap_size: int = 128, in_hand_size: int = 24,
                 n_rotations: int = 16, workspace_size: float = 0.3, max_steps: int | None = None,
                 render_mode: str | None = None):
        self.task = get_task(task)
        self.heightmap_size = _check_int("heightmap_size", heightmap_size, 16, 512)
        self.in_hand_size = _check_int("in_hand_size", in_hand_size, 4, self.heightmap_size)
        self.n_rotations = _check_int("n_rotations", n_rotations, 1, 64)
        if not isinstance(workspace_size, (int, float, np.floating)) or not 0.15 <= float(workspace_size) <= 1.0:
            raise ValueError(f"workspace_size={workspace_size!r} m is out of range: use a number in [0.15, 1.0]")
        self.workspace_size = float(workspace_size)
        self.max_steps = self.task.max_steps if max_steps is None else _check_int("max_steps", max_steps, 1, 1000)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}: use None or 'rgb_array'")
        self.render_mode = render_mode

        H, R = self.heightmap_size, self.n_rotations
        self.observation_space = spaces.Dict({
            "heightmap": spaces.Box(0.0, 1.0, (1, H, H), np.float32),
            "in_hand": spaces.Box(0.0, 1.0, (1, self.in_hand_size, self.in_hand_size), np.float32),
            "holding": spaces.Discrete(2),
        })
        self.action_space = spaces.MultiDiscrete([H, H, R])

        self.client = pb.connect(pb.DIRECT)
        self.scene = Scene(self.client, self.task.objects)
        self.camera = HeightmapCamera(self.client, H, self.workspace_size)
        self._heightmap = np.zeros((H, H), np.float32)
        self._in_hand = np.zeros((self.in_hand_size,) * 2, np.float32)
        self.steps = 0

    # ------------------------------------------------------------------ helpers
    def rotation_angle(self, rotation: int) -> float:
        """Gripper angle (radians) of rotation index ``rotation``."""
        return rotation * math.pi / self.n_rotations

    def angle_to_rotation(self, angle: float) -> int:
        """Nearest rotation index to ``angle`` (radians); angles are taken modulo pi."""
        return int(round((angle % math.pi) / (math.pi / self.n_rotations))) % self.n_rotations

    def _observe(self) -> dict[str, Any]:
        self._heightmap = self.camera.render()
        return {"heightmap": self._heightmap[None].copy(), "in_hand": self._in_hand[None].copy(),
                "holding": int(self.scene.held is not None)}

    def _info(self, **extra) -> dict[str, Any]:
        objs = self.scene.object_states()
        held = self.scene.held_kind
        info = {"abstract_state": self.task.abstract_state(objs, held),
                "success": self.task.is_success(objs, held), "invalid": self._invalid(objs),
                "steps": self.steps}
        info.update(extra)
        return info

    def _invalid(self, objs) -> bool:
        for o in objs:
            if not self.camera.in_workspace(o.position[0], o.position[1], margin=-0.01) or o.position[2] < -0.01:
                return True
            if o.kind in MUST_STAY_UPRIGHT and not upright(o):
                return True
        return False

    def _random_layout(self) -> list[tuple]:
        """Objects on the ground at uniform random positions and yaws, spaced as BulletArm does
        (2.4 block sizes for cubes and triangles, 3.4 for bricks and roofs)."""
        rng = self.np_random
        for _attempt in range(200):
            placed: list[tuple[float, float, float]] = []  # (x, y, radius)
            poses = []
            ok = True
            for kind in self.task.objects:
                radius = SPACING[kind] * BLOCK / 2
                for _ in range(100):
                    x, y = self.camera.center[0], self.camera.center[1]
                    half = self.workspace_size / 2 - radius
                    x += rng.uniform(-half, half)
                    y += rng.uniform(-half, half)
                    if all(math.hypot(x - px, y - py) >= radius + pr for px, py, pr in placed):
                        break
                else:
                    ok = False
                    break
                placed.append((x, y, radius))
                yaw = float(rng.uniform(0, 2 * math.pi))
                poses.append(((x, y, HALF_EXTENTS[kind][2] + 1e-4), quaternion_from_yaw(yaw)))
            if ok:
                return poses
        raise RuntimeError("could not find a valid initial layout; enlarge workspace_size")

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start an episode. ``options={"poses": [(position, quaternion), ...]}`` restores a
        recorded scene (one pose per object, in the task's object order) instead of a random one."""
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"poses"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}: the only option is 'poses'")
        poses = options.get("poses")
        if poses is None:
            poses = self._random_layout()
        elif len(poses) != self.task.n_objects:
            raise ValueError(f"options['poses'] has {len(poses)} poses; {self.task.name} has "
                             f"{self.task.n_objects} objects {self.task.objects}")
        self.scene = Scene(self.client, self.task.objects)  # a fresh world: same seed, same physics
        self.scene.set_poses(poses)
        self.scene.settle()
        self.steps = 0
        self._in_hand[:] = 0.0
        obs = self._observe()
        return obs, self._info(grasped=False)

    def validate_action(self, action: ArrayLike) -> tuple[int, int, int]:
        """(row, col, rotation) from ``action``; ValueError/TypeError naming what is wrong."""
        arr = np.asarray(action)
        if arr.shape != (3,):
            raise ValueError(f"action must have shape (3,) = (row, col, rotation), got shape {arr.shape}")
        if not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"action must hold integers (row, col, rotation), got dtype {arr.dtype}: "
                             "cast with np.asarray(action, dtype=np.int64)")
        H, R = self.heightmap_size, self.n_rotations
        row, col, rot = (int(v) for v in arr)
        for name, v, hi in (("row", row, H - 1), ("col", col, H - 1), ("rotation", rot, R - 1)):
            if not 0 <= v <= hi:
                raise ValueError(f"action {name}={v} is out of range: use an integer in [0, {hi}]")
        return row, col, rot

    def _local_max(self, row: int, col: int, radius_px: int) -> float:
        r0, r1 = max(row - radius_px, 0), min(row + radius_px + 1, self.heightmap_size)
        c0, c1 = max(col - radius_px, 0), min(col + radius_px + 1, self.heightmap_size)
        return float(self._heightmap[r0:r1, c0:c1].max())

    def max_height_in_rectangle(self, x: float, y: float, yaw: float, half_a: float, half_b: float) -> float:
        """Highest heightmap value (m) over the pixels whose centres lie in the rectangle centred
        at (x, y) with half sides ``half_a`` along angle ``yaw`` and ``half_b`` across it."""
        ca, sa = math.cos(yaw), math.sin(yaw)
        reach = abs(ca) * half_a + abs(sa) * half_b, abs(sa) * half_a + abs(ca) * half_b
        r0, c0 = self.camera.world_to_pixel(x - reach[0], y - reach[1])
        r1, c1 = self.camera.world_to_pixel(x + reach[0], y + reach[1])
        rows, cols = np.arange(r0, r1 + 1), np.arange(c0, c1 + 1)
        px, py = self.camera.pixel_to_world(rows[:, None], cols[None, :])
        dx, dy = px - x, py - y
        a, b = dx * ca + dy * sa, -dx * sa + dy * ca
        tol = 0.5 * self.camera.pixel_size
        inside = (np.abs(a) <= half_a + tol) & (np.abs(b) <= half_b + tol)
        window = self._heightmap[r0:r1 + 1, c0:c1 + 1]
        return float(window[inside].max()) if inside.any() else 0.0

    def _finger_floor(self, x: float, y: float, yaw: float) -> float:
        """Highest surface under the two open fingers (m): the gripper cannot go lower."""
        jaw = (-math.sin(yaw), math.cos(yaw))
        offset = MAX_OPENING / 2 + FINGER_HALF[1]
        return max(self.max_height_in_rectangle(x + side * offset * jaw[0], y + side * offset * jaw[1], yaw,
                                                FINGER_HALF[0], FINGER_HALF[1]) for side in (-1, 1))

    def step(self, action: ArrayLike) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        row, col, rot = self.validate_action(action)
        x, y = self.camera.pixel_to_world(row, col)
        yaw = self.rotation_angle(rot)
        grasped = False
        if self.scene.held is None:
            half_block_px = max(int(round(BLOCK / 2 / self.camera.pixel_size)), 1)
            z = self._local_max(row, col, half_block_px) - BLOCK / 2
            z = max(z, self._finger_floor(x, y, yaw) + 1e-3, 0.002)
            before = self._heightmap
            grasped = self.scene.pick(x, y, z, yaw)
            if grasped:
                self._in_hand = rotated_crop(before, row, col, self.in_hand_size, yaw)
        else:
            cx, cy, obj_yaw, half_a, half_b = self.scene.held_footprint(x, y, yaw)
            self.scene.place(x, y, yaw, support=self.max_height_in_rectangle(cx, cy, obj_yaw, half_a, half_b))
            self._in_hand[:] = 0.0
        self.steps += 1
        obs = self._observe()
        info = self._info(grasped=grasped)
        reward = 1.0 if info["success"] else 0.0
        terminated = bool(info["success"] or info["invalid"])
        truncated = bool(not terminated and self.steps >= self.max_steps)
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray:
        """RGB top-down picture (H, W, 3) uint8 of the workspace, for figures."""
        H = self.heightmap_size
        _, _, rgb, _, _ = pb.getCameraImage(H, H, self.camera._view, self.camera._proj,
                                            renderer=pb.ER_TINY_RENDERER, physicsClientId=self.client)
        return np.asarray(rgb, dtype=np.uint8).reshape(H, H, 4)[:, :, :3]

    def close(self) -> None:
        if getattr(self, "client", None) is not None:
            try:
                pb.disconnect(self.client)
            except pb.error:
                pass
            self.client = None
