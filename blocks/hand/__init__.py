"""The lumped Jinki hand plant, by concern.

- ``params``     the typed parameter model (names, defaults, checks, the documentation ``graspsim blocks`` shows)
- ``physics``    the equations, written once: kinematics, sub-stepped dynamics, contact, sensors
- ``codegen``    compiles the description into a float kernel (single runs) and a numpy kernel (ensembles)
- ``state``      the state layout
- ``draws``      the random draws (truncated by resampling) and their streams
- ``kinematics`` finger kinematics in numpy, ``nominal`` the nominal model for controllers
- ``plant``      the HandPlant block

docs/model.md states the equations and parameters.
"""

from . import nominal
from .kinematics import FINGER_BASES, finger_kinematics
from .plant import HandPlant

__all__ = ["HandPlant", "FINGER_BASES", "finger_kinematics"]
