"""The controller and loop benchmarks (the loop through the node processes, with the recorder) run
in quick mode and print the documented JSON (CI runs them; the numbers are not asserted — tests
check correctness, benchmarks check speed). The planner benchmark: test/unit/test_bench.py."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

EXE = Path(sys.executable).parent / "bezier_leap"


def bench(*args: str) -> dict:
    p = subprocess.run([str(EXE), "bench", *args, "--quick", "--json"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout)


@pytest.mark.ros
def test_bench_controller_and_loop_json():
    ctl = bench("controller")["controller"]
    assert {"tick_p50_us", "tick_p99_us", "rate_hz_mean", "rate_hz_target", "period_p99_us", "period_max_us",
            "overruns", "duration_s"} <= set(ctl)
    assert ctl["rate_hz_target"] == 4000.0 and ctl["ticks"] > 0 and ctl["tick_p50_us"] > 0
    loop = bench("loop")["loop"]
    assert loop["cross_process_rtf"] > 0 and loop["in_process_rtf"] > 0
    # the loop ran while the recorder recorded both 4 kHz topics, and the bag holds them
    assert loop["cross_process_rtf_recording"] > 0 and loop["recorded_messages"] > 1000
