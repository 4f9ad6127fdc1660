"""Writing files so that nothing is lost: a lock per result, unique temporary files renamed
atomically, and output folders checked before any work.

A result ``out.h5`` is only ever replaced by ``os.replace`` of a complete temporary file
``out.h5.<pid>.<random>.partial`` (or ``.tmp``) in the same folder, so a reader sees the old
file or the new one, never half of one, and a process killed at any moment leaves the old file
as it was. The lock ``out.h5.lock`` (``fcntl.flock``, held for the writer's life) keeps two
writers of one result apart; the kernel releases it when its holder dies, so a lock file left
by a killed process is never stale.
"""

import errno
import fcntl
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from demfat.errors import InputError

#: Longest suffix added to a result's name by a temporary file: ".<pid>.<random>.partial",
#: pid up to 7 digits (Linux pid_max 2^22), 8 random characters (tempfile).
TEMP_SUFFIX_MAX = 1 + 7 + 1 + 8 + len(".partial")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def temporary(path, suffix=".partial") -> Path:
    """A new empty file beside ``path``, named ``<name>.<pid>.<random><suffix>``, with the
    permissions a plain new file gets (mkstemp's own are 0600). InputError if the folder cannot
    hold it."""
    path = Path(path)
    try:
        fd, name = tempfile.mkstemp(prefix=f"{path.name}.{os.getpid()}.", suffix=suffix,
                                    dir=path.parent)
        os.fchmod(fd, 0o666 & ~_umask())
        os.close(fd)
    except OSError as exc:
        raise InputError(f"{path}: cannot write in {path.parent} ({_reason(exc)})") from None
    return Path(name)


def writable_folder(folder, what="output folder") -> Path:
    """Create ``folder`` if needed and check that a file can be created in it (root passes
    every permission test, so a real file is tried); InputError naming it otherwise."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise InputError(f"{folder}: cannot write the {what} here ({_reason(exc)})") from None
    return folder


def replace_atomically(path, write, suffix=".tmp", what="it") -> Path:
    """Call ``write(tmp)`` on a unique temporary file beside ``path``, then rename it over
    ``path``; InputError naming ``what`` if it cannot be written. Returns ``path``."""
    path = Path(path)
    tmp = temporary(path, suffix)
    try:
        write(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        raise InputError(f"{path}: cannot write {what} ({_reason(exc)})") from None
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_text(path, text: str) -> Path:
    """Write a text file atomically (unique temporary file, then rename); InputError if it
    cannot be written."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a file name")
    return replace_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


@contextmanager
def result_lock(path):
    """Hold ``<path>.lock`` for the duration: InputError (one line) at once if another process
    holds it. The lock file carries the holder's pid and is removed on release."""
    path = Path(path)
    lock = path.with_name(path.name + ".lock")
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise InputError(f"{path}: cannot create the result here ({_reason(exc)})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise InputError(f"{path}: cannot lock the result ({_reason(exc)})") from None
            raise InputError(f"{path}: another demfat process is writing this result (lock "
                             f"{lock.name}); wait for it or choose another file with -o") from None
        try:  # the holder before us may have removed the file we opened: lock the new one
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield lock
    finally:
        try:
            lock.unlink(missing_ok=True)
        finally:
            os.close(fd)
