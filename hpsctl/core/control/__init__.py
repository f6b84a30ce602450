"""Roll control: deadband, PID, cascade, the published baselines (thesis, PX4), and the fin mixer.

Sign convention (the one place it is defined): vehicle frame x forward,
y starboard, z down. Positive roll is starboard-down. A positive coupled fin
deflection delta puts the port fin trailing-edge down (+delta) and the
starboard fin trailing-edge up (-delta), which makes a positive rolling
moment. A controller therefore answers positive roll with negative delta.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hpsctl.core.control.cascade import CascadeController
    from hpsctl.core.control.controller import Controller, ControlOutput
    from hpsctl.core.control.deadband import Deadband
    from hpsctl.core.control.mixer import FinMixer
    from hpsctl.core.control.pid import RatePid
    from hpsctl.core.control.px4 import Px4UuvPd
    from hpsctl.core.control.thesis import ThesisPid

_HOME = {"CascadeController": "cascade", "Controller": "controller", "ControlOutput": "controller",
         "Deadband": "deadband", "FinMixer": "mixer", "RatePid": "pid", "Px4UuvPd": "px4", "ThesisPid": "thesis"}
__all__ = ["CascadeController", "ControlOutput", "Controller", "Deadband", "FinMixer", "Px4UuvPd",
           "RatePid", "ThesisPid"]


def __getattr__(name: str) -> Any:
    """Each class from its module when asked for: the names (core.control.names) cost the CLI's start nothing."""
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{home}"), name)
