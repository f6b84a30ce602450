"""What the user watches: a rich live panel, or one status line a second."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from hpsctl.core.health import HealthSnapshot
from hpsctl.core.limits import clamp
from hpsctl.core.pilot import PadReading, PilotInput
from hpsctl.core.session import BoardLosses
from hpsctl.core.station import ControlState, Tick

if TYPE_CHECKING:  # rich's widgets are imported when the panel is drawn: a run without it starts faster
    from rich.panel import Panel
    from rich.text import Text

BAR_WIDTH = 45
BAR_RANGE_DEG = 30.0


@dataclass(frozen=True, kw_only=True)
class View:
    """Everything the dashboard shows, gathered in the main thread from what the loop's thread published."""

    tick: Tick | None
    health: HealthSnapshot
    link_name: str
    link_state: str
    now_s: float
    lateness_p99_ms: float | None
    deadband_deg: float
    fin_limit_deg: float
    log_path: str | None
    log_rows: int  # in the file
    failsafe: bool
    override: bool
    speed_m_s: float
    gain_scale: float
    speed_keys: bool  # + and - change the speed
    board_refused: int = 0  # host frames the board refused, from its STATUS
    board_crc_drops: int = 0  # host frames the board dropped for a bad CRC, from its STATUS
    board_losses: BoardLosses | None = None  # what the board lost on its own, from its HEALTH (a copy)
    refusal: str = ""  # why it last refused one
    write_errors: int = 0  # host frames the link could not send (BLE: refused by the stack, or too long)
    pilot: PilotInput | None = None  # with --gamepad
    pad: PadReading | None = None
    gps_fixes: int | None = None  # run --gps: fixes so far (None: no GPS)
    gps_bad_lines: int = 0
    log_rows_lost: int = 0  # rows the log could not keep, since it stopped
    log_error: str | None = None  # why it stopped (a full disk)
    skipped_ticks: int = 0  # control ticks the loop gave up (it was a whole period late)
    hello_refusal: str | None = None  # why the HELLOs that came were refused, while no session is open
    hello_seen: bool = False


def pilot_line(pilot: PilotInput, pad: PadReading | None) -> str:
    """The gamepad and what the pilot asks for."""
    if pad is not None and pad.connected:
        where = pad.name
    elif pad is not None and pad.name:
        where = f"gamepad DISCONNECTED ({pad.name}), inputs neutral"
    else:
        where = "no gamepad yet"
    return f"{where}: {pilot.text}"


def horizon_bar(roll_deg: float, deadband_deg: float) -> Text:
    """One line of attitude: port-down on the left, the deadband shaded, the vehicle as O."""
    from rich.text import Text

    half = BAR_WIDTH // 2
    pos = None
    if not math.isnan(roll_deg):
        pos = half + round(clamp(roll_deg / BAR_RANGE_DEG, -1.0, 1.0) * half)
    marker = "bold green" if not math.isnan(roll_deg) and abs(roll_deg) <= deadband_deg else "bold red"
    text = Text(f"port down {BAR_RANGE_DEG:g} ")
    for i in range(BAR_WIDTH):
        shade = "on grey23" if abs((i - half) / half * BAR_RANGE_DEG) <= deadband_deg else ""
        if i == pos:
            text.append("O", style=f"{marker} {shade}".strip())
        else:
            text.append("|" if i == half else "-", style=shade)
    text.append(f" {BAR_RANGE_DEG:g} starboard down")
    return text


def _f(x: float | None, fmt: str = "+.2f", unit: str = "") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:{fmt}}{unit}"


