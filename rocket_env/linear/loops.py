"""The rocket's control loops as linear discrete systems, for margins.

Each loop is broken at the actuator command (the plant input), the point a rocketeer would add
gain or delay, and returned as a SISO python-control ``StateSpace`` at the controller period with
the negative-feedback convention of :func:`rocket_env.linear.margins.loop_margins` (closed loop
L / (1 + L)). The plant is the ZOH-discretised rocket model of :mod:`rocket_env.linear.rocket_model`
(servo and, optionally, the servo latch delay); the controllers are exactly what the flight
computer runs, linearised (saturations off):

* the seed PID (S0-CTRL-2..7): u = -k_all (kp + ki I(z) + kd D(z)) theta - k_damping Q, with the
  trapezoidal integral I(z) = T/2 (z + 1)/(z - 1) and the derivative on the error with the period
  D(z) = (z - 1)/(T z), times T_ref / T(t) when the torque controller is on;
* observer-based state feedback (LQR or robust gain) with its current-estimator observer.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rocket_env.flight_computer.controllers import SeedPID, StateFeedbackController
from rocket_env.linear.rocket_model import RocketLinearModel


def pid_loop(lm: RocketLinearModel, pid: SeedPID, thrust_n: float | None = None):
    """L(z) of the seed PID on the linear model (module docstring)."""
    import control

    dt = lm.controller_dt_s
    ad, bd, c, d = lm.discrete()
    plant = control.ss(ad, bd, c, d, dt)
    z = control.tf([1.0, 0.0], [1.0], dt)
    gain = 1.0  # the torque controller's T_ref / T at this time
    if pid.torque_controller:
        t = lm.point.thrust_n if thrust_n is None else thrust_n
        gain = pid.reference_thrust_n / max(t, 1e-3)
    kp, ki, kd = (float(np.mean(v)) for v in (pid.kp, pid.ki, pid.kd))
    k_all, k_damp = float(np.mean(pid.k_all)), float(np.mean(pid.k_damping))
    c_e = control.ss(gain * k_all * (kp + ki * (dt / 2.0) * (z + 1) / (z - 1) + kd * (z - 1) / (dt * z)))
    # one 1x2 controller (theta through the PID, Q through k_damping) in series with the one plant,
    # so the plant's modes are not duplicated (a parallel sum of two SISO paths would carry them twice)
    n_e = c_e.A.shape[0]
    row = control.ss(c_e.A, np.hstack([c_e.B, np.zeros((n_e, 1))]), c_e.C, np.hstack([c_e.D, [[gain * k_damp]]]), dt)
    return control.ss(row * plant)


def state_feedback_loop(lm: RocketLinearModel, ctrl: StateFeedbackController, t_s: float | None = None):
    """L(z) of observer-based state feedback (with its integral state when k_i != 0), the controller's
    schedule read at ``t_s`` (s since launch, as it flies; default: the model's time)."""
    import control

    ad, bd, c, d = lm.discrete()
    t = lm.point.t_s if t_s is None else t_s
    k, ad_c, bd_c, lg, k_i = ctrl.schedule_at(t)
    k_i = float(k_i)
    n = ad.shape[0]
    if ad_c.shape[0] != n:
        raise ValueError(f"the controller's model has {ad_c.shape[0]} states, the plant {n} (servo_delay differs?)")
    bd_c = bd_c.reshape(n, 1)
    i_lc = np.eye(n) - lg @ c
    acl = ad_c - bd_c @ k[None, :]
    # compensator from y = (theta, Q) to the command v; state s = predicted x_hat (and z)
    a_c = acl @ i_lc
    b_c = acl @ lg
    c_c = -k[None, :] @ i_lc
    d_c = -k[None, :] @ lg
    if k_i != 0.0:
        # z_{k+1} = z_k + T theta_k and v_k = ... - k_i z_k, which the observer's prediction sees too
        a_c = np.block([[a_c, -bd_c * k_i], [np.zeros((1, n)), np.ones((1, 1))]])
        b_c = np.vstack([b_c, [[lm.controller_dt_s, 0.0]]])
        c_c = np.hstack([c_c, [[-k_i]]])
    comp = control.ss(a_c, b_c, c_c, d_c, lm.controller_dt_s)
    plant = control.ss(ad, bd, c, d, lm.controller_dt_s)
    return control.ss(-comp * plant)


def closed_loop_summary(margins: Any) -> dict[str, Any]:
    """The figures a rocketeer reads first, JSON-safe."""
    def num(x):
        return None if x is None or (isinstance(x, float) and math.isnan(x)) else (
            "inf" if x == math.inf else ("-inf" if x == -math.inf else float(x)))

    return {
        "stable": bool(margins.stable),
        "phase_margin_deg": num(margins.phase_margin_deg),
        "gain_margin_db": num(margins.gain_margin_db),
        "gain_margin_lower_db": num(margins.gain_margin_lower_db),
        "crossover_hz": num(margins.crossover_hz),
        "delay_margin_s": num(margins.delay_margin_s),
        "least_damped_zeta": num(margins.least_damped_zeta),
        "least_damped_wn_rad_s": num(margins.least_damped_wn_rad_s),
    }


__all__ = ["closed_loop_summary", "pid_loop", "state_feedback_loop"]
