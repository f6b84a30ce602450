"""The README and docs say what the code does."""

from __future__ import annotations

import re
import select
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from hpsctl.core.config import reference_markdown
from tests.commands.test_progress import bar_drawn
from tests.conftest import ROOT, cores_per_worker, hpsctl_here, hpsctl_on_a_terminal

README = (ROOT / "README.md").read_text()


def _blocks() -> list[str]:
    return re.findall(r"```sh\n(.*?)```", README, re.S)


def test_readme_opens_with_the_two_setup_commands_and_ci_runs_the_second() -> None:
    install_run, test = (b.strip() for b in _blocks()[:2])
    assert "pip install -e ." in install_run and "hpsctl run" in install_run
    assert "pytest" in test
    assert test in (ROOT / ".ci" / "run").read_text()


def _readme_hpsctl_commands() -> list[list[str]]:
    cmds = []
    for block in _blocks()[2:]:
        for line in block.splitlines():
            line = line.split("#")[0].strip()
            if line.startswith(".venv/bin/hpsctl"):
                cmds.append(shlex.split(line)[1:])
    return cmds


# A file a README command names: a later command that names it too reads what the earlier one wrote.
_FILE = re.compile(r"[\w.-]+\.(?:csv|png|toml|mcap|parquet|tlog)")


def _readme_chains() -> list[list[list[str]]]:
    """The README's hpsctl commands in groups, each in the README's order: a command that names a file an
    earlier one named (`replay session.csv` after `run ... --log session.csv`) is in that one's group. The
    groups are independent, so the suite's workers run them side by side (together they were its longest
    test, about 2 minutes of CPU in one)."""
    chains: list[tuple[set[str], list[list[str]]]] = []
    for args in _readme_hpsctl_commands():
        files = {a for a in args if _FILE.fullmatch(a)}
        joined = [c for c in chains if c[0] & files]
        merged: tuple[set[str], list[list[str]]] = (set(files), [])
        for c in joined:  # in the README's order: each group only ever grows at its end
            merged[0].update(c[0])
            merged[1].extend(c[1])
            chains.remove(c)
        merged[1].append(args)
        chains.append(merged)
    return [cmds for _, cmds in chains]


def test_the_readme_commands_fall_into_independent_groups() -> None:
    """Every README command is in exactly one group, and a command that reads a file runs after the one that
    wrote it."""
    chains = _readme_chains()
    assert sorted(map(tuple, (c for chain in chains for c in chain))) == sorted(map(tuple, _readme_hpsctl_commands()))
    assert len(chains) >= 5
    by_first = {" ".join(chain[0]): chain for chain in chains}
    session = by_first["run --fast --duration 60 --log session.csv"]
    assert [c[0] for c in session] == ["run", "replay", "replay", "replay", "export", "export", "export", "export"]
    identify = ["identify", "fin.csv", "--out", "model.toml", "--plot", "fin.png"]
    fin = next(chain for chain in chains if identify in chain)
    assert fin[0][0] == "run" and fin[-1] == ["analyze", "--suggest", "--config", "model.toml"]


def _progress_title(args: list[str]) -> str | None:
    """The progress a README command shows, for those that take more than about 2 s (issue 29 measured each):
    bench, analyze, identify, replay's plots, export --mcap, and the free-roll fit after run --open-loop."""
    if args[0] in ("bench", "analyze", "identify"):
        return args[0]
    if args[0] == "replay" and ("--plot" in args or "--track" in args):
        return "replay"
    if args[0] == "export" and "--mcap" in args:
        return "export"
    if args[0] == "run" and "--open-loop" in args and not any(a.startswith("--excite") for a in args):
        return "fitting the free roll"
    return None


def test_each_kind_of_slow_readme_command_is_checked_for_its_progress() -> None:
    titles = [t for t in map(_progress_title, _readme_hpsctl_commands()) if t is not None]
    assert set(titles) == {"bench", "analyze", "identify", "replay", "export", "fitting the free roll"}, titles
    assert len(titles) >= 10


