"""A study's simulations on a process pool and on a Dask cluster: the same JSON, byte for byte, as one by one;
and replay --sweep, the what-if study.

The pools here are real (forkserver processes; a Dask LocalCluster with its scheduler on loopback TCP), each
running a short bench: what is checked is where the runs go and how their results come back, not the figures
(tests/commands/test_analysis.py holds those).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from hpsctl.commands.replay import SWEPT
from hpsctl.core.errors import HpsctlError
from hpsctl.runtime import signals, study
from hpsctl.runtime.study import Call, Part, run_parts
from tests.conftest import hpsctl_here, made_once, wait_until

# Two scenarios, two seeds, both sweeps: every study the bench runs (robustness included), in short runs; the
# trade-off sweeps the lean allowance, which acts through the thesis's band (the cascade has none by default)
BENCH = ("bench", "control", "--scenario", "list", "--scenario", "initial-roll", "--speeds", "0.5", "--seeds", "2",
         "--duration", "5", "--tradeoff", "0,1", "--scheduling", "--json",
         "--set", "control.deadband_deg=2", "--set", "control.deadband_release_deg=0.5")


@pytest.fixture(scope="module")
def one_by_one(tmp_path_factory: pytest.TempPathFactory) -> str:
    def bench(d: Path) -> None:
        r = hpsctl_here(*BENCH, "--workers", "1")
        assert r.returncode == 0, r.stderr
        (d / "bench.json").write_text(r.stdout)

    return (made_once(tmp_path_factory, "bench-one-by-one", bench) / "bench.json").read_text()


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


def _after_reported(k: int, reported: threading.Event | None) -> int:
    """Finishes only once the part after its own was reported finished: the last part asked finishes first.
    (Waiting on the next call's return raced: a call's future is marked done a moment after it returns.)"""
    if reported is not None:
        assert reported.wait(30.0), "the next part was never reported"
    return k * k


def test_results_come_back_in_the_order_asked_whatever_order_they_finish() -> None:
    reported = {f"part {p}": threading.Event() for p in range(3)}
    parts = [Part(f"part {p}", [Call(_after_reported, (k, reported.get(f"part {p + 1}"))) for k in (2 * p, 2 * p + 1)])
             for p in range(3)]
    finished: list[str] = []

    def told(label: str) -> None:
        finished.append(label)
        reported[label].set()

    with ThreadPoolExecutor(6) as pool:  # all at once: each part's calls wait on the part after it
        results = run_parts(pool, parts, told)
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


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(), reason="signals come to the main thread")
def test_a_ctrl_c_while_calls_are_submitted_is_raised_once_all_are_in() -> None:
    """A pool starts a worker as a call is submitted: a Ctrl-C cutting that start leaves a half-made worker's
    traceback. Held until the last call is in, then raised as the command's Ctrl-C."""
    submitted: list[Any] = []

    class Pressing(ThreadPoolExecutor):
        def submit(self, fn: Any, /, *args: Any, **kwargs: Any) -> Any:
            if not submitted:
                signal.raise_signal(signal.SIGINT)  # Python runs its handler before the next bytecode
            submitted.append(args[0])
            return super().submit(fn, *args, **kwargs)

    pressed = signals.pressed_during_cleanup()
    parts = [Part(f"part {i}", [Call(abs, (-i,))]) for i in range(4)]
    with Pressing(1) as pool, pytest.raises(KeyboardInterrupt):
        run_parts(pool, parts)
    assert submitted == [0, -1, -2, -3]
    assert signals.pressed_during_cleanup() == pressed  # a Ctrl-C held, not one that came during cleanup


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


# -- replay --sweep -----------------------------------------------------------------------------------------------

SWEEP = "control.inner.kp=0.5:1.5:0.5"


@pytest.fixture(scope="module")
def sprint_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("sweep")
    r = hpsctl_here("run", "--fast", "--scenario", "sprint", "--duration", "12", "--log", "sprint.csv",
                    "--no-calibration", "--no-dashboard", cwd=d)
    assert r.returncode == 0, r.stderr
    return d / "sprint.csv"


def test_a_sweep_is_one_what_if_a_value_the_same_on_a_pool(sprint_log: Path) -> None:
    one = hpsctl_here("replay", str(sprint_log), "--sweep", SWEEP, "--json", "--workers", "1")
    pool = hpsctl_here("replay", str(sprint_log), "--sweep", SWEEP, "--json", "--workers", "2")
    assert one.returncode == 0 and pool.returncode == 0, one.stderr + pool.stderr
    assert pool.stdout == one.stdout
    s = json.loads(one.stdout)
    assert s["sweep"]["key"] == "control.inner.kp" and [r["value"] for r in s["sweep"]["rows"]] == [0.5, 1.0, 1.5]
    for row in s["sweep"]["rows"]:  # each row is what `replay --set KEY=VALUE` finds
        single = json.loads(hpsctl_here("replay", str(sprint_log), "--set", f"control.inner.kp={row['value']}",
                                        "--json").stdout)
        assert {k: single[k] for k in SWEPT} == {k: row[k] for k in SWEPT}
        assert {k: single["what_if"][k]["logged"] for k in s["logged"]} == s["logged"]
    efforts = [r["fin_effort_deg_s"] for r in s["sweep"]["rows"]]
    assert len(set(efforts)) == 3  # the value reached the controller
    table = hpsctl_here("replay", str(sprint_log), "--sweep", SWEEP, "--workers", "1").stdout
    assert "logged" in table and all(f" {v} " in table for v in ("0.5", "1", "1.5"))


