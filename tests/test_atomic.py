"""atomic_write: the old file survives a failed write, and no temporary file is left."""

import os

import pytest

from lopal.atomic import atomic_write


def test_successful_write_replaces_the_file(tmp_path):
    path = tmp_path / "sub" / "f.txt"
    with atomic_write(path, "w") as fh:
        fh.write("new")
    assert path.read_text() == "new"
    assert [p.name for p in path.parent.iterdir()] == ["f.txt"]


def test_failed_write_keeps_the_old_content_and_removes_the_temp_file(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="killed"):
        with atomic_write(path) as fh:
            fh.write(b"half of the new")
            raise RuntimeError("killed mid-write")
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.bin"]


def test_new_files_get_the_umask_mode_and_replaced_files_keep_theirs(tmp_path):
    old = os.umask(0o022)
    try:
        with atomic_write(tmp_path / "new.csv", "w") as fh:
            fh.write("a\n")
        assert (tmp_path / "new.csv").stat().st_mode & 0o777 == 0o644  # not mkstemp's 0600
        target = tmp_path / "old.csv"
        target.write_text("x\n")
        os.chmod(target, 0o640)
        with atomic_write(target, "w") as fh:
            fh.write("y\n")
        assert target.stat().st_mode & 0o777 == 0o640 and target.read_text() == "y\n"
    finally:
        os.umask(old)
