"""Atomic output: permissions follow the umask, output paths are checked before any work."""

from __future__ import annotations

import os
import stat

import pytest

from aerotri.errors import AerotriError, OutputPathError
from aerotri.io import read_block, write_block
from aerotri.io.atomic import atomic_write_bytes, atomic_write_text, check_output_path


@pytest.fixture
def umask():
    """Set a umask for one test and restore the previous one after it."""
    old = os.umask(0o022)
    os.umask(old)

    def set_mask(mask):
        os.umask(mask)

    yield set_mask
    os.umask(old)


def _mode(p):
    return stat.S_IMODE(os.stat(p).st_mode)


@pytest.mark.parametrize("mask, expected", [(0o022, 0o644), (0o002, 0o664), (0o077, 0o600),
                                            (0o027, 0o640)])
def test_new_file_gets_umask_mode(tmp_path, umask, mask, expected):
    umask(mask)
    atomic_write_text(tmp_path / "a.txt", "x")
    atomic_write_bytes(tmp_path / "b.bin", b"x")
    assert _mode(tmp_path / "a.txt") == expected
    assert _mode(tmp_path / "b.bin") == expected


def test_replaced_file_keeps_its_mode(tmp_path, umask):
    umask(0o022)
    p = tmp_path / "a.txt"
    p.write_text("old")
    os.chmod(p, 0o664)
    atomic_write_text(p, "new")
    assert p.read_text() == "new" and _mode(p) == 0o664
    assert [q.name for q in tmp_path.iterdir()] == ["a.txt"]  # no temporary file left


def test_written_block_files_follow_umask(tmp_path, umask):
    umask(0o022)
    b = read_block(os.path.join(os.path.dirname(__file__), "..", "..", "sample_blocks", "demo"))
    out = write_block(b, tmp_path / "copy")
    modes = {q.name: _mode(q) for q in out.iterdir() if q.is_file()}
    assert modes and set(modes.values()) == {0o644}, modes


def test_check_output_path_accepts_stdout_and_writable_file(tmp_path):
    check_output_path("-", "--csv")
    check_output_path(tmp_path / "r.json", "--json")
    (tmp_path / "r.json").write_text("{}")
    check_output_path(tmp_path / "r.json", "--json")            # an existing file is replaced
    check_output_path(tmp_path / "new_dir", "OUT", directory=True)
    check_output_path(tmp_path, "OUT", directory=True)


def test_check_output_path_directory_given_for_file(tmp_path):
    with pytest.raises(OutputPathError, match=r"--json .*: is a directory; give a file name"):
        check_output_path(tmp_path, "--json")


def test_check_output_path_missing_parent(tmp_path):
    with pytest.raises(OutputPathError, match=r"--csv .*directory .*nope does not exist"):
        check_output_path(tmp_path / "nope" / "r.csv", "--csv")
    with pytest.raises(OutputPathError, match="does not exist"):
        check_output_path(tmp_path / "nope" / "out", "OUT", directory=True)


def test_check_output_path_parent_is_a_file(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputPathError, match="is not a directory"):
        check_output_path(tmp_path / "f" / "r.csv", "--csv")
    with pytest.raises(OutputPathError, match="exists and is not a directory"):
        check_output_path(tmp_path / "f", "OUT", directory=True)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="permission bits do not bind root")
def test_check_output_path_read_only_parent(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o555)
    try:
        with pytest.raises(OutputPathError, match="permission denied"):
            check_output_path(ro / "r.json", "--json")
    finally:
        os.chmod(ro, 0o755)


def test_output_path_error_is_an_aerotri_error():
    assert issubclass(OutputPathError, AerotriError) and issubclass(OutputPathError, OSError)


def test_check_output_path_not_writable_message(tmp_path, monkeypatch):
    # the same branch as the read-only test above, also where the tests run as root
    monkeypatch.setattr(os, "access", lambda p, mode: False)
    with pytest.raises(OutputPathError, match=r"cannot write to directory .*permission denied"):
        check_output_path(tmp_path / "r.json", "--json")
    with pytest.raises(OutputPathError, match="directory is not writable"):
        check_output_path(tmp_path, "OUT", directory=True)


def test_replace_files_moves_a_set_together_and_an_interrupt_waits(tmp_path, monkeypatch):
    """The files of a new block replace the old ones together: a SIGINT that arrives
    between two renames is delivered only after the last, a name the new set lacks is
    removed, other files stay, and a replaced file keeps its mode."""
    import signal

    from aerotri.io import atomic

    old, new = tmp_path / "blk", tmp_path / ".new.tmp"
    old.mkdir()
    new.mkdir()
    for n in ("a.csv", "b.csv", "gone.csv", "other.txt"):
        (old / n).write_text("old " + n)
    os.chmod(old / "a.csv", 0o640)
    for n in ("a.csv", "b.csv", "c.csv"):
        (new / n).write_text("new " + n)
    seen = []
    real = os.replace

    def replace(a, b):
        if not seen:
            os.kill(os.getpid(), signal.SIGINT)     # held: not raised here
        seen.append([p.read_text() for p in sorted(old.glob("*.csv"))])
        real(a, b)

    monkeypatch.setattr(atomic.os, "replace", replace)
    with pytest.raises(KeyboardInterrupt):
        atomic.replace_files(new, old, ("a.csv", "b.csv", "c.csv", "gone.csv"))
    assert len(seen) == 3                          # every rename ran before the interrupt
    assert {p.name: p.read_text() for p in old.iterdir()} == {
        "a.csv": "new a.csv", "b.csv": "new b.csv", "c.csv": "new c.csv",
        "other.txt": "old other.txt"}
    assert _mode(old / "a.csv") == 0o640
    assert not list(new.iterdir())
