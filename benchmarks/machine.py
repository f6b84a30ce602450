"""The line every benchmark prints first: the machine its numbers come from."""

from __future__ import annotations

import os
import platform


def describe() -> str:
    return (f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
            f"{platform.python_implementation()} {platform.python_version()}, "
            f"{platform.system()} {platform.release()}")
