"""The compiled-function cache (planner_node.cache, planner_node.compiled): a private directory,
entries checked before they are loaded (truncated, corrupt, stale, wrong hash: discarded and
rebuilt), a bounded size, several processes compiling the same structure once; and plans
solved with compiled functions pass the self-check and agree with the virtual machine's.

Compiling takes seconds even for the smallest problem, so one tiny structure (a three-node
stand-up) is compiled for the module and reused."""
from __future__ import annotations

import json
import os
import stat
import subprocess
import sys

import numpy as np
import pytest

from planner_node.cache import CacheUnavailable, CompileCache
from planner_node.compiled import Compiler, skip_marker, structure_key
from planner_node.solver import FEASIBILITY_TOL, Planner, build_layout
from planner_node.tasks import load_task
from bezier_leap.model import default_model

TINY = ["nodes=3", "grf_degree=1"]


def _tiny(backend: str = "ipopt") -> dict:
    return load_task("standup", TINY + [f"solver.backend={backend}"])


def _key(task: dict) -> str:
    layout, _ = build_layout(task, default_model())
    return structure_key(layout, "ipopt", task["solver"]["hessian"])


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    """A cache with the tiny structure compiled, and a planner using it."""
    cache = CompileCache(tmp_path_factory.mktemp("cache") / "compiled")
    planner = Planner(compiler=Compiler(cache, enabled=True))
    task = _tiny()
    bp = planner.prepare(task, wait_compiled=True, timeout_s=600)
    assert bp.job is not None and bp.job.error is None, bp.job.error
    assert bp.compiled
    return cache, planner, task, bp.key


def test_the_directory_is_private(tmp_path):
    root = tmp_path / "a" / "b"
    CompileCache(root).ensure()
    assert stat.S_IMODE(root.stat().st_mode) == 0o700
    wide = tmp_path / "wide"
    wide.mkdir(mode=0o755)
    os.chmod(wide, 0o755)
    CompileCache(wide).ensure()
    assert stat.S_IMODE(wide.stat().st_mode) == 0o700  # narrowed, not used as it was
    if os.getuid() == 0:  # a directory another user owns is refused (and nothing is loaded from it)
        other = tmp_path / "other"
        other.mkdir()
        os.chown(other, 65534, 65534)
        with pytest.raises(CacheUnavailable):
            CompileCache(other).ensure()
        assert CompileCache(other).lookup("0" * 40) is None


def test_a_compiled_solve_agrees_with_the_virtual_machine(compiled):
    cache, planner, task, key = compiled
    r = planner.solve(task)
    assert r.success and r.plan.report.extra["compiled"]
    vm = Planner(compiler=Compiler(enabled=False)).solve(task)
    assert vm.success and not vm.plan.report.extra["compiled"]
    assert r.plan.report.iterations == vm.plan.report.iterations
    assert r.plan.report.cost == pytest.approx(vm.plan.report.cost, abs=1e-9)
    np.testing.assert_allclose(r.x, vm.x, atol=1e-9)
    sc = r.plan.report.extra["self_check"]
    assert sc["com_quadrature_err_m"] < 1e-9 and sc["max_dense_violation"] <= FEASIBILITY_TOL


