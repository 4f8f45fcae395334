"""The tasks' progress checks on hand-built scenes (no simulator): what counts as a stage.

The distance bound ``SIDE_BY_SIDE`` gates a bare cube pair only; once a brick or roof rests on
both cubes the pair counts at any distance, as in BulletArm's labels (see ``_pair_stage``).
"""
import pytest

from leo_tutorial.env.tasks import BLOCK, BRICK, CUBE, HALF_EXTENTS, ROOF, SIDE_BY_SIDE, TASKS, ObjectState


def _obj(i, kind, x, y, z, touching=()):
    return ObjectState(i, kind, (x, y, z), 0.0, 0.0, frozenset(touching))


def _hb4_scene(gap, stages):
    """HB4 objects (cubes 0-3, brick 4, roof 5); the base pair ``gap`` m apart, centre to
    centre, and the first ``stages`` objects after the base pair in place (0: bare pair)."""
    h = HALF_EXTENTS
    far = [(0.45, 0.10), (0.45, -0.10), (0.60, 0.12), (0.60, -0.12)]
    objs = {0: _obj(0, CUBE, 0.5 - gap / 2, 0.0, h[CUBE][2]), 1: _obj(1, CUBE, 0.5 + gap / 2, 0.0, h[CUBE][2])}
    z_brick = 2 * h[CUBE][2] + h[BRICK][2]
    z_top = 2 * h[CUBE][2] + 2 * h[BRICK][2] + h[CUBE][2]
    z_roof = 4 * h[CUBE][2] + 2 * h[BRICK][2] + h[ROOF][2]
    placed = [(4, BRICK, 0.5, 0.0, z_brick, (0, 1)), (2, CUBE, 0.5 - 0.0275, 0.0, z_top, (4,)),
              (3, CUBE, 0.5 + 0.0275, 0.0, z_top, (4,)), (5, ROOF, 0.5, 0.0, z_roof, (2, 3))]
    for n, (i, kind, x, y, z, touch) in enumerate(placed):
        if n < stages:
            objs[i] = _obj(i, kind, x, y, z, touch)
        else:
            fx, fy = far.pop()
            objs[i] = _obj(i, kind, fx, fy, h[kind][2])
    touching = {i: set(o.touching) for i, o in objs.items()}
    for i, o in objs.items():
        for j in o.touching:
            touching[j].add(i)
    return [ObjectState(o.index, o.kind, o.position, o.yaw, o.tilt, frozenset(touching[o.index]))
            for o in sorted(objs.values(), key=lambda o: o.index)]


@pytest.mark.parametrize("gap", [0.055, 0.068])
def test_bare_pair_within_tolerance_is_a_stage(gap):
    assert TASKS["HB4"].abstract_state(_hb4_scene(gap, 0), None) == 8


@pytest.mark.parametrize("gap", [0.073, 0.080])
def test_bare_pair_past_tolerance_is_nothing_built(gap):
    assert gap > SIDE_BY_SIDE[1]
    assert TASKS["HB4"].abstract_state(_hb4_scene(gap, 0), None) == 10
    assert TASKS["HB4"].abstract_state(_hb4_scene(gap, 0), BRICK) == 10


@pytest.mark.parametrize("gap", [0.055, 0.073])
@pytest.mark.parametrize("stages,expected", [(1, 6), (2, 4), (3, 2), (4, 0)])
def test_a_pair_that_carries_the_brick_counts_at_any_distance(gap, stages, expected):
    """A house built on a reset pair 0.073 m apart is a house (the authors' check says so too)."""
    assert TASKS["HB4"].abstract_state(_hb4_scene(gap, stages), None) == expected


def _moved(scene, index, x):
    return [ObjectState(o.index, o.kind, (x, o.position[1], o.position[2]) if o.index == index else o.position,
                        o.yaw, o.tilt, o.touching) for o in scene]


def test_upper_pair_past_tolerance_counts_only_under_the_roof():
    """Two cubes on the brick 0.0725 m apart: without the roof, one stage (one cube on the
    brick); with the roof resting on both, the house is done."""
    assert TASKS["HB4"].abstract_state(_moved(_hb4_scene(0.055, 3), 3, 0.5 + 0.045), None) == 4
    assert TASKS["HB4"].abstract_state(_moved(_hb4_scene(0.055, 4), 3, 0.5 + 0.045), None) == 0


def test_hb4_held_next_object_counts_one_step():
    assert TASKS["HB4"].abstract_state(_hb4_scene(0.055, 0), BRICK) == 7
    assert TASKS["HB4"].abstract_state(_hb4_scene(0.073, 1), CUBE) == 5
