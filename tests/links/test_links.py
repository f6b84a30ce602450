"""Real links over real pseudo-terminals and loopback sockets, against `hpsctl simboard` processes."""

from __future__ import annotations

import csv
import hashlib
import json
import os
import random
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from hpsctl.commands.wizard import Sampler
from hpsctl.core import protocol as p
from hpsctl.core.errors import HpsctlError
from hpsctl.core.station import Station
from hpsctl.links.serial import SerialLink, _explain
from hpsctl.links.udp import UdpLink
from hpsctl.platform.clock import WallClock
from hpsctl.runtime.config_file import load_config
from tests.conftest import adopt
from tests.simboards import STATUS, SimBoardProcess, live_run, ports_env, simboard


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _run(args: list[str], registry: Path, cwd: Path, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hpsctl", "run", *args], cwd=cwd, env=ports_env(registry),
                          capture_output=True, text=True, timeout=timeout)


def _rows(log: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(log.read_text().splitlines()[2:]))


ENGAGED = {"deadband", "active", "saturated"}
ODR_HZ = 104  # the simulated board's IMU rate


def _engaged_after(rows: list[dict[str, str]], event: str, stretch_s: float = 0.5) -> bool:
    """Whether the log has an event row with `event` in it, then commands in control for `stretch_s` after it."""
    at = next((float(r["host_time_s"]) for r in rows if r["kind"] == "event" and event in r["detail"]), None)
    if at is None:
        return False
    engaged = [float(r["host_time_s"]) for r in rows if r["kind"] == "cmd" and r["state"] in ENGAGED
               and float(r["host_time_s"]) > at]
    return bool(engaged) and engaged[-1] - engaged[0] >= stretch_s


def _held(rows: list[dict[str, str]], after_s: float) -> float:
    late = [abs(float(r["roll_deg"])) for r in rows if r["kind"] == "cmd" and r["roll_deg"]
            and float(r["host_time_s"]) > after_s]
    assert late
    return max(late)


# The fins' mean delta that holds the propeller's torque: 1.83 deg in a --fast run of this scenario (0.09 deg of roll
# left). Neutral fins leave the hull only about 1 deg over, inside the roll bound, so the fins are checked too.
TORQUE_DELTA_DEG = 1.83


def _mean_delta_deg(rows: list[dict[str, str]], after_s: float) -> float:
    late = [0.5 * (float(r["port_deg"]) - float(r["starboard_deg"])) for r in rows if r["kind"] == "cmd"
            and float(r["host_time_s"]) > after_s]
    assert late
    return sum(late) / len(late)


TORQUE_AT_S = 1.5  # board time of the propeller's torque step (sim.prop_torque_at_s); the host controls from ~0.6 s
SETTLE_S = 1.5  # after the torque reaches the host, control has taken it up by then (in 1.25 s, --fast)
HOLD_S = 1.5  # and holds it this long, checked
LOSSY_IMU = 250  # IMU datagrams (3 s of them) over the lossy path: any first 150 or more of its pattern lose 18-22 %


def _torque_held_from(rows: list[dict[str, str]]) -> float | None:
    """The host time from which the roll is held after the torque step (SETTLE_S after the first sample of board
    time TORQUE_AT_S reached the host), once the log has HOLD_S of commands after it; None until then."""
    at = next((float(r["host_time_s"]) for r in rows if r["kind"] == "imu"
               and int(r["board_time_us"]) >= TORQUE_AT_S * 1e6), None)
    if at is None or float(rows[-1]["host_time_s"]) < at + SETTLE_S + HOLD_S:
        return None
    return at + SETTLE_S


def _closed_loop(link: list[str], tmp_path: Path, log: Path) -> tuple[dict[str, Any], float]:
    """A run over `link` until the torque step has been taken up and held, stopped then (Ctrl-C): its summary, and
    the largest |roll| while held, the fins carrying the torque meanwhile."""
    with live_run([*link, "--duration", "60"], cwd=tmp_path, env=ports_env(tmp_path), log=log) as run:
        run.wait_for(lambda: _torque_held_from(run.rows()) is not None, "the torque step taken up and held")
        code, s, err = run.interrupt()
    assert code == 0 and s is not None, err
    assert s["interrupted"] and s["samples"] > 0.9 * ODR_HZ * s["duration_s"], s
    held_from = _torque_held_from(_rows(log))
    assert held_from is not None
    delta = _mean_delta_deg(_rows(log), held_from)
    assert 0.5 * TORQUE_DELTA_DEG < abs(delta) < 2.0 * TORQUE_DELTA_DEG, delta
    return s, _held(_rows(log), held_from)


