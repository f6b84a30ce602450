"""Files the commands write: where they go, checked before the work, and each one reported.

A log path that names a directory gets a timestamped file inside it; an
existing file is never overwritten (the new one gets the next free `.N`
name, and that is said); a plot's format must be one matplotlib writes; and
every error names the option the path came from.
"""

from __future__ import annotations

import datetime as dt
import os
from dataclasses import dataclass
from pathlib import Path

from hpsctl.core.errors import HpsctlError

PLOT_FORMATS = ("png", "pdf", "svg", "svgz", "jpg", "jpeg", "tif", "tiff", "webp", "eps", "ps")


@dataclass(frozen=True, slots=True)
class Target:
    """Where a file will be written, and what the user asked for if that was taken."""

    path: Path
    asked: Path | None = None  # the requested path, when it existed and `path` is the next free name

    @property
    def note(self) -> str | None:
        if self.asked is None:
            return None
        return f"{self.asked} exists: writing {self.path} instead"


def free_path(path: Path) -> Path:
    """`path`, or the first `stem.N.suffix` beside it that does not exist yet."""
    if not path.exists():
        return path
    n = 1
    while True:
        candidate = path.with_name(f"{path.stem}.{n}{path.suffix}")
        if not candidate.exists():
            return candidate
        n += 1


def stamped_name(prefix: str = "hpsctl") -> str:
    return f"{prefix}-{dt.datetime.now().strftime('%Y%m%d-%H%M%S')}.csv"


def target(given: Path, option: str) -> Target:
    """A log or CSV output: inside `given` if it is a directory (or ends in a separator), never over a file."""
    path = given / stamped_name() if given.is_dir() or str(given).endswith(os.sep) else given
    check_writable(path, option)
    free = free_path(path)
    return Target(free, path if free != path else None)


def check_writable(path: Path, option: str) -> None:
    """Fail early, with the fix, if a file cannot be created at `path`."""
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise HpsctlError(f"cannot create {path}: {parent} is not a directory; pass a writable path to {option}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise HpsctlError(f"cannot create {path}: {parent} is not writable; pass a writable path to {option}")


def check_plot(path: Path, option: str = "--plot") -> None:
    """A plot path whose format matplotlib writes and whose directory takes files: before the work, not after."""
    suffix = path.suffix.lower().lstrip(".")
    if not suffix:
        raise HpsctlError(f"{option} {path}: give the file a format, e.g. {path}.png "
                          f"({', '.join(PLOT_FORMATS)})")
    if suffix not in PLOT_FORMATS:
        raise HpsctlError(f"{option} {path}: .{suffix} is not a format hpsctl can draw; use one of "
                          f"{', '.join(PLOT_FORMATS)}")
    parent = path.parent
    if not parent.is_dir():
        raise HpsctlError(f"cannot write the plot {path}: {parent} is not a directory; pass another {option} path")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise HpsctlError(f"cannot write the plot {path}: {parent} is not writable; pass another {option} path")
