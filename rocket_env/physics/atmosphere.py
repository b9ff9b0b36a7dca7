"""International Standard Atmosphere and speed of sound (S0-ATM-1/2)."""

import math

from numba import njit

from rocket_env.physics.constants import (
    G0,
    GAMMA_AIR,
    P_SEA_LEVEL,
    R_AIR,
    SUTHERLAND_MU0,
    SUTHERLAND_S,
    SUTHERLAND_T0,
    T_SEA_LEVEL,
)

# ISA layers up to 47 km: base geopotential altitude (m) and lapse rate (K/m).
_LAYER_H = (0.0, 11000.0, 20000.0, 32000.0, 47000.0)
_LAYER_L = (-0.0065, 0.0, 0.001, 0.0028)


@njit(cache=True)
def isa(h_m: float, r_air: float = R_AIR) -> tuple[float, float, float, float, float]:
    """ISA state at geopotential altitude ``h_m`` (m above sea level, clipped to [-5 km, 47 km]).

    Returns (temperature K, pressure Pa, density kg/m^3, speed of sound m/s, viscosity Pa s).
    S0-ATM-1; test vectors S0-ATM-2.
    """
    h = min(max(h_m, -5000.0), 47000.0)
    t = T_SEA_LEVEL
    p = P_SEA_LEVEL
    for i in range(4):
        h0 = _LAYER_H[i]
        h1 = _LAYER_H[i + 1]
        lapse = _LAYER_L[i]
        top = h if (h < h1 or i == 3) else h1
        dh = top - h0
        if i > 0 and dh <= 0.0:
            break
        if lapse != 0.0:
            t_new = t + lapse * dh
            p = p * (t_new / t) ** (-G0 / (lapse * r_air))
            t = t_new
        else:
            p = p * math.exp(-G0 * dh / (r_air * t))
        if h < h1:
            break
    rho = p / (r_air * t)
    a = math.sqrt(GAMMA_AIR * r_air * t)
    mu = SUTHERLAND_MU0 * (t / SUTHERLAND_T0) ** 1.5 * (SUTHERLAND_T0 + SUTHERLAND_S) / (t + SUTHERLAND_S)
    return t, p, rho, a, mu
