"""Hobby-servo model (S0-ACT-1..9): K/(s^2 + J s + K) with K, J from the move size, Tustin every step.

The servo latches a new command every servo period (+1 ms desync, S0-ACT-7), rounds it to the
servo resolution, and its position follows the second-order model discretised by Tustin at the
physics step. All angles in this module are servo-horn angles (rad), before the reduction ratio.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rocket_env.physics.constants import SERVO_FIT_MAX_RAD, SERVO_FIT_MIN_RAD, SERVO_LATCH_DESYNC_S


@njit(cache=True)
def servo_kj(u_delta_rad: float) -> tuple[float, float]:
    """SG90 trend lines K(u), J(u), u in rad clamped to the 10-90 deg fit range (S0-ACT-3)."""
    u = min(max(u_delta_rad, SERVO_FIT_MIN_RAD), SERVO_FIT_MAX_RAD)
    k = ((-2624.5 * u + 9996.2) * u - 13195.0) * u + 6616.2
    j = (39.382 * u - 125.81) * u + 124.56
    return k, j


@njit(cache=True)
def tustin(k: float, j: float, dt_s: float) -> tuple[float, float, float, float, float, float]:
    """Bilinear discretisation of A = [[0, 1], [-K, -J]], B = [0, K] (S0-ACT-2/4).

    Returns (a00, a01, a10, a11, b0, b1) of A_d = (2/dt I - A)^-1 (2/dt I + A), B_d = (2/dt I - A)^-1 B.
    """
    c = 2.0 / dt_s
    # (cI - A) = [[c, -1], [K, c + J]]; its inverse by the 2x2 formula.
    det = c * (c + j) + k
    m00 = (c + j) / det
    m01 = 1.0 / det
    m10 = -k / det
    m11 = c / det
    # (cI + A) = [[c, 1], [-K, c - J]]
    a00 = m00 * c - m01 * k
    a01 = m00 + m01 * (c - j)
    a10 = m10 * c - m11 * k
    a11 = m10 + m11 * (c - j)
    return a00, a01, a10, a11, m01 * k, m11 * k


@njit(cache=True)
def servo_latch_due(t_s: float, t_last_s: float, period_s: float) -> bool:
    """A new command is latched when t > t_last + 0.999 period + 1 ms (S0-ACT-7)."""
    return t_s > t_last_s + 0.999 * period_s + SERVO_LATCH_DESYNC_S


@njit(cache=True)
def quantise(angle_rad: float, resolution_rad: float) -> float:
    """Round a servo command to the servo resolution ("definition", S0-ACT-7)."""
    if resolution_rad <= 0.0:
        return angle_rad
    return round(angle_rad / resolution_rad) * resolution_rad


@njit(cache=True)
def servo_step(x0: float, x1: float, position: float, command: float, compensation: float,
               dt_s: float) -> tuple[float, float, float, float]:
    """Advance the servo one physics step (S0-ACT-4/5).

    ``x0, x1`` is the Tustin realisation's internal state, ``position`` the last output (rad),
    ``command`` the latched command (rad). Returns (x0', x1', position, rate): the output
    y = (A_d + I) x + B_d u is taken before the state update x <- A_d x + B_d u.
    """
    k, j = servo_kj(compensation * abs(command - position))
    a00, a01, a10, a11, b0, b1 = tustin(k, j, dt_s)
    y0 = (a00 + 1.0) * x0 + a01 * x1 + b0 * command
    y1 = a10 * x0 + (a11 + 1.0) * x1 + b1 * command
    return a00 * x0 + a01 * x1 + b0 * command, a10 * x0 + a11 * x1 + b1 * command, y0, y1


def servo_step_response(step_rad: float, compensation: float = 1.45, resolution_rad: float = math.radians(1.0),
                        period_s: float = 0.02, dt_s: float = 0.001, n_steps: int = 1000) -> np.ndarray:
    """The seed's servo test (S0-ACT-8): command a step at t = 0 and return (n_steps, 3) rows of
    (t_s, command_rad, position_rad), stepping exactly as the simulator does."""
    out = np.zeros((n_steps, 3))
    x0 = x1 = pos = latched = 0.0
    t_last = 0.0
    for i in range(n_steps):
        t = round(i * dt_s, 12)
        if servo_latch_due(t, t_last, period_s):
            latched = quantise(step_rad, resolution_rad)
            t_last = t
        x0, x1, pos, _ = servo_step(x0, x1, pos, latched, compensation, dt_s)
        out[i] = (t, latched, pos)
    return out


def step_metrics(t_s: np.ndarray, y: np.ndarray, final: float) -> tuple[float, float]:
    """10-90 % rise time (s, linear interpolation between samples) and overshoot (% of ``final``)."""
    def crossing(level: float) -> float:
        i = int(np.argmax(y >= level))
        if y[i] < level:
            return math.nan
        if i == 0:
            return float(t_s[0])
        return float(t_s[i - 1] + (level - y[i - 1]) / (y[i] - y[i - 1]) * (t_s[i] - t_s[i - 1]))

    rise = crossing(0.9 * final) - crossing(0.1 * final)
    overshoot = max(0.0, (float(np.max(y)) - final) / final * 100.0)
    return rise, overshoot
