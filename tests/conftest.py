from __future__ import annotations

import _posixsubprocess
import contextlib
import errno
import fcntl
import io
import json
import os
import pty
import select
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Generator, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

from hpsctl.core import protocol as p
from hpsctl.core.config import Config
from hpsctl.core.station import Station
from hpsctl.log.rows import CmdRow, EventRow, LogRow, read_back
from hpsctl.log.writer import LogFile
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.simulate import simulate_run
from hpsctl.sim.board import SimBoard

ROOT = Path(__file__).resolve().parents[1]
VECTORS = ROOT / "tests" / "vectors" / "protocol_v2.json"


def opened(board: SimBoard, origin: object = None) -> SimBoard:
    """A simulated board whose session this test holds, as a host's OPEN would open it (unkeyed)."""
    board.deliver(p.encode_open(1), peer=origin)
    board.advance_to(board.t_s)
    return board


def adopt(station: Station, t_s: float = 0.0, **hello: Any) -> None:
    """Give a station the HELLO that answers its challenge: the board session opens (unkeyed)."""
    from tests.vectors.generate import hello as make_hello

    hello.setdefault("flags", int(p.HelloFlag.OVERRIDE_INPUT | p.HelloFlag.OPENED))
    station.receive(p.encode_hello(make_hello(challenge=station.session.challenge, **hello)), t_s)


@pytest.fixture
def switch_every_microsecond() -> Iterator[None]:
    """The interpreter switches threads every microsecond: races between threads show within a second."""
    before = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        yield
    finally:
        sys.setswitchinterval(before)


@pytest.fixture(scope="session")
def vectors() -> dict[str, Any]:
    data: dict[str, Any] = json.loads(VECTORS.read_text())
    return data


def wait_until(condition: Callable[[], object], *, timeout_s: float = 20.0, what: str = "the condition") -> None:
    """Until `condition()` holds (a state another thread or process reaches), failing after `timeout_s`: a test
    waits for what it needs, never a fixed time, and a generous bound only costs a test that fails anyway."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out after {timeout_s:g} s waiting for {what}"
        time.sleep(0.005)


def process_ended(pid: int) -> bool:
    """Whether process `pid` has ended, from /proc (a zombie has ended: its new parent has not reaped it yet)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return True
    return state in ("Z", "X")


# A child script's last line: it stays until the test kills it (its stdin, a pipe the test holds, never closes
# before), instead of sleeping for a time a busy machine might outlast.
STAY_UNTIL_KILLED = "sys.stdin.read()\n"


