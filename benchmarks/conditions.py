"""The conditions a benchmark ran under, written the same way by every benchmark here."""

from __future__ import annotations

import os
import platform


def machine() -> str:
    """The processor's model name, the number of cores and the kernel."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"


def load() -> str:
    """The load averages over 1, 5 and 15 minutes, or n/a where the system has none."""
    try:
        return ", ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"
