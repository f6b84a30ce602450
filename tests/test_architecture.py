"""The layers of docs/architecture.md, checked on the source: no module imports a layer above its own.

A module's layer is named in LAYERS; a module this test does not know fails it, so a new module has to be
placed on purpose (and the doc kept true)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "hpsctl"

# Lowest first. Core: pure, deterministic, no I/O, threads or wall clock. Model: the simulated vehicle and
# board, and the analysis of that model, pure as well. Shell: links, the loop, logs, the terminal.
# Commands: the CLI and what each command does.
LAYERS: dict[str, tuple[str, ...]] = {
    "core": ("protocol", "imu", "estimator", "control", "station", "session", "board_clock", "health", "config",
             "errors", "metrics", "free_roll", "keys", "topics", "excitation", "identify"),
    "model": ("sim", "analysis"),
    "shell": ("links", "loop", "clock", "signals", "log", "logfile", "replay", "calibration", "outputs",
              "dashboard", "plot", "mcap_log"),
    "commands": ("cli", "entry", "__main__", "run", "simboard", "simulate", "wizard", "bench", "analyze_cli",
                 "calibrate_cli", "replay_cli", "export", "export_cli"),
}
RANK = {name: rank for rank, (_, names) in enumerate(LAYERS.items()) for name in names}


def _top(path: Path) -> str:
    """The first name under hpsctl/: a module, or a package (control, sim, links)."""
    return path.relative_to(ROOT).with_suffix("").parts[0]


def _imported(path: Path) -> set[str]:
    """The first names under hpsctl of what `path` imports (relative or absolute)."""
    package = path.relative_to(ROOT).parent.parts
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(package[: len(package) - (node.level - 1)])
                parts = base + (node.module.split(".") if node.module else [])
                names.update([parts[0]] if parts else [a.name for a in node.names])
            elif node.module and node.module.split(".")[0] == "hpsctl":
                parts = node.module.split(".")[1:]
                names.update(parts[:1] or [a.name for a in node.names])
        elif isinstance(node, ast.Import):
            names.update(a.name.split(".")[1] for a in node.names if a.name.startswith("hpsctl."))
    return names - {"__version__"}


def test_every_module_has_a_layer_and_imports_none_above_it() -> None:
    sources = [p for p in ROOT.rglob("*.py") if p.name != "__init__.py" or p.parent != ROOT]
    unplaced = sorted({_top(p) for p in sources} - set(RANK))
    assert not unplaced, f"place these in tests/test_architecture.py and docs/architecture.md: {unplaced}"
    upward = []
    for path in sources:
        own = _top(path)
        for name in _imported(path):
            if name in RANK and RANK[name] > RANK[own]:
                upward.append(f"{path.relative_to(ROOT)} ({own}) imports {name}")
    assert not upward, upward


def test_the_doc_names_every_layer_the_test_knows() -> None:
    doc = (ROOT.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    missing = [f"{layer}: {name}" for layer, names in LAYERS.items() for name in names if f"`{name}`" not in doc]
    assert not missing, missing