def made_once(tmp_path_factory: pytest.TempPathFactory, name: str, make: Callable[[Path], None]) -> Path:
    """A folder that `make` fills once in the whole run, whichever pytest-xdist worker asks first (the others
    wait for it), copied into this worker's own temporary folder: an expensive module fixture (a pool session's
    logs) is not made again by every worker that runs one of its tests, and what a test writes beside the
    files stays its worker's own, as with a fixture of its own."""
    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    done = shared / f"made-once-{name}"
    with open(shared / f"made-once-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.is_dir():
            partial = shared / f"made-once-{name}.partial"
            shutil.rmtree(partial, ignore_errors=True)
            partial.mkdir()
            make(partial)  # a failure here leaves no folder: the next worker to ask makes it again, and fails
            partial.rename(done)
    mine = tmp_path_factory.mktemp(name)
    shutil.copytree(done, mine, dirs_exist_ok=True)
    return mine


def hpsctl(*args: str, cwd: Path | None = None, timeout: float = 60.0,
           input: str | None = None) -> subprocess.CompletedProcess[str]:
    """Run the real CLI in a subprocess."""
    env = dict(os.environ, COLUMNS="120")
    return subprocess.run([sys.executable, "-m", "hpsctl", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout, input=input)


def took_at_once(monkeypatch: pytest.MonkeyPatch, method: str) -> list[bool]:
    """Each call of `RowOrder.<method>` from here on (a chunk offered whole): whether it let the chunk through."""
    from hpsctl.log.reader import RowOrder

    verdicts: list[bool] = []
    offered = getattr(RowOrder, method)

    def counted(self: RowOrder, *args: Any) -> Any:
        out = offered(self, *args)
        verdicts.append(out is not None)
        return out

    monkeypatch.setattr(RowOrder, method, counted)
    return verdicts


def hpsctl_here(*args: str, cwd: Path | None = None, input: str | None = None,
                columns: int = 120) -> subprocess.CompletedProcess[str]:
    """The `hpsctl` command's own function (hpsctl.commands.cli.main, what `python -m hpsctl` calls once it has
    loaded) in this process: for a test whose point is what the command does with its options and files, not
    its process. It saves each call the interpreter's start and the CLI's import (about 0.4 s of CPU).
    Like `hpsctl()` it gives a CompletedProcess: stdout and stderr as a pipe `columns` wide would carry them,
    the exit code main() ends with, and `input` as stdin. Signals, start-up and the process's own exit code are
    what the subprocess tests (tests/commands/test_cli.py and the like) are for."""
    from hpsctl.commands.cli import JsonReport
    from hpsctl.commands.cli import main as cli_main
    from hpsctl.runtime.signals import pressed_during_cleanup

    # main() ends 130 if Ctrl-C was ever counted in its process: in this one, an earlier test's
    assert not pressed_during_cleanup(), "a test earlier in this worker left a counted Ctrl-C behind"
    out, err = io.StringIO(), io.StringIO()
    argv = list(args)
    before = os.getcwd(), sys.stdin, os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(columns)
    JsonReport.printed = False  # one process, one command: the flag main() reads starts false in each
    code: int | str | None = 0
    try:
        if cwd is not None:
            os.chdir(cwd)
        sys.stdin = io.StringIO(input or "")
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                cli_main(argv)
            except SystemExit as e:
                code = e.code
    finally:
        os.chdir(before[0])
        sys.stdin = before[1]
        if before[2] is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = before[2]
    returncode = code if isinstance(code, int) else (0 if code is None else 1)
    return subprocess.CompletedProcess(["hpsctl", *argv], returncode, out.getvalue(), err.getvalue())


def cores_per_worker() -> int:
    """Processes a test's study may use: this machine's cores over the suite's workers (pytest-xdist's count). On
    a 2-core machine under the README's `-n auto` that is 1, the study in the test's process: a pool there only
    adds its workers' start-up (a third more CPU) to cores the suite's workers already fill."""
    from hpsctl.runtime.study import all_cores

    return max(1, all_cores() // int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))


@contextlib.contextmanager
def free_roll_unfitted() -> Iterator[None]:
    """`run --open-loop`'s summary without its free-roll fit (a second or two of least squares a run, after the
    log is closed: the log is the same): for a test that makes logs that way and never reads the summary's
    free roll. The fit itself is tests/sim/test_plant.py's and test_progress's; its summary says it was not."""
    from hpsctl.core import free_roll

    def unfitted(*_: object) -> free_roll.FreeRoll:
        raise free_roll.NoRelease("not fitted here: the test reads the log, not this")

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(free_roll, "fit_free_roll", unfitted)
        yield


@pytest.fixture
def free_roll_not_read() -> Iterator[None]:
    """For a test whose `run --open-loop` logs are what it reads, not their summaries (`free_roll_unfitted`)."""
    with free_roll_unfitted():
        yield


def hpsctl_on_a_terminal(*args: str, cwd: Path, columns: int = 110, timeout: float = 30.0,
                         keys: Sequence[tuple[float, bytes]] = (), ready: bytes = b"") -> tuple[int, str]:
    """Run the real CLI with a pseudo-terminal as its stdin, stdout and stderr: (exit code, all it drew).

    `keys` are (seconds, bytes) to type on that terminal, the seconds counted
    from when the output first shows `ready` (from the start if empty).
    """
    master, slave = pty.openpty()
    env = dict(os.environ, COLUMNS=str(columns), LINES="40", TERM="xterm-256color")
    p = subprocess.Popen([sys.executable, "-m", "hpsctl", *args], stdin=slave, stdout=slave, stderr=slave,
                         env=env, cwd=cwd)
    os.close(slave)
    start = None if ready else time.monotonic()
    pending = sorted(keys)
    out = b""
    try:
        while True:
            wait = timeout if not pending or start is None else max(0.0, start + pending[0][0] - time.monotonic())
            if not select.select([master], [], [], wait)[0]:
                if not pending or start is None:
                    break
                os.write(master, pending.pop(0)[1])
                continue
            try:
                chunk = os.read(master, 65536)
            except OSError:  # EIO: the child closed its end
                break
            if not chunk:
                break
            out += chunk
            if start is None and ready in out:
                start = time.monotonic()
    finally:
        p.wait(timeout=timeout)
        os.close(master)
    return p.returncode, out.decode(errors="replace")


class FullAfter(LogFile):
    """A test double for a disk that fills: a real file that takes `limit` bytes, then ENOSPC (a short write
    first, as a nearly full disk gives)."""

    def __init__(self, path: Path, limit: int) -> None:
        super().__init__(path)
        self.limit = limit

    def _write_some(self, data: memoryview) -> int:
        room = self.limit - self.size
        if room <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return super()._write_some(data[:room])


class ListLog:
    """Collects the rows the loop would write, for in-process tests."""

    def __init__(self) -> None:
        self.rows: list[LogRow] = []
        self.path = None

    def write(self, row: LogRow) -> None:
        self.rows.append(row)

    def commands(self) -> list[CmdRow]:
        """The command rows as a reader gives them back: numbers, not empty cells."""
        return [r for r in map(read_back, self.rows) if isinstance(r, CmdRow)]

    def events(self) -> list[EventRow]:
        return [r for r in map(read_back, self.rows) if isinstance(r, EventRow)]


def sim_run(scenario: str = "sprint", duration_s: float = 30.0, seed: int = 0,
            config: Config | None = None, open_loop: bool = False, overrides: tuple[str, ...] = (),
            log: ListLog | None = None) -> tuple[dict[str, Any], Station, SimBoard]:
    """A whole closed loop on the simulated clock, in-process, scored on the estimate."""
    cfg = config or load_config(overrides=overrides)
    return tuple(simulate_run(cfg, scenario, duration_s, seed, open_loop, log=log))  # type: ignore[return-value]


def stamp_ns(data: dict[str, Any]) -> int:
    """A topic message's own time: its `timestamp`, or a foxglove.SceneUpdate's first entity's."""
    stamp = data["timestamp"] if "timestamp" in data else data["entities"][0]["timestamp"]
    return int(stamp["sec"]) * 10**9 + int(stamp["nsec"])


# The suite's longest tests, longest first (their wall times with `--durations` on an idle 2-core machine,
# 2026-12-25; /work/team/suite.md). They are dealt out to the workers' first turns, one each in turn (`_dealt`):
# pytest-xdist's --dist worksteal hands each worker a contiguous share of the collection, so all of them at the
# head of the collection would be one worker's, one after another, while the others ran the short ones. Dealt,
# each worker starts on its own long ones, and the short ones at the end of each share are what the others
# steal: the run's tail is short tests, not one that started last. Most of these wait (real-time runs over a
# pty or a socket); the CPU-bound ones (identify's draws, the builds, the README's fin run) run meanwhile.
SLOW_FIRST = (
    # First, by turns, one that is CPU-bound (even places) and one that mostly waits (odd places): on two workers (a
    # busy machine's count) each core has one of each kind at the start, and the real-time tests that need CPU of
    # their own (the flood's sender in this process, Bumble's Python BLE stack on both ends: under four busy loops on
    # 2 cores each failed its rate or its control ticks) run beside one simulation, not two.
    "tests/firmware/test_firmware.py::test_firmware_core_host_tests_pass",  # an ASan build when firmware/build is new
    "tests/links/test_link_faults.py::test_the_reader_thread_survives_the_board_killed_at_random_moments",
    "tests/runtime/test_study.py::test_bench_on_a_dask_cluster_gives_the_same_json_byte_for_byte",
    "tests/links/test_flood.py::test_a_flood_of_forged_hellos_and_tagged_imu_frames_costs_the_loop_nothing",
    "tests/project/test_docs.py::test_every_readme_hpsctl_command_works[run --fast --open-loop --scenario calm",
    "tests/links/test_links.py::test_lossy_udp_path_keeps_the_loop_stable_and_reports_true_loss",
    "tests/commands/test_identify.py::test_pool_session_end_to_end",  # with its fixture, the pool's logs
    "tests/links/test_links.py::test_serial_finds_the_board_by_usb_id_and_reconnects_under_a_new_name",
    "tests/commands/test_outputs.py::test_piped_output_is_whole",
    "tests/links/test_ble_hci.py::test_a_run_through_bumble_as_the_host_opens_controls_and_ends_acknowledged",
    "tests/project/test_benchmarks.py::test_benchmark_smoke_run[study_speed.py]",
    "tests/links/test_link_faults.py::test_a_second_hpsctl_on_a_held_port_",
    # then by wall time, longest first
    "tests/links/test_links.py::test_closed_loop_over_",
    "tests/runtime/test_lifecycle.py::test_a_reboot_new_nonce_or_same_is_a_new_board_session",
    "tests/runtime/test_race.py::test_drawing_the_dashboard_while_sparse_frames_arrive_never_breaks_the_loop",
    "tests/project/test_docs.py::test_every_readme_hpsctl_command_works[bench control",
    "tests/firmware/test_firmware.py::test_override_is_honoured",
    "tests/project/test_docs.py::test_every_readme_hpsctl_command_works[run --fast --duration 60 --log session",
    "tests/runtime/test_study.py::test_bench_on_a_process_pool_gives_the_same_json_byte_for_byte",  # its fixture
    "tests/runtime/test_lifecycle.py::test_a_second_host_",
    "tests/project/test_docs.py::test_every_readme_hpsctl_command_works[analyze",
    "tests/links/test_links.py::test_forged_and_replayed_commands_are_refused_with_a_key",
    "tests/runtime/test_lifecycle.py::test_forged_board_hellos_change_nothing",
    "tests/runtime/test_lifecycle.py::test_a_radio_stuck_",
    "tests/commands/test_identify.py::test_identify_recovers_a_random_plant_and_its_gains_hold",  # twelve draws
    "tests/firmware/test_firmware.py::test_fuzzing_",
    "tests/project/test_docs.py::test_every_readme_hpsctl_command_works",
    "tests/links/test_links.py::test_the_calibration_sampler_opens_a_keyed_session",
    "tests/runtime/test_lifecycle.py::test_a_restarted_keyed_host_",
    "tests/runtime/test_lifecycle.py::test_a_wrong_key_",
    "tests/commands/test_progress.py::test_the_slow_commands_piped_say_each_part_as_it_finishes",
    "tests/commands/test_replay.py::test_a_long_log_shows_progress_on_a_terminal",
    "tests/commands/test_analysis.py::test_bench_", "tests/commands/test_analysis.py::test_margins_",
    "tests/firmware/test_firmware_emulator.py",
    "tests/commands/test_identify.py::test_a_log_that_cannot_give_the_test_gets_one_line",
)


def _slow_rank(item: pytest.Item) -> int:
    return next((k for k, prefix in enumerate(SLOW_FIRST) if item.nodeid.startswith(prefix)), len(SLOW_FIRST))


def _dealt(items: list[pytest.Item], workers: int) -> list[pytest.Item]:
    """The collection in the order that puts the long tests in turn at the head of each worker's share
    (worksteal's first hand-out: n // workers of what is left, in order), the short ones after in their order."""
    ranked = sorted(items, key=_slow_rank)  # stable: the rest keep their order, the same in every worker
    slow = [i for i in ranked if _slow_rank(i) < len(SLOW_FIRST)]
    rest = ranked[len(slow):]
    shares = [slow[w::workers] for w in range(workers)]
    left = len(items)
    for w, share in enumerate(shares):
        take = max(0, left // (workers - w) - len(share))
        share += rest[:take]
        del rest[:take]
        left -= len(share)
    return [i for share in shares for i in share] + rest


# The folders of the pure packages' tests (core/ and sim/: no I/O, threads or wall clock, docs/architecture.md):
# each of their tests is a unit test, and `pytest -m unit` runs just those.
UNIT_FOLDERS = frozenset({"core", "sim"})
TESTS = Path(__file__).resolve().parent


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int | None:
    """The README's `-n auto`: a worker a core, and one more for every two cores when the machine is not already
    busy. The real-time tests wait on the clock most of their time: on an idle 2-core machine two workers kept
    1.14 cores busy (4 min 58 s), three took the same CPU in 3 min 48 s (docs/benchmarks.md, "The test suite").
    On a machine whose load already fills its cores the extra worker would only take CPU from the real-time tests
    beside it. PYTEST_XDIST_AUTO_NUM_WORKERS still decides when set (pytest-xdist's own rule)."""
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None
    from hpsctl.runtime.study import all_cores

    cores = all_cores()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float(cores)  # none on Windows: as if busy
    return cores if load >= cores else cores + cores // 2


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        folder = item.path.resolve().parent
        if folder.parent == TESTS and folder.name in UNIT_FOLDERS:
            item.add_marker(pytest.mark.unit)
    workers = int(getattr(config, "workerinput", {}).get("workercount", 1))
    items[:] = _dealt(items, workers)


# What a unit test may not do, by the functions that do it: start a process (subprocess, multiprocessing, a
# process pool), open a socket or a pseudo-terminal, sleep on the wall clock.
_NOT_IN_A_UNIT_TEST = (
    (subprocess.Popen, "_execute_child", "starts a subprocess"), (_posixsubprocess, "fork_exec", "starts a process"),
    (os, "fork", "forks a process"),
    (os, "posix_spawn", "starts a process"), (os, "posix_spawnp", "starts a process"),
    (socket.socket, "__init__", "opens a socket"), (os, "openpty", "opens a pseudo-terminal"),
    (pty, "openpty", "opens a pseudo-terminal"), (time, "sleep", "sleeps on the wall clock"),
)


@pytest.fixture(autouse=True)
def _a_unit_test_stays_one(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Fails a unit test that starts a process, opens a socket or a pty, or sleeps: the subset stays what its
    name says. Counted from the test's own thread and the threads it starts (not a thread an earlier test left
    in this worker), and checked again at the end in case the code under test caught the error."""
    if request.node.get_closest_marker("unit") is None:
        yield
        return
    already = {t for t in threading.enumerate() if t is not threading.main_thread()}
    broken: list[str] = []

    def refuse(original: Any, what: str) -> Any:
        def refused(*args: Any, **kwargs: Any) -> Any:
            if threading.current_thread() in already:
                return original(*args, **kwargs)
            broken.append(what)
            raise UnitTestBroken(f"this unit test {what}: {UNIT_RULE}")
        return refused

    for owner, name, what in _NOT_IN_A_UNIT_TEST:
        if hasattr(owner, name):
            monkeypatch.setattr(owner, name, refuse(getattr(owner, name), what))
    yield
    if broken and not request.node.stash.get(_FAILED, False):  # one report: the test's own failure says it
        pytest.fail(f"this unit test {broken[0]}: {UNIT_RULE}", pytrace=False)


_FAILED = pytest.StashKey[bool]()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Generator[None, pytest.TestReport,
                                                                                           pytest.TestReport]:
    report = yield
    if call.when == "call":
        item.stash[_FAILED] = report.failed
    return report


UNIT_RULE = ("a unit test starts no process, opens no socket or pty and sleeps on no wall clock: make it pure, "
             "or move it to the folder of what it drives")


class UnitTestBroken(AssertionError):
    """What a unit test gets for doing what a unit test may not."""


def _pool_cpu_s() -> float:
    """The CPU time of this process's multiprocessing fork server and the pool workers it has reaped (an in-process
    study's pool): the fork server is never waited for, so RUSAGE_CHILDREN never counts it or its workers. A pool
    in a subprocess (`hpsctl bench` run as a command) stays uncounted: its fork server outlives the command."""
    from multiprocessing import forkserver

    pid = getattr(forkserver._forkserver, "_forkserver_pid", None)
    if not pid:
        return 0.0
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return sum(int(f) for f in fields[11:15]) / os.sysconf("SC_CLK_TCK")  # utime stime cutime cstime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    """With HPSCTL_TEST_TIMES=DIR, each test's wall and CPU time (this process's, its waited-for children's and
    its process pool's, setup to teardown) as one JSON line in DIR/WORKER.jsonl: on a shared machine CPU time is
    the figure that compares (docs/benchmarks.md, "The test suite"). Its start (Unix time) shows the run's tail:
    which tests each worker ran last, and when."""
    folder = os.environ.get("HPSCTL_TEST_TIMES")
    if not folder:
        yield
        return
    import resource

    def cpu_s() -> tuple[float, float]:
        own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return own.ru_utime + own.ru_stime, children.ru_utime + children.ru_stime + _pool_cpu_s()

    start, wall0, (own0, children0) = time.time(), time.monotonic(), cpu_s()
    yield
    wall1, (own1, children1) = time.monotonic(), cpu_s()
    Path(folder).mkdir(parents=True, exist_ok=True)
    with open(Path(folder) / f"{os.environ.get('PYTEST_XDIST_WORKER', 'main')}.jsonl", "a") as f:
        f.write(json.dumps({"test": item.nodeid, "start": round(start, 3), "wall_s": round(wall1 - wall0, 3),
                            "cpu_s": round(own1 - own0 + children1 - children0, 3)}) + "\n")
