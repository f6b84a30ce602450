"""The station's per-sample and per-tick path compiled: BoardClock.place, SampleSequence.classify, the Scaler's
arithmetic, core/estimator.py's Kalman roll/pitch filter and core/control/cascade.py's update in C
(hpsctl/core/_kernel.c, built by setup.py at every install that has a C compiler).

Where it was not built, or is of another version than these sources expect (an old build beside edited sources),
`compiled` is None and those classes run their own Python, which is the same arithmetic in the
same order: the same bits (tests/core/test_station_kernel.py, test_cascade_kernel.py), only slower
(docs/benchmarks.md, "The station's kernel").
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["description", "load_kernel"]

API = 4  # _kernel.c's API: a build of another one is not used


def load_kernel(name: str, api: int) -> ModuleType | None:
    """The C extension `name` if it was built and is of API `api` (an old build beside edited sources is not used),
    else None: its caller runs its Python. The station's kernel and the simulator's (sim/kernel.py) load by it."""
    try:
        module = importlib.import_module(name)
    except ImportError:
        return None
    return module if getattr(module, "API", None) == api else None


compiled = load_kernel("hpsctl.core._kernel", API)


def description() -> str:
    """For a summary or a bug report: which station path ran."""
    return "compiled (C)" if compiled is not None else "pure Python"
