"""Writing outputs safely: atomic files, output-path checks before a run, write errors as one line, folder locks.

Every command that writes checks its output path first (:func:`check_output_dir`), so a path naming a file, a
file standing in for a parent folder, a folder it cannot write or a disk without room for the first item
fails in one line before any work. Errors during the run (a full or read-only disk) become an
:class:`OutputError`, also one line, after the writer removed its partial item. A dataset writer holds a
:class:`FolderLock` on its folder for the whole run, so two writers never interleave into one folder.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import secrets
import stat
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType

from dexcraft_pb.errors import DexcraftError

# The lock file a writer holds in its folder; removed when the writer releases it.
LOCK_NAME = ".dexcraft.lock"
# Room every output must have before a run starts (its small JSON files, a log, a first checkpoint header).
MIN_FREE_BYTES = 1 << 20


class OutputError(DexcraftError, OSError):
    """An output that cannot be written: a bad output path, a full or read-only disk, a folder in use.

    A ``DexcraftError`` (the command line prints it on one line and exits with status 2) and an ``OSError`` (so
    code that handles write failures keeps handling it).
    """


def output_error(path: str | os.PathLike[str], err: OSError, doing: str = "write") -> OutputError:
    """``path: cannot <doing> (<the system's reason>)`` as an :class:`OutputError`."""
    if isinstance(err, OutputError):
        return err
    return OutputError(f"{path}: cannot {doing} ({err.strerror or err})")


def _create_exclusive(folder: Path, prefix: str) -> tuple[Path, int]:
    """A new file ``folder/prefix<random>`` opened for writing; its mode follows the umask, as open() does."""
    while True:
        path = folder / f"{prefix}{secrets.token_hex(4)}"
        try:
            return path, os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
        except FileExistsError:
            continue


def write_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename, so readers never see half a file.

    The file gets the mode a plain ``open(path, "w")`` would give it: the umask's for a new file, the old
    file's when it replaces one. A failed write leaves the old file (if any) and no temporary file; it raises
    :class:`OutputError`.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp, fd = _create_exclusive(path.parent, f".{path.name}.")
    except OSError as err:
        raise output_error(path, err) from None
    try:
        with contextlib.suppress(FileNotFoundError):  # replacing a file keeps its mode, as open() would
            os.fchmod(fd, stat.S_IMODE(os.stat(path).st_mode))
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise output_error(path, err) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_new_file(path: str | os.PathLike[str], data: bytes | memoryview) -> None:
    """Create ``path`` (which must not exist) holding ``data``, with ordinary writes; the mode follows the umask.

    Arrays go to disk this way rather than through a memory map: on a full disk a write returns ENOSPC (an
    ``OSError``), where a store into a mapped page that cannot be allocated kills the process with SIGBUS.
    """
    view = memoryview(data).cast("B")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
    try:
        while view:
            view = view[os.write(fd, view):]
    finally:
        os.close(fd)


def free_bytes(path: str | os.PathLike[str]) -> int:
    """Bytes an unprivileged writer may still use on the filesystem holding ``path``."""
    info = os.statvfs(path)
    return info.f_bavail * info.f_frsize


def _megabytes(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def check_output_dir(path: str | os.PathLike[str], need_bytes: int = 0) -> Path:
    """Check, before any work, that ``path`` can be (or already is) a folder this process writes into.

    Refused, each with one :class:`OutputError` line: ``path`` exists and is not a folder; a parent on the way
    is a file; the nearest existing folder cannot take a new file (read-only filesystem, no permission, a
    virtual filesystem like /proc); or its filesystem has less than ``max(need_bytes, MIN_FREE_BYTES)`` free,
    where ``need_bytes`` is what the first item the command writes takes. Nothing is created or changed.
    """
    path = Path(path)
    if os.path.lexists(path) and not path.is_dir():
        raise OutputError(f"{path}: exists and is not a folder")
    existing = path
    while not os.path.lexists(existing):
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(f"{path}: {existing} is not a folder")
    try:  # the one sure test of writability: make a file there (and take it away again)
        probe, fd = _create_exclusive(existing, ".dexcraft-probe-")
        os.close(fd)
        probe.unlink()
    except OSError as err:
        raise OutputError(f"{path}: cannot write there ({err.strerror or err})") from None
    need = max(int(need_bytes), MIN_FREE_BYTES)
    free = free_bytes(existing)
    if free < need:
        raise OutputError(f"{path}: too little free space ({_megabytes(free)} free, the first item needs about "
                          f"{_megabytes(need)})")
    return path


def check_output_file(path: str | os.PathLike[str], need_bytes: int = 0) -> Path:
    """Like :func:`check_output_dir` for a file to be written at ``path`` (which must not be a folder)."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder, not a file name")
    check_output_dir(path.parent, need_bytes)
    return path


class FolderLock:
    """Exclusive right to write into folder ``root``, held from construction until :meth:`release`.

    The lock is ``fcntl.flock`` on ``root/.dexcraft.lock``: the kernel drops it when its process ends, however
    it ends, so a ``kill -9`` never leaves a folder locked (the next writer takes the stale file over). The
    holder's pid is written into the file for the message of a second writer. Released, the lock file is
    removed; the inode check after locking makes that safe against a writer that opened the old file.

    A second writer **waits** (``wait=True``, what every command does): it prints one line naming the holder's
    pid to stderr and blocks until the folder is free, then continues from what the first left (every writer
    resumes a folder), so two identical commands started together give one complete folder, with nothing
    duplicated. With ``wait=False`` it raises :class:`OutputError` instead. A second lock on the same folder in
    the holder's own process is always an error (waiting would never end).
    """

    def __init__(self, root: str | os.PathLike[str], wait: bool = True) -> None:
        self.root = Path(root)
        self.path = self.root / LOCK_NAME
        self._fd: int | None = None
        self._owner = os.getpid()
        self._announced = False
        while self._fd is None:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
            except OSError as err:
                raise output_error(self.root, err, "lock the folder") from None
            try:
                self._lock(fd, wait)
            except BaseException:
                os.close(fd)
                raise

    def _lock(self, fd: int, wait: bool) -> None:
        """Lock ``fd``, and keep it when it is still the folder's lock file (else it was removed meanwhile and
        the caller opens the new one)."""
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_pid(fd)
            if holder == os.getpid():
                raise OutputError(f"{self.root} is already being written by this process") from None
            who = f"pid {holder}" if holder else "pid unknown"
            if not wait:
                raise OutputError(f"{self.root} is being written by another process ({who}); wait for it to "
                                  "finish, or write somewhere else") from None
            if not self._announced:
                self._announced = True
                print(f"dexcraft: {self.root} is being written by another process ({who}); waiting for it "
                      "to finish", file=sys.stderr, flush=True)
            fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            current = os.stat(self.path)
        except FileNotFoundError:
            current = None
        mine = os.fstat(fd)
        if current is None or (current.st_dev, current.st_ino) != (mine.st_dev, mine.st_ino):
            os.close(fd)  # the holder released and removed this file; lock the folder's new one
            return
        with contextlib.suppress(OSError):  # the pid only informs a second writer; a full disk may refuse it
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        """Give the folder up (removes the lock file); a second call does nothing."""
        fd, self._fd = self._fd, None
        if fd is None or os.getpid() != self._owner:
            return  # a forked child's copy: the lock and its file stay the parent's
        with contextlib.suppress(OSError):  # while still locked: a waiter then sees the file gone and retries
            self.path.unlink(missing_ok=True)
        os.close(fd)  # closing drops the flock

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None) -> None:
        self.release()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # at interpreter shutdown; the kernel drops the lock anyway
            self.release()


@contextlib.contextmanager
def writing_folder(root: str | os.PathLike[str], wait: bool = True) -> Iterator[Path]:
    """Create the folder ``root`` if needed and hold its :class:`FolderLock` for the ``with`` block."""
    root = Path(root)
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise output_error(root, err, "create the folder") from None
    with FolderLock(root, wait=wait):
        yield root


def _read_pid(fd: int) -> int | None:
    """The pid a lock holder wrote into its lock file (None when it has not written it yet)."""
    for _ in range(20):  # the holder writes it right after locking: wait up to 0.2 s for it
        text = os.pread(fd, 32, 0).decode(errors="replace").strip()
        if text.isdigit():
            return int(text)
        time.sleep(0.01)
    return None
