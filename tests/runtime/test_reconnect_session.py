"""A board that boots again with the nonce it had is still a new board session when the answer to the host's
first OPEN is lost (test_link_faults' random kills, 2026-12-24/25: the run stayed in board session 1), and a new
`hpsctl simboard` process is the board powered on again, with the next boot's nonce."""

from __future__ import annotations

import os
import select
import threading
import time
from pathlib import Path

import pytest

from hpsctl.commands.simboard import Flash
from hpsctl.core import protocol as p
from hpsctl.core.errors import HpsctlError
from hpsctl.core.metrics import RunMetrics
from hpsctl.core.session import HelloVerdict, HostSession
from hpsctl.core.station import Station
from hpsctl.links.base import LinkEvent, LinkState
from hpsctl.links.sim import SimLink
from hpsctl.platform.clock import SimClock
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.loop import ControlLoop
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario
from tests.conftest import ListLog
from tests.simboards import BoardForker, SimBoardProcess, ports_env
from tests.vectors.generate import hello as base_hello

OPENED = int(p.HelloFlag.OVERRIDE_INPUT | p.HelloFlag.OPENED)


class _Replugged(SimLink):
    """The cable pulled at `at_s` and plugged in again `outage_s` later, the board booted again meanwhile: nothing
    crosses while it is out, and the first answer to an OPEN after it is lost. (On USB the host's stream decoder
    still held the head of a frame the killed board never finished, its tail gone with the pty's hangup, and
    spoiled the new stream's first frame; that frame was the answer about one time in three.)"""

    def __init__(self, board: SimBoard, clock: SimClock, *, at_s: float, outage_s: float) -> None:
        super().__init__(board, clock)
        self.at_s, self.back_s = at_s, at_s + outage_s
        self.answers_lost = 0
        self._told = 0  # link events given: lost, then up

    def _out(self) -> bool:
        return self.at_s <= self.clock.now() < self.back_s

    @property
    def state(self) -> LinkState:
        return LinkState.LOST if self._out() else LinkState.UP

    def send(self, frame: bytes) -> None:
        if not self._out():
            super().send(frame)

    def poll(self) -> list[tuple[float, bytes]]:
        kept = []
        for t, raw in super().poll():
            if self.at_s <= t < self.back_s:
                continue
            if t >= self.back_s and not self.answers_lost and self._answer(raw):
                self.answers_lost += 1
                continue
            kept.append((t, raw))
        return kept

    @staticmethod
    def _answer(raw: bytes) -> bool:
        """A HELLO answering an OPEN (after a boot, an unasked one carries no challenge)."""
        frame = p.decode(raw)
        return isinstance(frame, p.Hello) and frame.challenge != 0

    def take_events(self) -> list[LinkEvent]:
        now = self.clock.now()
        if self._told == 0 and now >= self.at_s:
            self._told = 1
            return [LinkEvent("lost", "link lost: the cable")]
        if self._told == 1 and now >= self.back_s:
            self._told = 2
            return [LinkEvent("up", "reconnected", self.back_s - self.at_s)]
        return []


def _run_replugged(*, same_nonce: bool, seconds: float = 10.0) -> tuple[ControlLoop, _Replugged, ListLog]:
    cfg = load_config()
    board = SimBoard(cfg, make_scenario("prop-torque", cfg), 0)
    clock = SimClock()
    link = _Replugged(board, clock, at_s=5.0, outage_s=0.2)
    link.open()

    def replug(t: float) -> None:
        if t >= link.at_s and board.boots == 1:
            board.reboot(same_nonce=same_nonce, cause=p.ResetCause.POWER_ON)

    clock.on_advance(replug)
    log = ListLog()
    loop = ControlLoop(station=Station(cfg, entropy=b"replugged"), link=link, clock=clock,
                       metrics=RunMetrics(0.01, 2, 45), log=log, truth=link)
    loop.run(seconds, threading.Event())
    return loop, link, log


@pytest.mark.parametrize("same_nonce", [True, False], ids=["same-nonce", "new-nonce"])
def test_a_replugged_board_whose_first_answer_is_lost_is_a_new_board_session_at_the_next(same_nonce: bool) -> None:
    """The probe's plain OPEN opened the new boot's session and its tick's COMMAND was applied, so the answer to
    the OPEN sent again 0.5 s later carries a last_counter above what the old boot had acknowledged: only its
    board time, from the new boot's start, says the board rebooted."""
    loop, link, log = _run_replugged(same_nonce=same_nonce)
    assert loop.error is None and link.answers_lost == 1 and link.board.boots == 2
    session = loop.station.session
    new = [r.host_time_s for r in log.rows if r.kind == "hello" and str(r.state).startswith("new board")]
    assert session.sessions == 2 and len(new) == 2, [(r.host_time_s, r.state) for r in log.rows if r.kind == "hello"]
    assert new[1] - link.back_s <= 0.6  # the OPEN sent again after the lost answer's, answered
    assert loop.close_result is not None and loop.close_result.acknowledged