@pytest.mark.parametrize(("args", "says"), [
    (["--sweep", "control.inner.kp=2:1:0.5"], "TO at least FROM"),
    (["--sweep", "control.inner.kp=1:2:0"], "STEP must be above 0"),
    (["--sweep", "control.inner.kp=1:2"], "KEY=FROM:TO:STEP"),
    (["--sweep", "control.inner.kp=a:2:1"], "are numbers"),
    (["--sweep", "control.inner.kp=0:1000:0.5"], "at most 1000"),
    (["--sweep", "control.inner.kq=1:2:1"], "kq"),
    (["--sweep", "control.inner.kp=-2:-1:1"], "control.inner.kp"),  # out of the key's range
    (["--sweep", "sim.link_loss=0:0.2:0.1"], "sim."),  # a replay simulates nothing
    (["--sweep", SWEEP, "--set", "control.inner.kp=2"], "drop its --set"),
    (["--sweep", SWEEP, "--out", "x.csv"], "drop them or --sweep"),
    (["--workers", "2"], "--sweep"),
])
def test_a_bad_sweep_is_one_line(sprint_log: Path, args: list[str], says: str) -> None:
    r = hpsctl_here("replay", str(sprint_log), *args, cwd=sprint_log.parent)
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1 and says in r.stderr, r.stderr


def _fork_server_of(pid: int) -> bool:
    """Whether `pid` has started its pool's fork server (a child running multiprocessing.forkserver)."""
    for child in Path("/proc").glob("[0-9]*"):
        try:
            stat = (child / "stat").read_text()
            cmdline = (child / "cmdline").read_bytes()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid and b"multiprocessing.forkserver" in cmdline:
            return True
    return False


@pytest.mark.skipif(sys.platform != "linux", reason="finds the fork server in /proc")
def test_ctrl_c_on_a_pool_is_the_commands_one_line(tmp_path: Path) -> None:
    """A terminal's Ctrl-C goes to the whole process group: the fork server (still importing numpy and scipy
    when it comes early) and the workers leave it to the command, which stops the study and says so."""
    proc = subprocess.Popen([sys.executable, "-m", "hpsctl", *BENCH, "--workers", "2"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 60.0
        while not _fork_server_of(proc.pid) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert proc.poll() is None, "the bench ended before its pool started"
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60.0)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130 and err.strip() == "hpsctl: interrupted", err


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="the fork server's start holds Ctrl-C by mask")
@pytest.mark.parametrize("sent_by", ["this thread", "the process"])
def test_a_ctrl_c_while_the_fork_server_starts_is_raised_once_it_runs(monkeypatch: pytest.MonkeyPatch,
                                                                       sent_by: str) -> None:
    """The race CI found: a terminal's Ctrl-C comes to the group the moment the server starts, and the command
    held Ctrl-C ignored for that moment, so it was lost and the study ran on. The real server's start is stood
    in for (one is already up in this worker); the signal is real, to this thread or to the whole process."""
    from multiprocessing import forkserver

    held: list[bool] = []
    ended: list[bool] = []

    def start() -> None:
        held.append(signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, []))  # what the server inherits
        if sent_by == "this thread":
            signal.raise_signal(signal.SIGINT)
        else:
            os.kill(os.getpid(), signal.SIGINT)  # the kernel picks a thread that does not block it, if any
        # Until the signal is where the start holds it (an unheld Ctrl-C would raise in here): pending in this
        # thread's mask, or, sent to the process, counted once the thread the kernel handed it to (the bystander)
        # has run its C handler. The process's pending set shows that one before the bystander takes it: too soon,
        # the start would end first (four hogs on 2 cores caught it, "Signal 2 ignored due to race condition")
        if sent_by == "this thread":
            wait_until(lambda: signal.SIGINT in signal.sigpending(), what="the Ctrl-C held pending")
        else:
            wait_until(lambda: signals._Noted.count > noted, what="the Ctrl-C counted")
        ended.append(True)

    noted, pressed = signals._Noted.count, signals.pressed_during_cleanup()
    handler = signal.getsignal(signal.SIGINT)
    monkeypatch.setattr(forkserver, "ensure_running", start)
    # a thread that does not block Ctrl-C (a dashboard's refresh, say), so the kernel hands the process's signal
    # to it whatever other threads this worker has
    release = threading.Event()
    bystander = threading.Thread(target=release.wait, name="bystander")
    bystander.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            study._start_fork_server()
    finally:
        release.set()
        bystander.join()
    assert held == [True] and ended == [True]  # Ctrl-C held in what the server inherits, and the start not cut
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])
    assert signal.getsignal(signal.SIGINT) is handler
    # no cleanup's count: a command run in this process later (hpsctl_here) would take it for its own Ctrl-C
    assert signals.pressed_during_cleanup() == pressed


def _ends_its_process() -> None:
    os._exit(9)  # what the kernel's OOM killer does to a worker, as far as the pool can tell


def test_a_worker_that_dies_is_one_line_not_a_broken_pool() -> None:
    with pytest.raises(HpsctlError, match="ended before its run did"), study.study_executor(workers=2) as pool:
        study.run_calls(pool, [Call(_ends_its_process, ())])
