"""The robot: model (1), its parameters, saturation (2) and a fixed-step integrator.

May import: numpy. Nothing else of the project: every other package builds on this one.
"""

__version__ = "0.1.0"

from plant_models.parameters import RobotParameters
from plant_models.robot import STATE_NAMES, STATE_UNITS, Robot, dynamics, rk4_advance, saturate

__all__ = ["STATE_NAMES", "STATE_UNITS", "Robot", "RobotParameters", "dynamics", "rk4_advance", "saturate"]
