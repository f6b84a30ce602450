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

__all__ = [
    "BAR_RANGE_DEG",
    "Dashboard",
    "MiddlePath",
    "View",
    "board_losses_short",
    "board_losses_text",
    "horizon_bar",
    "middle",
    "pilot_line",
    "render",
    "status_line",
]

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
    command_limit_deg: float | None = None  # where the commands stop (fins.command_limit_deg); None: fin_limit_deg
    ended: bool = False  # the run ended and the board acknowledged the fins neutral (the last frame)


def pilot_line(pilot: PilotInput, pad: PadReading | None) -> str:
    """The gamepad and what the pilot asks for."""
    if pad is not None and pad.connected:
        where = pad.name
    elif pad is not None and pad.name:
        where = f"gamepad DISCONNECTED ({pad.name}), inputs neutral"
    else:
        where = "no gamepad yet"
    return f"{where}: {pilot.text}"


def horizon_bar(roll_deg: float, deadband_deg: float, room: int = 76) -> Text:
    """One line of attitude in `room` characters: port-down on the left, the deadband shaded, the vehicle as O."""
    from rich.text import Text

    left, right = f"port down {BAR_RANGE_DEG:g} ", f" {BAR_RANGE_DEG:g} starboard down"
    if room < BAR_WIDTH + len(left) + len(right):  # a narrow terminal: a shorter bar, then shorter words
        left, right = ("port ", " stbd") if room < 31 + len(left) + len(right) else (left, right)
    width = max(11, min(BAR_WIDTH, room - len(left) - len(right)))
    width -= 1 - width % 2  # odd: a centre mark
    half = width // 2
    pos = None
    if not math.isnan(roll_deg):
        pos = half + round(clamp(roll_deg / BAR_RANGE_DEG, -1.0, 1.0) * half)
    marker = "bold green" if not math.isnan(roll_deg) and abs(roll_deg) <= deadband_deg else "bold red"
    text = Text(left)
    for i in range(width):
        shade = "on grey23" if abs((i - half) / half * BAR_RANGE_DEG) <= deadband_deg else ""
        if i == pos:
            text.append("O", style=f"{marker} {shade}".strip())
        else:
            text.append("|" if i == half else "-", style=shade)
    text.append(right)
    return text


def _f(x: float | None, fmt: str = "+.2f", unit: str = "") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:{fmt}}{unit}"


def middle(text: str, width: int) -> str:
    """`text` in `width` characters, cut in the middle: a path keeps its file's name, the end a user looks for."""
    if len(text) <= width:
        return text
    if width <= 1:
        return text[-width:] if width > 0 else ""
    head = (width - 1) // 2
    return f"{text[:head]}…{text[len(text) - (width - 1 - head):]}"


class MiddlePath:
    """A path as a table cell: whole where it fits, else cut in the middle (`middle`) to the cell's width."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __rich_measure__(self, console: Any, options: Any) -> Any:
        from rich.measure import Measurement

        return Measurement(min(len(self.path), 16), len(self.path))

    def __rich_console__(self, console: Any, options: Any) -> Any:
        from rich.text import Text

        yield Text(middle(self.path, options.max_width), no_wrap=True)


# The layout's rows, most important first: a short terminal keeps the first that fit (and the alerts always).
WIDE_FROM_COLUMNS = 110  # below it the labels and values are the short ones, so that 80 columns fit
PAIRS_FROM_COLUMNS = 78  # two figures a line; below, one
PANEL_ROWS = 2  # the border's


@dataclass(frozen=True)
class _Row:
    rank: int  # lower is kept first
    cells: tuple[str, str, str, str]


def _rows(v: View, wide: bool) -> list[_Row]:
    """The panel's rows, in order, each with its rank: the control's, the link's, then the alerts and extras."""
    return [*_control_rows(v, wide), *_link_rows(v, wide), *_extra_rows(v)]


