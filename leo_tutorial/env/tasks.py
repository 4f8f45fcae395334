"""Task specifications: which objects a task has, what the finished structure looks like, how
far a scene is from it (the true abstract state) and when it is done.

Every length is in metres, every angle in radians. The block size is 0.03 m.

A task is a *build sequence* of stages. ``progress(scene)`` counts how many stages of that
sequence are complete in a scene (objects lying in the workspace, the held one excluded). The
true abstract state is then the number of optimal steps still needed::

    abstract_state = 2N - 2 - 2 * progress - (1 if the gripper holds the object the next stage needs)

so 0 is the finished structure and 2N - 2 is "everything on the ground, nothing held", exactly
the labels the deconstruction expert gives (``leo_tutorial.planner``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

BLOCK = 0.03  # block size (m): the edge of a cube

CUBE, BRICK, TRIANGLE, ROOF = "cube", "brick", "triangle", "roof"
OBJECT_TYPES = (CUBE, BRICK, TRIANGLE, ROOF)

#: half extents (x, y, z) of each object's bounding box in its own frame (m). The long axis of
#: a brick and the ridge of a roof lie along the object's own x axis.
HALF_EXTENTS = {
    CUBE: (0.015, 0.015, 0.015),
    BRICK: (0.045, 0.015, 0.015),
    TRIANGLE: (0.015, 0.0105, 0.0125),
    ROOF: (0.05, 0.0175, 0.0125),
}
#: objects that must stay upright (tilt below 20 degrees), or the episode is invalid
MUST_STAY_UPRIGHT = (TRIANGLE, ROOF)
MAX_TILT = math.radians(20.0)
#: reset spacing between objects, in block sizes (BulletArm: 2.4 for small, 3.4 for long ones)
SPACING = {CUBE: 2.4, TRIANGLE: 2.4, BRICK: 3.4, ROOF: 3.4}
#: centre distance of two cubes that stand "side by side" under a roof or brick (m)
SIDE_BY_SIDE = (0.036, 0.07)
#: centre distance used when the expert builds a structure (m)
PAIR_GAP = 0.055


@dataclass(frozen=True)
class ObjectState:
    """What the task logic needs to know of one object: type, pose and its contacts.

    position: (3,) metres; yaw: radians about z; tilt: radians between the object's z axis and
    the world's; touching: indices of the objects it touches (the ground is not an object).
    """

    index: int
    kind: str
    position: tuple[float, float, float]
    yaw: float
    tilt: float
    touching: frozenset[int] = field(default_factory=frozenset)

    @property
    def bottom(self) -> float:
        return self.position[2] - HALF_EXTENTS[self.kind][2]


def _xy_dist(a: ObjectState, b: ObjectState) -> float:
    return math.hypot(a.position[0] - b.position[0], a.position[1] - b.position[1])


def on_top(a: ObjectState, b: ObjectState) -> bool:
    """``a`` rests on ``b``: they touch and a's centre is at least half a block higher."""
    return b.index in a.touching and a.position[2] - b.position[2] >= 0.5 * BLOCK


def on_ground(a: ObjectState) -> bool:
    return a.bottom < 0.25 * BLOCK


def upright(a: ObjectState) -> bool:
    return a.tilt < MAX_TILT


def side_by_side(a: ObjectState, b: ObjectState) -> bool:
    """Two objects at the same level, far enough apart that a roof or brick can span them."""
    lo, hi = SIDE_BY_SIDE
    return abs(a.position[2] - b.position[2]) < 0.25 * BLOCK and lo <= _xy_dist(a, b) <= hi


def on_both(top: ObjectState, a: ObjectState, b: ObjectState) -> bool:
    """``top`` rests on both ``a`` and ``b``, within 0.03 m of their midpoint."""
    mid = (0.5 * (a.position[0] + b.position[0]), 0.5 * (a.position[1] + b.position[1]))
    close = math.hypot(top.position[0] - mid[0], top.position[1] - mid[1]) <= BLOCK
    return on_top(top, a) and on_top(top, b) and close


# ----------------------------------------------------------------------------- progress checks
def _of(objs: Sequence[ObjectState], kind: str) -> list[ObjectState]:
    return [o for o in objs if o.kind == kind]


def _stack_height(objs: Sequence[ObjectState], kinds: Sequence[str]) -> tuple[int, ObjectState | None]:
    """Longest chain base-on-ground, next on top of it, ... following ``kinds`` (cubes)."""
    best, best_top = 0, None
    for base in _of(objs, kinds[0]):
        if not on_ground(base):
            continue
        n, top = 1, base
        while n < len(kinds):
            nxt = [o for o in _of(objs, kinds[n]) if on_top(o, top) and o.index != top.index]
            if not nxt:
                break
            top = nxt[0]
            n += 1
        if n > best:
            best, best_top = n, top
    return best, best_top


