"""Files the processes of a MAVLink run leave for the supervisor: ``.npz`` parts and a progress file.

A part holds what one process flew: :class:`~sitl.runlog.RunLog` arrays by their field names (the process's
UAV columns), plant extras as ``extra__<name>``, counters, events, ``uav_ids`` and ``ticks_done``.  A process
rewrites its part every :data:`PART_PERIOD_S` of wall time while it flies (each time whole, through a temporary
file) and once more at the end, so a process that is killed (even by SIGKILL) leaves what it had flown until
shortly before.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from sitl.outputs import write_atomic, write_text_atomic

#: The progress file is rewritten at most this often [s of wall time].
PROGRESS_PERIOD_S = 0.25
#: A flying process rewrites its part at most this often [s of wall time].
PART_PERIOD_S = 0.5
#: Key prefix of the plant extras in a part.
EXTRA_PREFIX = "extra__"


def event_arrays(events: Sequence[tuple[float, int, str, str]]) -> dict[str, np.ndarray]:
    """A process's events (sim time [s], UAV id, kind, text) as the part arrays ``event_t_s``, ``event_uav``,
    ``event_kind`` and ``event_text`` (:func:`sitl.merge.link_events` reads them back)."""
    return {"event_t_s": np.array([e[0] for e in events], dtype=float),
            "event_uav": np.array([e[1] for e in events], dtype=int),
            "event_kind": np.array([e[2] for e in events], dtype=str),
            "event_text": np.array([e[3] for e in events], dtype=str)}


def write_part(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` to ``path`` (.npz) through a temporary file, so a reader never sees half a file."""
    write_atomic(path, lambda fh: np.savez(fh, **arrays))


class PartWriter:
    """Writes a process's part now and then while it flies (:meth:`update`) and at the end (:meth:`write`);
    ``build`` makes the arrays of the moment.  No path: does nothing."""

    def __init__(self, path: Path | None, build: Callable[[], dict[str, np.ndarray]],
                 period_s: float = PART_PERIOD_S) -> None:
        self.path, self.build, self.period_s = path, build, period_s
        self._last = time.monotonic()

    def update(self) -> None:
        if self.path is None or time.monotonic() - self._last < self.period_s:
            return
        self.write()

    def write(self) -> None:
        if self.path is None:
            return
        write_part(self.path, self.build())
        self._last = time.monotonic()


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
