"""The package also builds the ROS way: `colcon build --paths . msg_defs` installs both packages
with the executables in lib/bezier_leap (where `ros2 run` looks) and the ament resource marker."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT, VENV_BIN

IGNORE = shutil.ignore_patterns(".venv", "build", "install", "log", ".git", "__pycache__", "*.egg-info",
                                ".pytest_cache", ".hypothesis", "out", "bags")
EXECUTABLES = ("planner_node", "controller_node", "hw_bridge", "bezier_leap")


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory) -> Path:
    ws = tmp_path_factory.mktemp("ws")
    src = ws / "src"
    shutil.copytree(ROOT, src, ignore=IGNORE)
    env = dict(os.environ, PATH=f"{VENV_BIN}:{os.environ['PATH']}", AMENT_PREFIX_PATH=str(VENV_BIN.parent))
    proc = subprocess.run(
        [str(VENV_BIN / "colcon"), "--log-base", str(ws / "log"), "build", "--paths", ".", "msg_defs",
         "--build-base", str(ws / "build"), "--install-base", str(ws / "install"),
         "--cmake-args", "-DBUILD_TESTING=OFF"],
        cwd=src, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "2 packages finished" in proc.stdout
    return ws / "install"


@pytest.mark.colcon
def test_colcon_installs_the_ament_layout(colcon_install):
    pkg = colcon_install / "bezier_leap"
    for exe in EXECUTABLES:
        path = pkg / "lib" / "bezier_leap" / exe
        assert path.is_file() and os.access(path, os.X_OK), f"missing executable {path}"
    assert (pkg / "share" / "ament_index" / "resource_index" / "packages" / "bezier_leap").is_file()
    assert (pkg / "share" / "bezier_leap" / "package.xml").is_file()
    assert (pkg / "share" / "bezier_leap" / "config" / "robot.yaml").is_file()
    msgs = colcon_install / "bezier_leap_msgs"
    assert (msgs / "share" / "ament_index" / "resource_index" / "packages" / "bezier_leap_msgs").is_file()
    assert list(msgs.glob("lib/python3.11/site-packages/bezier_leap_msgs/msg/_trajectory.py"))
    assert (msgs / "lib" / "libbezier_leap_msgs__rosidl_typesupport_fastrtps_c.so").is_file()


@pytest.mark.colcon
def test_installed_executables_run_from_the_install_space(colcon_install, tmp_path):
    pkg, msgs = colcon_install / "bezier_leap", colcon_install / "bezier_leap_msgs"
    site = [str(pkg / "lib/python3.11/site-packages"), str(msgs / "lib/python3.11/site-packages")]
    # what `source install/setup.bash` would set; run from an unrelated directory
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(site),
               AMENT_PREFIX_PATH=os.pathsep.join([str(pkg), str(msgs), str(VENV_BIN.parent)]),
               LD_LIBRARY_PATH=os.pathsep.join([str(msgs / "lib"), os.environ.get("LD_LIBRARY_PATH", "")]))
    env.pop("BEZIER_LEAP_CONFIG_DIR", None)
    out = subprocess.run([str(pkg / "lib/bezier_leap/bezier_leap"), "--help"], env=env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "usage: bezier_leap" in out.stdout
    probe = ("import bezier_leap, bezier_leap_msgs.msg as m; from bezier_leap.model import load_robot_params;"
             "p = load_robot_params(); print(bezier_leap.__file__); print(m.__file__); print(p.total_mass)")
    out = subprocess.run([sys.executable, "-c", probe], env=env, cwd=tmp_path, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.split()
    assert lines[0].startswith(str(pkg)), "the installed package must be the one imported"
    assert lines[1].startswith(str(msgs))
    assert abs(float(lines[2]) - 31 / 30 * 1.9) < 1e-12


def test_launch_file_is_valid_python_naming_installed_executables():
    # `launch`/`launch_ros` are not on PyPI: check the file compiles and names real executables
    import ast
    src = (ROOT / "launch" / "demo.launch.py").read_text()
    tree = ast.parse(src)
    names = {kw.value.value for node in ast.walk(tree) if isinstance(node, ast.Call)
             for kw in node.keywords if kw.arg == "executable" and isinstance(kw.value, ast.Constant)}
    setup = (ROOT / "setup.py").read_text()
    assert names == {"planner_node", "hw_bridge", "controller_node", "recorder"}
    for exe in names:
        assert f'"{exe} = ' in setup, exe