def _control_rows(v: View, wide: bool) -> list[_Row]:
    """Roll, rates, fins, limits and speed."""
    t = v.tick
    roll = t.roll_deg if t else math.nan
    state = t.state.value if t else "starting"
    limit = v.fin_limit_deg if v.command_limit_deg is None else v.command_limit_deg
    structural = f" (structural {v.fin_limit_deg:g})" if wide else f" ({v.fin_limit_deg:g} max)"
    return [
        _Row(0, ("roll", _f(roll, "+6.2f", " deg"), "state", state)),
        _Row(5, ("roll rate", _f(t.rate_dps if t else None, "+6.2f", " deg/s"),
                 "rate setpoint", _f(t.rate_setpoint_dps if t else None, "+6.2f", " deg/s"))),
        _Row(1, ("port fin", _f(t.port_deg if t else None, "+6.2f", " deg"),
                 "starboard fin", _f(t.starboard_deg if t else None, "+6.2f", " deg"))),
        # where the commands stop (the stall less its margin, or the structure's), the structural limit beside it
        # the band the run's figures are judged by (the cascade's, or with none the thesis's: metrics.scored_band_deg)
        _Row(4, ("roll band", f"+-{v.deadband_deg:g} deg", "fin limit",
                 f"+-{limit:g} deg" + (structural if limit != v.fin_limit_deg else ""))),
        _Row(6, ("speed", f"{v.speed_m_s:.2f} m/s" + ("  (+/- keys)" if v.speed_keys else ""),
                 "inner gains", f"x{v.gain_scale:.3g}")),
    ]


def _link_words(v: View, wide: bool) -> tuple[str, str, str]:
    """(reconnects, the board's longest pass, loss) in the wide words or the short ones."""
    h, lost = v.health, v.board_losses
    if wide:
        outages = ", ".join(f"{x:.1f}" for x in h.outages_s[-3:]) + " s" if h.outages_s else "none"
        restarts = "" if lost is None else f" ({lost.imu_restarts} IMU restarts)"
        longest = "-" if lost is None or not lost.reports else f"{lost.pass_max_ms} ms{restarts}"
        return (f"{h.reconnects} (outages: {outages})", longest,
                f"{h.loss_pct:.2f} % ({h.lost_samples} samples lost)")
    return (f"{h.reconnects}" + (f" (last {h.outages_s[-1]:.1f} s)" if h.outages_s else ""),
            "-" if lost is None or not lost.reports else f"{lost.pass_max_ms} ms",
            f"{h.loss_pct:.2f} % ({h.lost_samples} lost)")


def _link_rows(v: View, wide: bool) -> list[_Row]:
    """The loop's timing and the link's health, and what the board lost and refused."""
    h, lost = v.health, v.board_losses
    since = None if h.last_frame_s is None else v.now_s - h.last_frame_s
    reconnects, longest, loss = _link_words(v, wide)
    return [
        _Row(2, ("loop lateness p99" if wide else "lateness p99",
                 _f(v.lateness_p99_ms, ".3f", " ms") + f" ({v.skipped_ticks} skipped)",
                 "link", f"{v.link_name} ({v.link_state})")),
        _Row(7, ("frames/s", f"{h.frames_per_s:.0f}", "loss", loss)),
        _Row(9, ("crc errors", f"{h.crc_errors} (board: {v.board_crc_drops})", "rtt p50/p99",
                 f"{_f(h.rtt_p50_ms, '.1f')}/{_f(h.rtt_p99_ms, '.1f')} ms")),
        _Row(10, ("board lost", board_losses_text(lost) if wide else board_losses_short(lost),
                  "board's longest pass" if wide else "longest pass", longest)),
        _Row(8, ("last frame", _f(since, ".2f", " s ago"), "reconnects", reconnects)),
        _Row(12, ("duplicates", str(h.duplicates), "reordered", str(h.reordered))),
        _Row(11, ("refused by board" if wide else "refused",
                  f"{v.board_refused}" + (f" (last: {v.refusal})" if v.board_refused else ""),
                  "unauthenticated", str(h.unauthenticated))),
    ]


def _extra_rows(v: View) -> list[_Row]:
    """The alerts (forged frames, a stopped log, unsent frames) and the rows of what is in use (pilot, GPS)."""
    h = v.health
    rows = []
    if h.forged or h.dropped:
        rows.append(_Row(0, ("[bold red]forged[/]", f"{h.forged} frames", "dropped (flood)", f"{h.dropped} frames")))
    if v.log_error:
        rows.append(_Row(0, ("[bold red]log STOPPED[/]", v.log_error, "rows lost", str(v.log_rows_lost))))
    if v.write_errors:
        rows.append(_Row(0, ("[bold red]not sent[/]", f"{v.write_errors} host frames", "", "")))
    if v.pilot is not None:
        rows.append(_Row(1, ("pilot", pilot_line(v.pilot, v.pad), "", "")))
    if v.gps_fixes is not None:
        rows.append(_Row(9, ("gps fixes", str(v.gps_fixes), "bad NMEA lines", str(v.gps_bad_lines))))
    return rows


