"""The demo on two hosts (scripts/multihost_demo.sh): the planner and the demo client in one
network namespace, hw_bridge + controller_node + recorder in another, DDS over a veth pair only.

The run needs root (``ip netns``); without it the test is skipped with the reason. The physics
must be the local demo's: the robot lands where planned and does not fall; no node maps a Fast DDS
shared-memory segment, and the veth's counters show the DDS traffic crossed between the
namespaces in both directions.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from bezier_leap.cli.demo import node_options
from bezier_leap.cli.demo_stack import _node_options

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "multihost_demo.sh"

# the plan goes from host A to host B in /controller/set_plan, the service calls and the controller
# and bridge states at their publishing rates cross too
MIN_BYTES_EACH_WAY = 100_000


def netns_unavailable() -> str | None:
    """Why network namespaces cannot be created here, or None."""
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is missing"
    name = f"blh_probe_{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot create network namespaces (needs root / CAP_NET_ADMIN): {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True)
    return None


def test_node_options_parse_prefixes_and_environments() -> None:
    prefixes, envs = node_options(["bridge=ip netns exec ns_b", "planner=nice -n 5"],
                                  ["bridge=ROS_STATIC_PEERS=10.0.0.1;10.0.0.3", "bridge=A=", "recorder=B=x=y"])
    assert prefixes == {"bridge": ["ip", "netns", "exec", "ns_b"], "planner": ["nice", "-n", "5"]}
    assert envs == {"bridge": {"ROS_STATIC_PEERS": "10.0.0.1;10.0.0.3", "A": ""}, "recorder": {"B": "x=y"}}
    for bad in (["bridg=ip"], ["bridge="], ["bridge"]):
        with pytest.raises(ValueError):
            node_options(bad, [])
    for bad in (["bridge=NAME"], ["bridge==1"], ["nobody=A=1"]):
        with pytest.raises(ValueError):
            node_options([], bad)
    with pytest.raises(ValueError, match="unknown node"):
        _node_options({"brigde": ["x"]}, None)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_two_hosts_over_a_veth_land_where_planned(tmp_path: Path) -> None:
    reason = netns_unavailable()
    if reason:
        pytest.skip(reason)
    assert os.environ.get("ROS_DOMAIN_ID"), "scripts/run_tests.sh (or conftest) sets the domain"
    env = dict(os.environ, MULTIHOST_TIMEOUT_S="420")
    r = subprocess.run([str(SCRIPT), "--no-plots", "--out", str(tmp_path / "demo")], env=env,
                       capture_output=True, text=True, timeout=540)
    if r.returncode == 77:
        pytest.skip(r.stderr.strip().splitlines()[-1])
    assert r.stdout.strip(), f"no summary (exit {r.returncode}):\n{r.stderr[-4000:]}"
    s = json.loads(r.stdout.strip().splitlines()[-1])
    print(json.dumps({k: s.get(k) for k in ("planned_distance_m", "achieved_distance_m", "fell", "record_gaps",
                                            "motion_digest", "wall_s", "multihost")}))
    assert r.returncode == 0, f"exit {r.returncode}: {json.dumps(s)[:2000]}\n{r.stderr[-3000:]}"
    # the physics: the demo's leap lands where it was planned, and the robot stands
    assert not s.get("incomplete"), s.get("incomplete")
    assert s["fell"] is False
    planned, achieved = s["planned_distance_m"], s["achieved_distance_m"]
    assert planned > 0.2
    assert abs(achieved - planned) <= 0.10 * planned, (planned, achieved)
    assert s["executed_from"] == "bag" and s["record_gaps"] == 0   # the recorder on host B recorded it all
    # the nodes ran in the namespaces, in this test's domain, and talked over the veth
    mh = s["multihost"]
    assert mh["ros_domain_id"] == os.environ["ROS_DOMAIN_ID"]
    assert mh["host_a"]["netns"] != mh["host_b"]["netns"]
    assert mh["processes_max"]["a"] >= 2 and mh["processes_max"]["b"] >= 3, mh["processes_max"]
    assert mh["shm_mapping_processes_max"] == 0     # no Fast DDS shared memory: all DDS data on UDP
    veth = mh["veth"]
    assert veth["a_to_b_bytes"] >= MIN_BYTES_EACH_WAY, veth
    assert veth["b_to_a_bytes"] >= MIN_BYTES_EACH_WAY, veth
    # the namespaces are gone afterwards
    names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert mh["host_a"]["netns"] not in names and mh["host_b"]["netns"] not in names
