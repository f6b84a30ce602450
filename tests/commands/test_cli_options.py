"""Every option of every command: what --help shows of it is what the parser takes, each refusal is one line
naming the option and what it takes, and a value given twice is refused. In this process, parsing only: no
command runs (click's `make_context` parses without invoking; a refusal ends `main` before any work)."""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterator
from pathlib import Path

import click
import pytest

from hpsctl.commands.cli import JsonReport, app, main


def _commands(group: click.Group, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], click.Command]]:
    for name, command in group.commands.items():
        if isinstance(command, click.Group):
            yield from _commands(command, (*path, name))
        else:
            yield (*path, name), command


COMMANDS = dict(_commands(app))
OPTIONS = [(path, o) for path, command in COMMANDS.items() for o in command.params if isinstance(o, click.Option)]
NUMBERS = [(path, o) for path, o in OPTIONS if isinstance(o.type, (click.IntRange, click.FloatRange))]
CHOICES = [(path, o) for path, o in OPTIONS if isinstance(o.type, click.Choice)]
SINGLE = [(path, o) for path, o in OPTIONS if not o.is_flag and not o.multiple]
MANY = [(path, o) for path, o in OPTIONS if o.multiple]


@pytest.fixture(autouse=True)
def _nothing_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """A command that is not refused fails its test at once, rather than run (a run would go on until Ctrl-C)."""
    def ran(path: tuple[str, ...]) -> Callable[..., None]:
        def callback(**params: object) -> None:
            raise AssertionError(f"hpsctl {' '.join(path)} ran with {params}: nothing refused it")
        return callback

    for path, command in COMMANDS.items():
        monkeypatch.setattr(command, "callback", ran(path))


def _id(path: tuple[str, ...], option: click.Option) -> str:
    return f"{' '.join(path)} {option.opts[0]}"


def _ids(cases: list[tuple[tuple[str, ...], click.Option]]) -> list[str]:
    return [_id(*c) for c in cases]


def _arguments(command: click.Command) -> list[str]:
    """A value for each required argument (a log path), so that parsing gets as far as the options."""
    return ["x.csv" for p in command.params if isinstance(p, click.Argument) and p.required]


def _parse(path: tuple[str, ...], *args: str) -> dict[str, object]:
    """The command's parameters from ARGS, in a context with the CLI's settings: click keeps the help option it
    makes a command's first context with, so a context without `-h` left `hpsctl run -h` an unknown option to the
    help test after it in the same worker (a worker that started mid-file, under `--dist load`)."""
    command = COMMANDS[path]
    with command.make_context(path[-1], [*args, *_arguments(command)], **app.context_settings) as ctx:
        return ctx.params


def _refused(capsys: pytest.CaptureFixture[str], path: tuple[str, ...], *args: str) -> str:
    """The one line `hpsctl PATH ARGS` is refused with (exit 2, nothing on stdout)."""
    JsonReport.printed = False
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main([*path, *args, *_arguments(COMMANDS[path])])
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert e.value.code == 2 and not out and len(lines) == 1 and lines[0].startswith("hpsctl: error: "), err
    assert lines[0].endswith(f"(see 'hpsctl {' '.join(path)} --help')"), lines[0]
    return lines[0]


def _help(capsys: pytest.CaptureFixture[str], path: tuple[str, ...]) -> str:
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main([*path, "--help"])
    out, err = capsys.readouterr()
    assert e.value.code == 0 and not err
    return out


def test_the_commands_are_all_there_in_the_order_they_are_listed(capsys: pytest.CaptureFixture[str]) -> None:
    assert sorted(" ".join(p) for p in COMMANDS) == ["analyze", "bench control", "calibrate", "export", "identify",
                                                     "ports", "replay", "run", "scan", "simboard"]
    assert len(OPTIONS) > 80 and len(NUMBERS) >= 14 and len(CHOICES) >= 6
    listed = re.findall(r"^  (\w+)  ", _help(capsys, ()).partition("Commands:")[2], re.MULTILINE)
    assert listed == ["run", "calibrate", "replay", "export", "analyze", "identify", "simboard", "ports", "scan",
                      "bench"]


