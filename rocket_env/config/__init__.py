"""Validated, typed descriptions of a rocket: its body, fins, actuator, motor and environment.

:func:`load_rocket` reads a rocket TOML file into a frozen :class:`Rocket` (SI units, radians);
:mod:`~rocket_env.config.motor` reads RASP ``.eng`` and thrustcurve CSV motor files.
"""

from rocket_env.config.motor import Motor, MotorFileError, load_motor
from rocket_env.config.rocket import *  # noqa: F403  (the public names listed in rocket.__all__)
from rocket_env.config.rocket import __all__ as _rocket_all

__all__ = ["Motor", "MotorFileError", "load_motor", *_rocket_all]