@pytest.mark.parametrize("chain", _readme_chains(), ids=lambda chain: " ".join(chain[0]))
def test_every_readme_hpsctl_command_works(chain: list[list[str]], tmp_path: Path) -> None:
    """Each README command does what it says; each that takes more than about 2 s shows its progress bar with the
    time left on a terminal (a real pseudo-terminal: its stdin, stdout and stderr)."""
    assert len(_readme_hpsctl_commands()) >= 5
    for args in chain:
        # The README's port for --foxglove is Foxglove's default; here any free one, as other suites may run at once.
        args = ["127.0.0.1:0" if args[i - 1 : i] == ["--foxglove"] else a for i, a in enumerate(args)]
        args = [str(ROOT / a) if a.startswith("configs/") else a for a in args]
        if (args[0] == "bench" or "--sweep" in args) and "--workers" not in args:
            # all cores, the README's default, less the cores the suite's other workers fill: the same results
            # (tests/runtime/test_study.py), without a pool's start-up where it has no core to itself
            args = [*args, "--workers", str(cores_per_worker())]
        argv = [sys.executable, "-m", "hpsctl", *args]
        title = _progress_title(args)
        if title is not None:
            code, drawn = hpsctl_on_a_terminal(*args, cwd=tmp_path, timeout=120)
            assert code == 0 and "Traceback" not in drawn, (args, drawn[-3000:])
            assert bar_drawn(drawn, title), (args, drawn[-3000:])
            continue
        if args[0] != "run" or "--fast" in args:
            # the command's own function: what it does with the README's options and files is the point here, and
            # the process's start and exit are the terminal commands' above and tests/commands/test_cli.py's
            r = hpsctl_here(*args, cwd=tmp_path)
            assert r.returncode == 0 and "Traceback" not in r.stderr, (args, r.stderr)
            continue
        # real-time runs: start them, wait until they run (the status line), stop them like a user would
        p = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
        assert p.stderr is not None
        early = ""
        while "t=" not in early:
            assert select.select([p.stderr], [], [], 60)[0], (args, early)
            line = p.stderr.readline()
            assert line, (args, early)
            early += line
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=20)
        assert p.returncode == 0 and "Traceback" not in err, (args, early + err)
        assert "hpsctl run summary" in out
    _assert_ignored_by_the_clone(tmp_path)


def _assert_ignored_by_the_clone(folder: Path) -> None:
    """What the README's commands wrote (run here as in a clone's top folder) is what the clone's .gitignore
    ignores: a newcomer who follows the README keeps a clean `git status`."""
    written = sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())
    inside = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--is-inside-work-tree"], capture_output=True,
                            text=True)
    if not written or inside.stdout.strip() != "true":  # an unpacked release has no .git to ask
        return
    r = subprocess.run(["git", "-C", str(ROOT), "check-ignore", "--no-index", "--stdin"], input="\n".join(written),
                       capture_output=True, text=True)
    assert not set(written) - set(r.stdout.split()), sorted(set(written) - set(r.stdout.split()))


def test_config_reference_is_current() -> None:
    assert (ROOT / "docs" / "config.md").read_text().strip() == reference_markdown().strip()


def test_docs_links_exist() -> None:
    for target in re.findall(r"\]\(((?:docs|configs)/[^)#]*)", README):
        assert (ROOT / target).exists(), target


def _anchor(heading: str) -> str:
    """A heading's anchor as GitHub makes it: lower case, punctuation but `-` and `_` dropped, spaces to `-`."""
    return re.sub(r"[^\w\- ]", "", heading.replace("`", "").strip().lower()).replace(" ", "-")


def _headings(doc: Path) -> set[str]:
    return {m.group(1).replace("`", "").strip() for m in re.finditer(r"^#+ (.+)$", doc.read_text(), re.M)}


def _citing_files() -> list[Path]:
    roots = [ROOT / "README.md", ROOT / "setup.py", *(ROOT / "docs").glob("*.md"), *(ROOT / "configs").glob("*")]
    for folder in ("hpsctl", "tests", "benchmarks"):
        roots += (ROOT / folder).rglob("*.py")
    return [*roots, *(ROOT / ".ci").iterdir()]


