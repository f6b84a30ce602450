"""Roll control: deadband, PID, cascade, the published baselines (thesis, PX4), and the fin mixer.

Sign convention (the one place it is defined): vehicle frame x forward,
y starboard, z down. Positive roll is starboard-down. A positive coupled fin
deflection delta puts the port fin trailing-edge down (+delta) and the
starboard fin trailing-edge up (-delta), which makes a positive rolling
moment. A controller therefore answers positive roll with negative delta.
"""

from hpsctl.core.control.cascade import CascadeController
from hpsctl.core.control.controller import Controller, ControlOutput
from hpsctl.core.control.deadband import Deadband
from hpsctl.core.control.mixer import FinMixer
from hpsctl.core.control.pid import RatePid
from hpsctl.core.control.px4 import Px4UuvPd
from hpsctl.core.control.thesis import ThesisPid

__all__ = ["CascadeController", "ControlOutput", "Controller", "Deadband", "FinMixer", "Px4UuvPd",
           "RatePid", "ThesisPid"]
