"""sitl.atomic_file: the file appears whole or not at all, and no temporary file is left behind."""

from __future__ import annotations

from pathlib import Path

import pytest

from sitl.atomic_file import replacing, write_text_atomic


def test_write_replaces_the_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "summary.json"
    path.write_text("old", encoding="utf-8")
    write_text_atomic(path, "new\n")
    assert path.read_text(encoding="utf-8") == "new\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_an_error_keeps_the_old_content_and_removes_the_temporary(tmp_path: Path) -> None:
    path = tmp_path / "table1.md"
    path.write_text("old", encoding="utf-8")
    with pytest.raises(RuntimeError, match="half written"), replacing(path) as tmp:
        tmp.write_text("half", encoding="utf-8")
        raise RuntimeError("half written")
    assert path.read_text(encoding="utf-8") == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table1.md"]
