"""The on-disk cache of compiled NLP functions: one shared library per problem structure.

An entry is ``<key>.so`` (the compiled functions) and ``<key>.json`` (its metadata, written
last: an entry without it does not exist). The key is a hash of the problem's structure and
the CasADi version (:func:`planner_node.compiled.structure_key`). An entry is loaded only if its
metadata names the same key, format and CasADi version and the library's size and SHA-256 match
the metadata; anything else — a truncated or corrupt library, a stale CasADi version, a wrong
hash, unreadable metadata — is discarded so that it is rebuilt, never loaded.

The directory is per user (``$BEZIER_LEAP_CACHE_DIR``, else ``$XDG_CACHE_HOME/bezier_leap/compiled``,
else ``~/.cache/bezier_leap/compiled``), created with mode 0700; a directory that another user
owns is not used. Its total size is bounded: after every store the least recently used entries
are evicted. Several processes may share it: files are written under temporary names and
renamed into place, and a per-key lock file (``flock``) lets one process compile a key while
the others keep solving with the virtual machine.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import shutil
import stat
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import casadi as ca

#: version of the entry layout; a change makes every older entry stale
ENTRY_FORMAT = 1
#: default bound of the cache's total size [bytes]
DEFAULT_MAX_BYTES = 2 * 1024 ** 3
#: temporary files and build directories older than this are a killed process's leftovers [s]
STALE_S = 6 * 3600


class CacheUnavailable(RuntimeError):
    """The cache directory cannot be used (not creatable, or not private to this user)."""


def default_cache_dir() -> Path:
    """The per-user cache directory (see the module docstring)."""
    env = os.environ.get("BEZIER_LEAP_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "bezier_leap" / "compiled"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class Entry:
    """A validated cache entry."""

    key: str
    library: Path
    meta: dict


class CompileCache:
    """The cache directory ``root`` (default: :func:`default_cache_dir`) bounded to ``max_bytes``."""

    def __init__(self, root: str | Path | None = None, max_bytes: int | None = None):
        self.root = Path(root) if root is not None else default_cache_dir()
        env_max = os.environ.get("BEZIER_LEAP_CACHE_MAX_BYTES")
        self.max_bytes = int(max_bytes if max_bytes is not None else (env_max or DEFAULT_MAX_BYTES))
        self._ready = False

    # ---- the directory ----------------------------------------------------------------------
    def ensure(self) -> Path:
        """Create the directory (mode 0700) if needed and check that it is private to this user;
        raises :class:`CacheUnavailable` otherwise."""
        if self._ready:
            return self.root
        try:
            self.root.mkdir(mode=0o700, parents=True, exist_ok=True)
            st = os.stat(self.root, follow_symlinks=False)
        except OSError as exc:
            raise CacheUnavailable(f"cache directory {self.root}: {exc.strerror}") from exc
        if not stat.S_ISDIR(st.st_mode):
            raise CacheUnavailable(f"cache directory {self.root}: not a directory")
        if st.st_uid != os.getuid():
            raise CacheUnavailable(f"cache directory {self.root}: owned by uid {st.st_uid}, not this user")
        if stat.S_IMODE(st.st_mode) != 0o700:
            # mkdir's mode is masked by the umask, and an old directory may be wider: a library
            # another user could replace would run in this process, so the directory is private
            os.chmod(self.root, 0o700)
        self._ready = True
        return self.root

    def library_path(self, key: str) -> Path:
        return self.root / f"{key}.so"

    def meta_path(self, key: str) -> Path:
        return self.root / f"{key}.json"

    # ---- reading ----------------------------------------------------------------------------
    def lookup(self, key: str) -> Entry | None:
        """The valid entry for ``key``, or None. An invalid entry is discarded (and so rebuilt)."""
        try:
            self.ensure()
        except CacheUnavailable:
            return None
        meta_p, lib_p = self.meta_path(key), self.library_path(key)
        if not meta_p.exists():
            return None
        reason = None
        try:
            meta = json.loads(meta_p.read_text())
            if not isinstance(meta, dict):
                reason = "metadata is not an object"
            elif meta.get("format") != ENTRY_FORMAT:
                reason = f"entry format {meta.get('format')!r}"
            elif meta.get("key") != key:
                reason = "metadata names another key"
            elif meta.get("casadi") != ca.__version__:
                reason = f"built for CasADi {meta.get('casadi')!r}"
            elif not lib_p.is_file() or lib_p.stat().st_size != meta.get("bytes"):
                reason = "library missing or of the wrong size"
            elif _sha256(lib_p) != meta.get("sha256"):
                reason = "library checksum mismatch"
        except (OSError, ValueError) as exc:
            reason = f"unreadable ({exc})"
        if reason is not None:
            self.discard(key, reason)
            return None
        with contextlib.suppress(OSError):
            os.utime(meta_p)  # least recently *used* is evicted first
        return Entry(key, lib_p, meta)

    # ---- writing ----------------------------------------------------------------------------
    def store(self, key: str, built_library: Path, info: dict) -> Entry:
        """Move ``built_library`` into the cache as the entry for ``key`` (metadata last, both
        renamed into place), then evict down to the size bound."""
        self.ensure()
        lib_p, meta_p = self.library_path(key), self.meta_path(key)
        tmp_lib = self.root / f".{key}.{os.getpid()}.so.tmp"
        _copy(Path(built_library), tmp_lib)
        os.chmod(tmp_lib, 0o600)
        meta = dict(info, format=ENTRY_FORMAT, key=key, casadi=ca.__version__, bytes=tmp_lib.stat().st_size,
                    sha256=_sha256(tmp_lib), created=time.time())
        os.replace(tmp_lib, lib_p)
        tmp_meta = self.root / f".{key}.{os.getpid()}.json.tmp"
        tmp_meta.write_text(json.dumps(meta, indent=1))
        os.chmod(tmp_meta, 0o600)
        os.replace(tmp_meta, meta_p)
        self.evict(keep=key)
        return Entry(key, lib_p, meta)

    def discard(self, key: str, reason: str = "") -> None:
        """Remove the entry for ``key`` (metadata first, so no reader sees a half entry)."""
        for p in (self.meta_path(key), self.library_path(key)):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()

    def entries(self) -> list[tuple[float, int, str]]:
        """(last use, bytes, key) of every entry with metadata, oldest first."""
        out = []
        for meta_p in self.root.glob("*.json"):
            key = meta_p.stem
            try:
                used = meta_p.stat().st_mtime
                size = self.library_path(key).stat().st_size + meta_p.stat().st_size
            except OSError:
                continue
            out.append((used, size, key))
        return sorted(out)

    def evict(self, keep: str | None = None) -> list[str]:
        """Remove least recently used entries until the total is within ``max_bytes`` (never
        ``keep``); also removes stray temporary files and libraries without metadata older than
        an hour (left by a killed process). Returns the evicted keys."""
        now = time.time()
        for p in list(self.root.glob(".*.tmp")) + list(self.root.glob("*.so")):
            if p.suffix == ".so" and self.meta_path(p.stem).exists():
                continue
            with contextlib.suppress(OSError):
                if now - p.stat().st_mtime > STALE_S:
                    p.unlink()
        for d in self.root.glob(".build-*"):  # a compile worker's directory, if it was killed
            with contextlib.suppress(OSError):
                if now - d.stat().st_mtime > STALE_S:
                    shutil.rmtree(d, ignore_errors=True)
        entries = self.entries()
        total = sum(size for _, size, _ in entries)
        evicted = []
        for _, size, key in entries:
            if total <= self.max_bytes:
                break
            if key == keep:
                continue
            self.discard(key, "evicted")
            self._remove_lock(key)
            total -= size
            evicted.append(key)
        return evicted

    def _remove_lock(self, key: str) -> None:
        # only a lock file nobody holds: unlinking a held one would let a second process lock
        # a new file of the same name
        lock_p = self.root / f"{key}.lock"
        try:
            fd = os.open(lock_p, os.O_RDWR)
        except OSError:
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            lock_p.unlink()
        except OSError:
            pass
        finally:
            os.close(fd)

    @contextlib.contextmanager
    def compile_lock(self, key: str, blocking: bool = True) -> Iterator[bool]:
        """The per-key compile lock: one process compiles a key, a second one waits (and then
        finds the entry). Yields True once held; with ``blocking=False`` yields False at once if
        another process holds it."""
        self.ensure()
        lock_p = self.root / f"{key}.lock"
        fd = os.open(lock_p, os.O_RDWR | os.O_CREAT, 0o600)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
            except OSError as exc:
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    yield False
                    return
                raise
            try:
                yield True
            finally:
                fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)


def _copy(src: Path, dst: Path) -> None:
    with open(src, "rb") as a, open(dst, "wb") as b:
        for chunk in iter(lambda: a.read(1 << 20), b""):
            b.write(chunk)
        b.flush()
        os.fsync(b.fileno())
