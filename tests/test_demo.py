"""`leo demo`, the README's main job, on a tiny budget."""
from pathlib import Path

from leo_tutorial.demo import run_demo, shipped_abstractor


def test_demo_makes_pictures_a_run_and_a_curve(tmp_path):
    res = run_demo(task="HB1", episodes=1, out=tmp_path, updates=2, eval_every=1, eval_episodes=1)
    assert all(Path(p).exists() for p in res["pictures"])
    assert Path(res["learning_curve"]).stat().st_size > 10_000
    assert [s for s, _ in res["eval_success"]] == [0, 1, 2]
    assert 0.0 <= res["final_eval_success"] <= 1.0
    assert res["abstractor"] == ("invariant" if shipped_abstractor("HB1") else "true")


def test_demo_rejects_negative_updates(tmp_path):
    import pytest

    with pytest.raises(ValueError, match="updates"):
        run_demo(out=tmp_path, updates=-1)
