"""The C kernels at every install, and the optional compilation of the pure layers with mypyc.

Every install, editable ones too, builds hpsctl/sim/_kernel.c (the simulated board: its plant, IMU, firmware's
plain iterations; loaded by hpsctl/sim/kernel.py; docs/benchmarks.md, "The simulator's kernel"),
hpsctl/core/_kernel.c (the station's estimator with its scaling, the cascade controller, the board clock and the
sample sequence; loaded by hpsctl/core/kernel.py; "The station's kernel") and hpsctl/log/_reader.c (the log
reader's bulk parse of a chunk's lines, loaded by hpsctl/log/reader.py). Each is a module of its own that no .py
shadows, so an editable install can have it; where no C compiler works the build says so and the simulator, the
station and the reader run their Python, which gives the same numbers, only slower.

    HPSCTL_COMPILE=1 pip install .

compiles hpsctl/core and hpsctl/sim (but the modules in NOT_COMPILED) to C extensions. Without
HPSCTL_COMPILE=1 nothing here runs and the package is the pure-Python one, as every editable install is:
a compiled module shadows the .py beside it, so an edited file would silently not run. Where no C compiler
works the build says so and falls back to pure Python, which behaves the same, only slower.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

MYPY = "mypy>=1.10,<3"  # the test extra's range: mypyc is part of mypy
NOT_COMPILED = {
    # its dataclasses are filled from TOML values, which a compiled class type-checks (an int setting given
    # as 1.0 would raise), and it runs once per run
    "hpsctl/core/config.py",
    # numpy, scipy and python-control do the work in these, once per run or command
    *(f"hpsctl/core/identify/{m}.py"
      for m in ("__init__", "decay", "fin", "incline", "intervals", "motion", "results")),
    "hpsctl/core/free_roll.py",
    "hpsctl/sim/analysis.py",
}


def _note(text: str) -> None:
    sys.stderr.write(f"hpsctl build: {text}\n")


# The kernels must give the bits their Python gives: no fused multiply-adds, no library calls merged (sincos)
_EXACT = [] if sys.platform == "win32" else ["-ffp-contract=off", "-fno-builtin"]
KERNELS = [Extension("hpsctl.sim._kernel", ["hpsctl/sim/_kernel.c"], extra_compile_args=_EXACT),
           Extension("hpsctl.core._kernel", ["hpsctl/core/_kernel.c"], extra_compile_args=_EXACT),
           Extension("hpsctl.log._reader", ["hpsctl/log/_reader.c"], extra_compile_args=_EXACT)]


class _OptionalBuildExt(build_ext):
    """Builds the compiled modules, or none of them: without a working C compiler, pure Python. The kernels are
    tried on their own too, so a failed mypyc build still leaves the simulator and the station's estimator
    compiled."""

    def run(self) -> None:
        # run() replaces the compiler's name with its object, which a retry cannot take, and leaves inplace off
        # when a compile fails (setuptools copies in-place builds after a whole run): both restored for a retry
        self._options = (self.compiler, self.inplace)
        try:
            super().run()
        except Exception as e:  # distutils' compiler errors have no common base besides Exception
            self._drop_outputs()
            _note(f"compiling failed ({type(e).__name__}: {e}); installing pure Python instead")
            if len(self.extensions) > 1:
                self._kernels_alone()

    def _kernels_alone(self) -> None:
        for kernel in KERNELS:  # each on its own: one that fails leaves the other compiled
            self.extensions = [kernel]
            self.compiler, self.inplace = self._options
            try:
                super().run()
            except Exception as e:
                self._drop_outputs()
                _note(f"compiling {kernel.name} failed too ({type(e).__name__}: {e})")
            else:
                _note(f"{kernel.name} is compiled")

    def _drop_outputs(self) -> None:
        for out in self.get_outputs():  # a shim without its shared library would fail at import
            Path(out).unlink(missing_ok=True)


def _compiled() -> list[object]:
    if os.environ.get("HPSCTL_COMPILE") != "1":
        return []
    if {"editable_wheel", "develop"} & set(sys.argv):
        _note("HPSCTL_COMPILE=1 ignored for an editable install: compiled modules would shadow edited sources")
        return []
    try:
        from mypyc.build import mypycify
    except ImportError:
        return []  # pip asks for setup_requires first, then builds again with mypy installed
    here = Path(__file__).parent
    paths = sorted(p.relative_to(here).as_posix() for d in ("core", "sim") for p in (here / "hpsctl" / d).rglob("*.py"))
    return list(mypycify([p for p in paths if p not in NOT_COMPILED], group_name="hpsctl", opt_level="3"))


extensions = _compiled()
setup(
    ext_modules=[*KERNELS, *extensions],
    cmdclass={"build_ext": _OptionalBuildExt},
    setup_requires=[MYPY] if os.environ.get("HPSCTL_COMPILE") == "1" and not extensions else [],
)
