"""The env pool: stepping in a worker process gives the same transitions as stepping here, a
run with ``async_envs`` is deterministic and resumes, and worker errors reach the caller."""
import numpy as np
import pytest

from leo_tutorial.training.envpool import EnvPool
from leo_tutorial.training import TrainConfig, read_log, resume, train

KWARGS = {"heightmap_size": 32, "in_hand_size": 8, "n_rotations": 16, "max_steps": 4}


def rollout(pool, steps=6):
    rng = np.random.default_rng(0)
    out = [o["heightmap"] for o, _, _ in pool.reset([0, 1])]
    for _ in range(steps):
        pool.step_async(np.stack([rng.integers(0, 32, 2), rng.integers(0, 32, 2), rng.integers(0, 16, 2)], axis=1))
        results = pool.step_wait()
        out += [r[0]["heightmap"] for r in results]
        done = [k for k, r in enumerate(results) if r[2] or r[3]]
        if done:
            out += [o["heightmap"] for o, _, _ in pool.reset(done)]
    return np.stack(out), pool.states()


def test_worker_pool_matches_in_process_pool():
    with EnvPool("HB1", 2, KWARGS, seed=3) as here, EnvPool("HB1", 2, KWARGS, seed=3, in_worker=True) as worker:
        a, states_a = rollout(here)
        b, states_b = rollout(worker)
        assert np.array_equal(a, b)
        assert states_a == states_b
        restored = worker.restore(states_b)  # rebuilds each running episode from its seed + actions
        assert len(restored) == 2
    with pytest.raises(ValueError, match="2 envs"):
        EnvPool("HB1", 2, KWARGS, seed=3).step_async([[0, 0, 0]])


def test_worker_errors_are_reported_not_hung():
    with EnvPool("HB1", 1, KWARGS, seed=0, in_worker=True) as pool:
        pool.reset([0])
        pool.step_async([[99, 0, 0]])  # row 99 is off the 32-pixel heightmap
        with pytest.raises(RuntimeError, match="env worker: ValueError.*99"):
            pool.step_wait()
        assert len(pool.reset([0])) == 1  # the worker keeps serving


TINY = dict(task="HB1", agent="leo-sdqfd", demos=1, preset="cpu", heightmap_size=32, patch_size=8, in_hand_size=8,
            n_envs=2, max_steps=4, eval_episodes=2, updates=8, eval_every=4, checkpoint_every=4, target_update=3,
            progress=False, threads=1, async_envs=True, epsilon_start=0.0)


def test_async_run_is_deterministic_and_resumes(tmp_path):
    first = read_log(train(TrainConfig(**dict(TINY, out=str(tmp_path / "a")))))
    second = read_log(train(TrainConfig(**dict(TINY, out=str(tmp_path / "b"), updates=4))))
    resumed = read_log(resume(tmp_path / "b", updates=8))
    drop = ("wall_time",)
    strip = [{k: v for k, v in row.items() if k not in drop} for row in first]
    assert [row["step"] for row in first] == [0, 4, 8]
    assert strip == [{k: v for k, v in row.items() if k not in drop} for row in resumed]
    assert len(second) == 2