def test_a_cited_section_of_a_doc_is_a_heading_it_has() -> None:
    """A link to a doc's section (its anchor) and a citation of one by its quoted heading, in the README, the docs,
    code comments, configs and CI, name a heading the doc has: a section renamed or folded away breaks here, not
    in front of a reader."""
    missing = []
    for path in _citing_files():
        text = re.sub(r"\s+", " ", path.read_text())
        here = path.parent if path.parent.name == "docs" else ROOT
        for doc, anchor in re.findall(r"\]\(((?:docs/)?[\w-]+\.md)#([^)]+)\)", text):
            target = (here / doc) if (here / doc).exists() else ROOT / "docs" / doc
            if anchor not in {_anchor(h) for h in _headings(target)}:
                missing.append(f"{path.relative_to(ROOT)}: {doc}#{anchor}")
        for doc, heading in re.findall(r"(docs/[\w-]+\.md),? \(?\"([^\"]+)\"", text):
            # a heading's first words name it too: "HEALTH" for "HEALTH (0x04), 18 bytes, 26 with a key"
            if not any(h == heading or h.startswith(heading + " ") for h in _headings(ROOT / doc)):
                missing.append(f"{path.relative_to(ROOT)}: {doc} \"{heading}\"")
    assert not missing, missing


DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "firmware" / "README.md"]
# a command word: at the start of a line or a prompt, or after && ; | (, not a module (-m hpsctl) or a file's name
_COMMAND = re.compile(r"(?:^|\$ |&& |; |\| |\()(?:[A-Z_]+=\S+ )*(\S*?)(hpsctl|pip|pytest|python)(?=\s|$)")


def test_every_console_command_in_the_docs_says_venv_bin() -> None:
    """With or without an active venv the docs' commands work as written: .venv/bin/ before each of hpsctl, pip,
    pytest and python (the bare pip of a GPS block went to the system's Python)."""
    bare = []
    for path in DOCS:
        for _, block in re.findall(r"```(sh|console|bash)\n(.*?)```", path.read_text(), re.S):
            for line in block.splitlines():
                for where, _word in _COMMAND.findall(line.split("#")[0]):
                    if where != ".venv/bin/":
                        bare.append(f"{path.relative_to(ROOT)}: {line}")
    assert not bare, "\n".join(bare)
    inline = [m for m in re.findall(r"`([^`]*\bpip install[^`]*)`", README) if ".venv/bin/pip" not in m]
    assert not inline, inline


def test_each_missing_extra_says_the_venvs_pip_as_the_help_does() -> None:
    from hpsctl.commands.cli import needs
    from hpsctl.core.errors import ANALYSIS_EXTRA, install_command
    from hpsctl.core.gps import GPS_EXTRA
    from hpsctl.links import ble_bumble
    from hpsctl.log import foxglove_server, mavlink, mcap_writer
    from hpsctl.runtime import gamepad

    said = {"analysis": ANALYSIS_EXTRA, "gps": GPS_EXTRA, "ble-hci": ble_bumble.INSTALL,
            "foxglove": foxglove_server.INSTALL, "mavlink": mavlink.INSTALL, "export": mcap_writer.INSTALL,
            "gamepad": gamepad.INSTALL}
    for extra, text in said.items():
        assert text.startswith(f".venv/bin/pip install -e '.[{extra}]'"), (extra, text)
        assert install_command(extra) in needs(extra)
    sources = [p.read_text() for p in (ROOT / "hpsctl").rglob("*.py")]
    assert not [s for s in sources if re.search(r"[^/]pip install -e '", s)]  # none spelt out without the venv


def test_the_docs_agree_on_what_the_throttle_does_to_the_simulated_hull() -> None:
    """README and docs/track.md disagreed (it sets the hull's speed; "not yet"), and docs/pilot.md still said
    the hull is at the new speed from the next step: the code pedals the power that holds the speed, which the
    hull reaches at its surge time constant (SimBoard.set_water_speed_m_s)."""
    from hpsctl.sim.board import SimBoard

    assert "surge time constant" in (SimBoard.set_water_speed_m_s.__doc__ or "")
    for path in (ROOT / "README.md", ROOT / "docs" / "track.md", ROOT / "docs" / "pilot.md"):
        text = " ".join(path.read_text().split())
        assert "not yet the simulated hull" not in text and "no surge dynamics" not in text, path
        claims = [s for s in re.split(r"(?<=\.)\s", text) if "throttle" in s and "surge time constant" in s]
        assert claims, path


def test_the_readmes_replay_comment_names_a_figure_replay_prints() -> None:
    from hpsctl.commands.replay import SUMMARY_ROWS

    said = re.search(r"replay session\.csv +# the same commands again: (.+) 0\n", README)
    assert said is not None and said[1] in {label for _, label, _ in SUMMARY_ROWS} | {
        label.removesuffix(" from the log") for _, label, _ in SUMMARY_ROWS}, said
