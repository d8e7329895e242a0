"""Writing a file so that no reader ever sees half of it: write a temporary file beside it, then rename."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

#: Appended to the final name to make the temporary one (same folder, so the rename is atomic).
TMP_SUFFIX = ".tmp"


@contextmanager
def replacing(path: Path, tmp_suffix: str = TMP_SUFFIX) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; when the block ends without error it becomes ``path``
    (``os.replace``), otherwise it is removed and ``path`` keeps its old content.  The folder must exist."""
    tmp = path.with_name(path.name + tmp_suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` through :func:`replacing`."""
    with replacing(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
