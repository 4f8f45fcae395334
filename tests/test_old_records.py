"""Records written before the package was reorganised (issue #23) still load through today's
public names: a run folder, its checkpoint (networks, optimiser, replay buffer, RNG states), a
weight snapshot, and the run's label and summary. (Abstractor checkpoints: tests/test_abstractor.py.)"""
import shutil
from pathlib import Path

import numpy as np
import pytest

from leo_tutorial.training import load_agent, load_checkpoint, load_config, read_log, run_label, run_summary

REPO = Path(__file__).resolve().parents[1]
RUNS = REPO / "results" / "runs"
CHECKPOINTED = RUNS / "hb4-sdqfd-100-s0-filmwide" / "run"  # stopped at its checkpoint step_00003000 of 6000
SNAPSHOT = RUNS / "hb4-leo-sdqfd-25-expertonly-s0-filmwide" / "run" / "snapshots" / "step_00003000.pt"


def test_an_old_run_folder_and_its_checkpoint_load(tmp_path):
    run = tmp_path / "run"
    shutil.copytree(CHECKPOINTED, run)  # load_checkpoint may rename an unreadable checkpoint: never in results/
    config = load_config(run)
    assert (config.task, config.agent, config.preset) == ("HB4", "sdqfd", "cpu-film-wide")
    rows = read_log(run)
    assert rows[-1]["step"] == 3000 and config.updates == 6000 and 0.0 <= rows[-1]["eval_success"] <= 1.0  # stopped
    assert run_label(config).startswith("SDQfD-100") and run_summary(run)["updates_done"] == 3000
    folder, state, buffer = load_checkpoint(run)
    assert folder.name == "step_00003000" and state["step"] == 3000 and buffer.n_expert > 0
    assert {"agent", "rng", "slots", "log_offsets"} <= set(state)
    agent, loaded = load_agent(run)
    assert loaded == config
    batch = buffer.sample(4, np.random.default_rng(0))
    actions = agent.act(batch["heightmap"], batch["in_hand"], batch["holding"], batch["abstract_state"],
                        batch["goal"], epsilon=0.0)
    assert actions.shape == (4, 3) and (actions[:, :2] < config.network_preset().heightmap_size).all()


@pytest.mark.parametrize("safe", [False, True])
def test_an_old_snapshot_loads_and_acts(safe):
    agent, config = load_agent(SNAPSHOT, safe=safe)  # safe: without unpickling code, as the grader reads
    assert config.agent == "leo-sdqfd" and config.task == "HB4"
    size = config.network_preset().heightmap_size
    heightmaps = np.zeros((2, 1, size, size), np.float32)
    in_hands = np.zeros((2, 1, config.network_preset().in_hand_size, config.network_preset().in_hand_size), np.float32)
    actions = agent.act(heightmaps, in_hands, np.zeros(2, np.int8), np.array([4, 4]), np.array([3, 3]), epsilon=0.0)
    assert actions.shape == (2, 3)
