"""A study's independent simulations, on every core of this machine or on a Dask cluster.

A study (bench control, its --tradeoff and --scheduling, the robustness table, replay --sweep) is many calls,
each a pure function of its arguments (every run is seeded), so where a call runs does not change what it
returns. The results are gathered in the order they were asked for, never the order they finished, and every
figure built from several (an average over seeds) is built here in that order: a study's JSON is the same byte
for byte on one worker, on a pool and on a cluster.

The pool's processes start by `forkserver` where the platform has it (Linux, macOS), `spawn` elsewhere. Not
`fork`: the command forks while rich's status line has its refresh thread running, and a child forked from a
process with threads can inherit a lock that thread held, and hang (Python 3.12 warns of it; 3.14 no longer
forks by default). Not plain `spawn` either: each of its workers starts an interpreter and imports numpy,
scipy and hpsctl again (about 0.5 s of CPU each), where the fork server imports them once (the `preload`
modules) and forks each worker from its single thread.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import BrokenExecutor, Executor, Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any

from hpsctl.core.errors import HpsctlError
from hpsctl.runtime.signals import interrupts_held

__all__ = [
    "Call",
    "InProcess",
    "Part",
    "all_cores",
    "dask_executor",
    "process_pool",
    "run_calls",
    "run_parts",
    "study_executor",
]

DASK_EXTRA = ".venv/bin/pip install -e '.[dask]'"
# What a worker imports before it takes its first call: the simulator, the analysis and python-control
PRELOAD = ("hpsctl.commands.bench", "hpsctl.runtime.replay", "hpsctl.sim.analysis", "control")
DASK_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class Call:
    """One independent call: `fn(*args)`, with `fn` a module-level function (it is pickled by name)."""

    fn: Callable[..., Any]
    args: tuple[Any, ...]
    cost: float = 1.0  # what it takes, relative to the others (simulated seconds): the costliest go first


@dataclass(frozen=True)
class Part:
    """Calls that make one line of a study (a controller's seeds): reported done when the last finishes."""

    label: str
    calls: Sequence[Call] = field(default_factory=tuple)


class InProcess(Executor):
    """`--workers 1`: each call runs in this process as it is submitted, with no pool to start."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        future: Future[Any] = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as e:  # the caller's result() raises it, as a pool's would; Ctrl-C goes straight up
            future.set_exception(e)
        return future


def all_cores() -> int:
    """The cores this process may run on (a container's or a batch job's share, not the machine's)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _ignore_interrupt() -> None:
    """A worker leaves Ctrl-C to the command, which stops the study and says so (one line, no worker's traceback).
    Ignored first, then unblocked (the fork server passes its blocked Ctrl-C on): one still pending is dropped."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _start_method() -> str:
    return "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"


def process_pool(workers: int) -> ProcessPoolExecutor:
    context = multiprocessing.get_context(_start_method())
    if isinstance(context, multiprocessing.context.ForkServerContext):
        context.set_forkserver_preload(list(PRELOAD))  # the server imports them once; a missing one is skipped
        _start_fork_server()
    return ProcessPoolExecutor(workers, mp_context=context, initializer=_ignore_interrupt)


def _start_fork_server() -> None:
    """Start the fork server with Ctrl-C blocked, which it keeps across its exec until it ignores Ctrl-C after
    its imports (seconds on a busy machine): a Ctrl-C before then would print its traceback among the command's
    one line. CPython starts its resource tracker the same way (bpo-33613), so that is started first: it
    unblocks the signals it blocked.

    The command's own Ctrl-C in that moment is not lost (an ignored one would be, and a terminal's Ctrl-C comes
    to the whole group as the server starts): in this thread it waits, blocked, and one another thread takes is
    held; either way it is raised once the server runs.
    """
    from multiprocessing import forkserver, resource_tracker

    resource_tracker.ensure_running()
    with interrupts_held(), _interrupt_blocked():
        forkserver.ensure_running()


@contextlib.contextmanager
def _interrupt_blocked() -> Iterator[None]:
    """Ctrl-C held pending in this thread and in the processes it starts, and delivered on the way out."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def dask_executor(address: str) -> tuple[Executor, Callable[[], None]]:
    """An executor on the Dask scheduler at `address`, and what closes its client."""
    try:
        from distributed import Client
    except ImportError:
        raise HpsctlError(f"--dask needs Dask's distributed scheduler client, which is not installed: "
                          f"{DASK_EXTRA}") from None
    try:
        client = Client(address, timeout=DASK_TIMEOUT_S)  # type: ignore[no-untyped-call]
    except (OSError, ValueError, TypeError) as e:
        raise HpsctlError(f"cannot reach the Dask scheduler at {address} ({e}): start one (`dask scheduler`) "
                          "or give its address, as tcp://HOST:PORT") from None
    return client.get_executor(), client.close  # type: ignore[no-untyped-call]


@contextlib.contextmanager
def study_executor(*, workers: int | None = None, dask: str | None = None) -> Iterator[Executor]:
    """Where a study's calls run: `dask`'s scheduler if given, else `workers` processes (all cores if None;
    1: this process). Closed on the way out; on Ctrl-C the calls not yet started are dropped."""
    if dask is not None:
        executor, close = dask_executor(dask)
        try:
            yield executor
        finally:
            close()
        return
    count = all_cores() if workers is None else workers
    if count <= 1:
        yield InProcess()
        return
    pool = process_pool(count)
    try:
        yield pool
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def run_parts(executor: Executor | None, parts: Sequence[Part],
              progress: Callable[[str], None] | None = None) -> list[list[Any]]:
    """Each part's results, in the order of its calls, the parts in the order given.

    Every call is submitted at once, the costliest first, so the last to finish are short ones and no worker
    idles long at the end; `progress(label)` is called, in this thread, as each part's last call finishes.
    """
    if executor is None or isinstance(executor, InProcess):
        return [_in_order(part, progress) for part in parts]
    calls = [(p, k, c) for p, part in enumerate(parts) for k, c in enumerate(part.calls)]
    order = sorted(range(len(calls)), key=lambda i: -calls[i][2].cost)  # stable: equal costs keep their order
    futures: dict[Future[Any], tuple[int, int]] = {}
    try:
        # A pool starts its processes as calls are submitted: a Ctrl-C in the middle of a start leaves a worker
        # half made, which prints its traceback as it fails. Held until every call is in, then acted on.
        with interrupts_held():
            for i in order:
                p, k, call = calls[i]
                futures[executor.submit(call.fn, *call.args)] = (p, k)
        results: list[list[Any]] = [[None] * len(part.calls) for part in parts]
        left = [len(part.calls) for part in parts]
        for part in parts:
            if not part.calls and progress:
                progress(part.label)  # nothing to run
        for future in as_completed(futures):
            p, k = futures[future]
            results[p][k] = _result(future)
            left[p] -= 1
            if not left[p] and progress:
                progress(parts[p].label)
        return results
    except BaseException:
        for future in futures:
            future.cancel()
        raise


def _in_order(part: Part, progress: Callable[[str], None] | None) -> list[Any]:
    out = [call.fn(*call.args) for call in part.calls]
    if progress:
        progress(part.label)
    return out


def _result(future: Future[Any]) -> Any:
    try:
        return future.result()
    except BrokenExecutor:
        raise HpsctlError("a worker process of the study ended before its run did (out of memory, or killed): "
                          "run it again, with fewer --workers if memory is short") from None
    except ModuleNotFoundError as e:
        if e.name and e.name.split(".")[0] == "hpsctl":
            raise HpsctlError("the Dask workers cannot import hpsctl: install this hpsctl on them "
                              "(docs/control.md, \"Studies on every core, or on a cluster\")") from None
        raise


def run_calls(executor: Executor | None, calls: Sequence[Call],
              progress: Callable[[str], None] | None = None, label: Callable[[int], str] = str) -> list[Any]:
    """Each call's result in order: one part a call, `label(k)` naming the k-th as it finishes."""
    parts = [Part(label(k), (c,)) for k, c in enumerate(calls)]
    return [r[0] for r in run_parts(executor, parts, progress)]
