"""The lumped Jinki hand plant, by concern.

- ``params``     the typed parameter model (names, defaults, checks, the documentation ``graspsim blocks`` shows)
- ``physics``    the equations, written once: kinematics, sub-stepped dynamics, contact, sensors
- ``codegen``    rewrites the description into scalar kernel functions over one member (interpreted or compiled by
                 numba, the same bits), every number read from the block's params
- ``state``      the state layout (the block's ``state_names``)
- ``draws``      the random draws (truncated by resampling) and their streams
- ``kinematics`` finger kinematics in numpy, ``nominal`` the nominal model for controllers
- ``plant``      the HandPlant block and its tick logic (the update kernel)

docs/model.md states the equations and parameters.
"""

from . import nominal
from .kinematics import FINGER_BASES, finger_kinematics
from .plant import HandPlant

__all__ = ["HandPlant", "FINGER_BASES", "finger_kinematics"]
