"""The per-rocket parameter row the compiled physics reads (indices ``P_*``).

One rocket's scalar parameters are one float64 row; a batch is N rows, so mass, inertia, CG,
thrust scale, wind, misalignment, servo speed and initial attitude can differ per rocket.
:func:`rocket_env.physics.model.build_model` fills the row from a validated rocket.
"""

from __future__ import annotations

# --- per-rocket parameter row -------------------------------------------------------------------
PARAM_NAMES = (
    "mass_liftoff_kg", "mass_burnout_kg", "iy_liftoff_kg_m2", "iy_burnout_kg_m2", "cg_liftoff_m",
    "cg_burnout_m", "thrust_scale", "ignition_delay_s", "mount_m", "actuator_mode", "max_angle_rad",
    "reduction", "servo_resolution_rad", "servo_period_s", "servo_compensation", "misalignment_rad",
    "wind_speed_m_s", "gust_period_s", "site_altitude_m", "rail_length_m", "rail_angle_rad",
    "gravity_m_s2", "pitch_damping_scale", "galejs_k", "roughness_ratio", "friction_area_factor",
    "pressure_cd", "base_area_ratio", "cd_mode", "cd0", "diameter_m", "a_ref_m2", "length_m",
    "total_impulse_ns", "burn_time_s", "theta0_rad", "q0_rad_s", "tumble_angle_rad", "static_cp_m",
    "air_density_scale", "aero_extended",
)
(
    P_M0, P_M1, P_I0, P_I1, P_CG0, P_CG1, P_THRUST_SCALE, P_IGN_DELAY, P_XT, P_MODE, P_DMAX,
    P_NRED, P_SRES, P_SPERIOD, P_SCOMP, P_MISALIGN,
    P_WIND, P_GUST_PERIOD, P_SITE_ALT, P_RAIL_LEN, P_RAIL_ANGLE,
    P_G, P_DAMP_SCALE, P_GALEJS, P_ROUGH, P_FRIC,
    P_PRESS_CD, P_BASE_RATIO, P_CD_MODE, P_CD0, P_D, P_AREF, P_L,
    P_IMPULSE, P_BURN_TIME, P_THETA0, P_Q0, P_TUMBLE, P_STATIC_CP,
    P_RHO_SCALE, P_AERO_EXT,
) = range(len(PARAM_NAMES))
N_PARAMS = len(PARAM_NAMES)
PARAM_INDEX = {name: i for i, name in enumerate(PARAM_NAMES)}

MODE_NONE, MODE_TVC, MODE_FIN = 0.0, 1.0, 2.0  # actuator kinds (P_MODE)
CD_COMPUTED, CD_CONSTANT, CD_TABLE = 0.0, 1.0, 2.0  # zero-lift drag sources (P_CD_MODE)
AERO_SEED, AERO_EXTENDED = 0.0, 1.0  # aerodynamic models (P_AERO_EXT, rocket_env.physics.aero_extended)