@pytest.mark.parametrize("path", list(COMMANDS), ids=[" ".join(p) for p in COMMANDS])
def test_help_shows_every_option_with_its_metavar_help_default_and_range(capsys: pytest.CaptureFixture[str],
                                                                        path: tuple[str, ...]) -> None:
    text = _help(capsys, path)
    flat = "".join(text.split())  # click wraps the help to the terminal, breaking words at a hyphen too
    defaults = _parse(path)
    arguments = [p for p in COMMANDS[path].params if isinstance(p, click.Argument)]
    for argument in arguments:  # under their own heading, with their help, before the options
        record = "".join(" ".join(argument.get_help_record(click.Context(COMMANDS[path]))).split())
        assert "".join(text.partition("Arguments:")[2].partition("Options:")[0].split()) == record, text
        assert f" {argument.make_metavar(click.Context(COMMANDS[path]))}" in text.splitlines()[0], text  # usage
    assert ("Arguments:" in text) == bool(arguments)
    for option in COMMANDS[path].params:
        if not isinstance(option, click.Option):
            continue
        default = defaults[option.name or ""]
        names = " / ".join(option.opts + option.secondary_opts)
        metavar = option.make_metavar(click.Context(COMMANDS[path]))
        shown = names if option.is_flag else f"{names} {metavar}"
        assert re.search(rf"^  {re.escape(shown)}(  | *$)", text, re.MULTILINE), (shown, text)
        assert option.help and "".join(option.help.split()) in flat, names
        extras = []
        if isinstance(option.show_default, str):  # a default said in words
            extras.append(f"default: {option.show_default}")
        elif option.secondary_opts:
            extras.append(f"default: {(option.opts if option.default else option.secondary_opts)[0][2:]}")
        elif default is not None and default is not False and default != ():
            extras.append(f"default: {default}")
        if isinstance(option.type, (click.IntRange, click.FloatRange)):
            extras.append(f"{option.type.min}<=x<={option.type.max}")
        if extras:
            assert "".join(f"[{'; '.join(extras)}]".split()) in flat, (names, extras)


@pytest.mark.parametrize(("path", "option"), NUMBERS, ids=_ids(NUMBERS))
def test_a_number_takes_both_ends_of_its_range_and_refuses_past_them(capsys: pytest.CaptureFixture[str],
                                                                     path: tuple[str, ...],
                                                                     option: click.Option) -> None:
    name, (lo, hi) = option.opts[0], (option.type.min, option.type.max)  # type: ignore[attr-defined]
    assert lo is not None and hi is not None, name
    kind = int if isinstance(option.type, click.IntRange) else float
    for end in (lo, hi):
        got = _parse(path, name, str(end))[option.name or ""]
        assert got == end and type(got) is kind, (name, end, got)
    step = 1 if kind is int else max(abs(lo), abs(hi), 1) * 1e-6
    for past in (lo - step, hi + step):
        line = _refused(capsys, path, name, str(past))
        assert f"Invalid value for '{name}': " in line and f"is not in the range {lo}<=x<={hi}." in line, line
    line = _refused(capsys, path, name, "abc")
    assert f"'{name}': 'abc' is not a valid {'integer' if kind is int else 'number'}." in line, line
    if kind is float:
        assert f"'{name}': nan is not a finite number" in _refused(capsys, path, name, "nan")
        for infinite in ("inf", "-inf"):
            assert "is not in the range" in _refused(capsys, path, name, infinite)
    default = _parse(path)[option.name or ""]
    assert default is None or (type(default) is kind and lo <= default <= hi), (name, default)


@pytest.mark.parametrize(("path", "option"), CHOICES, ids=_ids(CHOICES))
def test_a_choice_takes_each_of_its_choices_and_refuses_another_naming_them_all(
        capsys: pytest.CaptureFixture[str], path: tuple[str, ...], option: click.Option) -> None:
    name, choices = option.opts[0], list(option.type.choices)  # type: ignore[attr-defined]
    assert option.make_metavar(click.Context(COMMANDS[path])) == f"[{'|'.join(choices)}]"  # click's, listing them
    for choice in choices:
        assert _parse(path, name, choice)[option.name or ""] == ((choice,) if option.multiple else choice)
    line = _refused(capsys, path, name, choices[0].upper())  # choices are case-sensitive
    assert f"'{name}': '{choices[0].upper()}' is not one of {', '.join(map(repr, choices))}." in line, line


@pytest.mark.parametrize(("path", "option"), SINGLE, ids=_ids(SINGLE))
def test_a_single_value_option_given_twice_is_refused_naming_both(capsys: pytest.CaptureFixture[str],
                                                                  path: tuple[str, ...],
                                                                  option: click.Option) -> None:
    name = option.opts[0]
    line = _refused(capsys, path, name, "1", f"{name}=2")
    assert f"hpsctl: error: {name} given twice (1, then 2): give it once" in line, line


