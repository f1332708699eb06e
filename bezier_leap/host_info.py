"""What machine a benchmark ran on (CPU, cores, system, Python), for its tables and JSON."""
from __future__ import annotations

import os
import platform


def machine_info() -> dict[str, str | int]:
    """``{"cpu", "cores", "system", "python"}`` of this machine (the CPU model from /proc/cpuinfo
    on Linux)."""
    cpu = platform.processor() or "unknown cpu"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count() or 0, "system": f"{platform.system()} {platform.release()}",
            "python": platform.python_version()}


def machine_line() -> str:
    """:func:`machine_info` as one line: ``"<cpu>, <n> cores, <system>, Python <version>"``."""
    m = machine_info()
    return f"{m['cpu']}, {m['cores']} cores, {m['system']}, Python {m['python']}"
