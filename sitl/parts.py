"""Files the processes of a MAVLink run leave for the supervisor: ``.npz`` parts and a progress file."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from sitl.atomic_file import replacing, write_text_atomic

#: The progress file is rewritten at most this often [s of wall time].
PROGRESS_PERIOD_S = 0.25


def write_part(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` to ``path`` (.npz) through a temporary file, so a reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path, ".tmp.npz") as tmp:  # np.savez appends .npz to a name without it
        np.savez(tmp, **arrays)


def read_part(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


class ProgressWriter:
    """Writes ``done total`` to a small file now and then (no file: does nothing)."""

    def __init__(self, path: Path | None, total: int) -> None:
        self.path, self.total = path, total
        self._last = 0.0

    def update(self, done: int) -> None:
        if self.path is None:
            return
        now = time.monotonic()
        if now - self._last < PROGRESS_PERIOD_S and done < self.total:
            return
        self._last = now
        write_text_atomic(self.path, f"{done} {self.total}\n")

    def close(self) -> None:
        """Nothing to release (the file is rewritten whole each time); here for symmetry with ``with``."""


def read_progress(path: Path) -> tuple[int, int] | None:
    try:
        done, total = path.read_text(encoding="utf-8").split()
        return int(done), int(total)
    except (OSError, ValueError):
        return None
