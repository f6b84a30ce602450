"""The compiled build's one hazard: a compiled module older than the source beside it.

`HPSCTL_COMPILE=1 pip install .` (setup.py) compiles the pure layers with mypyc. Python imports a compiled
module instead of the .py next to it, so if a source is edited after it was compiled (an in-place build in a
checkout), the old code runs without a sign. The simulator's C kernel (hpsctl/sim/_kernel.c, built in place by
every editable install) is the same hazard for its .c source, and so are the station's (hpsctl/core/_kernel.c)
and the log reader's (hpsctl/log/_reader.c).
`stale_compiled` names each such source; `hpsctl` warns at start (hpsctl.commands.entry). A kernel's source with
no build beside it (a checkout installed where no C compiler worked, or its build deleted) runs the Python, the
same numbers only slower: `unbuilt_kernels` names those, and `hpsctl` says so at start too. Both only list
folders, so a pure-Python install pays nothing for them.
"""

from __future__ import annotations

import os
from importlib.machinery import EXTENSION_SUFFIXES

__all__ = ["SLACK_S", "stale_compiled", "unbuilt_kernels"]

PACKAGE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COMPILED_FOLDERS = ("core", os.path.join("core", "control"), "sim")  # setup.py compiles in these
# setup.py's KERNELS, built by every install: each a C source (STEM.c) and its module beside it
KERNEL_STEMS = (os.path.join("core", "_kernel"), os.path.join("sim", "_kernel"), os.path.join("log", "_reader"))
_SCANNED = tuple(dict.fromkeys([*COMPILED_FOLDERS, *(os.path.dirname(stem) for stem in KERNEL_STEMS)]))
# an install writes a compiled module and its source within milliseconds of each other, in either order
SLACK_S = 2.0


def stale_compiled(package: str = PACKAGE) -> list[str]:
    """The sources under `package` modified more than SLACK_S after their compiled modules."""
    stale: list[str] = []
    for folder in _SCANNED:
        try:
            entries = list(os.scandir(os.path.join(package, folder)))
        except OSError:
            continue
        for entry in entries:
            suffix = next((s for s in EXTENSION_SUFFIXES if entry.name.endswith(s)), None)
            if suffix is None:
                continue
            stem = os.path.join(package, folder, entry.name[: -len(suffix)])
            for source in (stem + ".py", stem + ".c"):
                try:
                    edited_s = os.stat(source).st_mtime
                except OSError:
                    continue  # compiled without this source beside it: nothing to be out of date with
                if edited_s > entry.stat().st_mtime + SLACK_S:
                    stale.append(source)
    return sorted(stale)


def unbuilt_kernels(package: str = PACKAGE) -> list[str]:
    """The kernels' sources under `package` with no compiled module beside them (an install carries its kernels'
    .c files: one made where no compiler worked is named too; a package without them, nothing)."""
    unbuilt: list[str] = []
    for stem in KERNEL_STEMS:
        source = os.path.join(package, stem + ".c")
        if os.path.exists(source) and not any(os.path.exists(os.path.join(package, stem + suffix))
                                              for suffix in EXTENSION_SUFFIXES):
            unbuilt.append(source)
    return unbuilt
