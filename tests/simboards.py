"""Start `hpsctl simboard` processes for tests, and clean them up."""

from __future__ import annotations

import contextlib
import csv
import fcntl
import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from tests.conftest import wait_until


class SimBoardProcess:
    def __init__(self, args: list[str], env: dict[str, str]) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "hpsctl", "simboard", *args],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env=env)
        assert self.proc.stdout is not None
        self.first_line = self.proc.stdout.readline().strip()
        self.ready_at = time.monotonic()
        if not self.first_line:
            err = self.proc.stderr.read() if self.proc.stderr else ""
            raise RuntimeError(f"simboard did not start: {err}")

    @property
    def pty(self) -> str:
        return self.first_line

    @property
    def udp_port(self) -> int:
        """The port a `--udp-port 0` board was given: asked for 0, so no other process can take it first."""
        assert self.first_line.startswith("udp "), self.first_line
        return int(self.first_line.rsplit(":", 1)[1])

    def control(self, line: str, timeout_s: float = 10.0) -> None:
        """One control line (the board runs with --control-stdin); returns once the board says it is done."""
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        assert ready, f"simboard did not answer {line!r}"
        answer = self.proc.stdout.readline().strip()
        assert answer == f"ok {line}", answer

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill()


def ports_env(registry: Path) -> dict[str, str]:
    return dict(os.environ, HPSCTL_PORTS_DIR=str(registry), COLUMNS="120")


@contextmanager
def simboard(*args: str, registry: Path) -> Iterator[SimBoardProcess]:
    board = SimBoardProcess(list(args), ports_env(registry))
    try:
        yield board
    finally:
        board.stop()


ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "firmware"
NEUTRAL = 1500  # the virtual board's neutral servo pulse, us


