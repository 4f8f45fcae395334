"""leo_tutorial.atomic: a failed write keeps the old file and leaves no temporary behind."""
import numpy as np
import pytest

from leo_tutorial.atomic import atomic_write, atomic_write_text


def test_text_replaces_and_leaves_nothing_else(tmp_path):
    path = tmp_path / "sub" / "config.json"
    atomic_write_text(path, "one")
    atomic_write_text(path, "two")
    assert path.read_text() == "two"
    assert sorted(p.name for p in path.parent.iterdir()) == ["config.json"]


def test_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "data.npz"
    atomic_write(path, lambda tmp: np.savez_compressed(tmp, x=np.arange(3)), ".tmp.npz")

    def crash(tmp):
        with open(tmp, "wb") as f:
            f.write(b"half a file")
        raise KeyboardInterrupt  # as if the run were interrupted mid-write

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, crash, ".tmp.npz")
    assert np.load(path)["x"].tolist() == [0, 1, 2]
    assert [p.name for p in tmp_path.iterdir()] == ["data.npz"]
