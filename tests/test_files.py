"""files: atomic writes leave the old file or the new one, never a half-written one."""

import os

import pytest

from jaxqnav.files import create_exclusive, write_atomic


def test_write_atomic_replaces_or_keeps(tmp_path):
    path = tmp_path / "a.txt"
    write_atomic(str(path), lambda p: open(p, "w").write("first"))
    assert path.read_text() == "first"

    def fails(p):
        with open(p, "w") as f:
            f.write("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomic(str(path), fails)
    assert path.read_text() == "first"  # the old file, untouched
    assert os.listdir(tmp_path) == ["a.txt"]  # no temporary left


def test_create_exclusive_never_replaces(tmp_path):
    path = str(tmp_path / "manifest.json")
    assert create_exclusive(path, lambda p: open(p, "w").write("mine"))
    assert not create_exclusive(path, lambda p: open(p, "w").write("theirs"))
    assert open(path).read() == "mine" and os.listdir(tmp_path) == ["manifest.json"]
