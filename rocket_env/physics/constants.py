"""Physical and model constants (reference notes A.16), SI units."""

G0 = 9.80665  # standard gravity, m/s^2 (S0-EOM-5: one value, exposed as environment.gravity_m_s2)
R_AIR = 287.05287  # specific gas constant of dry air, J/(kg K) (S0-ATM-1; the seed code used 287.0)
GAMMA_AIR = 1.4  # ratio of specific heats (S0-ATM-1)
SUTHERLAND_MU0 = 1.716e-5  # Pa s at SUTHERLAND_T0 (S0-ATM-1)
SUTHERLAND_T0 = 273.15  # K
SUTHERLAND_S = 110.4  # K
T_SEA_LEVEL = 288.15  # K
P_SEA_LEVEL = 101325.0  # Pa

MACH_LIMIT = 0.6  # model validity (S0-SCOPE-3): flagged as an event, not enforced
MACH_FLOOR = 0.001  # S0-SCOPE-3 [CODE]
V2_EPS = 0.001  # m^2/s^2, regularises the V_i^2/V_cg^2 ratio (S0-FIN-11 step 11)

CROSSFLOW_CD = 1.1  # cylinder in crossflow (S0-BODY-4, eq 2.9)
FIN_CN_ALPHA_0 = 5.65  # 2-D C_n_alpha at alpha = 0, 1/rad (S0-FIN-5)
DETACHED_AR_FACTOR = 0.625  # AR_det = AR_att (1 - r/2), r = 0.75 (S0-FIN-7, eq 2.16)

PAD_RELEASE_ALTITUDE_M = 0.2  # S0-RUN-1
CRASH_ALTITUDE_M = -0.1  # S0-RUN-3

SERVO_FIT_MIN_RAD = 0.17453292519943295  # 10 deg, S0-ACT-3 fit range
SERVO_FIT_MAX_RAD = 1.5707963267948966  # 90 deg
SERVO_LATCH_DESYNC_S = 0.001  # S0-ACT-7: the extra 1 ms between servo latches
