"""hpsctl export (MCAP for Foxglove, Parquet, PlotJuggler's CSV) and read_log, through the real CLI and readers."""

from __future__ import annotations

import csv
import datetime as dt
import errno
import itertools
import json
import math
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

import jsonschema
import pandas as pd
import pytest
from mcap.reader import make_reader

from hpsctl.core.errors import HpsctlError
from hpsctl.log import plotjuggler
from hpsctl.log.reader import DTYPES, GPS_COLUMNS, read_log
from hpsctl.log.rows import COLUMNS
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.simulate import simulate_run
from tests.commands.test_replay import _monitor_capture
from tests.conftest import ROOT, FullAfter, ListLog, hpsctl_here, stamp_ns

TOPICS = ("/imu", "/roll", "/fins", "/hull", "/hull_shape", "/link", "/events", "/gps")


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("export")
    log = d / "run.csv"
    r = hpsctl_here("run", "--fast", "--duration", "5", "--log", str(log), "--no-calibration",
                    "--set", "sim.link_loss=0.05", cwd=d)
    assert r.returncode == 0, r.stderr
    return log


def _rows(log: Path) -> list[dict[str, str]]:
    lines = log.read_text().splitlines()
    return list(csv.DictReader(line for line in lines if not line.startswith("#")))


def _read_mcap(path: Path) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    """Every message by topic, each checked against the JSON schema its channel names."""
    out: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    # One validator a schema, its schema checked once: jsonschema.validate checks the schema itself again at each
    # call, which was nine tenths of this helper's time (about 25 s of CPU for a 5 s log).
    validators: dict[bytes, Any] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and schema.encoding == "jsonschema" and channel.message_encoding == "json"
            data = json.loads(message.data)
            if schema.data not in validators:
                spec = json.loads(schema.data)
                kind = jsonschema.validators.validator_for(spec)
                kind.check_schema(spec)
                validators[schema.data] = kind(spec)
            validators[schema.data].validate(data)
            assert message.log_time == stamp_ns(data)
            out.setdefault(channel.topic, []).append((message.log_time, data))
    return out


