"""Pre-shared key files of the wire protocol (ROS-free).

A key file holds one line: the 32-byte key as 64 hexadecimal digits. It must be a regular file
owned by the user who reads it and readable or writable by nobody else (mode 0600 or 0400):
anything else is refused with a message naming the file and its mode. Create one with

    python -m hw_bridge.link_key new FILE      # a fresh random key, mode 0600, never overwrites
    python -m hw_bridge.link_key check FILE    # exit 0 if the file would be accepted

and install the same file on both ends of the link (docs/wire_protocol.md, "Keys").
"""
from __future__ import annotations

import argparse
import os
import stat
import sys
from pathlib import Path
from typing import Optional, Union

from .protocol import KEY_SIZE

__all__ = ["KeyFileError", "load_key", "write_key", "main"]

_MAX_FILE = 4096          # bytes: a key file is one short line; anything longer is not one


class KeyFileError(ValueError):
    """A key file is missing, has unsafe permissions or is not a key."""


def load_key(path: Union[str, Path]) -> bytes:
    """The 32-byte pre-shared key in ``path``. The checks run on the opened file (so the file
    checked is the file read). Raises KeyFileError."""
    p = str(path)
    if not p:
        raise KeyFileError("no key file given (a pre-shared key file, mode 0600: "
                           "python -m hw_bridge.link_key new FILE)")
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise KeyFileError(f"key file {p} does not exist (create one: python -m hw_bridge.link_key new {p})") from None
    except OSError as exc:
        raise KeyFileError(f"key file {p}: cannot open: {exc.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise KeyFileError(f"key file {p} is not a regular file")
        mode = stat.S_IMODE(st.st_mode)
        if mode & 0o077:
            raise KeyFileError(f"key file {p} has mode {mode:04o}: it must be readable and writable by its "
                               f"owner only (mode 0600): chmod 600 {p}")
        if hasattr(os, "geteuid") and st.st_uid != os.geteuid():
            raise KeyFileError(f"key file {p} is owned by uid {st.st_uid}, not by this user (uid {os.geteuid()})")
        if st.st_size > _MAX_FILE:
            raise KeyFileError(f"key file {p} is {st.st_size} bytes: not a key file (one line of "
                               f"{2 * KEY_SIZE} hex digits)")
        raw = os.read(fd, _MAX_FILE + 1)
    finally:
        os.close(fd)
    text = raw.decode("ascii", errors="replace").strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_SIZE or len(text) != 2 * KEY_SIZE:
        raise KeyFileError(f"key file {p}: expected one line of {2 * KEY_SIZE} hex digits ({KEY_SIZE} bytes)")
    if not any(key):
        raise KeyFileError(f"key file {p}: the all-zero key is refused")
    return key


def write_key(path: Union[str, Path], key: Optional[bytes] = None) -> Path:
    """Create ``path`` (mode 0600; never overwrites, never follows a symlink) holding ``key``
    (default: 32 fresh random bytes). Raises KeyFileError."""
    p = Path(path)
    key = os.urandom(KEY_SIZE) if key is None else bytes(key)
    if len(key) != KEY_SIZE:
        raise KeyFileError(f"a key is {KEY_SIZE} bytes, got {len(key)}")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(p, flags, 0o600)
    except FileExistsError:
        raise KeyFileError(f"key file {p} exists already (not overwritten)") from None
    except OSError as exc:
        raise KeyFileError(f"key file {p}: cannot create: {exc.strerror}") from None
    try:
        os.fchmod(fd, 0o600)       # the umask may only have removed bits; make it exact
        os.write(fd, key.hex().encode("ascii") + b"\n")
        os.fsync(fd)
    finally:
        os.close(fd)
    return p


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hw_bridge.link_key",
                                 description="create or check a wire-protocol pre-shared key file")
    ap.add_argument("action", choices=("new", "check"))
    ap.add_argument("file")
    args = ap.parse_args(argv)
    try:
        if args.action == "new":
            write_key(args.file)
            print(f"wrote a new key to {args.file} (mode 0600); install the same file on the driver")
        else:
            load_key(args.file)
            print(f"{args.file}: ok")
    except KeyFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