def test_closed_loop_over_a_pty(tmp_path: Path) -> None:
    log = tmp_path / "serial.csv"
    with simboard("--serial-pty", "--set", f"sim.prop_torque_at_s={TORQUE_AT_S}", registry=tmp_path) as board:
        s, held = _closed_loop(["--link", "serial", "--port", board.pty], tmp_path, log)
    assert s["lost_samples"] == 0 and s["crc_errors"] == 0
    assert s["rtt_p50_ms"] is not None and s["rtt_p50_ms"] >= 0
    assert held < 2.0  # control takes up the torque and holds it
    assert any(r["kind"] == "status" for r in _rows(log))


def test_closed_loop_over_udp(tmp_path: Path) -> None:
    log = tmp_path / "udp.csv"
    with simboard("--udp-port", "0", "--set", f"sim.prop_torque_at_s={TORQUE_AT_S}", registry=tmp_path) as board:
        s, held = _closed_loop(["--link", "udp", "--host", "127.0.0.1", "--udp-port", str(board.udp_port)],
                               tmp_path, log)
    assert s["lost_samples"] == 0
    assert held < 2.0


def test_serial_finds_the_board_by_usb_id_and_reconnects_under_a_new_name(tmp_path: Path) -> None:
    log = tmp_path / "run.csv"
    # The board's two names, as udev gives them: the kernel's pty numbers are reused by whoever asks first.
    first = SimBoardProcess(["--serial-pty", "--device-link", str(tmp_path / "ttyACM0")], ports_env(tmp_path))
    second = None
    try:
        with live_run(["--link", "serial", "--duration", "60"], cwd=tmp_path, env=ports_env(tmp_path),
                      log=log) as run:
            run.wait_for_line(STATUS)  # hpsctl's first status line: it has the board
            first.kill()
            killed_at = time.monotonic()
            second = SimBoardProcess(["--serial-pty", "--device-link", str(tmp_path / "ttyACM1")],
                                     ports_env(tmp_path))
            assert second.pty != first.pty
            # Stopped (Ctrl-C) once it has reconnected and has controlled the new board for half a second: what
            # is asserted below has all happened by then.
            run.wait_for(lambda: _engaged_after(run.rows(), "reconnected"), "control of the board again")
            code, s, err = run.interrupt()
    finally:
        first.kill()
        if second:
            second.stop()
    assert code == 0 and s is not None, err
    assert "found by USB id 2341:8057" in err
    assert s["interrupted"] and s["reconnects"] == 1 and len(s["outages_s"]) == 1
    outage = s["outages_s"][0]
    back_after = second.ready_at - killed_at
    assert back_after - 0.2 < outage < back_after + 1.0  # reconnected within 1 s of its return
    rows = _rows(log)
    events = [r["detail"] for r in rows if r["kind"] == "event"]
    assert any("link lost" in e for e in events) and any(second.pty in e and "reconnected" in e for e in events)
    lost_t = next(float(r["host_time_s"]) for r in rows if r["kind"] == "event" and "link lost" in r["detail"])
    back_t = next(float(r["host_time_s"]) for r in rows if r["kind"] == "event" and "reconnected" in r["detail"])
    gap = [r["state"] for r in rows if r["kind"] == "cmd" and lost_t + 0.1 < float(r["host_time_s"]) < back_t]
    assert gap and set(gap) <= {"stale", "waiting"}  # no control while the board is away


