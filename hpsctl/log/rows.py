"""Log rows, typed: the row a run writes (its fields are the CSV's columns) and the rows a reader gives back.

`LogRow` is what the loop and replay hand to the CSV writer: one field per
column, in the file's order, `None` for an empty cell. Reading a log gives
one row type per kind instead (`ImuRow`, `CmdRow`, `HelloRow`, `StatusRow`,
`EventRow`), holding parsed values: a HELLO's frame and the verdict the live
station logged, an IMU sample as the protocol's `ImuSample`. They are
NamedTuples, the cheapest typed record to build and to send between
processes (a one-hour log is 730 000 rows), and a reader's consumer tells
them apart by type.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

from hpsctl.core import protocol as p
from hpsctl.core.session import HelloVerdict
from hpsctl.core.station import Tick
from hpsctl.core.track import Pose

__all__ = [
    "COLUMNS",
    "CmdRow",
    "EventRow",
    "HelloRow",
    "ImuRow",
    "LogRow",
    "ReadRow",
    "StatusRow",
    "bad_frames_event",
    "bad_frames_in",
    "command_row",
    "event_row",
    "hello_row",
    "read_back",
    "sample_row",
    "status_row",
]

Kind = Literal["imu", "cmd", "hello", "status", "event"]


class LogRow(NamedTuple):
    """One CSV row as written: `COLUMNS` are these fields. Units are in the names; raw values are LSB counts."""

    host_time_s: float
    kind: Kind
    board_time_us: int | None = None
    seq: int | None = None  # the sample's sequence number; on a cmd row, the command's
    ax_raw: int | None = None
    ay_raw: int | None = None
    az_raw: int | None = None
    gx_raw: int | None = None
    gy_raw: int | None = None
    gz_raw: int | None = None
    roll_deg: float | None = None
    roll_rate_dps: float | None = None
    rate_setpoint_dps: float | None = None
    delta_deg: float | None = None
    port_deg: float | None = None
    starboard_deg: float | None = None
    state: str | None = None  # a cmd row's ControlState, a hello row's HelloVerdict
    true_roll_deg: float | None = None  # the simulator's truth
    excite_deg: float | None = None  # run --excite: the excitation in this cmd row's delta_deg
    detail: str | None = None  # a frame's bytes in hex (hello, status), an event's text
    true_x_m: float | None = None  # the simulator's truth on a cmd row: where the board is, from the start
    true_y_m: float | None = None
    true_heading_deg: float | None = None


COLUMNS: tuple[str, ...] = LogRow._fields


def sample_row(t_s: float, sample: p.ImuSample, *, roll_deg: float | None = None, rate_dps: float | None = None,
               true_roll_deg: float | None = None) -> LogRow:
    s = sample
    return LogRow(t_s, "imu", s.t_us, s.seq, s.ax, s.ay, s.az, s.gx, s.gy, s.gz, roll_deg, rate_dps,
                  true_roll_deg=true_roll_deg)


def command_row(t_s: float, tick: Tick, true_roll_deg: float | None, true_pose: Pose | None = None) -> LogRow:
    # A row every tick: the state's _value_ is its plain attribute; CPython 3.11's .value is a Python-level property
    known = tick.roll_deg == tick.roll_deg  # not NaN: no estimate yet is an empty cell
    pose = (None, None, None) if true_pose is None else true_pose
    return LogRow(t_s, "cmd", None, tick.command_seq, None, None, None, None, None, None,
                  tick.roll_deg if known else None, tick.rate_dps if known else None, tick.rate_setpoint_dps,
                  tick.delta_deg, tick.port_deg, tick.starboard_deg, tick.state._value_, true_roll_deg,
                  tick.excite_deg, None, *pose)


def hello_row(t_s: float, raw: bytes, verdict: HelloVerdict) -> LogRow:
    return LogRow(t_s, "hello", state=verdict.value, detail=raw.hex())


def status_row(t_s: float, raw: bytes) -> LogRow:
    return LogRow(t_s, "status", detail=raw.hex())


def event_row(t_s: float, text: str) -> LogRow:
    return LogRow(t_s, "event", detail=text)


def bad_frames_event(kind: str, count: int, last: str, *, screened: bool = False) -> str:
    """The one event row for `count` bad frames of one kind (a FrameError kind, or a screen's drop kind) in one
    second: `bad frame: KIND xCOUNT ...`; `bad_frames_in` reads the count back."""
    where = ", dropped before the loop" if screened else ""
    return f"bad frame: {kind} x{count}{where} (last: {last})"


def bad_frames_in(text: str) -> int:
    """How many bad frames an event row stands for: its count, or 1 (a log from before the rows were counted)."""
    word = text.split(" ", 3)[3:4] if text.startswith("bad frame: ") else []
    count = word[0].split(" ", 1)[0].rstrip(",") if word else ""
    return int(count[1:]) if count[:1] == "x" and count[1:].isdigit() else 1


class ImuRow(NamedTuple):
    t_s: float
    sample: p.ImuSample
    true_roll_deg: float | None = None


class CmdRow(NamedTuple):
    t_s: float
    port_deg: float
    starboard_deg: float
    roll_deg: float | None = None
    rate_dps: float | None = None
    rate_setpoint_dps: float | None = None
    state: str = ""  # a ControlState's value; a capture's ticks have none
    true_roll_deg: float | None = None
    true_pose: Pose | None = None  # the simulator's, from the true_x_m, true_y_m, true_heading_deg columns
    excite_deg: float | None = None  # run --excite's part of the deflection

    @property
    def delta_deg(self) -> float:
        """The differential deflection the mixer made these fins from."""
        return 0.5 * (self.port_deg - self.starboard_deg)


class HelloRow(NamedTuple):
    t_s: float
    hello: p.Hello
    verdict: HelloVerdict  # what the live station made of it


class StatusRow(NamedTuple):
    t_s: float
    status: p.Status


class EventRow(NamedTuple):
    t_s: float
    text: str


ReadRow = ImuRow | CmdRow | HelloRow | StatusRow | EventRow


def read_back(row: LogRow) -> ReadRow | None:
    """A row as written -> the row a reader gives back for it (what the live MCAP recorder needs);
    None for a frame that does not decode to its kind."""
    t, kind = row.host_time_s, row.kind
    if kind == "imu":
        return _imu_back(row)
    if kind == "cmd":
        return _cmd_back(row)
    if kind == "hello":
        hello = p.decode(bytes.fromhex(row.detail or ""))
        return HelloRow(t, hello, HelloVerdict(row.state)) if isinstance(hello, p.Hello) else None
    if kind == "status":
        status = p.decode(bytes.fromhex(row.detail or ""))
        return StatusRow(t, status) if isinstance(status, p.Status) else None
    return EventRow(t, row.detail or "")


def _imu_back(row: LogRow) -> ImuRow:
    sample = p.ImuSample(row.seq or 0, row.board_time_us or 0, row.gx_raw or 0, row.gy_raw or 0,
                         row.gz_raw or 0, row.ax_raw or 0, row.ay_raw or 0, row.az_raw or 0)
    return ImuRow(row.host_time_s, sample, row.true_roll_deg)


def _cmd_back(row: LogRow) -> CmdRow:
    pose = (None if row.true_x_m is None or row.true_y_m is None or row.true_heading_deg is None
            else Pose(row.true_x_m, row.true_y_m, row.true_heading_deg))
    return CmdRow(row.host_time_s, row.port_deg or 0.0, row.starboard_deg or 0.0, row.roll_deg, row.roll_rate_dps,
                  row.rate_setpoint_dps, row.state or "", row.true_roll_deg, pose, row.excite_deg)