def _progress_stack(objs: Sequence[ObjectState], n_cubes: int, crown: str | None) -> int:
    kinds = [CUBE] * n_cubes + ([crown] if crown else [])
    height, top = _stack_height(objs, kinds)
    if crown and height == len(kinds) and not upright(top):
        height -= 1
    return max(height - 1, 0)


def progress_bs(objs: Sequence[ObjectState]) -> int:
    return _progress_stack(objs, 4, None)


def progress_hb1(objs: Sequence[ObjectState]) -> int:
    return _progress_stack(objs, 3, TRIANGLE)


def _pairs(objs: Sequence[ObjectState], test: Callable[[ObjectState, ObjectState], bool]):
    cubes = _of(objs, CUBE)
    return [(a, b) for i, a in enumerate(cubes) for b in cubes[i + 1:] if test(a, b)]


def _roof_on(objs, a, b) -> bool:
    return any(on_both(r, a, b) and upright(r) for r in _of(objs, ROOF))


def _pair_stage(pairs, on_pair) -> int:
    """Stages of a cube pair and what rests on it: ``max(on_pair(a, b))`` over the pairs that
    carry something (``on_pair`` > 0), else 1 if a bare pair stands side by side, else 0.

    The distance bound :data:`SIDE_BY_SIDE` gates only the *bare* pair. Once a roof or brick
    rests on both cubes (:func:`on_both`), the pair counts whatever its distance: the object
    on top shows it spans them. BulletArm's labels (``hmhuy2000/LEO``,
    ``house_building_4_env.get_true_abs_state``) do the same: only the bare-pair states 7 and 8
    ask for the cubes to be closer than 2.3 block sizes, the states above them ask nothing of
    the distance, and neither does the termination check. Until this rule, a house built on
    a reset pair 0.072-0.075 m apart (BulletArm's reset spacing is 2.4 block sizes = 0.072 m)
    never counted as built.
    """
    carried = max((on_pair(a, b) for a, b in pairs), default=0)
    if carried > 0:
        return carried
    return 1 if any(side_by_side(a, b) for a, b in pairs) else 0


def _roof_stage(objs):
    """``on_pair`` for a pair whose next stage is the roof: 2 when an upright roof rests on both."""
    return lambda a, b: 2 if _roof_on(objs, a, b) else 0


def _ground_pairs(objs):
    return _pairs(objs, lambda a, b: on_ground(a) and on_ground(b))


def progress_hb2(objs: Sequence[ObjectState]) -> int:
    return _pair_stage(_ground_pairs(objs), _roof_stage(objs))


def _cubes_on(objs, base) -> list[ObjectState]:
    return [c for c in _of(objs, CUBE) if on_top(c, base)]


def _progress_on_brick(objs, brick) -> int:
    """Stages above a brick that stands where it should: 1 cube on it, 2 side by side, roof."""
    cubes = _cubes_on(objs, brick)
    if not cubes:
        return 0
    pairs = [(a, b) for i, a in enumerate(cubes) for b in cubes[i + 1:]]
    return 1 + _pair_stage(pairs, _roof_stage(objs))


def progress_hb3(objs: Sequence[ObjectState]) -> int:
    bricks = [b for b in _of(objs, BRICK) if on_ground(b)]
    return max([_progress_on_brick(objs, b) for b in bricks] or [0])


def progress_hb4(objs: Sequence[ObjectState]) -> int:
    def on_pair(a, b):
        return max([2 + _progress_on_brick(objs, k) for k in _of(objs, BRICK) if on_both(k, a, b)] or [0])

    return _pair_stage(_ground_pairs(objs), on_pair)


# ----------------------------------------------------------------------------- goal structures
def _stack_layout(kinds: Sequence[str]):
    """Relative poses (dx, dy, z_centre) of a single stack, bottom first."""
    z, out = 0.0, []
    for k in kinds:
        h = HALF_EXTENTS[k][2]
        out.append((k, 0.0, 0.0, z + h))
        z += 2 * h
    return out


def _pair(z: float, kind: str = CUBE):
    h = HALF_EXTENTS[kind][2]
    return [(kind, -PAIR_GAP / 2, 0.0, z + h), (kind, PAIR_GAP / 2, 0.0, z + h)]


def layout_bs() -> list[tuple[str, float, float, float]]:
    return _stack_layout([CUBE] * 4)


