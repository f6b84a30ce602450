"""Ending a command from outside the way Ctrl-C ends it, and cleanup that a signal cannot cut short."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType, TracebackType
from typing import Protocol, Union

__all__ = ["CleanupStack", "NotedInterrupts", "Waitable", "interrupt_on_termination", "interrupts_held",
           "interrupts_noted", "pressed_during_cleanup", "uninterrupted"]

TERMINATING = (signal.SIGTERM, signal.SIGHUP)  # `kill`, a service manager; a closed terminal window
Handler = Union[Callable[[int, Union[FrameType, None]], None], signal.Handlers]


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def _handlers(signals: tuple[signal.Signals, ...], handler: Handler) -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set from the main thread
        return
    old = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def interrupt_on_termination() -> contextlib.AbstractContextManager[None]:
    """Inside, SIGTERM and SIGHUP raise KeyboardInterrupt in the main thread.

    So a command that is killed politely, or whose terminal is closed, takes
    the Ctrl-C path: for a run, fins neutral, log flushed and closed, summary.
    """
    return _handlers(TERMINATING, _interrupt)


class _Noted:
    """Signals that came while the main thread held them (`NotedInterrupts.held`): raised as KeyboardInterrupt once
    the block has ended."""

    count = 0
    holding = False


def _note(signum: int, frame: FrameType | None) -> None:
    if not _Noted.holding:
        raise KeyboardInterrupt
    _Noted.count += 1


class Waitable(Protocol):
    """What `NotedInterrupts.wait` waits on: a threading.Event, or anything that waits as one does."""

    def wait(self, timeout: float | None = None) -> bool: ...


class NotedInterrupts:
    """Blocks of the main thread that a signal does not cut: one that comes meanwhile is raised once the block
    has ended (see `interrupts_noted`)."""

    def __init__(self) -> None:
        self._before = _Noted.count

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        """Inside, a signal is noted; on a normal way out, KeyboardInterrupt if one came since `interrupts_noted`
        began (an exception on its way out goes on as it is)."""
        outer, _Noted.holding = _Noted.holding, True
        try:
            yield
        finally:
            _Noted.holding = outer
        if _Noted.count != self._before:
            raise KeyboardInterrupt

    def wait(self, event: Waitable, timeout_s: float) -> bool:
        """`event.wait(timeout_s)`; then KeyboardInterrupt if a signal came since the block began."""
        with self.held():
            return event.wait(timeout_s)


@contextlib.contextmanager
def interrupts_noted() -> Iterator[NotedInterrupts]:
    """Inside, Ctrl-C, SIGTERM and SIGHUP that come during a `NotedInterrupts.held` block (a wait) are noted and
    raised when it ends; elsewhere they raise KeyboardInterrupt where they land, as Python's own handler does (so a
    write to a terminal that has stopped its output can still be interrupted).

    Python raises a signal's KeyboardInterrupt at whatever bytecode the main thread is running. In
    `Event.wait` that is threading's own code, between a lock's acquire and its release: a lock released twice, or
    taken from the thread that holds it, breaks the event the cleanup then waits on.
    """
    with _handlers((signal.SIGINT, *TERMINATING), _note):
        yield NotedInterrupts()


@contextlib.contextmanager
def interrupts_held() -> Iterator[None]:
    """Inside, Ctrl-C, SIGTERM and SIGHUP are held and raised as KeyboardInterrupt once the block has ended: for a
    step a signal must not cut in half (a process's start) that is not cleanup, so the command still ends as a
    Ctrl-C ends it, just after. Only the main thread takes signals: elsewhere this holds nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    with interrupts_noted() as interrupts, interrupts.held():
        yield


class _Pressed:
    """Signals that arrived while cleanup could not be cut short: the user wanted out, and the exit code says so."""

    count = 0


def _count(signum: int, frame: FrameType | None) -> None:
    _Pressed.count += 1


def uninterrupted() -> contextlib.AbstractContextManager[None]:
    """Inside, Ctrl-C, SIGTERM and SIGHUP do not interrupt (closing a log must finish); they are counted."""
    return _handlers((signal.SIGINT, *TERMINATING), _count)


def pressed_during_cleanup() -> int:
    return _Pressed.count


class CleanupStack(contextlib.ExitStack):
    """An ExitStack whose unwinding no Ctrl-C, SIGTERM or SIGHUP cuts short: whatever a command opened is
    closed, in reverse order, however the command ends (its end, an exception, a signal)."""

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> bool:
        with uninterrupted():
            return bool(super().__exit__(exc_type, exc, tb))
