"""The station's per-sample estimator compiled: core/estimator.py's Kalman roll/pitch filter in C
(hpsctl/core/_kernel.c, built by setup.py at every install that has a C compiler).

Where it was not built, or is of another version than these sources expect (an old build beside edited sources),
`compiled` is None and RollEstimator runs its own Python, which is the same arithmetic in the same order: the same
bits (tests/core/test_station_kernel.py), only slower (docs/benchmarks.md, "The station's kernel").
"""

from __future__ import annotations

from types import ModuleType

__all__ = ["description"]

API = 1  # _kernel.c's API: a build of another one is not used


def _load() -> ModuleType | None:
    try:
        from hpsctl.core import _kernel
    except ImportError:
        return None
    return _kernel if getattr(_kernel, "API", None) == API else None


compiled = _load()


def description() -> str:
    """For a summary or a bug report: which estimator ran."""
    return "compiled (C)" if compiled is not None else "pure Python"
