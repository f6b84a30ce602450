"""The simulated board's per-step work compiled: the roll plant's RK4 step with its fin model and the surge, the
IMU's reading with its noise and its part of an IMU frame's bytes, and the firmware's read of an unsigned COMMAND,
in C (hpsctl/sim/_kernel.c, built by setup.py at every install that has a C compiler).

Where it was not built, or is of another version than these sources expect (an old build beside edited sources),
`compiled` is None and RollPlant, ImuSensor and FirmwareCore run their own Python (the firmware protocol.decode),
which is the same arithmetic in the same order: the same bits and bytes (tests/sim/test_kernel.py), only slower
(docs/benchmarks.md, "The simulator's kernel").
"""

from __future__ import annotations

from hpsctl.core.kernel import load_kernel

__all__ = ["description"]

API = 8  # _kernel.c's API: a build of another one is not used

compiled = load_kernel("hpsctl.sim._kernel", API)


def description() -> str:
    """For a summary or a bug report: which simulator ran."""
    return "compiled (C)" if compiled is not None else "pure Python"
