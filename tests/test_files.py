"""crowdnav_base.files.write_atomically: the old file or the new one, never half of one."""

from __future__ import annotations

from pathlib import Path

import pytest

from crowdnav_base.files import write_atomically


def test_replaces_whole_and_leaves_nothing_after_a_failed_write(tmp_path: Path) -> None:
    path = tmp_path / "summary.csv"
    write_atomically(path, lambda tmp: tmp.write_text("a\n1\n"))
    assert path.read_text() == "a\n1\n"

    def half(tmp: Path) -> None:
        tmp.write_text("a\n")  # part of the new file, then the write fails
        raise OSError("no space left on device")

    with pytest.raises(OSError, match="no space"):
        write_atomically(path, half)
    assert path.read_text() == "a\n1\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.csv"]  # no temporary left