def test_several_boards_mean_choose_one_and_none_means_say_so(tmp_path: Path) -> None:
    r = _run(["--link", "serial", "--no-log"], tmp_path, tmp_path)
    assert r.returncode == 1 and "no Nano 33 IoT found" in r.stderr and len(r.stderr.splitlines()) == 1
    with simboard("--serial-pty", "--serial-number", "A1", registry=tmp_path) as a, \
            simboard("--serial-pty", "--serial-number", "B2", registry=tmp_path) as b:
        r = _run(["--link", "serial", "--no-log"], tmp_path, tmp_path)
        listing = subprocess.run([sys.executable, "-m", "hpsctl", "ports"], env=ports_env(tmp_path),
                                 capture_output=True, text=True, timeout=30).stdout
    assert r.returncode == 1 and "several boards found" in r.stderr and "--port" in r.stderr
    assert a.pty in r.stderr and b.pty in r.stderr and len(r.stderr.splitlines()) == 1
    assert "2341:8057" in listing and "Nano 33 IoT" in listing


def test_missing_port_and_permission_denied_are_one_line(tmp_path: Path) -> None:
    r = _run(["--link", "serial", "--port", "/dev/does-not-exist", "--no-log"], tmp_path, tmp_path)
    assert r.returncode == 1 and "does not exist" in r.stderr and len(r.stderr.splitlines()) == 1
    denied = PermissionError(13, "Permission denied")
    assert "dialout" in str(_explain("/dev/ttyACM0", denied))


def _crafted_stream(rng: random.Random) -> tuple[bytes, set[int], int]:
    """200 one-sample IMU frames with damage between and inside some of them."""
    out = bytearray()
    damaged: set[int] = set()
    for k in range(200):
        frame = bytearray(p.encode_imu([p.ImuSample(k & 0xFF, k * 9615, 1, 2, 3, 0, 0, 16384)]))
        kind = k % 10
        if kind == 3:  # garbage between frames, delimited
            out += bytes(rng.randrange(1, 256) for _ in range(rng.randrange(1, 30))) + b"\x00"
        if kind == 5:  # a bit flip inside the frame
            frame[rng.randrange(len(frame))] ^= 1 << rng.randrange(8)
            damaged.add(k)
        enc = p.cobs_frame(bytes(frame))
        if kind == 7:  # truncated frame
            enc = enc[: rng.randrange(2, len(enc) - 2)] + b"\x00"
            damaged.add(k)
        out += enc
    return bytes(out), damaged, 200


def test_damaged_stream_loses_only_the_damaged_frames(tmp_path: Path) -> None:
    import pty

    master, slave = pty.openpty()
    path = os.ttyname(slave)
    link = SerialLink(path)
    link.open()
    try:
        data, damaged, total = _crafted_stream(random.Random(4))
        for i in range(0, len(data), 61):  # arbitrary chunking across frame borders
            os.write(master, data[i:i + 61])
        station = Station(load_config())
        adopt(station)
        got: list[int] = []
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and len(got) < total - len(damaged):
            for _, raw in link.poll():
                r = station.receive(raw, 0.0)
                got += [e.sample.seq for e in r.estimates]
            time.sleep(0.01)
        time.sleep(0.2)
        for _, raw in link.poll():
            got += [e.sample.seq for e in station.receive(raw, 0.0).estimates]
    finally:
        link.close()
        os.close(master)
        os.close(slave)
    assert got == [k for k in range(total) if k not in damaged]
    h = station.health
    assert h.lost_samples == len(damaged)
    screened = link.screen.dropped  # bad frames stop on the reader thread now: the loop copies these into health
    assert h.crc_errors + h.malformed + screened["crc"] + screened["malformed"] + link.resyncs >= len(damaged)


