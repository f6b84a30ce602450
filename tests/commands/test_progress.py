"""Long work shows progress (hpsctl/commands/progress.py): on a terminal a bar with the time left, piped one
line per finished part. The README's own slow commands are run under a pseudo-terminal in tests/project/test_docs.py
(test_every_readme_hpsctl_command_works); here the piped lines, in this process, on short versions of them."""

from __future__ import annotations

import os
import pty
import re
import threading
from pathlib import Path

from rich.console import Console

from hpsctl.commands.progress import Steps
from tests.conftest import cores_per_worker, hpsctl_here

PART = re.compile(r"^(\w[\w ]*): (.+) \((?:(\d+) %, )?(\d+\.\d) s\)$")


def bar_drawn(drawn: str, title: str) -> bool:
    """rich's bar (its line of U+2501), the time left (H:MM:SS, or -:--:-- before the first part) and the title."""
    return "━" in drawn and re.search(r"(\d+|-):(\d\d|--):(\d\d|--)", drawn) is not None and title in drawn


def _parts(err: str, title: str) -> list[tuple[str, int | None]]:
    found = [PART.match(line) for line in err.splitlines()]
    return [(m[2], None if m[3] is None else int(m[3])) for m in found if m and m[1] == title]


def test_on_a_terminal_a_bar_with_the_time_left_and_piped_a_line_per_part() -> None:
    master, slave = pty.openpty()
    drawn = bytearray()

    def read() -> None:
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # EIO: the other end closed
                return
            if not chunk:
                return
            drawn.extend(chunk)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    with os.fdopen(slave, "w", encoding="utf-8") as terminal:
        console = Console(file=terminal, width=100)
        assert console.is_terminal
        with Steps(console, "bench", 4) as steps:
            steps.done("sprint at 0.5 m/s: none")
            steps.done("sprint at 0.5 m/s: thesis", 3)
    reader.join(timeout=10)
    os.close(master)
    text = drawn.decode(errors="replace")
    assert bar_drawn(text, "bench"), text
    assert "sprint at 0.5 m/s: thesis" in text and not PART.search(text), text  # the bar, not the piped lines

    import io

    piped = io.StringIO()
    with Steps(Console(file=piped, width=80), "bench", 4) as steps:
        steps.done("sprint at 0.5 m/s: none")
        steps.done("sprint at 0.5 m/s: thesis", 3)
        steps.done("written by the caller", echo=False)
    assert _parts(piped.getvalue(), "bench") == [("sprint at 0.5 m/s: none", 25), ("sprint at 0.5 m/s: thesis", 100)]
    assert len(piped.getvalue().splitlines()) == 2


def test_the_slow_commands_piped_say_each_part_as_it_finishes(tmp_path: Path) -> None:
    # on the cores the suite's workers leave (`cores_per_worker`): in its process on 2 cores, where a pool only adds
    # its start-up; the parts are said as they finish either way (a pool's order: tests/runtime/test_study.py)
    r = hpsctl_here("bench", "control", "--scenario", "sprint", "--speeds", "0.5", "--seeds", "1", "--duration", "5",
                    "--workers", str(cores_per_worker()), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    parts = _parts(r.stderr, "bench")
    # each controller's run, python-control's import, each closed loop's margins: as each finished (on the
    # process pool, in the order they finish: the runs' and the margins' among themselves may change places)
    controllers = ("none", "thesis", "px4-uuv-pd", "cascade")
    names = [p for p, _ in parts]
    assert len(names) == 8 and names[4] == "python-control loaded", parts
    assert sorted(names[:4]) == sorted(f"sprint at 0.5 m/s: {c}" for c in controllers), parts
    assert sorted(names[5:]) == sorted(f"margins of {c} at 0.5 m/s" for c in controllers[1:]), parts
    shares = [s for _, s in parts]
    assert shares == sorted(shares) and shares[-1] == 100, shares  # type: ignore[type-var]

    r = hpsctl_here("analyze", "--plot", "bode.png", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert [p for p, _ in _parts(r.stderr, "analyze")] == ["python-control loaded", "margins and step responses",
                                                            "plot drawn: bode.png"], r.stderr

    r = hpsctl_here("run", "--fast", "--open-loop", "--scenario", "initial-roll", "--set", "sim.release_at_s=1",
                    "--duration", "6", "--log", "s.csv", "--no-calibration", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    fitted = _parts(r.stderr, "fitting the free roll")  # after "fins neutral": seconds of scipy
    assert [p for p, share in fitted] == ["the summary's free roll fitted"] and fitted[0][1] is None, r.stderr
    assert r.stderr.index("fins neutral") < r.stderr.index("fitting the free roll"), r.stderr
    r = hpsctl_here("replay", "s.csv", "--plot", "s.png", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    replayed = _parts(r.stderr, "replay")
    assert [p.split(" ", 1)[0] for p, _ in replayed] == ["replayed", "plot"] and replayed[-1][1] == 100, r.stderr
    r = hpsctl_here("replay", "s.csv", cwd=tmp_path)
    assert r.returncode == 0 and not _parts(r.stderr, "replay"), r.stderr  # a short replay: no progress to show

    r = hpsctl_here("export", "s.csv", "--mcap", "s.mcap", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert not _parts(r.stderr, "export") and r.stderr.count("wrote s.mcap") == 1, r.stderr  # its line is the part
