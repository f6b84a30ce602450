"""The `hpsctl` command's first moments: a signal while the CLI is still loading ends it quietly.

Importing the CLI (click, rich, the commands) takes a few hundred milliseconds. Until then no link is
open and no fin has been commanded, so Ctrl-C, kill or a closed terminal may simply exit, with the
usual 130 and no traceback; afterwards `hpsctl.commands.cli.main` takes over the signals.
"""

from __future__ import annotations

import os
import signal
import sys
from types import FrameType

__all__ = ["main"]

_EARLY = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _quit(signum: int, frame: FrameType | None) -> None:
    sys.stderr.write("hpsctl: interrupted while starting (nothing was sent to a board)\n")
    sys.stderr.flush()
    os._exit(130)  # mid-import: nothing to clean up, and unwinding an import would print a traceback


def main() -> None:
    for s in _EARLY:
        signal.signal(s, _quit)
    from hpsctl.runtime.compiled import stale_compiled, unbuilt_kernels

    for source in stale_compiled():
        sys.stderr.write(f"hpsctl: warning: {source} was edited after it was compiled, and the compiled module "
                         "runs instead: rebuild (.venv/bin/pip install -e . in a checkout, "
                         "HPSCTL_COMPILE=1 .venv/bin/pip install . for the mypyc build) or delete hpsctl's .so files\n")
    for source in unbuilt_kernels():
        sys.stderr.write(f"hpsctl: note: {source} is not compiled, so its Python runs (the same numbers, slower): "
                         "install a C compiler and Python's headers, then .venv/bin/pip install -e . again\n")
    from hpsctl.commands.cli import main as cli_main

    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    cli_main()