class LossyProxy:
    """A UDP path that drops, duplicates and reorders datagrams, both ways, and counts the truth."""

    def __init__(self, board_port: int, drop: float, dup: float, reorder: float, seed: int = 1) -> None:
        self.board = ("127.0.0.1", board_port)
        self.sock_host = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock_host.bind(("127.0.0.1", 0))
        self.sock_board = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock_board.bind(("127.0.0.1", 0))
        self.port = self.sock_host.getsockname()[1]
        self.host_addr: Any = None
        self.rng = random.Random(seed)
        # The board's IMU datagrams are dropped by a sequence of their own, one draw each: the same seeded pattern
        # in every run, however the two directions' threads interleave, so the true loss over a stretch of a given
        # length is the same each time (it is checked to be near `drop`).
        self.imu_rng = random.Random(seed)
        self.drop, self.dup, self.reorder = drop, dup, reorder
        self.samples_sent = self.samples_dropped = 0
        self.imu: list[tuple[int, int, bool]] = []  # (board time of the first sample, samples, dropped)
        self.captured: list[bytes] = []
        self.inject: list[bytes] = []
        self._stop = threading.Event()
        self._held: bytes | None = None
        self.threads = [threading.Thread(target=self._up, daemon=True),
                        threading.Thread(target=self._down, daemon=True)]
        for t in self.threads:
            t.start()

    def _up(self) -> None:
        self.sock_host.settimeout(0.05)
        while not self._stop.is_set():
            while self.inject:
                self.sock_board.sendto(self.inject.pop(0), self.board)
            try:
                data, addr = self.sock_host.recvfrom(2048)
            except TimeoutError:
                continue
            self.host_addr = addr
            if data[0] == p.FrameType.COMMAND:
                self.captured.append(data)
            if self.rng.random() >= self.drop:
                self.sock_board.sendto(data, self.board)

    def _down(self) -> None:
        self.sock_board.settimeout(0.05)
        while not self._stop.is_set():
            try:
                data, _ = self.sock_board.recvfrom(2048)
            except TimeoutError:
                continue
            n = (len(data) - 20) // 14 + 1 if data[0] == p.FrameType.IMU else 0
            if self.host_addr is None:
                continue
            self.samples_sent += n
            dropped = (self.imu_rng if n else self.rng).random() < self.drop
            if n:
                self.imu.append((int.from_bytes(data[2:6], "little"), n, dropped))
            if dropped:
                self.samples_dropped += n
                continue
            if self._held is None and n and self.rng.random() < self.reorder:
                self._held = data  # send it after the next one
                continue
            self.sock_host.sendto(data, self.host_addr)
            if n and self.rng.random() < self.dup:
                self.sock_host.sendto(data, self.host_addr)
            if self._held is not None:
                self.sock_host.sendto(self._held, self.host_addr)
                self._held = None

    def close(self) -> None:
        self._stop.set()
        for t in self.threads:
            t.join(timeout=2)
        self.sock_host.close()
        self.sock_board.close()


def test_lossy_udp_path_keeps_the_loop_stable_and_reports_true_loss(tmp_path: Path) -> None:
    log = tmp_path / "lossy.csv"
    with simboard("--udp-port", "0", "--set", f"sim.prop_torque_at_s={TORQUE_AT_S}", registry=tmp_path) as board:
        proxy = LossyProxy(board.udp_port, drop=0.2, dup=0.05, reorder=0.05)
        try:
            with live_run(["--link", "udp", "--host", "127.0.0.1", "--udp-port", str(proxy.port), "--duration", "60"],
                          cwd=tmp_path, env=ports_env(tmp_path), log=log) as run:
                # stopped (Ctrl-C) once the torque has been taken up and held, and the proxy has passed LOSSY_IMU
                # of the board's IMU datagrams on (or dropped them)
                run.wait_for(lambda: _torque_held_from(run.rows()) is not None and len(proxy.imu) >= LOSSY_IMU,
                             "the torque step held through the lossy path")
                code, s, err = run.interrupt()
        finally:
            proxy.close()
    assert code == 0 and s is not None, err
    # the truth over exactly the stretch hpsctl saw, first to last sample it received
    rows = _rows(log)
    seen = [int(x["board_time_us"]) for x in rows if x["kind"] == "imu"]
    window = [(n, dropped) for t, n, dropped in proxy.imu if min(seen) <= t <= max(seen)]
    true_loss = 100.0 * sum(n for n, d in window if d) / sum(n for n, _ in window)
    print(f"imu datagrams {len(proxy.imu)}, in the window {len(window)}; true loss {true_loss:.2f} %, "
          f"hpsctl's {s['loss_pct']:.2f} %")
    assert 15 < true_loss < 25
    assert abs(s["loss_pct"] - true_loss) <= 1.0, (s["loss_pct"], true_loss)
    assert s["duplicates"] > 0 and s["reordered"] > 0
    held_from = _torque_held_from(rows)
    assert held_from is not None and _held(rows, held_from) < 2.5  # still controlled through 20 % loss


