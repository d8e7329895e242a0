"""Output folders and files: checked before anything flies, written whole or not at all.

:func:`check_out_dir` makes sure a folder can be written (creating it) and names the path and the reason when it
cannot, so a bad ``--out`` costs nothing: no run is flown for outputs that cannot be kept.  :func:`write_atomic`
writes a file through a temporary name in the same folder and renames it, so a reader (or a run interrupted
half-way) never leaves half a file.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from sitl.schema import ScenarioError


def check_out_dir(path: Path, what: str = "--out") -> Path:
    """``path`` if it is, or can be made, a folder this process writes to; ScenarioError naming it and why
    otherwise.  Nothing is left behind: the folder itself is made only when the first output is written."""
    try:
        base = path
        while not base.exists():  # the nearest part of the path that exists must be a writable folder
            if base.parent == base:
                break
            base = base.parent
        if not base.is_dir():
            why = "exists and is not a folder" if base == path else f"{base} is a file, not a folder"
            raise ScenarioError(f"{what} {path}: {why}")
        probe = base / f".write-check-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ScenarioError(f"{what} {path}: cannot write there ({exc.strerror or exc})") from None
    return path


@contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (its folder made if missing) for a writer that wants a name; when the block
    ends without error it becomes ``path`` (``os.replace``), otherwise it is removed and ``path`` is left as it
    was.  The temporary name keeps the suffix (some writers append their own otherwise)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_atomic(path: Path, write: Callable[[IO[bytes]], object]) -> Path:
    """Write ``path`` whole: ``write`` fills a temporary file beside it, which then replaces ``path``."""
    with replacing(path) as tmp, tmp.open("wb") as fh:
        write(fh)
    return path


def write_text_atomic(path: Path, text: str) -> Path:
    """:func:`write_atomic` of UTF-8 text."""
    return write_atomic(path, lambda fh: fh.write(text.encode("utf-8")))

