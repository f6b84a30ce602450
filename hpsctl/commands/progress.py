"""Progress on work that takes more than a moment, said the one way every command says it: on a terminal a rich
bar with the time left; piped, one line per finished part (a script's log reads what was done and when,
without a bar's redraws). On stderr, the console it is given: stdout stays the command's result (--json).

A part is whatever the work is made of (a simulation, a plot, a file); `amount` weighs a part that takes longer
than the others, so that the time left is the time left. Work measured in bytes (a log read) moves the bar
with `at` and says a line only when a part is done.
"""

from __future__ import annotations

import time
from types import TracebackType
from typing import TYPE_CHECKING

from rich.console import Console

if TYPE_CHECKING:  # rich.progress (rich.live, rich.table) is imported when a bar is drawn: not at each run's start
    from rich.progress import Progress, TaskID

__all__ = ["Steps"]


class Steps:
    """`with Steps(err, "bench", total=48) as steps: ... steps.done("sprint at 0.5 m/s: cascade")`.

    `total` None: the work's size is unknown (one step, a fit): the bar pulses and the time spent is shown.
    `shown` False: work too short to show (a small log's replay): nothing is said.
    """

    def __init__(self, console: Console, title: str, total: float | None, *, shown: bool = True) -> None:
        self.console = console
        self.shown = shown
        self.title = title
        self.total = total
        self.completed = 0.0
        self.parts = 0
        self._start = time.monotonic()
        self._bar: Progress | None = None
        self._task: TaskID | None = None

    def __enter__(self) -> Steps:
        self._start = time.monotonic()
        if self.shown and self.console.is_terminal:
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

            self._bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                                 TimeRemainingColumn(), TimeElapsedColumn(), TextColumn("{task.fields[part]}"),
                                 console=self.console, transient=True)
            self._bar.start()
            self._task = self._bar.add_task(self.title, total=self.total, part="")
        return self

    def __exit__(self, kind: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        if self._bar is not None:
            self._bar.stop()

    def done(self, part: str, amount: float = 1.0, *, echo: bool = True) -> None:
        """A part finished: the bar moves on, or (piped) one line says it, with the share done and the time
        (`echo` False: the caller's own line says it, as export's "wrote FILE")."""
        self.completed += amount
        self.parts += 1
        if self._bar is not None and self._task is not None:
            self._bar.update(self._task, completed=self.completed, part=part)
            return
        if not (self.shown and echo):
            return
        share = "" if not self.total else f"{min(100.0, 100.0 * self.completed / self.total):.0f} %, "
        self.console.print(f"{self.title}: {part} ({share}{time.monotonic() - self._start:.1f} s)",
                           highlight=False, soft_wrap=True)

    def at(self, completed: float) -> None:
        """Work measured as it goes (bytes read): the bar only; piped, nothing until a part is done."""
        self.completed = completed
        if self._bar is not None and self._task is not None:
            self._bar.update(self._task, completed=completed)

    def __call__(self, part: str) -> None:
        """A `progress: Callable[[str], None]` callback (commands/bench.py's): one part done."""
        self.done(part)
