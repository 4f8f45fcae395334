"""Atomic file writes: a reader (or a resumed run) sees the old file or the new one, never half.

Every writer goes to a temporary file in the destination's own folder (so ``os.replace`` is
a rename on one file system), is flushed to disk, and only then replaces the destination.
A process killed mid-write leaves at most a stray temporary file, never a truncated result.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable


def atomic_write(path: str | Path, write: Callable[[str], None], suffix: str = ".tmp") -> Path:
    """Create or replace ``path`` with whatever ``write(tmp_path)`` writes to ``tmp_path``.

    ``write`` gets a path string (``np.savez``, ``torch.save`` and ``Path.write_text`` all
    take one). ``suffix`` is the temporary file's ending: ``np.savez`` appends ``.npz`` to
    names without it, so pass ``".tmp.npz"`` for it. Returns ``path`` as a ``Path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb+") as f:  # flush what write() left in the OS cache to disk
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Create or replace the text file ``path`` with ``text`` (UTF-8), atomically."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"), ".tmp")
