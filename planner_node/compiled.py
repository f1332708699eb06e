"""Compiled NLP functions: generated C code, compiled once per problem structure, cached on disk.

The functions an NLP solver evaluates (constraints, their Jacobian, the Hessian of the
Lagrangian, …) are generated as C code by CasADi and compiled with the system C compiler into a
shared library, which :mod:`planner_node.cache` keeps per structure key. Compiling takes from
seconds to minutes, so it never happens in a request's path: :class:`Compiler` compiles in a
child process (``python -m planner_node.compile_worker``, one at a time, at low priority) while
the planner keeps solving with CasADi's virtual machine, and a problem switches to the library
at its next solve once the library is there. A second process start finds the library in the
cache and loads it instead of building the virtual-machine solver.
"""
from __future__ import annotations

import hashlib
import json
import os
import queue
import subprocess
import sys
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca

from planner_node.cache import ENTRY_FORMAT, CacheUnavailable, CompileCache
from planner_node.formulation.nlp import NlpLayout

#: compiler flags (part of the structure key: a change rebuilds every entry); at -O0 the
#: generated Jacobian is no faster than the virtual machine (docs/performance.md)
CFLAGS = ("-O1", "-fPIC", "-shared")
#: bounds of one compile: a larger generated source, a longer compile or more memory is not worth
#: it (the virtual machine keeps solving that structure); a structure over a bound is marked in
#: the cache (``<key>.skip``, with the reason) and not tried again
MAX_SOURCE_BYTES = 32 * 2 ** 20
COMPILE_TIMEOUT_S = 900.0
COMPILE_MEMORY_BYTES = 4 * 2 ** 30


class CompileBoundExceeded(RuntimeError):
    """A structure that is not compiled because it exceeds a compile bound."""


def _limit_memory() -> None:  # runs in the compiler's child process, before exec
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (COMPILE_MEMORY_BYTES, COMPILE_MEMORY_BYTES))


def skip_marker(cache_root: Path, key: str) -> Path:
    """The file that records why ``key`` is not compiled."""
    return Path(cache_root) / f"{key}.skip"


def compiler_command() -> tuple[str, ...]:
    """The C compiler: ``$BEZIER_LEAP_CC`` (split on spaces), default ``gcc``; part of the key."""
    return tuple(os.environ.get("BEZIER_LEAP_CC", "gcc").split())


def structure_key(layout: NlpLayout, plugin: str, hessian: str) -> str:
    """Hash of the NLP's structure: its objective and constraint graph (which also fixes the
    variables, parameters and their order), the solver plugin and Hessian mode (which decide the
    generated functions), the compiler flags, the entry format and the CasADi version."""
    fn = ca.Function("nlp", [layout.x, layout.p], [layout.f, layout.g])
    h = hashlib.sha256()
    h.update(fn.serialize().encode())
    h.update(json.dumps([plugin, hessian, compiler_command(), CFLAGS, ENTRY_FORMAT, ca.__version__]).encode())
    return h.hexdigest()[:40]


