"""The layout rules the code keeps (docs/architecture.md): the linters are clean, the core is ROS-free,
rclpy lives only in the nodes' ``node.py`` and the command line, no import cycles, no long files."""
from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("bezier_leap", "node_kit", "planner_node", "controller_node", "hw_bridge", "recorder")
ROS_MODULES = ("rclpy", "bezier_leap_msgs", "rcl_interfaces", "sensor_msgs", "std_msgs", "std_srvs",
               "rosgraph_msgs", "builtin_interfaces", "diagnostic_msgs", "trajectory_msgs", "lifecycle_msgs")
MAX_LINES = 700
VENV_BIN = Path(sys.executable).parent


def _sources() -> dict[str, Path]:
    """Module name -> file of every project module."""
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Every import of the file, wherever it stands (function-local ones included), as absolute
    module names; ``from pkg import mod`` counts as an import of ``pkg.mod`` when that is a module."""
    is_pkg = path.name == "__init__.py"
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                head = base[:len(base) - node.level + 1]
                mod = ".".join(head + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            for a in node.names:
                if f"{mod}.{a.name}" in modules:
                    out.add(f"{mod}.{a.name}")
    return out


def _project_graph() -> dict[str, set[str]]:
    modules = _sources()
    graph = {}
    for name, path in modules.items():
        deps = set()
        for imp in _imports(name, path, modules):
            # the imported module itself, or the nearest project module that contains it
            parts = imp.split(".")
            while parts and ".".join(parts) not in modules:
                parts.pop()
            target = ".".join(parts)
            # a package's own modules importing the package's __init__ is not a dependency cycle
            if target and target != name and not name.startswith(target + "."):
                deps.add(target)
        graph[name] = deps
    return graph


def test_ruff_reports_nothing():
    r = subprocess.run([str(VENV_BIN / "ruff"), "check", "--no-cache", "."], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_import_linter_contracts_are_kept():
    r = subprocess.run([str(VENV_BIN / "lint-imports"), "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "broken" in r.stdout and " 0 broken" in r.stdout


def test_the_core_contract_names_every_core_module():
    """The forbidden-imports contract of the core lists its modules: a new core module must be
    added there (otherwise it would escape the check)."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"][0]
    listed = set(cfg["source_modules"])
    top = {".".join(n.split(".")[:2]) for n in _sources() if n.startswith("bezier_leap.")}
    assert top - {"bezier_leap.cli"} == listed


def test_ros_is_imported_only_by_node_modules_and_the_command_line():
    modules = _sources()
    offenders = []
    for name, path in modules.items():
        if path.name == "node.py" or name.startswith("bezier_leap.cli"):
            continue
        ros = sorted(i for i in _imports(name, path, modules) if i.split(".")[0] in ROS_MODULES)
        if ros:
            offenders.append(f"{path.relative_to(ROOT)}: {', '.join(ros)}")
    assert not offenders, "\n".join(offenders)


def test_no_import_cycles():
    """Tarjan's strongly connected components of the module import graph (function-local imports
    included): every component is a single module."""
    graph = _project_graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_no_long_source_files():
    long = [f"{p.relative_to(ROOT)}: {n} lines" for p in _sources().values()
            if (n := len(p.read_text().splitlines())) > MAX_LINES]
    assert not long, long
