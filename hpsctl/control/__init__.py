"""Roll control: deadband, PID, cascade, the published baselines (thesis, PX4), and the fin mixer.

Sign convention (the one place it is defined): vehicle frame x forward,
y starboard, z down. Positive roll is starboard-down. A positive coupled fin
deflection delta puts the port fin trailing-edge down (+delta) and the
starboard fin trailing-edge up (-delta), which makes a positive rolling
moment. A controller therefore answers positive roll with negative delta.
"""

from .cascade import CascadeController
from .controller import Controller, ControlOutput
from .deadband import Deadband
from .mixer import FinMixer
from .pid import RatePid
from .px4 import Px4UuvPd
from .thesis import ThesisPid

__all__ = ["CascadeController", "ControlOutput", "Controller", "Deadband", "FinMixer", "Px4UuvPd",
           "RatePid", "ThesisPid"]
