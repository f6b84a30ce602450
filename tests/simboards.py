"""Start `hpsctl simboard` processes for tests, and clean them up."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


class SimBoardProcess:
    def __init__(self, args: list[str], env: dict[str, str]) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "hpsctl", "simboard", *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        assert self.proc.stdout is not None
        self.first_line = self.proc.stdout.readline().strip()
        self.ready_at = time.monotonic()
        if not self.first_line:
            err = self.proc.stderr.read() if self.proc.stderr else ""
            raise RuntimeError(f"simboard did not start: {err}")

    @property
    def pty(self) -> str:
        return self.first_line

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