def render(v: View) -> Panel:
    from rich.console import Group
    from rich.panel import Panel
    from rich.table import Table
    from rich.text import Text

    t = v.tick
    h = v.health
    table = Table.grid(padding=(0, 2))
    table.add_column(justify="right", style="cyan")
    table.add_column()
    table.add_column(justify="right", style="cyan")
    table.add_column()
    roll = t.roll_deg if t else math.nan
    state = t.state.value if t else "starting"
    flags = []
    if t and t.state in (ControlState.STALE, ControlState.WAITING):
        flags.append("[bold yellow]STALE[/]")
    if v.failsafe:
        flags.append("[bold yellow]BOARD FAILSAFE[/]")
    if v.override:
        flags.append("[bold magenta]PILOT OVERRIDE[/]")
    if t and t.state is ControlState.SATURATED:
        flags.append("[bold red]SATURATED[/]")
    if v.board_refused:
        flags.append(f"[bold red]BOARD REFUSES COMMANDS ({v.refusal})[/]")
    if v.pilot is not None and v.pad is not None and v.pad.name and not v.pad.connected:
        flags.append("[bold yellow]GAMEPAD DISCONNECTED[/]")
    if v.pilot is not None and not v.pilot.autopilot:
        flags.append("[bold magenta]AUTOPILOT OFF[/]")
    table.add_row("roll", f"{_f(roll, '+6.2f', ' deg')}", "state", state)
    table.add_row("roll rate", _f(t.rate_dps if t else None, "+6.2f", " deg/s"),
                  "rate setpoint", _f(t.rate_setpoint_dps if t else None, "+6.2f", " deg/s"))
    table.add_row("port fin", _f(t.port_deg if t else None, "+6.2f", " deg"),
                  "starboard fin", _f(t.starboard_deg if t else None, "+6.2f", " deg"))
    table.add_row("deadband", f"+-{v.deadband_deg:g} deg", "fin limit", f"+-{v.fin_limit_deg:g} deg")
    table.add_row("speed", f"{v.speed_m_s:.2f} m/s" + ("  (+/- keys)" if v.speed_keys else ""),
                  "inner gains", f"x{v.gain_scale:.3g}")
    table.add_row("loop lateness p99", _f(v.lateness_p99_ms, ".3f", " ms") + f" ({v.skipped_ticks} skipped)",
                  "link", f"{v.link_name} ({v.link_state})")
    table.add_row("frames/s", f"{h.frames_per_s:.0f}",
                  "loss", f"{h.loss_pct:.2f} % ({h.lost_samples} samples lost)")
    table.add_row("crc errors", f"{h.crc_errors} (board: {v.board_crc_drops})", "rtt p50/p99",
                  f"{_f(h.rtt_p50_ms, '.1f')}/{_f(h.rtt_p99_ms, '.1f')} ms")
    lost = v.board_losses
    longest = "-" if lost is None or not lost.reports else f"{lost.pass_max_ms} ms ({lost.imu_restarts} IMU restarts)"
    table.add_row("board lost", board_losses_text(lost), "board's longest pass", longest)
    since = None if h.last_frame_s is None else v.now_s - h.last_frame_s
    outages = ", ".join(f"{x:.1f}" for x in h.outages_s[-3:]) + " s" if h.outages_s else "none"
    table.add_row("last frame", _f(since, ".2f", " s ago"), "reconnects",
                  f"{h.reconnects} (outages: {outages})")
    table.add_row("duplicates", str(h.duplicates), "reordered", str(h.reordered))
    table.add_row("refused by board", f"{v.board_refused}" + (f" (last: {v.refusal})" if v.board_refused else ""),
                  "unauthenticated", str(h.unauthenticated))
    if h.forged or h.dropped:
        table.add_row("[bold red]forged[/]", f"{h.forged} frames", "dropped (flood)", f"{h.dropped} frames")
    table.add_row("log", v.log_path or "off", "rows", str(v.log_rows))
    if v.log_error:
        table.add_row("[bold red]log STOPPED[/]", v.log_error, "rows lost", str(v.log_rows_lost))
    if v.write_errors:
        table.add_row("[bold red]not sent[/]", f"{v.write_errors} host frames", "", "")
    if v.pilot is not None:
        table.add_row("pilot", pilot_line(v.pilot, v.pad), "", "")
    if v.gps_fixes is not None:
        table.add_row("gps fixes", str(v.gps_fixes), "bad NMEA lines", str(v.gps_bad_lines))
    parts: list[Any] = [horizon_bar(roll, v.deadband_deg), table]
    if flags:
        parts.append(Text.from_markup("  ".join(flags)))
    return Panel(Group(*parts), title=f"hpsctl  t={v.now_s:7.1f} s", border_style="blue")


def _log_stopped(v: View) -> str:
    return f" LOG_STOPPED(lost={v.log_rows_lost})" if v.log_error else ""


def board_losses_text(lost: BoardLosses | None) -> str:
    """What the board lost on its own (HEALTH), next to its CRC drops; a board that sends no HEALTH says so."""
    if lost is None or not lost.reports:
        return "no HEALTH yet (firmware older than the HEALTH frame sends none)"
    return (f"{lost.queue_drops} BLE queue drops, {lost.stream_resyncs} USB garbage, {lost.tx_unsent} unsent, "
            f"{lost.tx_failed} send failures")


def _board_lost(v: View) -> str:
    lost = v.board_losses
    if lost is None:
        return ""
    n = lost.queue_drops + lost.stream_resyncs + lost.tx_unsent + lost.tx_failed
    return f" BOARD_LOST={n}" if n else ""


def status_line(v: View) -> str:
    t = v.tick
    h = v.health
    if t is None or t.state is ControlState.WAITING:
        why = (f"HELLOs refused: {v.hello_refusal}" if v.hello_refusal else
               "a HELLO came, no session open yet" if v.hello_seen else "no HELLO yet")
        return (f"t={v.now_s:.1f}s waiting for the board ({why}) link={v.link_state} log_rows={v.log_rows}"
                + _log_stopped(v))
    flags = "".join((" FAILSAFE" if v.failsafe else "", " OVERRIDE" if v.override else "",
                     f" REFUSED={v.board_refused}({v.refusal})" if v.board_refused else "",
                     f" NOT_SENT={v.write_errors}" if v.write_errors else "", _board_lost(v),
                     f" SKIPPED={v.skipped_ticks}" if v.skipped_ticks else "",
                     f" FORGED={h.forged}" if h.forged else "", f" DROPPED={h.dropped}" if h.dropped else ""))
    pilot = f"pilot=[{pilot_line(v.pilot, v.pad)}] " if v.pilot is not None else ""
    return (f"t={v.now_s:.1f}s roll={_f(t.roll_deg, unit='deg')} rate={_f(t.rate_dps, unit='deg/s')} "
            f"port={t.port_deg:+.2f} stbd={t.starboard_deg:+.2f} state={t.state.value}{flags} "
            f"speed={v.speed_m_s:.2f}m/s {pilot}"
            f"link={v.link_state} {h.frames_per_s:.0f}fr/s loss={h.loss_pct:.2f}% "
            f"lat_p99={_f(v.lateness_p99_ms, '.3f', 'ms')} log_rows={v.log_rows}{_log_stopped(v)}"
            + (f" gps_fixes={v.gps_fixes} bad_nmea={v.gps_bad_lines}" if v.gps_fixes is not None else ""))