def _flags(v: View) -> list[str]:
    t = v.tick
    flags = []
    if t and t.state in (ControlState.STALE, ControlState.WAITING):
        flags.append("[bold yellow]STALE[/]")
    if v.failsafe and not v.ended:  # at a normal end the board's failsafe is the run's own closing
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
    if v.ended:
        flags.append("[bold green]ENDED: fins neutral[/]")
    return flags


class Dashboard:
    """The panel, laid out when drawn, for the terminal it is drawn on: the wide labels from 110 columns, the
    short ones below (80 x 24 fits whole); on fewer rows the least important rows go first, the alerts never."""

    def __init__(self, view: View) -> None:
        self.view = view

    def __rich_console__(self, console: Any, options: Any) -> Any:
        height = options.height or console.size.height
        yield self.panel(options.max_width, height)

    def panel(self, width: int, height: int) -> Panel:
        from rich.console import Group
        from rich.panel import Panel
        from rich.table import Table
        from rich.text import Text

        v = self.view
        wide = width >= WIDE_FROM_COLUMNS
        inner = max(10, width - 4)  # the border and its padding
        rows = _rows(v, wide)
        flags = _flags(v)
        log = "off" if v.log_path is None else f"{v.log_path}"
        rows_text = f" ({v.log_rows} rows)" if v.log_path is not None else ""
        log_line = Text.assemble(("log ", "cyan"), middle(log, inner - 4 - len(rows_text)) + rows_text)
        # what fits: the panel's border, the horizon, the log line and the alerts first, then rows by rank
        room = height - PANEL_ROWS - 1 - bool(flags)
        show_horizon = room >= 4
        room -= show_horizon
        show_log = room >= 3
        room -= show_log
        if width < PAIRS_FROM_COLUMNS:  # a row takes two lines
            fits, used = [], 0
            for r in sorted(rows, key=lambda r: r.rank):
                used += 1 + bool(r.cells[2])
                if used > room:
                    break
                fits.append(r)
        else:
            fits = sorted(rows, key=lambda r: r.rank)[:max(0, room)]
        kept = {id(r) for r in fits}
        table = Table.grid(padding=(0, 2))
        table.add_column(justify="right", style="cyan")
        table.add_column()
        if width >= PAIRS_FROM_COLUMNS:
            table.add_column(justify="right", style="cyan")
            table.add_column()
        for row in rows:
            if id(row) in kept and width >= PAIRS_FROM_COLUMNS:
                table.add_row(*row.cells)
            elif id(row) in kept:  # narrower than 80 columns: one figure a line, the most important first
                table.add_row(*row.cells[:2])
                if row.cells[2]:
                    table.add_row(*row.cells[2:])
        parts: list[Any] = []
        if show_horizon:
            parts.append(horizon_bar(v.tick.roll_deg if v.tick else math.nan, v.deadband_deg, inner))
        parts.append(table)
        if show_log:
            parts.append(log_line)
        if flags:
            parts.append(Text.from_markup("  ".join(flags)))
        return Panel(Group(*parts), title=f"hpsctl  t={v.now_s:7.1f} s", border_style="blue")


def render(v: View) -> Dashboard:
    return Dashboard(v)


def _log_stopped(v: View) -> str:
    return f" LOG_STOPPED(lost={v.log_rows_lost})" if v.log_error else ""


def board_losses_text(lost: BoardLosses | None) -> str:
    """What the board lost on its own (HEALTH), next to its CRC drops; a board that sends no HEALTH says so."""
    if lost is None or not lost.reports:
        return "no HEALTH yet (firmware older than the HEALTH frame sends none)"
    return (f"{lost.queue_drops} BLE queue drops, {lost.stream_resyncs} USB garbage, {lost.tx_unsent} unsent, "
            f"{lost.tx_failed} send failures")


def board_losses_short(lost: BoardLosses | None) -> str:
    """board_losses_text in the room 80 columns leave: the total, and the kinds that are not zero."""
    if lost is None or not lost.reports:
        return "no HEALTH yet"
    kinds = {"queue": lost.queue_drops, "USB": lost.stream_resyncs, "unsent": lost.tx_unsent,
             "failed": lost.tx_failed}
    n = sum(kinds.values())
    return "none" if not n else f"{n}: " + ", ".join(f"{k} {name}" for name, k in kinds.items() if k)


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
