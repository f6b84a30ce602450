"""`hpsctl export LOG`: check the options, convert, say what was written."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console

from hpsctl.core.errors import HpsctlError
from hpsctl.log.export import Exported, export_mcap, export_parquet, export_plotjuggler, export_tlog


def execute(log: Path, *, mcap: Path | None, parquet: Path | None, plotjuggler: Path | None, rescale_gyro: bool,
            err: Console, tlog: Path | None = None, force: bool = False) -> list[Exported]:
    if mcap is None and parquet is None and plotjuggler is None and tlog is None:
        raise HpsctlError("say what to write: --mcap OUT.mcap, --parquet OUT.parquet, --plotjuggler OUT.csv or "
                          "--tlog OUT.tlog")
    done = []
    if mcap is not None:
        r = export_mcap(log, mcap, rescale_gyro=rescale_gyro, force=force)
        counts = ", ".join(f"{topic} {n}" for topic, n in r.messages.items())
        done.append(r)
        _say(err, r, f"messages: {counts}")
    if parquet is not None:
        r = export_parquet(log, parquet, rescale_gyro=rescale_gyro, force=force)
        done.append(r)
        _say(err, r, f"{r.messages['rows']} rows")
    if plotjuggler is not None:
        r = export_plotjuggler(log, plotjuggler, rescale_gyro=rescale_gyro, force=force)
        done.append(r)
        _say(err, r, f"{r.messages['rows']} messages, a column per series; in PlotJuggler choose time_s as the "
                     "time column (the layout: docs/plotjuggler-layout.xml)")
    if tlog is not None:
        r = export_tlog(log, tlog, rescale_gyro=rescale_gyro, force=force)
        done.append(r)
        counts = ", ".join(f"{kind} {n}" for kind, n in sorted(r.messages.items()))
        _say(err, r, f"MAVLink messages: {counts}")
    return done


def _say(err: Console, r: Exported, what: str) -> None:
    for note in r.notes:
        err.print(f"[dim]{note}[/]")
    if r.note:
        err.print(r.note)
    err.print(f"wrote {r.path} ({what})")
