"""What a controller is given at each flight-computer tick, and the Controller protocol.

Two distinct views: :class:`TrueState` is what :func:`rocket_env.sim.simulate` passes (the
simulator's true states); :class:`SensedState` is what the env core passes
(:func:`rocket_env.envs.rollout.rollout`): sensed attitude and rate, the setpoint and the env's
observation vector, no velocities. Both carry the fields a classical controller reads
(``t_s``, ``theta_rad``, ``q_rad_s``, ``actuator_rad``, ``active``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass
class Observation:
    """What the flight computer sees at one tick, batched over N rockets (S0-CTRL-2).

    :func:`simulate` passes the true states. Flown through the env core
    (:func:`rocket_env.envs.rollout.rollout`), ``theta_rad`` and ``q_rad_s`` are the sensed
    attitude and gyro rate, ``setpoint_rad`` is each rocket's own setpoint program at ``t_s``
    (controllers use it instead of their own program when it is given) and ``features`` is the
    env's observation vector (N, OBS_DIM), for learned policies. The velocity fields are zero
    there: a flight computer does not know them.
    """

    t_s: float
    theta_rad: np.ndarray
    q_rad_s: np.ndarray
    altitude_m: np.ndarray
    vx_m_s: np.ndarray
    vz_m_s: np.ndarray
    actuator_rad: np.ndarray
    active: np.ndarray
    setpoint_rad: np.ndarray | None = None
    features: np.ndarray | None = None


class Controller(Protocol):
    """Anything that flies the rocket: ``reset`` before a flight, ``act`` at every flight-computer tick
    returning the actuator command (rad, mount or fin angle before the reduction), shape (N,)."""

    def reset(self, n: int) -> None: ...

    def act(self, obs: Observation) -> np.ndarray: ...