def _statuses(rows: list[dict[str, str]]) -> list[tuple[float, p.Status]]:
    """(host time, STATUS) of each STATUS row."""
    frames = [(float(x["host_time_s"]), p.decode(bytes.fromhex(x["detail"]))) for x in rows if x["kind"] == "status"]
    return [(t, st) for t, st in frames if isinstance(st, p.Status)]


def _refused_then(rows: list[dict[str, str]], refused: int, stretch_s: float) -> bool:
    """Whether a STATUS has counted `refused` commands rejected, and STATUS went on for `stretch_s` after it."""
    statuses = _statuses(rows)
    at = next((t for t, st in statuses if st.commands_rejected >= refused), None)
    return at is not None and statuses[-1][0] >= at + stretch_s


def test_forged_and_replayed_commands_are_refused_with_a_key(tmp_path: Path) -> None:
    key = "00112233445566778899aabbccddeeff"
    cfg = tmp_path / "keyed.toml"
    cfg.write_text(f'[link]\nkey_hex = "{key}"\n')
    log = tmp_path / "keyed.csv"
    with simboard("--udp-port", "0", "--config", str(cfg), registry=tmp_path) as board:
        port = board.udp_port
        proxy = LossyProxy(port, drop=0.0, dup=0.0, reorder=0.0)

        def attack() -> None:
            deadline = time.monotonic() + 30.0
            # once the session runs: five of its signed commands, each already applied once
            while len(commands := [f for f in proxy.captured if f[0] == p.FrameType.COMMAND]) < 50:
                if time.monotonic() > deadline:
                    return  # the run's own assertions say what went wrong
                time.sleep(0.01)
            replays = commands[-5:]
            forged = []
            for k, good in enumerate(replays):
                f = bytearray(good)
                f[6:8] = (4000).to_bytes(2, "little", signed=True)  # port fin to 40 deg
                forged.append(p.seal(bytes(f[:-2])))  # CRC fixed up; the tag cannot be
                forged.append(p.encode_command(10**9 + k, 4000, -4000))  # no tag at all
                forged.append(p.encode_command(10**9 + 100 + k, 4000, -4000, key=bytes(16), nonce=0))
            proxy.inject.extend(replays + forged)
        attacker = threading.Thread(target=attack)
        attacker.start()
        try:
            with live_run(["--link", "udp", "--host", "127.0.0.1", "--udp-port", str(proxy.port), "--duration", "60",
                           "--config", str(cfg)], cwd=tmp_path, env=ports_env(tmp_path), log=log) as run:
                # stopped (Ctrl-C) once the board's STATUS has counted the 20 refused and a second of the session
                # has followed (five more STATUS, each checked below)
                run.wait_for(lambda: _refused_then(run.rows(), 20, 1.0), "the board refusing the attack")
                code, summary, err = run.interrupt()
        finally:
            attacker.join()
            proxy.close()
    assert code == 0 and summary is not None, err
    assert summary["samples"] > 0.8 * ODR_HZ * summary["duration_s"]  # the keyed session itself works
    frames = [p.decode(bytes.fromhex(x["detail"])) for x in _rows(log) if x["kind"] == "status"]
    statuses = [st for st in frames if isinstance(st, p.Status)]
    assert statuses and len(statuses) == len(frames)
    assert max(st.commands_rejected for st in statuses) >= 20  # 5 replays + 15 forgeries
    assert all(st.port_cdeg != 4000 for st in statuses)
    assert statuses[-1].flags & p.StatusFlag.COMMANDED
    # Logs get shared: the key stays out of them, and replay does not need it.
    assert key not in log.read_text()
    meta = json.loads(log.read_text().splitlines()[1][len("# meta: "):])
    assert meta["link_key_sha256"] == hashlib.sha256(bytes.fromhex(key)).hexdigest()[:8]
    replayed = subprocess.run([sys.executable, "-m", "hpsctl", "replay", str(log), "--json"], capture_output=True,
                              text=True, timeout=60)
    assert replayed.returncode == 0, replayed.stderr
    assert json.loads(replayed.stdout)["max_command_diff_deg"] == 0


