"""Files the commands write: where they go, checked before the work, and each one reported.

One rule for every file a command writes (README, "Files hpsctl writes"): an
existing file is never replaced: the new one gets the next free `.N` name
beside it, and that is said (`--force` replaces it instead; a calibration,
which `run` reads by its name, keeps the old one as the next free `.bak`).
Missing parent directories are made. A device or FIFO (`--out /dev/stdout`)
is written as it is. A log path that names a directory gets a timestamped
file inside it; a plot's format must be one matplotlib writes; and every
error names the option the path came from.
"""

from __future__ import annotations

import datetime as dt
import os
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from hpsctl.core.errors import HpsctlError

__all__ = [
    "Target",
    "backup_path",
    "check_plot",
    "check_writable",
    "free_path",
    "is_stream",
    "output",
    "plot_output",
    "stamped_name",
    "target",
    "whole",
]

PLOT_FORMATS = ("png", "pdf", "svg", "svgz", "jpg", "jpeg", "tif", "tiff", "webp", "eps", "ps")


@dataclass(frozen=True, slots=True)
class Target:
    """Where a file will be written, and what the user asked for if that was taken."""

    path: Path
    asked: Path | None = None  # the requested path, when it existed and `path` is the next free name
    replaces: bool = False  # --force over an existing file

    @property
    def note(self) -> str | None:
        if self.replaces:
            return f"{self.path} exists: replacing it (--force)"
        if self.asked is None:
            return None
        return f"{self.asked} exists: writing {self.path} instead"


def is_stream(path: Path) -> bool:
    """A device, FIFO or socket, or anything under /dev (`/dev/stdout` is a link to a regular file when stdout
    is redirected to one, and renaming onto it would replace the link): written as it is, never renamed."""
    if path.is_absolute() and path.parts[1:2] == ("dev",):
        return True
    try:
        mode = path.stat().st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


def output(given: Path, option: str, *, force: bool = False) -> Target:
    """Where a file output goes: `given`, or (it exists, no --force) the next free name beside it; its missing
    parent directories made. Checked before the work, so a bad path costs none."""
    if is_stream(given):
        if not os.access(given, os.W_OK):
            raise HpsctlError(f"cannot write {given}: it is not writable; pass another {option} path")
        return Target(given)
    if given.is_dir():
        raise HpsctlError(f"{option} {given} is a directory: give a file name inside it")
    check_writable(given, option)
    try:
        given.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise HpsctlError(f"cannot create {given.parent}: {e.strerror or e}; pass another {option} path") from None
    if not given.exists():
        return Target(given)
    if force:
        return Target(given, replaces=True)
    return Target(free_path(given), given)


def backup_path(path: Path) -> Path:
    """The next free backup name of `path`: `name.bak`, then `name.1.bak`, `name.2.bak`..."""
    return free_path(path.with_name(path.name + ".bak"))


@contextmanager
def whole(path: Path) -> Iterator[Path]:
    """Write to the yielded path: a hidden partial file renamed onto `path` once whole (a device or FIFO is
    written directly: it cannot be renamed onto)."""
    if is_stream(path):
        yield path
        return
    path = Path(os.path.realpath(path))  # --force over a symbolic link: its file, not the link
    partial = path.with_name(f".{path.name}.partial")
    try:
        yield partial
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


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


def target(given: Path, option: str, *, directory: bool = False) -> Target:
    """A log or CSV output: inside `given` if it is a directory (or ends in a separator, or `directory`: a
    folder that may not exist yet, as the default logs/ on a first run), never over a file."""
    if is_stream(given):
        return Target(given)
    inside = directory or given.is_dir() or str(given).endswith(os.sep)
    path = given / stamped_name() if inside else given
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


def plot_output(path: Path, option: str = "--plot", *, force: bool = False) -> Target:
    """A plot's target under the one rule, its format checked first."""
    check_plot(path, option)
    return output(path, option, force=force)
