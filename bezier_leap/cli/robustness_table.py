"""The robustness benchmarks' text tables (``bench robustness`` and its ``--realtime`` variant): one
row per task and level, columns as data, then the first failures with the command that re-runs one."""
from __future__ import annotations

import math
from typing import Any

__all__ = ["BASE_COLUMNS", "num", "pct", "table"]


def pct(v: Any) -> str:
    """A rate as a table cell (``-`` for none)."""
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{100 * v:.0f} %"


def num(v: Any, fmt: str = ".1f") -> str:
    """A number as a table cell (``-`` for none)."""
    return "-" if v is None else f"{v:{fmt}}"


#: the columns every robustness table starts with: (title, width, cell of a level's summary)
BASE_COLUMNS = (("success", 8, lambda r: pct(r["success_rate"])),
                ("falls", 7, lambda r: f"{r['falls']:>3d}/{r['trials']:<3d}"),
                ("at rest", 8, lambda r: pct(r["rest_rate"])))


def table(header: list[str], doc: dict[str, Any], columns: tuple, rerun: str) -> str:
    """A robustness table: ``header`` lines, one row per task and level with ``columns`` (title,
    width, cell function), then the first failures with the command that re-runs one."""
    lines = list(header)
    lines.append(f"{'task':12s} {'level':9s} " + " ".join(f"{title:>{w}s}" for title, w, _ in columns))
    for task, levels in doc["tasks"].items():
        if "error" in levels:
            lines.append(f"{task:12s} {levels['error']}")
            continue
        for level, r in levels.items():
            lines.append(f"{task:12s} {level:9s} " + " ".join(f"{cell(r):>{w}s}" for _, w, cell in columns))
    fails = [(t, lv, f) for t, levels in doc["tasks"].items() if "error" not in levels
             for lv, r in levels.items() for f in r["failed"][:3]]
    if fails:
        lines.append(f"first failures (re-run: {rerun}):")
        lines += [f"  {t} {lv} seed {f['seed']}: {f['failure'][:160]}" for t, lv, f in fails]
    return "\n".join(lines)
