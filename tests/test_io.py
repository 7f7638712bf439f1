"""Unit tests of dexcraft_pb.io: atomic writes and their file mode, output-path checks, the folder lock."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dexcraft_pb import io
from dexcraft_pb.io import (
    LOCK_NAME,
    FolderLock,
    OutputError,
    check_output_dir,
    check_output_file,
    write_atomic,
    write_new_file,
)

# A process that takes the folder lock of argv[1], says so on stdout, then holds it until stdin closes or it is
# killed.
HOLDER = """
import sys
from dexcraft_pb.io import FolderLock
lock = FolderLock(sys.argv[1], wait=False)
print("locked", flush=True)
sys.stdin.read()
lock.release()
"""


def _holder(folder: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(folder)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "locked"
    return proc


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_write_atomic_honours_the_umask(tmp_path, mask):
    old = os.umask(mask)
    try:
        path = write_atomic(tmp_path / "sub" / "a.json", "{}\n")
    finally:
        os.umask(old)
    assert path.read_text() == "{}\n"
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask
    assert [p.name for p in path.parent.iterdir()] == ["a.json"]  # no temporary file left


def test_write_atomic_keeps_the_mode_of_the_file_it_replaces(tmp_path):
    path = tmp_path / "a.json"
    path.write_text("old")
    path.chmod(0o640)
    write_atomic(path, "new")
    assert path.read_text() == "new" and path.stat().st_mode & 0o777 == 0o640


def test_write_atomic_failure_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "a.json"
    path.write_text("old")

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(io.os, "replace", full)
    with pytest.raises(OutputError, match="No space left on device"):
        write_atomic(path, "new")
    monkeypatch.undo()
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_write_new_file_writes_the_bytes_and_never_overwrites(tmp_path):
    path = tmp_path / "f.memmap"
    write_new_file(path, memoryview(bytes(range(8))))
    assert path.read_bytes() == bytes(range(8))
    with pytest.raises(FileExistsError):
        write_new_file(path, b"x")


def test_check_output_dir_accepts_a_new_nested_folder_and_creates_nothing(tmp_path):
    target = tmp_path / "a" / "b"
    assert check_output_dir(target) == target
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fault", ["file", "parent_file", "proc"])
def test_check_output_dir_refuses_bad_paths(tmp_path, fault):
    (tmp_path / "f").write_text("x")
    target = {"file": tmp_path / "f", "parent_file": tmp_path / "f" / "sub", "proc": Path("/proc/dexcraft-out")}[fault]
    message = {"file": "exists and is not a folder", "parent_file": "is not a folder", "proc": "cannot write there"}
    with pytest.raises(OutputError, match=message[fault]):
        check_output_dir(target)
    assert (tmp_path / "f").read_text() == "x" and sorted(p.name for p in tmp_path.iterdir()) == ["f"]


def test_check_output_dir_refuses_a_disk_without_room_for_the_first_item(tmp_path, monkeypatch):
    monkeypatch.setattr(io, "free_bytes", lambda path: 3_000_000)
    check_output_dir(tmp_path, need_bytes=2_000_000)
    with pytest.raises(OutputError, match=r"too little free space \(3\.0 MB free.*5\.0 MB"):
        check_output_dir(tmp_path, need_bytes=5_000_000)


def test_check_output_file_refuses_a_folder(tmp_path):
    with pytest.raises(OutputError, match="is a folder"):
        check_output_file(tmp_path)
    assert check_output_file(tmp_path / "x.gif") == tmp_path / "x.gif"


def test_a_second_writer_is_refused_with_the_holders_pid_and_takes_over_after_kill_9(tmp_path):
    holder = _holder(tmp_path)
    try:
        with pytest.raises(OutputError, match=rf"being written by another process \(pid {holder.pid}\)"):
            FolderLock(tmp_path, wait=False)
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert (tmp_path / LOCK_NAME).exists()  # a kill -9 leaves the file, but no lock
    with FolderLock(tmp_path, wait=False) as lock:
        assert lock.held and (tmp_path / LOCK_NAME).read_text().strip() == str(os.getpid())
    assert not (tmp_path / LOCK_NAME).exists()  # released: the folder is as it was


def test_a_waiting_writer_gets_the_folder_when_the_holder_finishes(tmp_path, capfd):
    holder = _holder(tmp_path)
    started = time.monotonic()
    subprocess.Popen(["sh", "-c", f"sleep 1; kill {holder.pid}"])  # the holder ends a second from now
    with FolderLock(tmp_path):
        waited = time.monotonic() - started
        assert holder.wait() == -signal.SIGTERM
    assert waited > 0.5
    err = capfd.readouterr().err
    assert f"is being written by another process (pid {holder.pid}); waiting" in err


def test_a_second_lock_in_the_same_process_fails_instead_of_waiting_forever(tmp_path):
    with FolderLock(tmp_path), pytest.raises(OutputError, match="already being written by this process"):
        FolderLock(tmp_path)
