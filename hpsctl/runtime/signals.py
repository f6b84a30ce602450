"""Ending a command from outside the way Ctrl-C ends it, and cleanup that a signal cannot cut short."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType, TracebackType
from typing import Protocol, Union

__all__ = ["CleanupStack", "NotedInterrupts", "Waitable", "interrupt_on_termination", "interrupts_noted",
           "pressed_during_cleanup", "uninterrupted"]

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
    """Signals that came while the main thread waited on an event: raised as KeyboardInterrupt once it returns."""

    count = 0
    waiting = False


def _note(signum: int, frame: FrameType | None) -> None:
    if not _Noted.waiting:
        raise KeyboardInterrupt
    _Noted.count += 1


class Waitable(Protocol):
    """What `NotedInterrupts.wait` waits on: a threading.Event, or anything that waits as one does."""

    def wait(self, timeout: float | None = None) -> bool: ...


class NotedInterrupts:
    """Waits on an event with a Ctrl-C that comes meanwhile raised once the wait has returned (see
    `interrupts_noted`)."""

    def __init__(self) -> None:
        self._before = _Noted.count

    def wait(self, event: Waitable, timeout_s: float) -> bool:
        """`event.wait(timeout_s)`; then KeyboardInterrupt if a signal came since the block began."""
        _Noted.waiting = True
        try:
            done = event.wait(timeout_s)
        finally:
            _Noted.waiting = False
        if _Noted.count != self._before:
            raise KeyboardInterrupt
        return done


@contextlib.contextmanager
def interrupts_noted() -> Iterator[NotedInterrupts]:
    """Inside, Ctrl-C, SIGTERM and SIGHUP that come during a `NotedInterrupts.wait` are noted and raised when it
    returns; elsewhere they raise KeyboardInterrupt where they land, as Python's own handler does (so a write to a
    terminal that has stopped its output can still be interrupted).

    Python raises a signal's KeyboardInterrupt at whatever bytecode the main thread is running. In
    `Event.wait` that is threading's own code, between a lock's acquire and its release: a lock released twice, or
    taken from the thread that holds it, breaks the event the cleanup then waits on.
    """
    with _handlers((signal.SIGINT, *TERMINATING), _note):
        yield NotedInterrupts()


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
