"""A one-line description of the machine, for benchmark tables."""
from __future__ import annotations

import os
import platform


def machine_info() -> dict[str, str | int]:
    cpu = platform.processor() or "unknown cpu"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count() or 0, "system": f"{platform.system()} {platform.release()}",
            "python": platform.python_version()}


def machine_line() -> str:
    m = machine_info()
    return f"{m['cpu']}, {m['cores']} cores, {m['system']}, Python {m['python']}"
