"""The replay buffer: a ring of online transitions plus a permanent store of expert ones.

Every batch is half expert, half online (the SDQfD / LEO recipe): the expert transitions
are never overwritten, so the agent keeps seeing how the task is done however long it
trains. With no expert transitions (DQN-0, LEO-DQN-0) the whole batch is online, and before
the first online transition the whole batch is expert.

One transition (all numpy, per field; H = heightmap side, h = in-hand side, pixels):

==================== ============ ==========================================================
field                dtype, shape meaning
==================== ============ ==========================================================
heightmap            f16 (1,H,W)  heights above the table (m); float16 halves the memory
in_hand              f16 (1,h,h)  in-hand image (m)
holding              i8  ()       gripper flag k: 0 empty (pick), 1 holding (place)
action               i64 (3,)     (row, col, rotation index)
reward               f32 ()       the reward the agent learns from (env or goal reward)
next_heightmap       f16 (1,H,W)  after the action
next_in_hand         f16 (1,h,h)
next_holding         i8  ()
done                 f32 ()       1 = do not bootstrap from the next state
abstract_state       i64 ()       s_bar of the state (abstractor or true label)
next_abstract_state  i64 ()       s_bar' of the next state
goal                 i64 ()       the abstract goal the action was taken for
is_expert            bool ()      True for demonstration transitions (margin loss applies)
==================== ============ ==========================================================

Memory: at the ``cpu`` preset (64 x 64) one transition is about 16.7 kB, so the default
100k capacity can reach 1.7 GB; the arrays are allocated lazily by numpy / the OS and only
the filled part is saved in a checkpoint.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def transition_fields(heightmap_size: int, in_hand_size: int) -> dict:
    """``{field: (dtype, shape)}`` of one transition for the given image sides (pixels)."""
    H, h = int(heightmap_size), int(in_hand_size)
    return {
        "heightmap": (np.float16, (1, H, H)),
        "in_hand": (np.float16, (1, h, h)),
        "holding": (np.int8, ()),
        "action": (np.int64, (3,)),
        "reward": (np.float32, ()),
        "next_heightmap": (np.float16, (1, H, H)),
        "next_in_hand": (np.float16, (1, h, h)),
        "next_holding": (np.int8, ()),
        "done": (np.float32, ()),
        "abstract_state": (np.int64, ()),
        "next_abstract_state": (np.int64, ()),
        "goal": (np.int64, ()),
        "is_expert": (np.bool_, ()),
    }


class _Store:
    """Fixed-capacity ring of transitions, one numpy array per field."""

    def __init__(self, fields: dict, capacity: int):
        self.fields = fields
        self.capacity = int(capacity)
        self.arrays = {k: np.zeros((self.capacity, *shape), dtype) for k, (dtype, shape) in fields.items()}
        self.size = 0  # how many slots hold data
        self.next = 0  # where the next write goes

    def add_many(self, batch: dict) -> None:
        n = len(batch["reward"])
        slots = (self.next + np.arange(n)) % self.capacity
        for key in self.fields:
            self.arrays[key][slots] = batch[key]
        self.next = int((self.next + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def take(self, index: np.ndarray) -> dict:
        return {k: a[index] for k, a in self.arrays.items()}


class ReplayBuffer:
    """Online ring buffer (``capacity`` transitions) + permanent expert store.

    Args:
        heightmap_size, in_hand_size: image sides in pixels (must match the env).
        capacity: online transitions kept (oldest overwritten first); 100k as in the paper.
        expert_capacity: most expert transitions (100 demos x 10 steps of HB4 = 1000 fit).
    """

    def __init__(self, heightmap_size: int, in_hand_size: int, capacity: int = 100_000,
                 expert_capacity: int = 4096):
        for name, value in (("heightmap_size", heightmap_size), ("in_hand_size", in_hand_size),
                            ("capacity", capacity), ("expert_capacity", expert_capacity)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name}={value!r} must be a positive int")
        self.heightmap_size, self.in_hand_size = int(heightmap_size), int(in_hand_size)
        self.fields = transition_fields(heightmap_size, in_hand_size)
        self.online = _Store(self.fields, capacity)
        self.expert = _Store(self.fields, expert_capacity)

    def __len__(self) -> int:
        return self.online.size + self.expert.size

    @property
    def n_online(self) -> int:
        return self.online.size

    @property
    def n_expert(self) -> int:
        return self.expert.size

    def _check(self, batch: dict) -> dict:
        missing = set(self.fields) - {"is_expert"} - set(batch)
        if missing:
            raise ValueError(f"transition batch lacks fields {sorted(missing)}; need {sorted(self.fields)}")
        n = len(np.asarray(batch["reward"]).reshape(-1))
        out = {}
        for key, (dtype, shape) in self.fields.items():
            if key == "is_expert":
                continue
            value = np.asarray(batch[key])
            if value.shape != (n, *shape):
                raise ValueError(f"field {key!r} has shape {value.shape}; expected {(n, *shape)} "
                                 f"(batch of {n}; images {self.heightmap_size} / {self.in_hand_size} px)")
            out[key] = value.astype(dtype, copy=False)
        return out

    def add(self, batch: dict) -> None:
        """Append a batch of online transitions (dict of arrays with a leading batch axis)."""
        batch = self._check(batch)
        batch["is_expert"] = np.zeros(len(batch["reward"]), bool)
        self.online.add_many(batch)

    def add_expert(self, batch: dict) -> None:
        """Store demonstration transitions permanently (they are never overwritten)."""
        batch = self._check(batch)
        n = len(batch["reward"])
        if self.expert.size + n > self.expert.capacity:
            raise ValueError(f"{self.expert.size + n} expert transitions exceed expert_capacity="
                             f"{self.expert.capacity}; build the buffer with a larger expert_capacity")
        batch["is_expert"] = np.ones(n, bool)
        self.expert.add_many(batch)

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict:
        """``batch_size`` transitions drawn uniformly with replacement: ``batch_size // 2``
        from the expert store and the rest online (all from one store when the other is
        empty). Returns ``{field: array (batch_size, ...)}``; images stay float16."""
        if len(self) == 0:
            raise ValueError("the replay buffer is empty: add transitions before sampling")
        if self.expert.size == 0:
            n_expert = 0
        elif self.online.size == 0:
            n_expert = batch_size
        else:
            n_expert = batch_size // 2
        n_online = batch_size - n_expert
        parts = []
        if n_expert:
            parts.append(self.expert.take(rng.integers(0, self.expert.size, n_expert)))
        if n_online:
            parts.append(self.online.take(rng.integers(0, self.online.size, n_online)))
        return {k: np.concatenate([p[k] for p in parts]) for k in self.fields}

    # ------------------------------------------------------------------ checkpoints
    def save(self, path: str | Path) -> None:
        """Write the filled part of both stores to ``path`` with ``np.savez`` (uncompressed:
        compressing 100 MB of heightmaps costs more time than the disk it saves)."""
        arrays = {}
        for prefix, store in (("online", self.online), ("expert", self.expert)):
            for key, array in store.arrays.items():
                arrays[f"{prefix}/{key}"] = array[: store.size]
            arrays[f"{prefix}/meta"] = np.array([store.capacity, store.size, store.next], np.int64)
        arrays["sizes"] = np.array([self.heightmap_size, self.in_hand_size], np.int64)
        with open(path, "wb") as f:  # a file object: np.savez would append ".npz" to a name
            np.savez(f, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> "ReplayBuffer":
        """The buffer saved by :meth:`save`."""
        with np.load(path) as f:
            heightmap_size, in_hand_size = (int(v) for v in f["sizes"])
            online_meta, expert_meta = f["online/meta"], f["expert/meta"]
            buffer = cls(heightmap_size, in_hand_size, int(online_meta[0]), int(expert_meta[0]))
            for prefix, store, meta in (("online", buffer.online, online_meta), ("expert", buffer.expert, expert_meta)):
                store.size, store.next = int(meta[1]), int(meta[2])
                for key in store.arrays:
                    store.arrays[key][: store.size] = f[f"{prefix}/{key}"]
        return buffer
