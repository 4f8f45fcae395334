"""The pybullet scene: a table, the task's objects and a floating parallel-jaw gripper.

Physics decides, as in BulletArm, but without an arm (an arm-driven step costs ~100 ms here):

* **pick** at (x, y, yaw): the open gripper comes down to the pick height (local maximum of the
  heightmap minus half a block, or higher if a finger would land on something), the two
  fingers close under a force limit in simulation, and the grasp succeeds only when *both*
  fingers touch the same object. That object is then carried rigidly: it leaves the scene and
  remembers its pose relative to the gripper.
* **place** at (x, y, yaw): the carried object is put back with that relative pose, its lowest
  point just above the local maximum of the heightmap under its footprint, and released. The
  scene settles physically (stopping early once everything is at rest): a bad place topples.

Lengths in metres, angles in radians, time steps of 1/240 s.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from leo_tutorial.env.tasks import BRICK, CUBE, HALF_EXTENTS, ROOF, TRIANGLE, ObjectState, yaw_tilt_from_quaternion

OBJECT_MASS = 0.1  # kg
FINGER_HALF = (0.01, 0.005, 0.02)  # finger half extents (x, jaw axis y, z), m
MAX_OPENING = 0.06  # m between the finger pads: wider than a cube's diagonal, narrower than a brick
CLOSE_STEPS = 16  # simulation steps for the fingers to close
SETTLE_STEPS = 150  # at most this many steps after a place (BulletArm: 100)
PARK = (10.0, 10.0, 1.0)  # where the gripper and a carried object wait, far outside the camera

COLORS = {CUBE: (0.85, 0.2, 0.2, 1), BRICK: (0.2, 0.4, 0.85, 1), TRIANGLE: (0.2, 0.7, 0.3, 1),
          ROOF: (0.9, 0.6, 0.1, 1)}


def _prism(hx: float, hy: float, hz: float, ridge_axis: str):
    """Vertices and triangle indices of a triangular prism in its bounding box (+-hx, +-hy, +-hz).

    The ridge runs along ``ridge_axis`` ('x' for a roof, 'y' for the triangle) at the top.
    """
    if ridge_axis == "x":
        tri = [(-hy, -hz), (hy, -hz), (0.0, hz)]  # (y, z) of the cross-section
        verts = [(sx, y, z) for sx in (-hx, hx) for (y, z) in tri]
    else:
        tri = [(-hx, -hz), (hx, -hz), (0.0, hz)]  # (x, z)
        verts = [(x, sy, z) for sy in (-hy, hy) for (x, z) in tri]
    faces = [(0, 1, 2), (3, 4, 5), (0, 1, 4), (0, 4, 3), (1, 2, 5), (1, 5, 4), (2, 0, 3), (2, 3, 5)]
    v = np.array(verts)
    idx = []
    for a, b, c in faces:  # wind every face counter-clockwise seen from outside (renderers cull the rest)
        normal = np.cross(v[b] - v[a], v[c] - v[a])
        outward = (v[a] + v[b] + v[c]) / 3.0 - v.mean(axis=0)
        idx += [a, b, c] if normal @ outward > 0 else [a, c, b]
    return [list(v) for v in verts], idx


@dataclass
class Held:
    """The carried object and its pose in the gripper frame (position (3,), quaternion (4,))."""

    index: int
    rel_pos: tuple
    rel_orn: tuple


class Scene:
    """One pybullet world for one task.

    Args:
        client: pybullet client id (DIRECT).
        object_kinds: type of each object, in index order.
    """

    def __init__(self, client: int, object_kinds):
        self.client = client
        self.kinds = tuple(object_kinds)
        self.bodies: list[int] = []
        self.held: Held | None = None
        self._build_world()

    # ------------------------------------------------------------------ construction
    def _build_world(self) -> None:
        c = self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, numSolverIterations=20,
                                     physicsClientId=c)
        pb.setGravity(0, 0, -9.8, physicsClientId=c)
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        self.table = pb.createMultiBody(0, plane, physicsClientId=c)
        pb.changeDynamics(self.table, -1, lateralFriction=1.0, physicsClientId=c)
        self._shapes = {k: self._make_shape(k) for k in set(self.kinds)}
        self.bodies = []
        for i, kind in enumerate(self.kinds):
            col, vis, com = self._shapes[kind]
            body = pb.createMultiBody(OBJECT_MASS, col, vis, basePosition=[PARK[0] + i, PARK[1], 0.5],
                                      baseInertialFramePosition=com, physicsClientId=c)
            pb.changeDynamics(body, -1, lateralFriction=0.9, rollingFriction=1e-4, spinningFriction=1e-3,
                              physicsClientId=c)
            self.bodies.append(body)
        self._inertia = [pb.getDynamicsInfo(b, -1, physicsClientId=c)[2] for b in self.bodies]
        self._build_gripper()

    def _make_shape(self, kind: str):
        c = self.client
        hx, hy, hz = HALF_EXTENTS[kind]
        if kind in (CUBE, BRICK):
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[hx, hy, hz], physicsClientId=c)
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[hx, hy, hz], rgbaColor=COLORS[kind],
                                       physicsClientId=c)
            return col, vis, [0, 0, 0]
        verts, idx = _prism(hx, hy, hz, "x" if kind == ROOF else "y")
        col = pb.createCollisionShape(pb.GEOM_MESH, vertices=verts, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_MESH, vertices=verts, indices=idx, rgbaColor=COLORS[kind],
                                   physicsClientId=c)
        # centre of mass at the bounding-box centre, so a reported position is the box centre
        return col, vis, [0, 0, 0]

    def _build_gripper(self) -> None:
        c = self.client
        fx, fy, fz = FINGER_HALF
        finger = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[fx, fy, fz], physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[fx, fy, fz], rgbaColor=(0.3, 0.3, 0.3, 1),
                                   physicsClientId=c)
        # base frame = centre between the fingertips; fingers slide along the base's y axis.
        # Finger link frames sit on the base; a finger's pad (inner face) is at y = +-q.
        self.gripper = pb.createMultiBody(
            baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=-1, basePosition=PARK,
            linkMasses=[0.2, 0.2], linkCollisionShapeIndices=[finger, finger],
            linkVisualShapeIndices=[vis, vis],
            linkPositions=[[0, 0, fz], [0, 0, fz]], linkOrientations=[[0, 0, 0, 1]] * 2,
            linkInertialFramePositions=[[0, 0, 0]] * 2, linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2,
            linkParentIndices=[0, 0], linkJointTypes=[pb.JOINT_PRISMATIC] * 2,
            linkJointAxis=[[0, 1, 0], [0, -1, 0]], physicsClientId=c)
        for j in (0, 1):
            pb.changeDynamics(self.gripper, j, lateralFriction=1.5, jointLowerLimit=0.0,
                              jointUpperLimit=MAX_OPENING / 2 + fy, physicsClientId=c)
        self._open_gripper()

    def _open_gripper(self) -> None:
        q = MAX_OPENING / 2 + FINGER_HALF[1]
        for j in (0, 1):
            pb.resetJointState(self.gripper, j, q, 0.0, physicsClientId=self.client)
            pb.setJointMotorControl2(self.gripper, j, pb.VELOCITY_CONTROL, force=0, physicsClientId=self.client)

    def _park_gripper(self) -> None:
        pb.resetBasePositionAndOrientation(self.gripper, PARK, (0, 0, 0, 1), physicsClientId=self.client)
        self._open_gripper()

    # ------------------------------------------------------------------ poses
    def set_poses(self, poses: Sequence[tuple[Sequence[float], Sequence[float]]]) -> None:
        """Put every object at ``poses[i] = (position (3,), quaternion (4,))`` at rest; nothing held."""
        if len(poses) != len(self.bodies):
            raise ValueError(f"poses has {len(poses)} entries; this task has {len(self.bodies)} objects")
        self.held = None
        for i, (b, (pos, orn)) in enumerate(zip(self.bodies, poses)):
            self._set_mass(i, OBJECT_MASS)
            pb.resetBasePositionAndOrientation(b, list(pos), list(orn), physicsClientId=self.client)
            pb.resetBaseVelocity(b, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)
        self._park_gripper()

    def poses(self) -> list[tuple[tuple, tuple]]:
        """(position, quaternion) of every object; a carried object reports its parked pose."""
        return [tuple(map(tuple, pb.getBasePositionAndOrientation(b, physicsClientId=self.client)))
                for b in self.bodies]

    def _set_mass(self, i: int, mass: float) -> None:
        pb.changeDynamics(self.bodies[i], -1, mass=mass, localInertiaDiagonal=self._inertia[i] if mass else [0, 0, 0],
                          physicsClientId=self.client)

    def object_states(self) -> list[ObjectState]:
        """Pose and contacts of every object lying in the scene (the carried one excluded)."""
        c = self.client
        body_to_index = {b: i for i, b in enumerate(self.bodies)}
        touching: dict[int, set[int]] = {i: set() for i in range(len(self.bodies))}
        for cp in pb.getContactPoints(physicsClientId=c):
            a, b = body_to_index.get(cp[1]), body_to_index.get(cp[2])
            if a is not None and b is not None and cp[8] < 2e-3:
                touching[a].add(b)
                touching[b].add(a)
        out = []
        for i, (b, kind) in enumerate(zip(self.bodies, self.kinds)):
            if self.held is not None and self.held.index == i:
                continue
            pos, orn = pb.getBasePositionAndOrientation(b, physicsClientId=c)
            yaw, tilt = yaw_tilt_from_quaternion(orn)
            out.append(ObjectState(i, kind, tuple(pos), yaw, tilt, frozenset(touching[i])))
        return out

    @property
    def held_kind(self) -> str | None:
        return None if self.held is None else self.kinds[self.held.index]

    # ------------------------------------------------------------------ physics
    def settle(self, max_steps: int = SETTLE_STEPS, check_every: int = 10) -> int:
        """Step the simulation until every object is at rest (or ``max_steps``); returns steps."""
        c = self.client
        steps = 0
        while steps < max_steps:
            for _ in range(check_every):
                pb.stepSimulation(physicsClientId=c)
            steps += check_every
            moving = False
            for i, b in enumerate(self.bodies):
                if self.held is not None and self.held.index == i:
                    continue
                lin, ang = pb.getBaseVelocity(b, physicsClientId=c)
                if max(map(abs, lin)) > 5e-3 or max(map(abs, ang)) > 5e-2:
                    moving = True
                    break
            if not moving:
                break
        return steps

    def pick(self, x: float, y: float, z: float, yaw: float) -> bool:
        """Close the gripper at fingertip height ``z``; True when both fingers hold one object."""
        c = self.client
        orn = pb.getQuaternionFromEuler([0, 0, yaw])
        pb.resetBasePositionAndOrientation(self.gripper, [x, y, z], orn, physicsClientId=c)
        self._open_gripper()
        for j in (0, 1):
            pb.setJointMotorControl2(self.gripper, j, pb.POSITION_CONTROL, targetPosition=0.0, force=20.0,
                                     maxVelocity=0.4, physicsClientId=c)
        for _ in range(CLOSE_STEPS):
            pb.stepSimulation(physicsClientId=c)
        grasped = None
        per_finger = []
        for j in (0, 1):
            hits = {cp[2] for cp in pb.getContactPoints(bodyA=self.gripper, linkIndexA=j, physicsClientId=c)
                    if cp[9] > 0}
            per_finger.append(hits)
        both = per_finger[0] & per_finger[1]
        for i, b in enumerate(self.bodies):
            if b in both:
                grasped = i
                break
        if grasped is not None:
            gpos, gorn = pb.getBasePositionAndOrientation(self.gripper, physicsClientId=c)
            opos, oorn = pb.getBasePositionAndOrientation(self.bodies[grasped], physicsClientId=c)
            inv_p, inv_o = pb.invertTransform(gpos, gorn)
            rel_p, rel_o = pb.multiplyTransforms(inv_p, inv_o, opos, oorn)
            self.held = Held(grasped, tuple(rel_p), tuple(rel_o))
            self._set_mass(grasped, 0.0)
            pb.resetBasePositionAndOrientation(self.bodies[grasped], [PARK[0], PARK[1] + 1.0, PARK[2]],
                                               oorn, physicsClientId=c)
        self._park_gripper()
        self.settle()
        return grasped is not None

    def held_pose_at(self, x: float, y: float, yaw: float) -> tuple[tuple, tuple]:
        """Pose the carried object takes when the gripper is at (x, y, z=0) with ``yaw``."""
        orn = pb.getQuaternionFromEuler([0, 0, yaw])
        return pb.multiplyTransforms([x, y, 0.0], orn, self.held.rel_pos, self.held.rel_orn)

    def held_footprint(self, x: float, y: float, yaw: float) -> tuple[float, float, float, float, float]:
        """Where the carried object would lie for a gripper at (x, y) with ``yaw``: its centre
        (x, y), its yaw and the half sides of its footprint rectangle (m)."""
        pos, orn = self.held_pose_at(x, y, yaw)
        hx, hy, _ = HALF_EXTENTS[self.kinds[self.held.index]]
        return pos[0], pos[1], yaw_of(orn), hx, hy

    def _lowest_below_centre(self, orn) -> float:
        """Height of the carried object's lowest corner relative to its centre (m, <= 0)."""
        hx, hy, hz = HALF_EXTENTS[self.kinds[self.held.index]]
        rot = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
        corners = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return float((corners @ rot.T)[:, 2].min())

    def place(self, x: float, y: float, yaw: float, support: float) -> None:
        """Release the carried object above height ``support`` (m) and let the scene settle."""
        c = self.client
        pos, orn = self.held_pose_at(x, y, yaw)
        z = support + 0.002 - self._lowest_below_centre(orn)
        i = self.held.index
        self.held = None
        self._set_mass(i, OBJECT_MASS)
        pb.resetBasePositionAndOrientation(self.bodies[i], [pos[0], pos[1], z], orn, physicsClientId=c)
        pb.resetBaseVelocity(self.bodies[i], [0, 0, 0], [0, 0, 0], physicsClientId=c)
        self.settle()


def quaternion_from_yaw(yaw: float) -> tuple:
    return tuple(pb.getQuaternionFromEuler([0.0, 0.0, yaw]))


def yaw_of(orn: Sequence[float]) -> float:
    return yaw_tilt_from_quaternion(orn)[0]


def angle_mod(a: float, period: float) -> float:
    """``a`` wrapped into [0, period)."""
    return a % period if period > 0 else a


__all__ = ["Scene", "quaternion_from_yaw", "yaw_of", "angle_mod", "MAX_OPENING", "math"]
