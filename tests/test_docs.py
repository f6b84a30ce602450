"""The README and docs say what the code does."""

from __future__ import annotations

import re
import select
import shlex
import signal
import subprocess
import sys
from pathlib import Path

from hpsctl.core.config import reference_markdown
from tests.conftest import ROOT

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


def test_every_readme_hpsctl_command_works(tmp_path: Path) -> None:
    cmds = _readme_hpsctl_commands()
    assert len(cmds) >= 5
    for args in cmds:
        argv = [sys.executable, "-m", "hpsctl", *[str(ROOT / a) if a.startswith("configs/") else a
                                                  for a in args]]
        if args[0] != "run" or "--fast" in args:
            r = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=120)
            assert r.returncode == 0, (args, r.stderr)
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


def test_config_reference_is_current() -> None:
    assert (ROOT / "docs" / "config.md").read_text().strip() == reference_markdown().strip()


def test_docs_links_exist() -> None:
    for target in re.findall(r"\]\(((?:docs|configs)/[^)#]*)", README):
        assert (ROOT / target).exists(), target