@contextlib.contextmanager
def firmware_build_held() -> Iterator[None]:
    """firmware/build to this test alone while it lasts: the test workers share it, and a make writes its files
    in place (`make emulate` rewrites emu.sym each time: read meanwhile, it was empty)."""
    (FIRMWARE / "build").mkdir(exist_ok=True)
    with open(FIRMWARE / "build" / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield


def make_firmware(target: str, *args: str) -> subprocess.CompletedProcess[str]:
    """make in firmware/, one at a time (`firmware_build_held`)."""
    with firmware_build_held():
        return subprocess.run(["make", "-s", "-C", str(FIRMWARE), target, *args], capture_output=True, text=True,
                              timeout=600)


def build_virtual_board() -> Path:
    r = make_firmware("virtual-board")
    assert r.returncode == 0, r.stdout + r.stderr
    return FIRMWARE / "build" / "virtual_board"


class VirtualBoard:
    """The firmware's own main loop on a pty (firmware/test/virtual_board.cpp), with its servo log."""

    def __init__(self, binary: Path, tmp: Path, *args: str) -> None:
        self.servo_log = tmp / f"servo-{time.monotonic_ns()}.log"
        self.override = tmp / "override"
        self.proc = subprocess.Popen([str(binary), "--servo-log", str(self.servo_log), "--override-file",
                                      str(self.override), *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        self.pty = self.proc.stdout.readline().strip()
        assert self.pty.startswith("/dev/"), self.proc.stderr.read() if self.proc.stderr else ""

    def _lines(self) -> list[list[str]]:
        try:
            text = self.servo_log.read_text()
        except FileNotFoundError:  # the board has not opened it yet
            return []
        return [line.split() for line in text.splitlines() if line.count(" ") == 2]

    def pulses(self) -> list[tuple[float, int, int]]:
        """(board process time s, fin, pulse us) for every servo write so far."""
        return [(int(t) * 1e-6, int(fin), int(us)) for t, fin, us in self._lines() if fin.isdigit()]

    def commands(self) -> list[float]:
        """When (board process time s) the count of valid commands last changed, for each change."""
        return [int(t) * 1e-6 for t, tag, _ in self._lines() if tag == "C"]

    def sent_gaps(self) -> int:
        """How many samples are missing from the seq numbers of the IMU frames the board sent: the periods its
        loop missed while its process was descheduled, which the IMU overwrote."""
        counts = [int(n) for _, tag, n in self._lines() if tag == "G"]
        return counts[-1] if counts else 0

    def missed_ticks_between(self, start_s: float, end_s: float) -> int:
        """SysTick interrupts the board's process missed (descheduled) between two of its times: each one
        puts a failsafe's count of ticks a millisecond later."""
        marks = [(int(t) * 1e-6, int(n)) for t, tag, n in self._lines() if tag == "M"]
        before = max((n for t, n in marks if t <= start_s), default=0)
        until = max((n for t, n in marks if t <= end_s), default=0)
        return until - before

    def last_command_s(self) -> float:
        return self.commands()[-1]

    def clock_s(self) -> float:
        lines = self._lines()
        return int(lines[-1][0]) * 1e-6 if lines else 0.0

    def wait_for(self, done: Callable[[], bool], what: str, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            assert time.monotonic() < deadline, f"the virtual board never showed {what}"
            time.sleep(0.02)

    def wait_for_neutral_after_last_command(self, timeout_s: float = 20.0) -> None:
        """Until both fins got a neutral pulse after the last valid command (the failsafe fired)."""
        def neutral() -> bool:
            cmds = self.commands()
            if not cmds:
                return False
            fins = {fin for t, fin, us in self.pulses() if t > cmds[-1] and us == NEUTRAL}
            return fins == {0, 1}
        self.wait_for(neutral, "neutral fins after the last command", timeout_s)

    def control(self, line: str, timeout_s: float = 10.0) -> None:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        assert ready, f"the virtual board did not answer {line!r}"
        answer = self.proc.stdout.readline().strip()
        assert answer == f"ok {line}", answer

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@contextmanager
def virtual_board(binary: Path, tmp: Path, *args: str) -> Iterator[VirtualBoard]:
    vb = VirtualBoard(binary, tmp, *args)
    try:
        yield vb
    finally:
        vb.stop()


_FORKER = """
import os, signal, sys
from hpsctl.commands.simboard import serve_pty
from hpsctl.runtime.config_file import load_config
cfg = load_config()
signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # children are reaped as they die
for line in sys.stdin:
    if os.fork() == 0:
        try:
            print(os.getpid(), flush=True)
            serve_pty(cfg, "prop-torque", 0, "SIM0001", device_link=line.strip())
        finally:
            os._exit(0)
"""


class ForkedBoard:
    """One `hpsctl simboard --serial-pty` board in its own process, forked from a BoardForker."""

    def __init__(self, pid: int, pty: str) -> None:
        self.pid, self.pty = pid, pty

    def kill(self) -> None:
        """SIGKILL, as a pulled cable or a crashed board; returns once the process is gone."""
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.pid, signal.SIGKILL)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                os.kill(self.pid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.002)
        raise AssertionError(f"simulated board {self.pid} did not die")


class BoardForker:
    """Simulated serial boards, each its own process on its own pty, forked from one process that imported
    hpsctl once: a new board in milliseconds rather than the 0.7-2 s a fresh interpreter takes, for tests
    that start dozens."""

    def __init__(self, env: dict[str, str]) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", _FORKER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, env=env)

    def spawn(self, name: Path) -> ForkedBoard:
        """A new board, its pty also named `name` (a symlink, as --device-link makes)."""
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(f"{name}\n")
        self.proc.stdin.flush()
        ready, _, _ = select.select([self.proc.stdout], [], [], 30)
        assert ready, "the board forker did not answer"
        pid = int(self.proc.stdout.readline())
        pty = self.proc.stdout.readline().strip()
        assert pty, self.proc.stderr.read() if self.proc.stderr else ""
        return ForkedBoard(pid, pty)

    def stop(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=10)


STATUS = "^t="  # for LiveRun.wait_for_line: a status line (once a second), which starts with "t="


class LiveRun:
    """`hpsctl run --json --no-dashboard` in a subprocess, watched while it runs: its stderr lines as they come (a
    thread of this test reads them; without a terminal it prints a status line a second) and its CSV log as it
    grows (on disk within 0.1 s of each row). A test ends it with Ctrl-C (`interrupt`) once it has seen what it
    checks, as a user would: the run CLOSEs the session, the board acknowledges neutral fins, and the summary says
    `interrupted`. A --duration it is given is only a bound, so that a broken build fails rather than hangs."""

    def __init__(self, args: list[str], *, cwd: Path, env: dict[str, str] | None = None,
                 log: Path | None = None) -> None:
        self.log = log
        logged = ["--log", str(log)] if log is not None else []
        self.proc = subprocess.Popen([sys.executable, "-m", "hpsctl", "run", *args, "--json", "--no-dashboard",
                                      *logged], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd,
                                     env=dict(env or dict(os.environ, COLUMNS="120"), PYTHONFAULTHANDLER="1"))
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._rows: list[dict[str, str]] = []
        self._header: list[str] | None = None
        self._partial = ""
        self._log_file: IO[str] | None = None

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line)

    def text(self) -> str:
        return "".join(self.lines)

    def wait_for(self, done: Callable[[], bool], what: str, timeout_s: float = 30.0) -> None:
        """Until `done()`; fails if hpsctl ends first or after `timeout_s`."""
        try:
            wait_until(lambda: done() or self.proc.poll() is not None, timeout_s=timeout_s, what=what)
        except AssertionError as e:
            raise AssertionError(f"{str(e).splitlines()[0]}: {self.text()}") from None
        if not done():
            self._reader.join(timeout=10)  # what it said on its way out
            assert done(), f"hpsctl ended before {what}: {self.text()}"

    def line_with(self, *words: str, after: int = 0) -> int | None:
        """The index of the first stderr line from `after` on that holds one of `words` (one that starts with ^:
        at the line's start, as `STATUS`)."""
        def holds(line: str) -> bool:
            return any(line.startswith(w[1:]) if w.startswith("^") else w in line for w in words)
        return next((k for k in range(after, len(self.lines)) if holds(self.lines[k])), None)

    def wait_for_line(self, *words: str, after: int = 0, timeout_s: float = 30.0) -> int:
        """The index of the first stderr line from `after` on that holds one of `words`, once it has come."""
        self.wait_for(lambda: self.line_with(*words, after=after) is not None, f"a line with one of {words}",
                      timeout_s)
        found = self.line_with(*words, after=after)
        assert found is not None
        return found

    def rows(self) -> list[dict[str, str]]:
        """The log's rows on disk so far, by column (read on from where the last call stopped)."""
        assert self.log is not None
        if self._log_file is None:
            if not self.log.exists():
                return self._rows
            self._log_file = open(self.log, encoding="utf-8", newline="")  # noqa: SIM115 (closed in finish)
        *whole, self._partial = (self._partial + self._log_file.read()).split("\n")
        for record in csv.reader(line.rstrip("\r") for line in whole):
            if self._header is None:
                if record[:2] == ["host_time_s", "kind"]:  # after the format tag and the meta line
                    self._header = record
            elif record:
                self._rows.append(dict(zip(self._header, record, strict=False)))
        return self._rows

    def log_time_s(self) -> float:
        """The host time of the last row on disk (0 before the first)."""
        rows = self.rows()
        return float(rows[-1]["host_time_s"]) if rows else 0.0

    def interrupt(self, timeout_s: float = 60.0) -> tuple[int, dict[str, Any] | None, str]:
        """Ctrl-C, then what `finish` gives."""
        self.proc.send_signal(signal.SIGINT)
        return self.finish(timeout_s)

    def finish(self, timeout_s: float = 60.0) -> tuple[int, dict[str, Any] | None, str]:
        """Once hpsctl has exited: (exit code, its JSON summary or None, all it wrote on stderr)."""
        try:
            code = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"hpsctl did not exit within {timeout_s:g} s: {self._post_mortem()}") from None
        self._reader.join(timeout=10)
        assert self.proc.stdout is not None
        out = self.proc.stdout.read()
        if self._log_file is not None:
            self._log_file.close()
        return code, json.loads(out) if out.strip() else None, self.text()

    def _post_mortem(self) -> str:
        """What a process that would not end was doing: the kernel's view of each of its threads (a stopped one, one
        asleep in the kernel), then every thread's Python stack (PYTHONFAULTHANDLER prints them on SIGABRT)."""
        tasks = Path(f"/proc/{self.proc.pid}/task")
        kernel = [_task_line(task) for task in sorted(tasks.iterdir())] if tasks.is_dir() else []
        with contextlib.suppress(OSError):
            status = Path(f"/proc/{self.proc.pid}/status").read_text()
            kernel += [line for line in status.splitlines() if line.startswith(("State", "Sig", "ShdPnd"))]
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.proc.pid, signal.SIGCONT)
            os.kill(self.proc.pid, signal.SIGABRT)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)
        self._reader.join(timeout=10)
        return "\n".join(["the kernel's view:", *kernel, "what it said:", self.text()])

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)


def _task_line(task: Path) -> str:
    """One thread as the kernel sees it: its id, name, state (R running, S asleep, D in the disk's hands, T stopped)
    and the kernel function it sleeps in."""
    try:
        state = (task / "stat").read_text().rsplit(")", 1)[1].split()[0]
        return f"thread {task.name} {(task / 'comm').read_text().strip()}: {state} in {(task / 'wchan').read_text()}"
    except OSError as e:
        return f"thread {task.name}: {e}"


@contextmanager
def live_run(args: list[str], *, cwd: Path, env: dict[str, str] | None = None,
             log: Path | None = None) -> Iterator[LiveRun]:
    """A LiveRun, killed on the way out if the test failed before it ended."""
    run = LiveRun(args, cwd=cwd, env=env, log=log)
    try:
        yield run
    finally:
        run.kill()