def test_a_keyed_board_without_the_key_is_one_line(tmp_path: Path) -> None:
    cfg = tmp_path / "keyed.toml"
    cfg.write_text('[link]\nkey_hex = "00112233445566778899aabbccddeeff"\n')
    with simboard("--udp-port", "0", "--config", str(cfg), registry=tmp_path) as board, \
            live_run(["--link", "udp", "--host", "127.0.0.1", "--udp-port", str(board.udp_port), "--duration", "30",
                      "--no-log"], cwd=tmp_path, env=ports_env(tmp_path)) as run:
        # Its HELLO refused (the status line says why, from the first second on), the run is stopped as a user
        # would: the one line it ends with is what is checked.
        run.wait_for_line("HELLOs refused")
        code, _, text = run.interrupt()
    assert code == 1
    last = text.strip().splitlines()[-1]
    assert "requires a link key" in last and "key_hex" in last and "Traceback" not in text


def test_the_calibration_sampler_opens_a_keyed_session(tmp_path: Path) -> None:
    key = "00112233445566778899aabbccddeeff"
    cfg = tmp_path / "keyed.toml"
    cfg.write_text(f'[link]\nkey_hex = "{key}"\n')
    with simboard("--udp-port", "0", "--config", str(cfg), registry=tmp_path) as board:
        port = board.udp_port
        link = UdpLink("127.0.0.1", port)
        clock = WallClock()
        link.bind_clock(clock.now)
        link.open()
        try:
            sampler = Sampler(link, clock, bytes.fromhex(key))
            assert sampler.connect().flags & p.HelloFlag.AUTH_REQUIRED
            gyro, accel = sampler.collect(1.0, lambda _: None)
            with pytest.raises(HpsctlError, match="requires a link key"):
                # connect() gives up at its timeout and says what it saw: the board, which has just answered within
                # milliseconds, answers this OPEN too; 2 s (not the wizard's 5) is ample for that HELLO.
                Sampler(link, clock).connect(timeout_s=2.0)
        finally:
            link.close()
    assert len(gyro) > 50  # a keyed board streams over UDP only after an authenticated OPEN
    assert abs(float((accel.mean(axis=0) ** 2).sum()) ** 0.5 - 9.81) < 0.3  # gravity, scaled


def test_no_board_at_the_address_ends_with_the_reason_and_keeps_the_log(tmp_path: Path) -> None:
    port = _free_udp_port()  # nobody listens here
    log = tmp_path / "nobody.csv"
    r = _run(["--link", "udp", "--host", "127.0.0.1", "--udp-port", str(port), "--duration", "1.5",
              "--no-dashboard", "--log", str(log)], tmp_path, tmp_path)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("hpsctl: error: the board was never heard over 127.0.0.1:") and "HPS_RADIO_WIFI_UDP" in last
    assert any("waiting for the board" in line for line in r.stderr.splitlines())
    # a socket that sends to nobody is no link: never "up", never "connected" (issue 29 item 8)
    status = [line for line in r.stderr.splitlines() if line.startswith("t=")]
    assert status and all("link=connecting" in line for line in status), status
    assert "connected" not in r.stderr, r.stderr
    rows = _rows(log)
    assert rows and all(x["state"] == "waiting" for x in rows if x["kind"] == "cmd")  # the log is whole
    assert not any("connected" in x["detail"] for x in rows if x["kind"] == "event")
    assert f"; logged {len(rows)} rows (" in last and f"kB) of what it sent to {log}:" in last, last


def test_udp_without_host_is_one_line(tmp_path: Path) -> None:
    r = _run(["--link", "udp"], tmp_path, tmp_path)
    assert r.returncode == 1 and "--host" in r.stderr and len(r.stderr.splitlines()) == 1


@pytest.mark.parametrize("bad", ["nohost", "127.0.0.1:", "127.0.0.1:99999"])
def test_simboard_bad_address_is_one_line(bad: str) -> None:
    r = subprocess.run([sys.executable, "-m", "hpsctl", "simboard", "--udp", bad], capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 1 and "HOST:PORT" in r.stderr and len(r.stderr.splitlines()) == 1
