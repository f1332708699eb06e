"""Writing files so that a planted symbolic link is refused, not followed, and a crash never
leaves half a file; reading untrusted files with a size bound (ROS-free; used by the bag writer
and reader and the plan file).

* :func:`read_bounded` reads a regular file of at most ``limit`` bytes; a FIFO or a device is
  refused (:class:`NotRegularFileError`) without blocking on it.

* :func:`create_new` creates a file that must not exist (``O_CREAT|O_EXCL|O_NOFOLLOW``): a
  symlink at the name — even a dangling one — makes it fail instead of writing through it.
* :func:`create_temp` creates the temporary sibling of a target. A leftover *regular* file of
  that name (from a process killed between create and rename) is removed first; a symlink or
  anything else that is not a regular file is refused with :class:`UnsafePathError`.
* :func:`write_atomic` writes ``<target>.tmp`` in the target's directory and renames it over
  the target (atomic on POSIX); with ``fsync`` the data and then the directory entry are
  flushed to the disk, so the new content survives a power loss too.
"""
from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

#: the mode of files we create (before the umask)
FILE_MODE = 0o644
_CREATE_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC


class UnsafePathError(OSError):
    """A path where we were to create a file is a symlink or not a regular file: refused."""


class NotRegularFileError(OSError):
    """A file to read is not a regular file (a FIFO, a device, a directory): refused."""


def read_bounded(path: str | os.PathLike[str], limit: int) -> bytes:
    """At most ``limit`` + 1 bytes of the regular file ``path`` (more than ``limit`` means the file
    is too large: the caller refuses it). Raises OSError (NotRegularFileError for anything that is
    not a regular file)."""
    fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC | os.O_NONBLOCK)
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
            raise NotRegularFileError(errno.EINVAL, "not a regular file", str(path))
        return f.read(limit + 1)


def create_new(path: str | os.PathLike[str], mode: int = FILE_MODE) -> int:
    """Create ``path`` for writing and return its file descriptor. It must not exist; a symlink
    at ``path`` is never followed (FileExistsError, like any existing name)."""
    return os.open(path, _CREATE_FLAGS, mode)


def check_temp(path: str | os.PathLike[str]) -> None:
    """Raise UnsafePathError if :func:`create_temp` would refuse ``path`` (a symlink or a
    non-regular file is there) — to refuse before anything else has been changed."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if stat.S_ISLNK(st.st_mode):
        raise UnsafePathError(errno.ELOOP, "is a symbolic link; refusing to follow it", str(path))
    if not stat.S_ISREG(st.st_mode):
        raise UnsafePathError(errno.EEXIST, "exists and is not a regular file; refusing to use it", str(path))


def create_temp(path: str | os.PathLike[str], mode: int = FILE_MODE) -> int:
    """Create the temporary file ``path`` (a sibling of its target) and return its descriptor.

    A regular file already there is a leftover of ours (a process killed before its rename) and
    is replaced; a symlink, directory, FIFO or device there is refused with UnsafePathError,
    because following or reusing it could write somewhere else than the target directory.
    """
    for attempt in range(2):
        try:
            return create_new(path, mode)
        except FileExistsError:
            if attempt:
                raise
            check_temp(path)
            try:
                os.unlink(path)  # unlink never follows: it removes the leftover name, nothing else
            except FileNotFoundError:
                pass
    raise AssertionError("unreachable")  # pragma: no cover


def fsync_dir(path: str | os.PathLike[str]) -> None:
    """Flush a directory's entries (a rename or a new file in it) to the disk."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: str | os.PathLike[str], data: bytes, fsync: bool = False) -> None:
    """Replace ``path`` with ``data`` atomically through ``<path>.tmp`` in the same directory.

    Readers see the old or the new content, never a mix. ``fsync``: flush the file before the
    rename and the directory after it. Raises OSError (UnsafePathError for a planted symlink);
    the temporary file is removed on failure.
    """
    target = Path(path)
    tmp = target.with_name(target.name + ".tmp")
    fd = create_temp(tmp)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    if fsync:
        fsync_dir(target.parent)