def layout_hb1() -> list[tuple[str, float, float, float]]:
    return _stack_layout([CUBE, CUBE, CUBE, TRIANGLE])


def layout_hb2() -> list[tuple[str, float, float, float]]:
    return _pair(0.0) + [(ROOF, 0.0, 0.0, 2 * BLOCK / 2 + HALF_EXTENTS[ROOF][2])]


def layout_hb3() -> list[tuple[str, float, float, float]]:
    b = HALF_EXTENTS[BRICK][2]
    return ([(BRICK, 0.0, 0.0, b)] + _pair(2 * b)
            + [(ROOF, 0.0, 0.0, 2 * b + BLOCK + HALF_EXTENTS[ROOF][2])])


def layout_hb4() -> list[tuple[str, float, float, float]]:
    b = HALF_EXTENTS[BRICK][2]
    return (_pair(0.0) + [(BRICK, 0.0, 0.0, BLOCK + b)] + _pair(BLOCK + 2 * b)
            + [(ROOF, 0.0, 0.0, 2 * BLOCK + 2 * b + HALF_EXTENTS[ROOF][2])])


@dataclass(frozen=True)
class TaskSpec:
    """One block-construction task.

    objects: the object types, in the order they are created (the object index).
    stage_kinds: the type of object each build stage places (len N - 1).
    layout: () -> [(type, dx, dy, z)] of the finished structure relative to its centre, bottom
        first; the structure's x axis is its long axis (the expert rotates it at random).
    """

    name: str
    objects: tuple[str, ...]
    stage_kinds: tuple[str, ...]
    progress: Callable[[Sequence[ObjectState]], int]
    layout: Callable[[], list]
    max_steps: int
    description: str

    @property
    def n_objects(self) -> int:
        return len(self.objects)

    @property
    def optimal_steps(self) -> int:
        return 2 * self.n_objects - 2

    @property
    def n_classes(self) -> int:
        """Number of abstract states, 2N - 1 (0 .. 2N - 2)."""
        return 2 * self.n_objects - 1

    def abstract_state(self, objs: Sequence[ObjectState], held_kind: str | None) -> int:
        """True abstract state of a scene: optimal steps still needed (0 = done)."""
        m = self.progress(objs)
        holding_next = held_kind is not None and m < len(self.stage_kinds) and held_kind == self.stage_kinds[m]
        return self.optimal_steps - 2 * m - (1 if holding_next else 0)

    def is_success(self, objs: Sequence[ObjectState], held_kind: str | None) -> bool:
        return held_kind is None and self.progress(objs) == len(self.stage_kinds)


TASKS: dict[str, TaskSpec] = {
    "BS": TaskSpec("BS", (CUBE,) * 4, (CUBE,) * 3, progress_bs, layout_bs, 10,
                   "block stacking: one stack of 4 cubes"),
    "HB1": TaskSpec("HB1", (CUBE, CUBE, CUBE, TRIANGLE), (CUBE, CUBE, TRIANGLE), progress_hb1,
                    layout_hb1, 10, "a stack of 3 cubes with a triangle on top, upright"),
    "HB2": TaskSpec("HB2", (CUBE, CUBE, ROOF), (CUBE, ROOF), progress_hb2, layout_hb2, 10,
                    "two cubes side by side, a roof on both"),
    "HB3": TaskSpec("HB3", (BRICK, CUBE, CUBE, ROOF), (CUBE, CUBE, ROOF), progress_hb3, layout_hb3, 10,
                    "a brick on the ground, two cubes on the brick, a roof on both cubes"),
    "HB4": TaskSpec("HB4", (CUBE, CUBE, CUBE, CUBE, BRICK, ROOF), (CUBE, BRICK, CUBE, CUBE, ROOF),
                    progress_hb4, layout_hb4, 20,
                    "two cubes, a brick on both, two cubes on the brick, a roof on those"),
}


def get_task(name: str) -> TaskSpec:
    """The task called ``name`` (BS, HB1, HB2, HB3, HB4); ValueError for anything else."""
    if not isinstance(name, str) or name.upper() not in TASKS:
        raise ValueError(f"unknown task {name!r}: choose one of {sorted(TASKS)}")
    return TASKS[name.upper()]


def yaw_tilt_from_quaternion(q: Sequence[float]) -> tuple[float, float]:
    """(yaw about z of the object's x axis, tilt of its z axis from vertical) in radians."""
    x, y, z, w = q
    # rotation matrix columns: object x axis and z axis in the world
    xx = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])
    zz = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    return math.atan2(xx[1], xx[0]), math.acos(float(np.clip(zz[2], -1.0, 1.0)))
