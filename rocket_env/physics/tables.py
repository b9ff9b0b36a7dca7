"""The tables of one rocket design that every rocket of a batch shares, as one bundle.

Per-rocket scalars live in the parameter row (:mod:`rocket_env.physics.params`); the geometry,
the motor curve and the drag table are the same for the whole batch, so the compiled physics
takes them together as one :class:`AeroTables` (a NamedTuple of float64 arrays, which numba
passes to compiled functions like any tuple). :attr:`rocket_env.physics.model.RocketModel.tables`
builds it from a design.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class AeroTables(NamedTuple):
    """The shared tables the compiled force model reads (SI units, float64, C-contiguous).

    Attributes
    ----------
    components : (n, 8) body components, see :func:`rocket_env.physics.body.body_components`.
    fins : (n_fins, 6) fin table, columns ``rocket_env.physics.fins.F_*``.
    pitch_damping : (n, 2) CG station (m) -> pitch-damping coefficient M_Q (m^5).
    motor_t : (n,) time since ignition (s) of the thrust curve.
    motor_f : (n,) thrust (N) at ``motor_t``.
    motor_impulse : (n,) impulse delivered up to ``motor_t`` (N s).
    cd_mach : (n, 2) Mach -> zero-lift C_D0 (one dummy row when the design does not use it).
    protuberance_cd : (n, 2) Mach -> C_D of launch lugs and rail buttons, added to the computed
        C_D0 (one zero row in the seed's aerodynamic model or without protuberances).
    """

    components: np.ndarray
    fins: np.ndarray
    pitch_damping: np.ndarray
    motor_t: np.ndarray
    motor_f: np.ndarray
    motor_impulse: np.ndarray
    cd_mach: np.ndarray
    protuberance_cd: np.ndarray


__all__ = ["AeroTables"]
