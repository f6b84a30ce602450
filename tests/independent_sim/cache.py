"""Sessions written once and kept: the logs depend only on this package's code, hpsctl's version and defaults and the
seed, so a cache under the temporary directory, keyed by those, serves every later test run."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from hpsctl import __version__
from hpsctl.core.config import Config, to_dict
from tests.independent_sim.session import Session, without_nuisances, write_session
from tests.independent_sim.truth import World, draw

HERE = Path(__file__).parent


def cache_root() -> Path:
    # the logs record the config the station ran with, the team's on hpsctl's defaults: a default's change is theirs
    digest = hashlib.sha256(__version__.encode() + json.dumps(to_dict(Config()), sort_keys=True).encode())
    for source in sorted(HERE.glob("*.py")):
        if source.name.startswith("test_"):
            continue  # the simulator's own physics tests do not change its logs
        digest.update(source.name.encode() + source.read_bytes())
    return Path(tempfile.gettempdir()) / "hpsctl-independent-sim" / digest.hexdigest()[:16]


def _name(seed: int, clean: bool, world: World) -> str:
    return f"{world.value}-seed{seed}-{'clean' if clean else 'nuisances'}"


def _load(directory: Path, seed: int, clean: bool, world: World) -> Session | None:
    marker = directory / "session.json"
    if not marker.exists():
        return None
    data = json.loads(marker.read_text(encoding="utf-8"))
    truth = draw(seed, world=world)
    return Session(directory=directory, truth=without_nuisances(truth) if clean else truth,
                   config=directory / "team.toml",
                   calibration=directory / "calibration.toml" if data["calibration"] else None,
                   incline=directory / "incline.csv", decays=tuple(directory / n for n in data["decays"]),
                   fin=directory / "fin.csv", weight_kg=data["weight_kg"], shift_m=data["shift_m"],
                   expected=data["expected"])


def _write(root: Path, seed: int, clean: bool, world: World) -> None:
    final = root / _name(seed, clean, world)
    if (final / "session.json").exists():
        return
    work = Path(tempfile.mkdtemp(prefix=_name(seed, clean, world) + "-", dir=root))
    s = write_session(work, draw(seed, world=world), clean=clean)
    (work / "session.json").write_text(json.dumps({
        "calibration": s.calibration is not None, "decays": [p.name for p in s.decays], "weight_kg": s.weight_kg,
        "shift_m": s.shift_m, "expected": s.expected}), encoding="utf-8")
    try:
        os.rename(work, final)  # whole or not at all: another process may have written it meanwhile
    except OSError:
        shutil.rmtree(work, ignore_errors=True)


def sessions(draws: list[tuple[int, bool]], *, workers: int = 2,
             world: World = World.QUASI_STEADY) -> list[Session]:
    """The sessions of (seed, clean) pairs in `world`, written where missing (in `workers` processes)."""
    root = cache_root()
    root.mkdir(parents=True, exist_ok=True)
    missing = [(s, c) for s, c in draws if _load(root / _name(s, c, world), s, c, world) is None]
    if len(missing) > 1 and workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            list(pool.map(_write, [root] * len(missing), *zip(*missing, strict=True), [world] * len(missing)))
    else:
        for s, c in missing:
            _write(root, s, c, world)
    out = []
    for s, c in draws:
        session = _load(root / _name(s, c, world), s, c, world)
        assert session is not None
        out.append(session)
    return out
