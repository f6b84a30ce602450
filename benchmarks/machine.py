"""The line every benchmark prints first: the machine its numbers come from."""

from __future__ import annotations

import datetime as dt
import os
import platform


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _memory_gb() -> str:
    try:
        pages, size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return "? GB RAM"
    return f"{pages * size / 2**30:.0f} GB RAM"


def describe() -> str:
    return (f"machine: {_cpu_model()}, {os.cpu_count()} CPUs, {_memory_gb()}, "
            f"{platform.python_implementation()} {platform.python_version()}, "
            f"{platform.system()} {platform.release()}, {dt.date.today().isoformat()}")


if __name__ == "__main__":
    print(describe())
