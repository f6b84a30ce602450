"""A Ctrl-C while a run waits on its loop is raised where the main thread looks, not inside what it waits on.

These send real signals to the thread that waits (pytest runs each test in a worker's main thread, where Python runs
signal handlers).
"""

from __future__ import annotations

import os
import signal
import threading
from dataclasses import dataclass
from types import SimpleNamespace

import pytest
from rich.console import Console

from hpsctl.commands import run as run_command
from hpsctl.runtime import signals
from hpsctl.runtime.signals import interrupts_held, interrupts_noted

pytestmark = pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                                reason="signal handlers run in the main thread only")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_during_a_wait_is_raised_once_the_wait_has_returned(signum: int) -> None:
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    event, entered = threading.Event(), threading.Event()
    main = threading.main_thread().ident
    assert main is not None

    class Entered:
        """The event, saying when the wait on it has begun."""

        def wait(self, timeout: float | None = None) -> bool:
            entered.set()
            return event.wait(timeout)

    def send() -> None:  # once the wait is on: the signal, then the event
        if not entered.wait(60.0):
            return  # the test failed before its wait: nothing to send into
        signal.pthread_kill(main, signum)  # to the thread that waits
        event.set()

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    with interrupts_noted() as interrupts:
        assert interrupts.wait(threading.Event(), 0.0) is False  # nothing yet
        with pytest.raises(KeyboardInterrupt):
            interrupts.wait(Entered(), 60.0)  # woken, and the signal it noted raised on the way out
    sender.join(timeout=60.0)
    assert {s: signal.getsignal(s) for s in before} == before  # the handlers are given back


def test_a_signal_outside_a_wait_raises_where_it_lands() -> None:
    """A write to a terminal whose output is stopped (Ctrl-S) must still be interruptible."""
    reached = False
    with interrupts_noted(), pytest.raises(KeyboardInterrupt):
        signal.raise_signal(signal.SIGINT)
        reached = True
    assert not reached


def test_a_wait_sees_only_the_signals_of_its_own_block() -> None:
    event = threading.Event()
    with interrupts_noted() as interrupts, pytest.raises(KeyboardInterrupt):
        interrupts.wait(_Signalling(event), 0.0)
    with interrupts_noted() as interrupts:
        assert interrupts.wait(event, 0.0) is False  # the earlier block's Ctrl-C is not this one's


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_held_block_runs_to_its_end_and_then_raises(signum: int) -> None:
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    pressed = signals.pressed_during_cleanup()
    reached = False
    with pytest.raises(KeyboardInterrupt), interrupts_held():
        signal.raise_signal(signum)
        reached = True
    assert reached
    assert {s: signal.getsignal(s) for s in before} == before
    assert signals.pressed_during_cleanup() == pressed  # held is not cleanup: no exit code of its own
    with interrupts_held():
        pass  # the last block's signal is not this one's


class _Signalling:
    """An event whose wait is where the Ctrl-C comes."""

    def __init__(self, event: threading.Event) -> None:
        self.event = event

    def wait(self, timeout: float | None = None) -> bool:
        signal.raise_signal(signal.SIGINT)
        return self.event.wait(timeout)


class _Finished:
    """A loop's `finished` event whose wait is where the Ctrl-C comes: the signal is sent, then the wait goes on
    to its end (as threading's lock code must, once it has taken a lock)."""

    def __init__(self) -> None:
        self.waits = 0
        self.completed = 0

    def wait(self, timeout: float | None = None) -> bool:
        self.waits += 1
        signal.raise_signal(signal.SIGINT)
        self.completed += 1  # with Python's own handler, the KeyboardInterrupt comes from the line above
        return self.waits >= 3  # a watch that never raises it ends all the same


@dataclass(frozen=True)
class _View:
    ended: bool = False


@pytest.mark.parametrize("dashboard", [False, True], ids=["status-lines", "dashboard"])
def test_the_run_s_watch_raises_a_ctrl_c_after_the_wait_it_came_in_has_ended(dashboard: bool,
                                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """Mutations: the watch without interrupts_noted (Python's handler raises inside the wait): `completed` is 0;
    a wait that does not raise what it noted: no KeyboardInterrupt."""
    monkeypatch.setattr(run_command, "dashboard_view", lambda *args, **kwargs: _View())
    monkeypatch.setattr(run_command, "render", lambda view: "")
    handler = signal.getsignal(signal.SIGINT)
    finished = _Finished()
    loop = SimpleNamespace(finished=finished, snapshot=SimpleNamespace(t_s=0.0), close_result=None)  # what _watch reads
    with open(os.devnull, "w") as sink:
        err = Console(file=sink, force_terminal=dashboard)
        run = SimpleNamespace(prep=SimpleNamespace(link=None), watch=run_command.OutputWatch(err), log=None, gps=None)
        with pytest.raises(KeyboardInterrupt):
            run_command._watch(SimpleNamespace(dashboard=dashboard), err, run, loop)  # type: ignore[arg-type]
    assert finished.waits == 1 and finished.completed == 1
    assert signal.getsignal(signal.SIGINT) == handler  # given back