def compile_library(nlp: dict[str, ca.SX], plugin: str, options: dict[str, Any], workdir: Path) -> Path:
    """Generate the C code of everything ``plugin`` evaluates for ``nlp`` and compile it into
    ``workdir``; returns the library's path. Raises RuntimeError with the compiler's message."""
    solver = ca.nlpsol("nlp", plugin, nlp, options)
    cwd = os.getcwd()
    os.chdir(workdir)  # generate_dependencies writes into the working directory
    try:
        solver.generate_dependencies("nlp.c", {"with_header": False})
    finally:
        os.chdir(cwd)
    size = (workdir / "nlp.c").stat().st_size
    if size > MAX_SOURCE_BYTES:
        raise CompileBoundExceeded(f"generated code of {size / 2 ** 20:.0f} MiB exceeds "
                                   f"{MAX_SOURCE_BYTES / 2 ** 20:.0f} MiB")
    lib = workdir / "nlp.so"
    try:
        proc = subprocess.run([*compiler_command(), *CFLAGS, str(workdir / "nlp.c"), "-o", str(lib), "-lm"],
                              capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S, preexec_fn=_limit_memory)
    except subprocess.TimeoutExpired:
        raise CompileBoundExceeded(f"the compile took more than {COMPILE_TIMEOUT_S:.0f} s") from None
    except OSError as exc:
        raise RuntimeError(f"cannot run the C compiler {compiler_command()[0]!r}: {exc.strerror}") from exc
    if proc.returncode != 0:
        raise RuntimeError(f"compiler failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return lib


@dataclass
class CompileJob:
    """A library to build: the key, and what the worker needs to rebuild the same graph."""

    key: str
    task: dict
    plugin: str
    hessian: str
    done: threading.Event = field(default_factory=threading.Event)
    error: str | None = None


class Compiler:
    """Builds libraries in the background, one child process at a time, and finds them in the
    cache. ``enabled=False`` (or an unusable cache directory) keeps every problem on the
    virtual machine; by default compiling is on unless ``$BEZIER_LEAP_NO_COMPILE`` is set."""

    def __init__(self, cache: CompileCache | None = None, enabled: bool | None = None):
        self.cache = cache or CompileCache()
        if enabled is None:
            enabled = os.environ.get("BEZIER_LEAP_NO_COMPILE", "") in ("", "0")
        self.enabled = enabled
        self._jobs: dict[str, CompileJob] = {}
        self._queue: queue.Queue[CompileJob] = queue.Queue()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    def library(self, key: str) -> Path | None:
        """The valid cached library for ``key``, or None."""
        if not self.enabled:
            return None
        entry = self.cache.lookup(key)
        return entry.library if entry is not None else None

    def request(self, key: str, task: dict, plugin: str, hessian: str) -> CompileJob | None:
        """Queue a background build of ``key`` (once per key and process); None if compiling is
        disabled or the cache is unusable."""
        if not self.enabled:
            return None
        try:
            self.cache.ensure()
        except CacheUnavailable:
            return None
        if skip_marker(self.cache.root, key).exists():
            return None
        with self._lock:
            job = self._jobs.get(key)
            if job is None:
                job = self._jobs[key] = CompileJob(key, json.loads(json.dumps(task)), plugin, hessian)
                self._queue.put(job)
                if self._thread is None or not self._thread.is_alive():
                    self._thread = threading.Thread(target=self._run, name="planner-compiler", daemon=True)
                    self._thread.start()
            return job

    def pending(self) -> list[str]:
        """Keys queued or compiling in this process."""
        with self._lock:
            return [k for k, j in self._jobs.items() if not j.done.is_set()]

    def _run(self) -> None:
        while True:
            try:
                job = self._queue.get(timeout=1.0)
            except queue.Empty:
                with self._lock:
                    if self._queue.empty():
                        self._thread = None
                        return
                continue
            try:
                self._build(job)
            except Exception as exc:  # noqa: BLE001 - a failed build leaves the VM in use
                job.error = f"{type(exc).__name__}: {exc}"
            finally:
                job.done.set()

    def _build(self, job: CompileJob) -> None:
        request = {"key": job.key, "task": job.task, "plugin": job.plugin, "hessian": job.hessian,
                   "cache_dir": str(self.cache.root), "max_bytes": self.cache.max_bytes}
        with tempfile.TemporaryFile(mode="w+") as err:
            proc = subprocess.run([sys.executable, "-m", "planner_node.compile_worker"], input=json.dumps(request),
                                  text=True, stdout=subprocess.DEVNULL, stderr=err)
            if proc.returncode != 0:
                err.seek(0)
                job.error = f"compile worker exited with {proc.returncode}: {err.read()[-2000:]}"


__all__ = ["CFLAGS", "CompileBoundExceeded", "Compiler", "CompileJob", "compile_library", "compiler_command",
           "skip_marker", "structure_key"]