def test_a_second_process_loads_the_library_instead_of_compiling(compiled):
    cache, _, task, key = compiled
    code = ("import json, sys; from planner_node.solver import Planner; from planner_node.compiled import Compiler;"
            "from planner_node.cache import CompileCache; from planner_node.tasks import load_task;"
            f"p = Planner(compiler=Compiler(CompileCache({str(cache.root)!r}), enabled=True));"
            f"bp, _ = p.problem_for(load_task('standup', {TINY!r}));"
            "print(json.dumps({'compiled': bp.compiled, 'job': bp.job is not None}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {"compiled": True, "job": False}


def _corrupt(cache: CompileCache, key: str, how: str) -> None:
    lib, meta = cache.library_path(key), cache.meta_path(key)
    if how == "truncated":
        data = lib.read_bytes()
        lib.write_bytes(data[: len(data) // 2])
    elif how == "flipped":
        data = bytearray(lib.read_bytes())
        data[len(data) // 2] ^= 0xFF
        lib.write_bytes(bytes(data))
    elif how == "stale":
        m = json.loads(meta.read_text())
        m["casadi"] = "0.0.1"
        meta.write_text(json.dumps(m))
    elif how == "wrong_hash":
        m = json.loads(meta.read_text())
        m["key"] = "f" * 40
        meta.write_text(json.dumps(m))
    elif how == "garbage_meta":
        meta.write_text("{not json")
    elif how == "missing_library":
        lib.unlink()


@pytest.mark.parametrize("how", ["truncated", "flipped", "stale", "wrong_hash", "garbage_meta", "missing_library"])
def test_a_bad_entry_is_discarded_not_loaded(compiled, tmp_path, how):
    cache, _, task, key = compiled
    # a copy of the good entry in its own cache, then broken
    mine = CompileCache(tmp_path / "c")
    mine.ensure()
    for p in (cache.library_path(key), cache.meta_path(key)):
        (mine.root / p.name).write_bytes(p.read_bytes())
    assert mine.lookup(key) is not None
    _corrupt(mine, key, how)
    assert mine.lookup(key) is None
    assert not mine.meta_path(key).exists() and not mine.library_path(key).exists()
    # a planner on that cache does not load it: it solves on the virtual machine and asks for a build
    planner = Planner(compiler=Compiler(mine, enabled=False))
    r = planner.solve(task)
    assert r.success and not r.plan.report.extra["compiled"]


def test_concurrent_processes_compile_a_structure_once_and_the_entry_is_rebuilt(compiled, tmp_path):
    """A discarded entry is rebuilt; two processes asking for it at once compile it once."""
    _, _, task, key = compiled
    cache = CompileCache(tmp_path / "c")
    cache.ensure()
    request = json.dumps({"key": key, "task": task, "plugin": "ipopt", "hessian": task["solver"]["hessian"],
                          "cache_dir": str(cache.root), "max_bytes": cache.max_bytes})
    procs = [subprocess.Popen([sys.executable, "-m", "planner_node.compile_worker"], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(request, timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-2000:] for o in outs]
    said = sorted(o[0].split()[0] for o in outs)
    assert said == ["cached", "compiled"], outs
    assert cache.lookup(key) is not None
    assert not list(cache.root.glob(".*.tmp")) and not list(cache.root.glob(".build-*"))
    planner = Planner(compiler=Compiler(cache, enabled=True))
    assert planner.solve(task).plan.report.extra["compiled"]


def test_the_cache_is_bounded_and_evicts_the_least_recently_used(tmp_path):
    cache = CompileCache(tmp_path / "c", max_bytes=10 ** 6)
    cache.ensure()
    blob = tmp_path / "lib.so"
    blob.write_bytes(os.urandom(1000))
    for i, key in enumerate(("a" * 40, "b" * 40, "c" * 40)):
        cache.store(key, blob, {"task": "t"})
        os.utime(cache.meta_path(key), (1000.0 + i, 1000.0 + i))
    cache.lookup("a" * 40)  # used now: the newest
    cache.max_bytes = 2600  # room for two entries (library + metadata each)
    cache.store("d" * 40, blob, {"task": "t"})
    left = {k for _, _, k in cache.entries()}
    assert left == {"a" * 40, "d" * 40}
    assert sum(size for _, size, _ in cache.entries()) <= 2600


def test_a_missing_compiler_leaves_the_virtual_machine_in_use(tmp_path, monkeypatch):
    """A failed build (here: no C compiler) is reported on the job; solves keep working."""
    monkeypatch.setenv("BEZIER_LEAP_CC", str(tmp_path / "no-such-cc"))
    cache = CompileCache(tmp_path / "c")
    task = _tiny()
    planner = Planner(compiler=Compiler(cache, enabled=True))
    bp = planner.prepare(task, wait_compiled=True, timeout_s=600)
    assert bp.job is not None and bp.job.done.is_set()
    assert "no-such-cc" in (bp.job.error or ""), bp.job.error
    assert not bp.compiled and cache.lookup(bp.key) is None
    r = planner.solve(task)
    assert r.success and not r.plan.report.extra["compiled"]


def test_a_structure_over_the_compile_bounds_is_not_compiled_and_not_tried_again(tmp_path):
    """A generated source over the size bound is not handed to the compiler; the worker marks the
    structure in the cache with the reason, the next request for it queues nothing, and solves
    keep working on the virtual machine."""
    cache = CompileCache(tmp_path / "c")
    task = _tiny()
    code = ("import planner_node.compiled as c, runpy, sys; c.MAX_SOURCE_BYTES = 1000; "
            "sys.argv = ['compile_worker']; runpy.run_module('planner_node.compile_worker', run_name='__main__')")
    key = _key(task)
    request = {"key": key, "task": task, "plugin": "ipopt", "hessian": task["solver"]["hessian"],
               "cache_dir": str(cache.root), "max_bytes": cache.max_bytes}
    p = subprocess.run([sys.executable, "-c", code], input=json.dumps(request), capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 3, p.stderr[-2000:]
    marker = skip_marker(cache.root, key)
    assert "exceeds" in marker.read_text() and cache.lookup(key) is None
    compiler = Compiler(cache, enabled=True)
    assert compiler.request(key, task, "ipopt", task["solver"]["hessian"]) is None
    r = Planner(compiler=compiler).solve(task)
    assert r.success and not r.plan.report.extra["compiled"]