def _adopted(session: HostSession, t_s: float, **fields: int) -> HelloVerdict | None:
    """The host's plain OPEN at `t_s` and the board's answer with `fields`, 1 ms later."""
    raw = session.open_frame(t_s)
    assert raw is not None
    answer = base_hello(challenge=session.challenge, flags=OPENED, **fields)
    return session.admit(p.encode_hello(answer), t_s + 0.001).verdict


def test_an_answer_whose_board_time_went_back_is_a_reboot_and_one_that_ran_on_is_not() -> None:
    """Adopted at host time 0 with board time 1 s; probed at 10 s. A board that did not reboot is at 11 s or
    later (10 s of host time at no less than 1/1.05 of its rate: 10.52 s at the least); more than 1 s short of
    that, its clock started again."""
    for board_s, verdict in ((10.6, HelloVerdict.OPEN), (9.6, HelloVerdict.OPEN), (9.4, HelloVerdict.NEW_BOARD_OPEN),
                             (0.2, HelloVerdict.NEW_BOARD_OPEN)):
        session = HostSession(key=None, entropy=b"clock")
        assert _adopted(session, 0.0, t_us=1_000_000, last_counter=10) == HelloVerdict.NEW_BOARD_OPEN
        session.acked_counter = 500
        session.data_stale(10.0)
        got = _adopted(session, 10.0, t_us=round(board_s * 1e6), last_counter=600)
        assert got == verdict, (board_s, got)
    # a wrap of board time since is counted by the HELLO's epoch
    session = HostSession(key=None, entropy=b"clock")
    assert _adopted(session, 0.0, t_us=0xFFFF0000, last_counter=10) == HelloVerdict.NEW_BOARD_OPEN
    session.data_stale(10.0)
    assert _adopted(session, 10.0, t_us=10_000_000, epoch=1, last_counter=600) == HelloVerdict.OPEN


def test_the_simulated_board_answers_an_open_from_the_state_it_found_as_the_firmware_does() -> None:
    """An OPEN and the tick's COMMAND read in one pass: the HELLO is the OPEN's answer, made before the COMMAND is
    read (firmware/hps_link/hps_board.cpp, handle_host_frames), so its last_counter is the new boot's 0."""
    cfg = load_config()
    board = SimBoard(cfg, make_scenario("prop-torque", cfg), 0)
    sent: list[bytes] = []
    board.attach(lambda frame, peer: sent.append(frame))
    board.advance_to(0.5)
    sent.clear()
    board.deliver(p.encode_open(0x1234))
    board.deliver(p.encode_command(700, 100, -100))
    board.advance_to(0.5)
    hellos = [h for h in map(p.decode, sent) if isinstance(h, p.Hello)]
    assert len(hellos) == 1 and hellos[0].challenge == 0x1234 and hellos[0].flags & p.HelloFlag.OPENED
    assert hellos[0].last_counter == 0 and board.core.last_counter == 700


def _boot_hello(pty: str) -> p.Hello:
    """The HELLO the board sends once a second on USB."""
    fd = os.open(pty, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    rx = p.Packetizer()
    deadline = time.monotonic() + 30
    try:
        while time.monotonic() < deadline:
            select.select([fd], [], [], 0.5)
            try:
                data = os.read(fd, 4096)
            except BlockingIOError:
                continue
            for raw in rx.feed(data):
                if raw[0] == p.FrameType.HELLO:
                    hello = p.decode(raw)
                    assert isinstance(hello, p.Hello)
                    return hello
    finally:
        os.close(fd)
    raise AssertionError(f"no HELLO from {pty}")


def test_each_simboard_process_is_the_board_powered_on_again(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Its boot counter kept as the firmware keeps it in flash: the next process draws the next boot's nonce,
    where every process drew the first boot's, and one rebooted by its control line counts on from there."""
    env = ports_env(tmp_path)
    forker = BoardForker(env)
    try:
        first = forker.spawn(tmp_path / "board-0")
        hellos = [_boot_hello(first.pty)]
        first.kill()
        controlled = SimBoardProcess(["--serial-pty", "--control-stdin"], env)  # boot 2
        try:
            controlled.control("reboot")  # boot 3
        finally:
            controlled.stop()
        last = forker.spawn(tmp_path / "board-1")  # boot 4
        hellos.append(_boot_hello(last.pty))
        last.kill()
    finally:
        forker.stop()
    assert hellos[0].board_uid == hellos[1].board_uid and all(h.reset_cause == p.ResetCause.POWER_ON for h in hellos)
    salt = hellos[0].session_nonce - 1 & 0xFFFF  # the crypto chip's bits above the low 16 of count + salt
    assert hellos[1].session_nonce & 0xFFFF == salt + 4 & 0xFFFF, [hex(h.session_nonce) for h in hellos]
    monkeypatch.setenv("HPSCTL_PORTS_DIR", str(tmp_path))
    assert Flash(0).path.read_text() == "4\n"


def test_a_boot_count_that_cannot_be_kept_is_one_line_naming_the_folder(tmp_path: Path,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "a-file").write_text("")
    monkeypatch.setenv("HPSCTL_PORTS_DIR", str(tmp_path / "a-file" / "ports"))
    with pytest.raises(HpsctlError, match=r"boot count in .*a-file/ports/simboard-0\.boots .*set HPSCTL_PORTS_DIR"):
        Flash(0).power_on()
