"""Child process that compiles one problem structure into the cache (``python -m
planner_node.compile_worker``, a JSON request on stdin; see :mod:`planner_node.compiled`).

It rebuilds the problem's graph from the task, checks that it has the requested structure key
(a different key means the parent and the worker run different code: nothing is stored),
generates and compiles the C code at low priority and stores the library. Holding the key's
compile lock, it first looks the key up again, so two processes that ask for the same key
compile it once.
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
from pathlib import Path


def main() -> int:
    request = json.loads(sys.stdin.read())
    try:
        os.nice(10)  # the planner's solves (and the rest of the machine) come first
    except OSError:
        pass
    from planner_node.backends import backend_of
    from planner_node.cache import CompileCache
    from planner_node.compiled import CompileBoundExceeded, compile_library, skip_marker, structure_key
    from planner_node.solver import build_layout
    from bezier_leap.model import default_model

    cache = CompileCache(request["cache_dir"], request["max_bytes"])
    key = request["key"]
    with cache.compile_lock(key):
        if cache.lookup(key) is not None:
            print(f"cached {key}", flush=True)  # another process compiled it while this one waited
            return 0
        task = request["task"]
        layout, _ = build_layout(task, default_model())
        got = structure_key(layout, request["plugin"], request["hessian"])
        if got != key:
            print(f"structure key mismatch: asked for {key}, built {got}", file=sys.stderr)
            return 2
        opts = backend_of(task).options(task["solver"])
        work = Path(tempfile.mkdtemp(prefix=".build-", dir=cache.root))
        try:
            try:
                lib = compile_library({"x": layout.x, "p": layout.p, "f": layout.f, "g": layout.g},
                                      request["plugin"], opts, work)
            except CompileBoundExceeded as exc:
                # remembered: later processes do not try this structure again
                skip_marker(cache.root, key).write_text(f"{task.get('name')}: {exc}\n")
                print(f"not compiled {key}: {exc}", file=sys.stderr, flush=True)
                return 3
            cache.store(key, lib, {"task": task.get("name"), "plugin": request["plugin"]})
            print(f"compiled {key}", flush=True)
        finally:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
