"""The machine a benchmark ran on: CPU model and cache sizes, for printing beside timings.

Timings in particle-steps/s differ by 1.5-2x between machines; a benchmark prints what it ran on
so that a reader can tell absolute figures apart and compare ratios measured in one run.
"""
from __future__ import annotations

import os
import platform
from pathlib import Path


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith(("model name", "hardware", "cpu model")):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _caches(cpu: int = 0) -> list[dict]:
    base = Path(f"/sys/devices/system/cpu/cpu{cpu}/cache")
    out = []
    try:
        for d in sorted(base.glob("index*")):
            def read(name):
                return (d / name).read_text().strip()
            out.append({"level": int(read("level")), "type": read("type"), "size": read("size"),
                        "shared_cpu_list": read("shared_cpu_list") if (d / "shared_cpu_list").exists() else ""})
    except (OSError, ValueError):
        return []
    return out


def machine_info() -> dict:
    """``{"cpu_model", "cores", "caches": [{"level", "type", "size", "shared_cpu_list"}], "python",
    "numpy", "scipy"}``; the caches are those of cpu0 (empty where the OS does not expose them)."""
    import numpy as np
    try:
        import scipy
        sv = scipy.__version__
    except ImportError:          # pragma: no cover - scipy is a dependency
        sv = ""
    return {"cpu_model": _cpu_model(), "cores": os.cpu_count(), "caches": _caches(),
            "python": platform.python_version(), "numpy": np.__version__, "scipy": sv}


def describe() -> str:
    """One line: CPU model, core count and caches, e.g. ``Intel Xeon ... | 2 cores | L1d 48K L2 2048K``."""
    m = machine_info()
    caches = " ".join(f"L{c['level']}{'d' if c['type'] == 'Data' else 'i' if c['type'] == 'Instruction' else ''} "
                      f"{c['size']}" for c in m["caches"]) or "caches unknown"
    return f"{m['cpu_model']} | {m['cores']} cores | {caches} | numpy {m['numpy']}, scipy {m['scipy']}"
