"""The state row of one rocket, its events and its logged channels (the simulator's data layout).

One rocket's integrated state is one float64 row (indices ``S_*``): position and velocity in the
global frame (X up, Z downrange), pitch angle theta from the vertical and rate q, the servo's
internal states, and the pad / rail / active flags. A batch is N rows. Events are times (s), -1
until they happen; the log is one row of ``LOG_CHANNELS`` per flight-computer period.
"""

from __future__ import annotations

import numpy as np

from rocket_env.physics.params import P_Q0, P_RAIL_ANGLE, P_RAIL_LEN, P_THETA0

# --- state row of one rocket ---------------------------------------------------------------------
STATE_NAMES = (
    "x_m", "z_m", "vx_m_s", "vz_m_s", "theta_rad", "q_rad_s", "servo_x0", "servo_x1", "servo_pos_rad",
    "servo_rate_rad_s", "servo_cmd_rad", "servo_t_last_s", "on_pad", "on_rail", "active", "max_alt_m",
    "prev_axb", "prev_azb", "prev_qdot", "lifted_off",
)
(S_X, S_Z, S_VX, S_VZ, S_TH, S_Q, S_SX0, S_SX1, S_SPOS, S_SRATE, S_SCMD, S_STLAST, S_ONPAD, S_ONRAIL,
 S_ACTIVE, S_MAXALT, S_PAXB, S_PAZB, S_PQD, S_LIFTED) = range(len(STATE_NAMES))
N_STATE = len(STATE_NAMES)

EVENT_NAMES = ("liftoff", "rail_exit", "burnout", "mach_limit", "tumble", "apogee", "crash", "nonfinite")
(E_LIFTOFF, E_RAIL_EXIT, E_BURNOUT, E_MACH, E_TUMBLE, E_APOGEE, E_CRASH, E_NONFINITE) = range(len(EVENT_NAMES))
N_EVENTS = len(EVENT_NAMES)
STOPPING_EVENTS = ("crash", "nonfinite")

# The physical range of a state row (the env's guard: rocket_env.sim.kernel.hold_in_range). Far
# outside any model or high-power rocket's flight (apogees up to ~100 km, speeds below ~Mach 5,
# pitch rates of at most tens of rad/s before a tumble), so no real flight meets it: a row past
# it has left physics (a numerical blow-up, e.g. a CG far outside the body), and the env ends it
# as a failure with the ``nonfinite`` event ("non-finite or out of range"), its state held at the
# range's edge so that every value derived from it stays finite.
RANGE_POSITION_M = 1.0e6  # |altitude|, |downrange| (m): 1,000 km
RANGE_SPEED_M_S = 1.0e4  # |vx|, |vz| (m/s): 10 km/s, about Mach 30
RANGE_THETA_RAD = 1.0e5  # |theta| (rad): about 16,000 turns
RANGE_Q_RAD_S = 5.0e3  # |q| (rad/s): about 48,000 rpm

# --- logged channels (one row per flight-computer period) -----------------------------------------
LOG_CHANNELS = (
    "t_s", "theta_rad", "q_rad_s", "alpha_rad", "actuator_rad", "actuator_cmd_rad", "servo_rad",
    "altitude_m", "downrange_m", "vx_m_s", "vz_m_s", "airspeed_m_s", "mach", "thrust_n", "cn", "ca", "cm",
    "cp_m", "mass_kg", "iy_kg_m2", "cg_m", "wind_m_s", "dynamic_pressure_pa",
)
N_LOG = len(LOG_CHANNELS)
LOG_INDEX = {name: i for i, name in enumerate(LOG_CHANNELS)}

INTEGRATORS = {"rk4": 0, "seed": 1}


def initial_states(params: np.ndarray) -> np.ndarray:
    """Rockets on the pad (or rail) at t = 0, tilted by the rail angle + theta0 (S0-INT-4, S0-RUN-1)."""
    n = params.shape[0]
    st = np.zeros((n, N_STATE))
    on_rail = params[:, P_RAIL_LEN] > 0.0
    st[:, S_TH] = params[:, P_RAIL_ANGLE] + params[:, P_THETA0]
    st[:, S_Q] = np.where(on_rail, 0.0, params[:, P_Q0])
    st[:, S_ONPAD] = 1.0
    st[:, S_ONRAIL] = on_rail
    st[:, S_ACTIVE] = 1.0
    return st


