"""What the commands write and print: paths a user expects, every file reported, piped output whole,
every option honoured or refused, and exit codes that tell the truth."""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import free_roll_unfitted, hpsctl_here


def _one_line(r: subprocess.CompletedProcess[str], *words: str) -> str:
    assert r.returncode == 1, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("hpsctl: error")]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def short_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("outputs")
    log = d / "run.csv"
    r = hpsctl_here("run", "--fast", "--duration", "2", "--log", str(log), "--no-calibration", cwd=d)
    assert r.returncode == 0, r.stderr
    return log


def test_the_default_log_goes_into_a_logs_folder_made_on_the_first_run(tmp_path: Path) -> None:
    r = hpsctl_here("run", "--fast", "--duration", "1", "--no-calibration", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "logs").is_dir(), "the first run wrote a file named logs, not a folder of logs"
    made = list((tmp_path / "logs").glob("hpsctl-*.csv"))
    assert len(made) == 1 and made[0].read_text().startswith("# hpsctl log")


def test_log_dir_gets_a_timestamped_file_inside_and_every_file_written_is_reported(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    r = hpsctl_here("run", "--fast", "--duration", "1", "--log", str(logs), "--no-calibration", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    made = list(logs.glob("hpsctl-*.csv"))
    assert len(made) == 1 and not (tmp_path / "logs.1").exists()
    assert re.search(rf"^wrote {re.escape(str(made[0]))} \(\d+ rows\)$", r.stderr, re.M), r.stderr
    again = hpsctl_here("run", "--fast", "--duration", "1", "--log", str(made[0]), "--no-calibration", "--json",
                        cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    renamed = made[0].with_name(made[0].stem + ".1.csv")
    assert renamed.exists() and f"{made[0]} exists: writing {renamed} instead" in again.stderr  # said, with --json
    assert f"wrote {renamed}" in again.stderr
    assert json.loads(again.stdout)["log"] == str(renamed)


@pytest.mark.parametrize("plot", ["x.jpg2", "noext"])
def test_a_plot_format_is_checked_before_the_work(plot: str, short_log: Path, tmp_path: Path) -> None:
    _one_line(hpsctl_here("replay", str(short_log), "--plot", str(tmp_path / plot), cwd=tmp_path), "--plot")
    _one_line(hpsctl_here("analyze", "--plot", str(tmp_path / plot), cwd=tmp_path), "--plot")
    assert not list(tmp_path.iterdir())


def test_replay_out_names_its_own_option_and_writes_a_log_that_replays(short_log: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    _one_line(hpsctl_here("replay", str(short_log), "--out", str(blocker / "x.csv"), cwd=tmp_path), "--out")
    out = tmp_path / "again.csv"
    r = hpsctl_here("replay", str(short_log), "--out", str(out), "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert re.search(rf"^wrote {re.escape(str(out))} \(\d+ rows\)$", r.stderr, re.M), r.stderr
    kinds = {line.split(",")[1] for line in out.read_text().splitlines()[3:]}
    assert {"hello", "status", "event", "imu", "cmd"} <= kinds
    first = json.loads(r.stdout)
    second = hpsctl_here("replay", str(out), "--json", cwd=tmp_path)
    assert second.returncode == 0, second.stderr
    s = json.loads(second.stdout)
    assert s["samples"] == first["samples"] > 100 and s["max_command_diff_deg"] == 0


def test_piped_output_is_whole(tmp_path: Path) -> None:
    env_free = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}  # no COLUMNS: what a pipe gets
    # one speed: its table (about 136 columns) is as much wider than a pipe's default 80 as the four speeds' is,
    # for a quarter of their 25 s of CPU, in 5 s runs (the table's width is its labels', not the runs' length);
    # in the command's process (--workers 1: the same results as on a pool, tests/runtime/test_study.py), without
    # the pool's start-up (a third more CPU on a 2-core machine)
    bench = subprocess.run([sys.executable, "-m", "hpsctl", "bench", "control", "--scenario", "initial-roll",
                            "--seeds", "1", "--speeds", "0.5", "--duration", "5", "--workers", "1"],
                           capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env_free)
    assert bench.returncode == 0, bench.stderr
    assert "…" not in bench.stdout and re.search(r"│ cascade +│", bench.stdout), bench.stdout
    assert max(len(line) for line in bench.stdout.splitlines() if "│ cascade" in line) > 100
    suggest = subprocess.run([sys.executable, "-m", "hpsctl", "analyze", "--suggest"], capture_output=True,
                             text=True, timeout=120, cwd=tmp_path, env=env_free)
    assert suggest.returncode == 0, suggest.stderr
    sets = [ln for ln in suggest.stdout.splitlines() if "--set" in ln]
    assert len(sets) == 1 and sets[0].count("--set") == 4  # the suggested command line, on one line
    # the caption: each of its lines whole, from the first column, not centred and wrapped to the table's width
    lines = suggest.stdout.splitlines()
    for start, end in (("plant: inertia ", "from the fins)"), ("binding: the ", "before it goes unstable"),
                       ("closed-loop bandwidth ", " Hz"), ("roll step: rise ", " s")):
        assert any(ln.startswith(start) and ln.endswith(end) for ln in lines), (start, suggest.stdout)


def test_replays_table_has_labels_and_units_and_its_caption_whole_when_piped(short_log: Path, tmp_path: Path) -> None:
    r = hpsctl_here("replay", str(short_log), "--set", "control.inner.kp=1.5", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = {cells[0]: cells[1:] for cells in ([c.strip() for c in ln.strip("│").split("│")]
                                              for ln in r.stdout.splitlines() if ln.startswith("│"))}
    assert rows["mean roll"][-1] == "deg" and re.fullmatch(r"-?\d+\.\d{3}", rows["mean roll"][0]), rows
    assert rows["fin effort"][-1] == "deg s" and rows["duration"][-1] == "s", rows
    assert re.fullmatch(r"[+-]\d+\.\d{3}", rows["fin effort"][2]), rows  # the what-if's change, signed
    assert not any("_" in label for label in rows), rows  # no raw keys
    assert ("what-if: the same recorded motion with other settings; the vehicle's response to the new commands "
            "is not simulated") in r.stdout.splitlines(), r.stdout


@pytest.mark.parametrize(("args", "word"), [
    (["simboard", "--serial-pty", "--set", "sim.link_loss=0.2"], "simboard does not use sim.link_loss"),
    (["run", "--link", "udp", "--host", "127.0.0.1", "--set", "sim.pilot_power_w=3", "--no-log"],
     "run does not use sim.pilot_power_w"),
    (["analyze", "--set", "estimator.time_constant_s=2"], "analyze does not use estimator.time_constant_s"),
    (["bench", "control", "--set", "link.key_hex='00112233445566778899aabbccddeeff'"], "bench does not use link"),
])
def test_a_set_that_a_command_would_ignore_is_refused(args: list[str], word: str, tmp_path: Path) -> None:
    _one_line(hpsctl_here(*args, cwd=tmp_path), word)


def test_a_replay_what_if_of_the_simulator_is_refused(short_log: Path, tmp_path: Path) -> None:
    _one_line(hpsctl_here("replay", str(short_log), "--set", "vehicle.roll_inertia_kg_m2=20", cwd=tmp_path),
              "replay does not use vehicle.roll_inertia_kg_m2", "not simulated")


def test_a_vehicle_the_integrator_cannot_follow_is_refused_with_the_values(tmp_path: Path) -> None:
    # tiny fins, so that their added inertia does not rescue it
    _one_line(hpsctl_here("run", "--fast", "--duration", "5", "--no-log", "--set", "vehicle.roll_inertia_kg_m2=0.001",
                          "--set", "vehicle.roll_damping_n_m_s=1000", "--set", "fins.chord_m=0.005",
                          "--set", "fins.span_m=0.005", cwd=tmp_path),
              "too stiff", "roll_inertia_kg_m2 = 0.001", "roll_damping_n_m_s = 1000")


def test_a_run_without_samples_exits_non_zero_and_keeps_its_log(tmp_path: Path) -> None:
    log = tmp_path / "empty.csv"
    line = _one_line(hpsctl_here("run", "--fast", "--rate", "1", "--duration", "1", "--log", str(log), cwd=tmp_path),
                     "no samples")  # one tick a second: the board's answer to OPEN comes after the run
    assert str(log) in line and log.exists()


def test_calibrate_from_a_log_does_not_claim_a_pose_fit(short_log: Path, tmp_path: Path) -> None:
    r = hpsctl_here("calibrate", "--from-log", str(short_log), "--still-s", "1", "--out", str(tmp_path / "c.toml"),
                    cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "over 0 poses" not in r.stdout and "kept from before" in r.stdout


def _cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """hpsctl in this process (its start-up is not what these tests are about): exit code, stdout, stderr."""
    from hpsctl.commands.cli import JsonReport, main

    JsonReport.printed = False
    capsys.readouterr()
    try:
        main(list(args))
        code = 0
    except SystemExit as e:
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def decay_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("decay")
    log = d / "decay.csv"
    with free_roll_unfitted():  # its tests read the log
        r = hpsctl_here("run", "--fast", "--scenario", "decay", "--open-loop", "--duration", "10", "--log", str(log),
                        "--no-calibration", cwd=d)
    assert r.returncode == 0, r.stderr
    return log


# Every command that writes a file, with the --json key that names it ("" : the command has no --json).
WRITERS = [
    (["export", "{log}", "--plotjuggler", "{out}", "--json"], "pj.csv", "plotjuggler"),
    (["export", "{log}", "--mcap", "{out}", "--json"], "topics.mcap", "mcap"),
    (["export", "{log}", "--tlog", "{out}", "--json"], "run.tlog", "tlog"),
    (["replay", "{log}", "--out", "{out}", "--json"], "replayed.csv", "out"),
    (["replay", "{log}", "--plot", "{out}", "--json"], "replay.png", "plot"),
    (["replay", "{log}", "--track", "{out}", "--json"], "track.png", "track.png"),
    (["analyze", "--plot", "{out}", "--json"], "bode.png", "plot"),
    (["identify", "{decay}", "--test", "decay", "--out", "{out}", "--json"], "model.toml", "out"),
    (["identify", "{decay}", "--test", "decay", "--plot", "{out}", "--json"], "model.png", "plot"),
    (["bench", "control", "--scenario", "cruise", "--speeds", "0.5", "--seeds", "1", "--duration", "5",
      "--tradeoff", "0", "--workers", "1", "--plot", "{out}", "--json", "--set", "control.deadband_deg=2",
      "--set", "control.deadband_release_deg=0.5"], "tradeoff.png", "plot"),
]
# A run's log and MCAP are never replaced (no --force): a second run writes beside them, and says where.
RUN_WRITERS = [(["run", "--fast", "--duration", "1", "--no-calibration", "--log", "{out}", "--json"], "run.csv", "log"),
               (["run", "--fast", "--duration", "1", "--no-calibration", "--log", "{out}.csv", "--mcap", "{out}",
                 "--json"],
                "run.mcap", "mcap")]


def _json_path(stdout: str, key: str) -> str:
    data = json.loads(stdout)
    for part in key.split("."):
        data = data[part] if part in data else data[key]
        if part not in ("track",):
            break
    return str(data)


def _quick_drawings(monkeypatch: pytest.MonkeyPatch) -> None:
    """Which name a plot goes to is the point here, not the drawing (seconds each under matplotlib): all but
    replay --plot, drawn for real, write a stand-in file to the path they are given."""
    from hpsctl.commands import analyze, identify, plot

    def stand_in(*args: object) -> None:
        path = next(a for a in args if isinstance(a, Path))
        path.write_bytes(b"stand-in " + repr(args[0])[:40].encode())

    monkeypatch.setattr(analyze, "plot_analysis", stand_in)
    monkeypatch.setattr(analyze, "plot_tradeoff", stand_in)
    monkeypatch.setattr(identify, "plot_result", stand_in)
    monkeypatch.setattr(plot, "plot_track", stand_in)


def _studies_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where bench control's plot goes is the point here, not its simulations (6 s of CPU a call): its studies
    run for real on the first call and give the same results again on the second and the --force one."""
    from hpsctl.commands import analyze

    for name in ("run_bench", "robustness", "lean_tradeoff"):
        study = getattr(analyze, name)
        results: dict[str, Any] = {}

        def once(*args: object, _study: Any = study, _results: dict[str, Any] = results, **kwargs: object) -> Any:
            key = repr(([a for a in args if not callable(a)],  # the progress callback is new each call
                        sorted((k, v) for k, v in kwargs.items() if k not in ("progress", "executor"))))
            if key not in _results:
                _results[key] = _study(*args, **kwargs)
            return copy.deepcopy(_results[key])

        monkeypatch.setattr(analyze, name, once)


@pytest.mark.parametrize(("args", "name", "key"), WRITERS, ids=[" ".join(w[0][:3]) for w in WRITERS])
def test_an_existing_output_is_never_replaced_unless_forced(args: list[str], name: str, key: str, short_log: Path,
                                                            decay_log: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str],
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    _quick_drawings(monkeypatch)
    if args[0] == "bench":
        _studies_once(monkeypatch)
    if "--mcap" in args:
        pytest.importorskip("mcap")
    if "--tlog" in args:
        pytest.importorskip("pymavlink")
    path = tmp_path / "new" / name  # a missing folder: made, as for every output
    argv = [a.format(log=short_log, decay=decay_log, out=path) for a in args]
    code, out, err = _cli(capsys, *argv)
    assert code == 0, err
    first = path.read_bytes()
    assert first and f"wrote {path}" in err
    code, out, err = _cli(capsys, *argv)
    assert code == 0, err
    beside = path.with_name(f"{path.stem}.1{path.suffix}")
    assert path.read_bytes() == first, "the second run replaced the first one's file"
    assert beside.exists() and f"{path} exists: writing {beside} instead" in err, err
    assert f"wrote {beside}" in err
    if key:
        assert _json_path(out, key) == str(beside), out
    code, out, err = _cli(capsys, *argv, "--force")
    assert code == 0, err
    assert f"{path} exists: replacing it (--force)" in err and f"wrote {path}" in err, err
    assert not path.with_name(f"{path.stem}.2{path.suffix}").exists()
    if key:
        assert _json_path(out, key) == str(path), out


@pytest.mark.parametrize(("args", "name", "key"), RUN_WRITERS, ids=["run --log", "run --mcap"])
def test_a_second_run_writes_beside_the_first_ones_files(args: list[str], name: str, key: str, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    if "--mcap" in args:
        pytest.importorskip("mcap")
    path = tmp_path / "new" / name
    argv = [a.format(out=path) for a in args]
    code, out, err = _cli(capsys, *argv)
    assert code == 0, err
    first = path.read_bytes()
    assert first and f"wrote {path}" in err and json.loads(out)[key] == str(path)
    code, out, err = _cli(capsys, *argv)
    assert code == 0, err
    beside = path.with_name(f"{path.stem}.1{path.suffix}")
    assert path.read_bytes() == first and f"{path} exists: writing {beside} instead" in err, err
    assert f"wrote {beside}" in err and json.loads(out)[key] == str(beside)


def test_each_calibration_is_kept_under_its_own_backup_name(short_log: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cal" / "calibration.toml"
    code, _, err = _cli(capsys, "calibrate", "--yes", "--out", str(out))
    assert code == 0, err
    original = out.read_bytes()
    assert _cli(capsys, "calibrate", "--yes", "--out", str(out), "--seed", "3")[0] == 0
    second = out.read_bytes()
    code, stdout, err = _cli(capsys, "calibrate", "--yes", "--out", str(out), "--seed", "4")
    assert code == 0, err
    backups = [out.with_name("calibration.toml.bak"), out.with_name("calibration.toml.1.bak")]
    assert [b.read_bytes() for b in backups] == [original, second], "a later run lost the original calibration"
    assert f"kept the previous calibration as {backups[1]}" in stdout + err
    assert _cli(capsys, "calibrate", "--yes", "--out", str(out), "--force")[0] == 0
    assert not out.with_name("calibration.toml.2.bak").exists()


def test_a_device_given_as_an_output_is_written_as_such(short_log: Path, tmp_path: Path) -> None:
    def piped(*args: str) -> subprocess.CompletedProcess[str]:  # stdout a pipe: a FIFO, not a file
        return subprocess.run([sys.executable, "-m", "hpsctl", *args], cwd=tmp_path, capture_output=True,
                              text=True, timeout=60, check=False)

    r = piped("replay", str(short_log), "--out", "/dev/stdout")
    assert r.returncode == 0, r.stderr
    assert "# hpsctl log v2" in r.stdout and not list(tmp_path.iterdir()), r.stderr
    r = piped("export", str(short_log), "--plotjuggler", "/dev/stdout")
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0].startswith("time_s,/imu/") and not list(tmp_path.iterdir()), r.stdout[:200]
