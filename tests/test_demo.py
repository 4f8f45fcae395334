"""`leo demo`, the README's main job, on a tiny budget; its timing and slow-machine logic as pure functions."""
import json
from pathlib import Path

import pytest

from leo_tutorial import demo
from leo_tutorial.demo import run_demo, shipped_abstractor

ROOT = Path(__file__).resolve().parents[1]


def test_demo_makes_pictures_a_run_a_curve_and_its_record(tmp_path):
    said = []
    res = run_demo(task="HB1", episodes=1, out=tmp_path, updates=2, eval_every=1, eval_episodes=1, say=said.append)
    assert all(Path(p).exists() for p in res["pictures"])
    assert Path(res["learning_curve"]).stat().st_size > 10_000
    assert [s for s, _ in res["eval_success"]] == [0, 1, 2]
    assert 0.0 <= res["final_eval_success"] <= 1.0
    assert res["abstractor"] == ("invariant" if shipped_abstractor("HB1") else "true")
    assert res["seconds_per_update"] > 0 and res["cpu"] in ("bf16", "fp32")
    record = json.loads(Path(res["record"]).read_text())
    assert record["final_eval_success"] == res["final_eval_success"]
    # the committed record of a measured demo has the same keys
    kept = json.loads((ROOT / "results" / "demo" / demo.RECORD).read_text())
    assert set(kept) <= set(record) and "cpu" in record


def test_demo_times_its_first_updates_then_resumes_the_same_run(tmp_path):
    said = []
    res = run_demo(task="HB1", episodes=1, out=tmp_path, updates=3, eval_every=3, eval_episodes=1, timed_updates=1,
                   say=said.append)
    assert [s for s, _ in res["eval_success"]] == [0, 3]  # the planned evaluations only
    assert any(line.startswith("expected: about ") and "for 3 updates" in line for line in said)
    config = json.loads((Path(res["run_dir"]) / "config.json").read_text())
    assert (config["updates"], config["eval_every"]) == (3, 3)


def test_demo_rejects_negative_updates(tmp_path):
    with pytest.raises(ValueError, match="updates"):
        run_demo(out=tmp_path, updates=-1)


@pytest.mark.parametrize("kind", sorted(demo.SPEED_REFERENCES))
def test_reference_speed_is_read_from_the_benchmark_result(kind):
    relative, keys = demo.SPEED_REFERENCES[kind]
    value = json.loads((ROOT / relative).read_text())
    for key in keys:
        value = value[key]
    assert demo.reference_speed(kind) == {"seconds_per_update": value, "source": relative}
    assert demo.reference_speed(kind, root=ROOT / "nowhere") is None


def test_seconds_per_update_leaves_the_evaluations_out():
    assert demo.seconds_per_update(12.0, 10, evaluations=1, eval_seconds=2.0) == pytest.approx(1.0)
    # evaluations that seem to take longer than the whole: the whole time counts (never 0)
    assert demo.seconds_per_update(1.0, 4, evaluations=1, eval_seconds=2.0) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="timed_updates"):
        demo.seconds_per_update(1.0, 0, 0, 0.0)


def test_expected_seconds_counts_the_updates_and_evaluations_to_come():
    assert demo.evaluations_after(10, 300, 100) == 3  # at 100, 200, 300
    assert demo.evaluations_after(10, 250, 100) == 3  # at 100, 200 and the last update
    assert demo.evaluations_after(100, 300, 100) == 2
    assert demo.expected_seconds(5.0, 10, 300, 100, per_update=0.5, eval_seconds=2.0) == pytest.approx(
        5.0 + 290 * 0.5 + 3 * 2.0)


def test_speed_lines_say_the_expected_time_and_flag_a_slow_machine():
    reference = {"seconds_per_update": 0.5, "source": "results/x.json"}
    quiet = demo.speed_lines(0.6, 180.0, 300, 10, "fp32", reference)
    assert quiet == ["expected: about 3.0 min for 300 updates on this machine (0.60 s per update over the first 10)"]
    slow = demo.speed_lines(25.0, 7500.0, 300, 10, "fp32", reference)
    assert len(slow) == 2
    assert "25.00 s per update measured, 0.50 s expected" in slow[1] and "results/x.json" in slow[1]
    assert "another job" in slow[1] and "--updates" in slow[1]
    assert demo.speed_lines(0.5 * demo.SLOW_FACTOR, 1.0, 300, 10, "bf16", reference)[1:] == []
    assert len(demo.speed_lines(25.0, 1.0, 300, 10, "bf16", None)) == 1  # no reference: no verdict
