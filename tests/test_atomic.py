"""Atomic writes: the new file replaces the old whole, with the mode a plain open() gives."""

import os
import stat

import pytest

from chatter.atomic import atomic_write, atomic_write_text


def test_atomic_write_replaces_whole_and_keeps_the_usual_mode(tmp_path):
    path = tmp_path / "page.html"
    path.write_text("old")
    old_mask = os.umask(0o022)
    try:
        atomic_write_text(path, "new")
    finally:
        os.umask(old_mask)
    assert path.read_text() == "new"
    assert stat.S_IMODE(path.stat().st_mode) == 0o644  # not mkstemp's owner-only 0600
    assert [p.name for p in tmp_path.iterdir()] == ["page.html"]


def test_a_failed_write_leaves_the_previous_file_and_no_temporary(tmp_path):
    path = tmp_path / "report.json"
    path.write_text("good")

    def broken(tmp):
        with open(tmp, "w") as fh:
            fh.write("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write(path, broken)
    assert path.read_text() == "good"
    assert [p.name for p in tmp_path.iterdir()] == ["report.json"]