def test_a_value_that_may_be_left_out_is_not_taken_from_the_next_option(capsys: pytest.CaptureFixture[str]) -> None:
    assert _parse(("run",), "--gamepad")["gamepad"] == ""  # the first gamepad
    assert _parse(("run",), "--gamepad", "2", "--fast")["gamepad"] == "2"
    params = _parse(("run",), "--gamepad", "--seed", "3")
    assert (params["gamepad"], params["seed"]) == ("", 3)
    line = _refused(capsys, ("run",), "--gamepad", "--seed", "1", "--seed", "2")
    assert "--seed given twice (1, then 2)" in line, line
    line = _refused(capsys, ("run",), "--gamepad", "--gamepad", "1")
    assert "--gamepad given twice (without a value, then 1)" in line, line


@pytest.mark.parametrize(("path", "option"), MANY, ids=_ids(MANY))
def test_a_repeatable_option_keeps_every_value_in_order(path: tuple[str, ...], option: click.Option) -> None:
    name = option.opts[0]
    assert _parse(path)[option.name or ""] == ()
    b, a = option.type.choices[:2] if isinstance(option.type, click.Choice) else ("b=2", "a=1")
    assert _parse(path, name, b, f"{name}={a}", name, b)[option.name or ""] == (b, a, b)


def test_flags_and_their_negations_and_paths_parse_to_what_the_commands_take() -> None:
    for path, option in OPTIONS:
        key = option.name or ""
        if option.is_flag:
            assert _parse(path, option.opts[0])[key] is True and _parse(path)[key] is option.default, option.opts
            for negation in option.secondary_opts:
                assert _parse(path, option.opts[0], negation)[key] is False, negation
        elif isinstance(option.type, click.Path):
            assert _parse(path, option.opts[0], "some/where.csv")[key] == Path("some/where.csv")
    assert math.isclose(_parse(("run",), "--duration", "1e1")["duration"], 10.0)  # type: ignore[arg-type]


@pytest.mark.parametrize("path", [p for p, c in COMMANDS.items() if _arguments(c)], ids=" ".join)
def test_a_missing_argument_is_named_as_the_help_names_it(capsys: pytest.CaptureFixture[str],
                                                          path: tuple[str, ...]) -> None:
    (argument,) = (p for p in COMMANDS[path].params if isinstance(p, click.Argument))
    json_ = any("--json" in p.opts for p in COMMANDS[path].params)
    with pytest.raises(SystemExit) as e:
        main([*path, *(["--json"] if json_ else [])])
    out, err = capsys.readouterr()
    said = f"Missing argument '{argument.name}'."
    assert e.value.code == 2 and err == f"hpsctl: error: {said} (see 'hpsctl {' '.join(path)} --help')\n", err
    assert out == (f'{{"error": "{said}", "exit_code": 2}}\n' if json_ else "")  # --json: the refusal, as JSON


# A placeholder that names a type (typer's <list[str]>, <float range>, a {log} usage line, click's TEXT) where
# a user needs to be told what to write.
TYPE_NAME = re.compile(r"<[^>]*>|\{[^}]*\}|\b(?:str|int|float|bool|list|Path|TEXT|INTEGER|FLOAT|RANGE|BOOLEAN)\b")
EXTRAS = {**{(" ".join(p), o.opts[0]): "analysis" for p, o in OPTIONS if o.opts[0] in ("--plot", "--track")},
          ("run", "--mcap"): "export", ("run", "--foxglove"): "foxglove", ("run", "--gamepad"): "gamepad",
          ("run", "--gps"): "gps", ("run", "--mavlink"): "mavlink", ("run", "--hci"): "ble-hci",
          ("calibrate", "--hci"): "ble-hci", ("scan", "--hci"): "ble-hci", ("export", "--mcap"): "export",
          ("export", "--parquet"): "parquet", ("export", "--tlog"): "mavlink", ("bench control", "--dask"): "dask",
          ("replay", "--dask"): "dask"}


def _placeholders(text: str) -> list[str]:
    """The usage line's arguments and each option's or argument's left column, as the help shows them."""
    usage = text.splitlines()[0].partition("[OPTIONS]")[2]
    return [usage, *re.findall(r"^  (\S.*?)(?:  |$)", text, re.MULTILINE)]


