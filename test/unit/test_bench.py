"""The planner benchmark runs in quick mode and prints the documented JSON (CI runs it; the numbers
are not asserted — tests check correctness, benchmarks check speed). The controller and loop
benchmarks, which start node processes: test/ros/test_bench_nodes.py."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

EXE = Path(sys.executable).parent / "bezier_leap"


def bench(*args: str) -> dict:
    p = subprocess.run([str(EXE), "bench", *args, "--quick", "--json"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout)


def test_bench_planner_json():
    doc = bench("planner", "--tasks", "standup")
    assert {"cpu", "cores"} <= set(doc["machine"])
    r = doc["tasks"]["standup"]
    assert {"build_s", "solve_median_s", "warm_median_s", "iterations", "max_violation", "baseline_median_s",
            "speedup", "cached_build_s", "baseline_iterations"} <= set(r)
    assert r["success"] and r["max_violation"] < 1e-6 and r["iterations"] > 0
    # the baseline is the planner's original configuration: its iteration count is fixed
    assert r["baseline_iterations"] == 15
    rp = doc["replan"]["standup"]["half_time"]
    assert {"median_s", "p95_s", "success_rate", "cases"} <= set(rp)
    assert rp["cases"] == 10 and 0.0 <= rp["success_rate"] <= 1.0
