"""A study's simulations on a process pool and on a Dask cluster: the same JSON, byte for byte, as one by one.

The pools here are real (forkserver processes; a Dask LocalCluster with its scheduler on loopback TCP), each
running a short bench: what is checked is where the runs go and how their results come back, not the figures
(tests/test_analysis.py holds those).
"""

from __future__ import annotations

import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import pytest

from hpsctl.runtime import study
from hpsctl.runtime.study import Call, Part, run_parts
from tests.conftest import hpsctl_here

# Two scenarios at two speeds, two seeds, both sweeps: every study the bench runs (robustness included)
BENCH = ("bench", "control", "--scenario", "list", "--scenario", "initial-roll", "--speeds", "0.5,1", "--seeds", "2",
         "--duration", "5", "--tradeoff", "0,1", "--scheduling", "--json")


@pytest.fixture(scope="module")
def one_by_one() -> str:
    r = hpsctl_here(*BENCH, "--workers", "1")
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_bench_on_a_process_pool_gives_the_same_json_byte_for_byte(one_by_one: str) -> None:
    r = hpsctl_here(*BENCH, "--workers", "2")
    assert r.returncode == 0, r.stderr
    assert r.stdout == one_by_one
    assert '"tradeoff"' in r.stdout and '"scheduling"' in r.stdout and '"robustness"' in r.stdout


def test_bench_on_a_dask_cluster_gives_the_same_json_byte_for_byte(one_by_one: str) -> None:
    distributed = pytest.importorskip("distributed")  # the dask extra; the test extra installs it
    # threads in this process (no worker processes to start): the scheduler is still a real one, on TCP
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None,
                                  protocol="tcp") as cluster:
        r = hpsctl_here(*BENCH, "--dask", cluster.scheduler_address)
    assert r.returncode == 0, r.stderr
    assert r.stdout == one_by_one


def _chained(k: int, done: list[threading.Event]) -> int:
    """Finishes only after call k+1 has: the last call submitted finishes first."""
    if k + 1 < len(done):
        assert done[k + 1].wait(30.0), f"call {k + 1} never finished"
    done[k].set()
    return k * k


def test_results_come_back_in_the_order_asked_whatever_order_they_finish() -> None:
    done = [threading.Event() for _ in range(6)]
    parts = [Part(f"part {p}", [Call(_chained, (k, done)) for k in (2 * p, 2 * p + 1)]) for p in range(3)]
    finished: list[str] = []
    with ThreadPoolExecutor(6) as pool:  # all at once: each waits on the one after it
        results = run_parts(pool, parts, finished.append)
    assert results == [[0, 1], [4, 9], [16, 25]]
    assert finished == ["part 2", "part 1", "part 0"]  # as each part's last call finished


def test_the_costliest_calls_are_submitted_first() -> None:
    order: list[Any] = []

    class Recording(ThreadPoolExecutor):
        def submit(self, fn: Any, /, *args: Any, **kwargs: Any) -> Any:
            order.append(args[0])
            return super().submit(fn, *args, **kwargs)

    parts = [Part("short", [Call(abs, (-1,), cost=5.0)]), Part("long", [Call(abs, (-2,), cost=60.0)]),
             Part("short too", [Call(abs, (-3,), cost=5.0)])]
    with Recording(1) as pool:
        assert run_parts(pool, parts) == [[1], [2], [3]]
    assert order == [-2, -1, -3]


def test_a_missing_dask_extra_is_one_line_naming_the_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # what an install without the extra imports
    r = hpsctl_here(*BENCH, "--dask", "tcp://127.0.0.1:8786")
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert ".venv/bin/pip install -e '.[dask]'" in r.stderr


def test_an_unreachable_scheduler_and_two_places_at_once_are_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("distributed")
    monkeypatch.setattr(study, "DASK_TIMEOUT_S", 1.0)
    for args, says in ((["--dask", "tcp://127.0.0.1:9"], "cannot reach the Dask scheduler at tcp://127.0.0.1:9"),
                       (["--dask", "tcp://127.0.0.1:9", "--workers", "2"], "give one of them"),
                       (["--workers", "0"], "--workers")):
        r = hpsctl_here(*BENCH, *args)
        assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1 and says in r.stderr, (args, r.stderr)
