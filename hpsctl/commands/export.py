"""`hpsctl export LOG`: check the options, convert, say what was written."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich.console import Console

from hpsctl.commands.progress import Steps
from hpsctl.core.errors import HpsctlError
from hpsctl.log.export import Exported, export_mcap, export_parquet, export_plotjuggler, export_tlog

__all__ = ["execute", "summary"]


def execute(log: Path, *, mcap: Path | None, parquet: Path | None, plotjuggler: Path | None, rescale_gyro: bool,
            err: Console, tlog: Path | None = None, force: bool = False) -> dict[str, Exported]:
    if mcap is None and parquet is None and plotjuggler is None and tlog is None:
        raise HpsctlError("say what to write: --mcap OUT.mcap, --parquet OUT.parquet, --plotjuggler OUT.csv or "
                          "--tlog OUT.tlog")
    done: dict[str, Exported] = {}  # by format, in the order written
    wanted = [p for p in (mcap, parquet, plotjuggler, tlog) if p is not None]
    with Steps(err, "export", len(wanted)) as steps:
        if mcap is not None:
            r = export_mcap(log, mcap, rescale_gyro=rescale_gyro, force=force,
                            progress=lambda share: steps.at(len(done) + share))
            counts = ", ".join(f"{topic} {n}" for topic, n in r.messages.items())
            done["mcap"] = r
            _say(err, r, f"messages: {counts}", steps)
        if parquet is not None:
            r = export_parquet(log, parquet, rescale_gyro=rescale_gyro, force=force)
            done["parquet"] = r
            _say(err, r, f"{r.messages['rows']} rows", steps)
        if plotjuggler is not None:
            r = export_plotjuggler(log, plotjuggler, rescale_gyro=rescale_gyro, force=force)
            done["plotjuggler"] = r
            _say(err, r, f"{r.messages['rows']} messages, a column per series; in PlotJuggler choose time_s as "
                         "the time column (the layout: docs/plotjuggler-layout.xml)", steps)
        if tlog is not None:
            r = export_tlog(log, tlog, rescale_gyro=rescale_gyro, force=force)
            done["tlog"] = r
            counts = ", ".join(f"{kind} {n}" for kind, n in sorted(r.messages.items()))
            _say(err, r, f"MAVLink messages: {counts}", steps)
    return done


def summary(log: Path, written: dict[str, Exported]) -> dict[str, Any]:
    """`export --json`: the log, each file written under its format's key, and what each holds."""
    out: dict[str, Any] = {"log": str(log)}
    for kind, r in written.items():
        out[kind] = str(r.path)
        out[f"{kind}_messages"] = dict(r.messages)
        out[f"{kind}_notes"] = [*r.notes, *([r.note] if r.note else [])]
    return out


def _say(err: Console, r: Exported, what: str, steps: Steps) -> None:
    """What was written: the progress's part on a terminal, the line a script reads in any case."""
    for note in r.notes:
        err.print(f"[dim]{note}[/]")
    if r.note:
        err.print(r.note)
    steps.at(steps.parts)  # the file is whole: its share done, whatever its reading said last
    steps.done(f"wrote {r.path}", echo=False)  # piped, the line below says it
    err.print(f"wrote {r.path} ({what})")
