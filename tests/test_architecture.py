"""The layers of docs/architecture.md, checked on the source: no module imports a layer above its own.

Each folder under hpsctl/ is one layer's (LAYERS); a folder this test does not know fails it, so a new one is
placed on purpose, and every module has to be named in the doc, so the doc stays true."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "hpsctl"

# Lowest first. Core: pure, deterministic, no I/O, threads or wall clock. Model: the simulated vehicle and
# board, and the analysis of that model, pure as well. Shell: links, logs, the loop and what runs around it.
# Commands: the CLI and what each command does.
LAYERS: dict[str, tuple[str, ...]] = {
    "core": ("core",),
    "model": ("sim",),
    "shell": ("links", "log", "runtime"),
    "commands": ("commands", "__main__"),
}
RANK = {folder: rank for rank, (_, folders) in enumerate(LAYERS.items()) for folder in folders}
PURE = ("core", "sim")  # the layers that may not touch a clock, a thread or a file
IMPURE_MODULES = ("threading", "time", "socket", "serial", "asyncio", "subprocess", "select", "os", "pathlib")


def _folder(path: Path) -> str:
    """The first name under hpsctl/: a layer's folder, or __main__."""
    return path.relative_to(ROOT).with_suffix("").parts[0]


def _imports(path: Path) -> list[str]:
    """The absolute dotted names `path` imports (relative imports resolved)."""
    package = ["hpsctl", *path.relative_to(ROOT).parent.parts]
    names: list[str] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            base = package[: len(package) - (node.level - 1)] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            names += [module] if node.module else [f"{module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names += [a.name for a in node.names]
    return names


def _sources() -> list[Path]:
    return sorted(p for p in ROOT.rglob("*.py") if p.parent != ROOT or p.name == "__main__.py")


def test_every_module_is_in_a_layer_and_imports_none_above_it() -> None:
    unplaced = sorted({_folder(p) for p in _sources()} - set(RANK))
    assert not unplaced, f"place these folders in tests/test_architecture.py and docs/architecture.md: {unplaced}"
    upward = []
    for path in _sources():
        own = _folder(path)
        for name in _imports(path):
            parts = name.split(".")
            if parts[0] == "hpsctl" and len(parts) > 1 and RANK.get(parts[1], -1) > RANK[own]:
                upward.append(f"{path.relative_to(ROOT)} ({own}) imports {name}")
    assert not upward, upward


def test_the_pure_layers_import_no_clock_thread_or_io() -> None:
    impure = [f"{p.relative_to(ROOT)} imports {name}" for p in _sources() if _folder(p) in PURE
              for name in _imports(p) if name.split(".")[0] in IMPURE_MODULES]
    assert not impure, impure


def test_the_doc_names_every_folder_and_module() -> None:
    doc = (ROOT.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    folders = [f for names in LAYERS.values() for f in names if f != "__main__" and f"`{f}/`" not in doc]
    assert not folders, f"docs/architecture.md does not name these folders: {folders}"
    modules = sorted({p.stem for p in _sources() if p.stem not in ("__init__", "__main__")})
    missing = [m for m in modules if f"`{m}`" not in doc]
    assert not missing, f"docs/architecture.md does not name these modules: {missing}"