def test_mcap_of_a_sim_log_has_a_message_per_row_on_each_topic(sim_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    r = hpsctl_here("export", str(sim_log), "--mcap", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert f"wrote {out}" in r.stderr
    got = _read_mcap(out)
    rows = _rows(sim_log)
    kinds = [row["kind"] for row in rows]
    cmds = [row for row in rows if row["kind"] == "cmd"]
    times = [float(row["host_time_s"]) for row in rows]
    expected = {"/imu": kinds.count("imu"), "/roll": len(cmds), "/fins": len(cmds),
                "/hull": sum(1 for row in cmds if row["roll_deg"]),
                "/events": kinds.count("event") + kinds.count("hello"),
                "/link": math.floor(times[-1]) - math.floor(times[0]) + 1, "/gps": 0}
    expected["/hull_shape"] = expected["/link"] - 1  # with each whole link window: the last one is cut short
    assert {topic: len(got.get(topic, [])) for topic in TOPICS} == expected
    assert expected["/imu"] > 400 and expected["/hull"] > 400

    # Host time, as the log has it: the run's start plus host_time_s.
    meta = json.loads(sim_log.read_text().splitlines()[1][len("# meta: "):])
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{6}\+00:00", meta["started_utc"])  # to the microsecond
    since_epoch = dt.datetime.fromisoformat(meta["started_utc"]) - dt.datetime(1970, 1, 1, tzinfo=dt.timezone.utc)
    start_ns = since_epoch // dt.timedelta(microseconds=1) * 1000
    assert [t for t, _ in got["/fins"]] == [start_ns + round(float(row["host_time_s"]) * 1e9) for row in cmds]
    assert [d["port_deg"] for _, d in got["/fins"]] == [float(row["port_deg"]) for row in cmds]
    # The hull's attitude is the estimated roll about x, so the 3D panel rolls with the estimate.
    rolls = [float(row["roll_deg"]) for row in cmds if row["roll_deg"]]
    assert all(math.isclose(math.degrees(2 * math.atan2(d["rotation"]["x"], d["rotation"]["w"])), roll, abs_tol=1e-9)
               for (_, d), roll in zip(got["/hull"], rolls, strict=True))
    # Scaled SI, in the vehicle frame: gravity's magnitude, and a roll rate that follows the estimate's sign.
    first = got["/imu"][0][1]["linear_acceleration_m_s2"]
    assert 9.0 < math.hypot(first["x"], first["y"], first["z"]) < 10.6
    truth = [d for _, d in got["/imu"] if "true_roll_deg" in d]
    assert len(truth) == expected["/imu"]
    board = [d["board_time_s"] for _, d in got["/imu"]]
    assert board == sorted(board) and 4.0 < board[-1] - board[0] < 5.1
    # The lossy link's gaps show in its health.
    assert sum(d["lost_samples"] for _, d in got["/link"]) > 0
    assert sum(d["samples"] for _, d in got["/link"]) == expected["/imu"]


def test_a_serial_monitor_capture_converts_too(tmp_path: Path) -> None:
    cap = tmp_path / "thesis.txt"
    _monitor_capture(cap)
    out = tmp_path / "thesis.mcap"
    r = hpsctl_here("export", str(cap), "--mcap", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    got = _read_mcap(out)
    assert len(got["/imu"]) == 2000 and len(got["/events"]) == 1 and "/roll" not in got
    # The gyro rates are rescaled as replay does: the capture's 10 deg amplitude at 0.5 Hz peaks at 31.4 deg/s.
    peak = max(abs(d["angular_velocity_rad_s"]["x"]) for _, d in got["/imu"])
    assert math.isclose(math.degrees(peak), 10 * 2 * math.pi * 0.5, rel_tol=0.01)
    assert got["/imu"][0][0] == 0  # no date in a capture: its times start at 0


@pytest.mark.parametrize("case", ["missing", "not a log", "directory out", "no output"])
def test_bad_input_is_one_line_and_a_non_zero_exit(case: str, tmp_path: Path) -> None:
    text = tmp_path / "notes.txt"
    text.write_text("shopping list\neggs\n")
    args = {"missing": ("nope.csv", "--mcap", "x.mcap"), "not a log": (str(text), "--mcap", "x.mcap"),
            "directory out": (str(text), "--mcap", str(tmp_path)), "no output": (str(text),)}[case]
    r = hpsctl_here("export", *args, cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.startswith("hpsctl: error: ")
    assert not (tmp_path / "x.mcap").exists()


def _without(tmp_path: Path, names: tuple[str, ...], *args: str) -> subprocess.CompletedProcess[str]:
    """The real CLI with `names` failing to import, as a missing package does."""
    hide = tmp_path / "hidden"
    for name in names:
        (hide / name).mkdir(parents=True, exist_ok=True)
        (hide / name / "__init__.py").write_text(f"raise ModuleNotFoundError(\"No module named '{name}'\")\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(hide), str(ROOT)]))
    return subprocess.run([sys.executable, "-m", "hpsctl", *args], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize(("hidden", "option", "extra"), [
    (("mcap",), "--mcap", "export"), (("pyarrow",), "--parquet", "parquet"), (("pandas",), "--parquet", "export")])
def test_without_the_library_it_says_what_to_install(sim_log: Path, tmp_path: Path, hidden: tuple[str, ...],
                                                     option: str, extra: str) -> None:
    r = _without(tmp_path, hidden, "export", str(sim_log), option, "out")
    assert r.returncode == 1, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and f"pip install -e '.[{extra}]'" in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


def test_read_log_round_trips_columns_dtypes_values_and_meta(sim_log: Path) -> None:
    df = read_log(sim_log)
    rows = _rows(sim_log)
    assert list(df.columns) == [*COLUMNS, *GPS_COLUMNS] and len(df) == len(rows)
    assert {c: str(t) for c, t in df.dtypes.items()} == {**DTYPES, **GPS_COLUMNS}
    assert df["gps_lat_deg"].isna().all()  # no --gps: no fixes
    assert df.attrs["format"] == "hpsctl" and df.attrs["bad_lines"] == []
    meta = json.loads(sim_log.read_text().splitlines()[1][len("# meta: "):])
    assert {k: df.attrs[k] for k in meta} == meta
    imu = df[df["kind"] == "imu"]
    assert list(imu["gx_raw"]) == [int(r["gx_raw"]) for r in rows if r["kind"] == "imu"]
    assert list(imu["board_time_us"]) == [int(r["board_time_us"]) for r in rows if r["kind"] == "imu"]
    cmd = df[df["kind"] == "cmd"]
    assert list(cmd["port_deg"]) == [float(r["port_deg"]) for r in rows if r["kind"] == "cmd"]
    assert cmd["ax_raw"].isna().all() and imu["port_deg"].isna().all()
    assert list(df["detail"].dropna()) == [r["detail"] for r in rows if r["detail"]]


def test_read_log_keeps_a_damaged_log_and_reads_a_capture(sim_log: Path, tmp_path: Path) -> None:
    lines = sim_log.read_text().splitlines(keepends=True)
    damaged = tmp_path / "damaged.csv"
    bad = next(i for i, line in enumerate(lines) if ",imu," in line)
    fields = lines[bad].split(",")
    fields[COLUMNS.index("gx_raw")] = "12x"
    lines[bad] = ",".join(fields)
    damaged.write_text("".join(lines) + "0.5,imu,12")  # a corrupted value, and a crash's cut last line
    r = hpsctl_here("export", str(damaged), "--mcap", str(tmp_path / "damaged.mcap"), cwd=tmp_path)
    assert r.returncode == 0 and f"skipped 2 unreadable row(s): line {bad + 1}, {len(lines) + 1}" in r.stderr, r.stderr
    df = read_log(damaged)
    assert len(df) == len(lines) - 3 + 1  # every row kept, the damaged values missing
    assert df["gx_raw"].iloc[bad - 3] is pd.NA and df["board_time_us"].iloc[bad - 3] == int(fields[2])
    assert df.attrs["bad_lines"] == [bad + 1, len(lines) + 1]
    assert {c: str(t) for c, t in df.dtypes.items()} == {**DTYPES, **GPS_COLUMNS}
    cap = tmp_path / "thesis.txt"
    _monitor_capture(cap)
    frame = read_log(cap)
    assert len(frame) == 2000 and set(frame["kind"]) == {"imu"} and frame.attrs["format"] == "serial-monitor"
    assert {c: str(t) for c, t in frame.dtypes.items()} == {**DTYPES, **GPS_COLUMNS}


def test_read_log_in_one_pass_gives_the_frame_the_row_by_row_reader_gives(sim_log: Path,
                                                                          tmp_path: Path) -> None:
    """The C parser's frame of an undamaged log is the careful path's, cell for cell; a damage the column checks
    catch (a count past 16 bits, which pandas parses fine) sends the log down the careful path, which names it."""
    from hpsctl.log import reader

    fast = read_log(sim_log)[list(COLUMNS)]
    careful = reader._damaged_log(pd, reader.detect(sim_log))
    pd.testing.assert_frame_equal(fast, careful)
    lines = sim_log.read_text().splitlines(keepends=True)
    bad = next(i for i, line in enumerate(lines) if ",imu," in line)
    fields = lines[bad].split(",")
    fields[COLUMNS.index("gx_raw")] = "40000"
    lines[bad] = ",".join(fields)
    damaged = tmp_path / "damaged.csv"
    damaged.write_text("".join(lines))
    assert reader._whole_log(pd, reader.detect(damaged)) is None
    assert read_log(damaged).attrs["bad_lines"] == [bad + 1]


def test_parquet_holds_the_same_frame(sim_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.parquet"
    r = hpsctl_here("export", str(sim_log), "--parquet", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    back = pd.read_parquet(out)
    df = read_log(sim_log)
    assert back.equals(df) and back.attrs["seed"] == 0 and back.attrs["config"] == df.attrs["config"]


def _plotjuggler_delimiter(first_line: str) -> str:
    """PlotJuggler's DataLoadCSV DetectDelimiter (csv_parser.cpp): the most frequent of tab, ';', ',' and runs of
    spaces (a space needs two), ties to tab, then ';', then ','; ',' when none is there (no quotes here)."""
    counts = {"\t": first_line.count("\t"), ";": first_line.count(";"), ",": first_line.count(","),
              " ": len(re.findall(" +", first_line))}
    priority = {"\t": 4, ";": 3, ",": 2, " ": 1}
    eligible = [d for d, n in counts.items() if n >= (2 if d == " " else 1)]
    return max(eligible, key=lambda d: (counts[d], priority[d])) if eligible else ","


def test_plotjuggler_gets_a_series_per_column_in_si_with_a_header_first_line(sim_log: Path, tmp_path: Path) -> None:
    # As the log is, PlotJuggler's loader would take '# hpsctl log v2' for the header, split at spaces.
    assert _plotjuggler_delimiter(sim_log.read_text().splitlines()[0]) == " "
    out = tmp_path / "pj.csv"
    r = hpsctl_here("export", str(sim_log), "--plotjuggler", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = out.read_text().splitlines()
    assert _plotjuggler_delimiter(lines[0]) == "," and lines[0].split(",") == plotjuggler.columns()
    assert lines[0].split(",")[0] == "time_s" and "time_s" in r.stderr
    rows = list(csv.DictReader(lines))
    stamps = [float(row["time_s"]) for row in rows]
    assert stamps == sorted(stamps)  # PlotJuggler warns about a time column that goes back
    start = json.loads(sim_log.read_text().splitlines()[1].removeprefix("# meta: "))["started_utc"]
    assert abs(stamps[0] - dt.datetime.fromisoformat(start).timestamp()) < 1.0  # seconds since 1970, as the MCAP
    # One series per counter: the IMU's 8-bit counter alone in /imu/seq, never the command's 32-bit one.
    logged = [row for row in _rows(sim_log) if row["kind"] == "imu"]
    seqs = [int(row["/imu/seq"]) for row in rows if row["/imu/seq"]]
    assert seqs == [int(row["seq"]) for row in logged] and max(seqs) <= 255
    # The gyro in rad/s: the raw counts at 8.75 mdps per count (+-245 dps), this run being uncalibrated.
    gyro = [float(row["/imu/angular_velocity_rad_s/x"]) for row in rows if row["/imu/seq"]]
    for value, row in zip(gyro, logged, strict=True):
        assert math.isclose(value, math.radians(int(row["gx_raw"]) * 8.75e-3), rel_tol=1e-9, abs_tol=1e-12)
    # STATUS decoded into numbers, text kept as text, each column only on its own topic's rows.
    assert any(row["/link/board_crc_errors"] == "0" for row in rows)
    assert any(row["/events/message"].startswith("HELLO from board") for row in rows)
    for row in rows:
        topics = {name.split("/")[1] for name, value in row.items() if name != "time_s" and value}
        assert len(topics) == 1, row
    # The layout in docs plots columns this file has, each with points.
    curves = [c.get("name") for c in ElementTree.parse(ROOT / "docs" / "plotjuggler-layout.xml").iter("curve")]
    assert curves and all(any(row[name] for row in rows) for name in curves), curves


def test_run_records_the_same_topics_live_beside_the_csv(tmp_path: Path) -> None:
    log, live, exported = tmp_path / "run.csv", tmp_path / "live.mcap", tmp_path / "exported.mcap"
    r = hpsctl_here("run", "--fast", "--duration", "5", "--log", str(log), "--mcap", str(live), "--no-calibration",
                    "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["mcap"] == str(live) and s["mcap_error"] is None
    folder = tmp_path / "logs"
    folder.mkdir()
    r = hpsctl_here("run", "--fast", "--duration", "1", "--log", f"{folder}/", "--mcap", f"{folder}/", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    made = sorted(p.suffix for p in folder.iterdir())
    assert made == [".csv", ".mcap"] and len({p.stem for p in folder.iterdir()}) == 1  # a folder: the log's name
    r = hpsctl_here("export", str(log), "--mcap", str(exported), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    recorded, converted = _read_mcap(live), _read_mcap(exported)
    assert set(recorded) == set(TOPICS) - {"/gps"}  # no --gps in this run
    assert recorded == converted  # the CSV is the source of truth: the live file is what it converts to


@pytest.mark.parametrize("case", ["no log", "the log's path", "no mcap library"])
def test_run_mcap_refusals_are_one_line(case: str, tmp_path: Path) -> None:
    if case == "no log":
        r = hpsctl_here("run", "--fast", "--duration", "1", "--no-log", "--mcap", "x.mcap", cwd=tmp_path)
    elif case == "the log's path":
        r = hpsctl_here("run", "--fast", "--duration", "1", "--log", "x.csv", "--mcap", "x.csv", cwd=tmp_path)
    else:
        r = _without(tmp_path, ("mcap",), "run", "--fast", "--duration", "1", "--log", "x.csv", "--mcap", "x.mcap")
    assert r.returncode == 1, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
    assert {"no log": "drop --no-log", "the log's path": "e.g. x.mcap",
            "no mcap library": "pip install -e '.[export]'"}[case] in r.stderr
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "x.csv").exists()


@pytest.mark.usefixtures("free_roll_not_read")
def test_imu_is_in_the_vehicle_frame_with_the_recorded_mounting(tmp_path: Path) -> None:
    """A board mounted turned round (yaw 180) sends x and y negated; the export turns them back with the
    mounting the log recorded, as the station does, so the hull's roll rate reads as on a board mounted straight
    (but for the simulated gyro's bias, which is the board's and turns with it: a constant difference)."""
    rates = []
    for name, yaw in (("straight", 0.0), ("turned", 180.0)):
        log, out = tmp_path / f"{name}.csv", tmp_path / f"{name}.mcap"
        # open loop, released from a roll: the same motion whatever the estimator makes of the board
        r = hpsctl_here("run", "--fast", "--duration", "5", "--log", str(log), "--no-calibration", "--open-loop",
                        "--scenario", "initial-roll", "--set", f"mounting.board_to_vehicle_rpy_deg=[0.0, 0.0, {yaw}]",
                        cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert hpsctl_here("export", str(log), "--mcap", str(out), cwd=tmp_path).returncode == 0
        rates.append({d["board_time_us"]: d["angular_velocity_rad_s"]["x"] for _, d in _read_mcap(out)["/imu"]})
    straight, turned = rates
    both = straight.keys() & turned.keys()
    assert len(both) > 400
    diffs = sorted(straight[t] - turned[t] for t in both)
    swing = max(straight[t] for t in both) - min(straight[t] for t in both)
    assert swing > 0.1
    assert max(abs(d - diffs[len(diffs) // 2]) for d in diffs) < 0.05 * swing


def _wait(condition: Callable[[], bool], timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def test_a_live_mcap_whose_disk_fills_keeps_its_committed_chunks(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 24: the recorder's OSError was its only trace. Now the file ends at its last whole chunk, the rows in
    it and the rows lost are counted, and close() raises nothing."""
    from mcap.exceptions import EndOfFile
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    from hpsctl.log import mcap_writer

    monkeypatch.setattr(mcap_writer, "COMMIT_EVERY_S", 0.0)  # a chunk every drain: several before the disk fills
    cfg = load_config()
    rows = ListLog()
    simulate_run(cfg, "prop-torque", 6.0, log=rows)
    path = tmp_path / "live.mcap"
    rec = mcap_writer.McapRecorder(path, config=cfg, calibration=None, start_ns=0, meta={},
                                   opener=lambda p: FullAfter(p, 60_000))
    quarter = len(rows.rows) // 4
    for row in rows.rows[:quarter]:
        rec.write(row)
    _wait(lambda: rec.rows > 0)
    for row in rows.rows[quarter:]:
        rec.write(row)
    _wait(lambda: rec.error is not None)
    rec.close()
    assert rec.error == os.strerror(errno.ENOSPC) and rec.failed_at is not None
    assert rec.rows > 0 and rec.rows_lost > 0 and rec.rows + rec.rows_lost + rec.skipped_rows == len(rows.rows)
    assert rec.warning is not None and "CSV log is unaffected" in rec.warning
    read = 0
    with open(path, "rb") as f:  # no summary or footer: read as a stream, it ends after the last whole chunk
        try:
            for record in StreamReader(f).records:
                read += isinstance(record, Message)
        except EndOfFile:
            pass
    assert read == rec.messages > 0 and path.stat().st_size <= 60_000


def test_a_killed_run_loses_at_most_about_half_a_second_of_its_mcap(tmp_path: Path) -> None:
    from mcap.exceptions import EndOfFile
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    log, live = tmp_path / "run.csv", tmp_path / "live.mcap"
    p = subprocess.Popen([sys.executable, "-m", "hpsctl", "run", "--link", "sim", "--duration", "60", "--no-dashboard",
                          "--no-calibration", "--log", str(log), "--mcap", str(live)], cwd=tmp_path,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait(lambda: live.exists() and live.stat().st_size > 0, timeout_s=60)
        grew_at: list[float] = []
        sizes = [live.stat().st_size]
        while len(grew_at) < 6:  # the file grows at each committed chunk
            _wait(lambda: live.stat().st_size != sizes[-1], timeout_s=10)
            sizes.append(live.stat().st_size)
            grew_at.append(time.monotonic())
        killed_at = time.time()
        p.kill()
    finally:
        p.kill()
        p.wait()
    gaps = sorted(b - a for a, b in itertools.pairwise(grew_at))
    assert gaps[len(gaps) // 2] < 0.75, gaps  # chunks twice a second, not once
    last_ns = 0
    with open(live, "rb") as f:  # no summary: a streaming reader takes every whole chunk
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Message):
                    last_ns = max(last_ns, record.log_time)
        except EndOfFile:
            pass
    assert 0 < killed_at - last_ns / 1e9 < 1.5  # half a second of chunk, a drain, and a busy machine's delays


def test_a_live_mcap_whose_start_does_not_fit_is_refused(tmp_path: Path) -> None:
    from hpsctl.log.mcap_writer import McapRecorder

    path = tmp_path / "live.mcap"
    with pytest.raises(HpsctlError, match=r"cannot write the start of .*No space left on device.*--mcap"):
        McapRecorder(path, config=load_config(), calibration=None, start_ns=0, meta={"x": "y" * 400},
                     opener=lambda p: FullAfter(p, 100))
    assert not path.exists()
