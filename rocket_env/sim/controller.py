"""What a controller is given at each flight-computer tick, and the Controller protocol.

Two distinct views: :class:`TrueState` is what :func:`rocket_env.sim.simulate` passes (the
simulator's true states); :class:`SensedState` is what the env core passes
(:func:`rocket_env.envs.rollout.rollout`): sensed attitude and rate, the setpoint and the env's
observation vector, no velocities. Both carry the fields a classical controller reads
(``t_s``, ``theta_rad``, ``q_rad_s``, ``actuator_rad``, ``active``, ``setpoint_rad``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from rocket_env.sim.laws import ControlLaw


@dataclass
class TrueState:
    """The simulator's true state at one tick, batched over N rockets (S0-CTRL-2): what
    :func:`rocket_env.sim.simulate` passes. Arrays have shape (N,).

    ``setpoint_rad`` is None there: each controller flies its own setpoint program.
    """

    t_s: float  # flight time (s)
    theta_rad: np.ndarray  # pitch angle from vertical (rad)
    q_rad_s: np.ndarray  # pitch rate (rad/s)
    altitude_m: np.ndarray
    vx_m_s: np.ndarray
    vz_m_s: np.ndarray
    actuator_rad: np.ndarray  # mount or fin angle (rad, before the reduction)
    active: np.ndarray  # bool: still flying
    setpoint_rad: np.ndarray | None = None


@dataclass
class SensedState:
    """What the flight computer senses at one tick, batched over N rockets: what the env core
    passes (:func:`rocket_env.envs.rollout.rollout`). Arrays have shape (N,).

    ``theta_rad`` and ``q_rad_s`` are the sensed (or estimated) attitude and gyro rate, not the
    truth; there are no velocities: a flight computer does not know them. ``setpoint_rad`` is each
    rocket's own setpoint program at ``t_s`` (controllers use it instead of their own program when
    it is given); ``features`` is the env's observation vector (N, OBS_DIM), for learned policies.
    :class:`rocket_env.flight_computer.estimators.EstimatingController` passes one to its inner
    controller with the barometer's ``altitude_m`` and without ``features``.
    """

    t_s: float  # flight time (s)
    theta_rad: np.ndarray  # sensed or estimated pitch angle (rad)
    q_rad_s: np.ndarray  # gyro rate, bias-corrected where an estimator runs (rad/s)
    actuator_rad: np.ndarray  # mount or fin angle (rad, before the reduction)
    active: np.ndarray  # bool: still flying
    setpoint_rad: np.ndarray | None = None
    features: np.ndarray | None = None
    altitude_m: np.ndarray | None = None  # barometer altitude (m), where one is read


class Controller(Protocol):
    """Anything that flies the rocket: ``reset`` before a flight, ``act`` at every flight-computer tick
    returning the actuator command (rad, mount or fin angle before the reduction), shape (N,)."""

    def reset(self, n: int) -> None: ...

    def act(self, obs: TrueState | SensedState) -> np.ndarray: ...


class TrueStateController(Protocol):
    """What :func:`rocket_env.sim.simulate` needs: a controller that flies on the true states only
    (e.g. a SITL link, whose sensors are sampled from the truth). Every :class:`Controller` is one."""

    def reset(self, n: int) -> None: ...

    def act(self, obs: TrueState) -> np.ndarray: ...


class CompiledController(Protocol):
    """A controller the compiled kernels can fly themselves (the built-in ones): ``compiled_law``
    gives its law as a :class:`~rocket_env.sim.laws.ControlLaw` for ``n`` rockets flown at the
    flight-computer ticks ``tick_times_s`` (s), with a fresh state, or None when this
    configuration must go through ``act`` tick by tick. Both paths must give the same flight."""

    def compiled_law(self, n: int, tick_times_s: np.ndarray) -> ControlLaw | None: ...