@pytest.mark.parametrize("path", [(), ("bench",), *COMMANDS], ids=lambda p: " ".join(p) or "hpsctl")
def test_help_says_each_value_in_words_and_what_repeats_defaults_and_needs(capsys: pytest.CaptureFixture[str],
                                                                         path: tuple[str, ...]) -> None:
    text = _help(capsys, (*path, "--help"))
    assert _help(capsys, (*path, "-h")) == text  # click's short form too
    assert "-h, --help" in text
    placeholders = _placeholders(text)
    assert len(placeholders) > 1 and "--no-no-" not in text
    named_types = [p for p in placeholders if TYPE_NAME.search(re.sub(r"\[[\w-]+(\|[\w-]+)+\]", "", p))]  # not a choice
    assert not named_types, named_types
    flat = "".join(text.split())  # click wraps the help to the terminal, breaking words at a hyphen too
    for option in COMMANDS[path].params if path in COMMANDS else ():
        record = " ".join(option.get_help_record(click.Context(COMMANDS[path], show_default=True)) or ())
        assert "".join(record.split()) in flat, record
        assert ("Repeatable." in record) == option.multiple, record
        extra = EXTRAS.get((" ".join(path), option.opts[0]))
        said = re.findall(r"\[needs the (\S+) extra: \.venv/bin/pip install -e '\.\[(\S+)\]'\]", record)
        assert said == ([(extra, extra)] if extra else []), record


def test_the_defaults_the_help_says_in_words_are_the_configs_and_the_bench_scenarios_are_all_listed() -> None:
    from hpsctl.commands import bench, cli
    from hpsctl.core.config import Config

    c = Config()
    assert cli.RATE_DEFAULT.startswith(f"{c.loop.rate_hz:g} (") and "loop.rate_hz" in cli.RATE_DEFAULT
    assert cli.SPEED_DEFAULT.startswith(f"{c.vehicle.speed_m_s:g} (") and "vehicle.speed_m_s" in cli.SPEED_DEFAULT
    assert cli.CONTROLLER_DEFAULT.startswith(f"{c.control.controller} (")
    assert tuple(bench.SCENARIOS) == cli.BENCH_SCENARIOS


# One spelling per concept (issue 28 item 7), each old one still accepted. simboard's --udp HOST:PORT is now
# --host and --udp-port, the words run and calibrate use for the board's address and port; simboard's --control
# (its control lines on stdin) is --control-stdin, apart from run's --controller; bench control's --suggested is
# analyze's --suggest.
RENAMED = [
    (("simboard",), ["--udp", "10.0.0.2:0"], ["--host", "10.0.0.2", "--udp-port", "0"], "--udp",
     "--host HOST --udp-port PORT"),
    (("simboard",), ["--udp=127.0.0.1:5005"], ["--udp-port", "5005"], "--udp", "--host HOST --udp-port PORT"),
    (("simboard",), ["--serial-pty", "--control"], ["--serial-pty", "--control-stdin"], "--control",
     "--control-stdin"),
    (("bench", "control"), ["--suggested"], ["--suggest"], "--suggested", "--suggest"),
]


@pytest.mark.parametrize(("path", "old", "new", "name", "now"), RENAMED, ids=[" ".join(c[1]) for c in RENAMED])
def test_an_old_spelling_gives_what_the_new_one_gives_and_one_line_saying_so(
        capsys: pytest.CaptureFixture[str], path: tuple[str, ...], old: list[str], new: list[str], name: str,
        now: str) -> None:
    capsys.readouterr()
    assert _parse(path, *new) == _parse(path, *old)
    assert capsys.readouterr().err.splitlines() == [
        f"hpsctl: deprecated: {name} is now {now} (the old spelling still works, for now)"]


def test_an_old_spelling_that_cannot_be_read_is_its_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    for bad in ("nohost", "127.0.0.1:", "127.0.0.1:99999"):
        JsonReport.printed = False
        capsys.readouterr()
        with pytest.raises(SystemExit) as e:
            main(["simboard", "--udp", bad])
        lines = capsys.readouterr().err.splitlines()
        assert e.value.code == 1 and lines == [f"hpsctl: error: --udp {bad!r}: expected HOST:PORT, e.g. "
                                               "127.0.0.1:5005 (port 0: any free one, printed)"], lines
