"""Pack a validated :class:`~rocket_env.config.Rocket` into the flat arrays the compiled physics reads.

One rocket's scalar parameters are one row of ``params`` (indices ``P_*``); a batch is N rows, so
mass, inertia, CG, thrust scale, wind, misalignment, servo speed and initial attitude can differ
per rocket. Geometry tables (body components, fins, pitch damping, motor curve, C_D(Mach)) are
shared by the batch.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from rocket_env.config import Rocket, radius_profile
from rocket_env.physics import aero_extended as ext
from rocket_env.physics import body as body_mod
from rocket_env.physics.drag import drag_geometry
from rocket_env.physics.dynamics import aerodynamics
from rocket_env.physics.fins import N_FIN_COLS, SEED_BETA2_FLOOR, FinGeometry, fin_geometry
from rocket_env.physics.params import (
    AERO_EXTENDED,
    AERO_SEED,
    CD_COMPUTED,
    CD_CONSTANT,
    CD_TABLE,
    MODE_FIN,
    MODE_NONE,
    MODE_TVC,
    N_PARAMS,
    P_AERO_EXT,
    P_AREF,
    P_BASE_RATIO,
    P_BURN_TIME,
    P_CD0,
    P_CD_MODE,
    P_CG0,
    P_CG1,
    P_D,
    P_DAMP_SCALE,
    P_DMAX,
    P_FRIC,
    P_G,
    P_GALEJS,
    P_GUST_PERIOD,
    P_I0,
    P_I1,
    P_IGN_DELAY,
    P_IMPULSE,
    P_L,
    P_M0,
    P_M1,
    P_MISALIGN,
    P_MODE,
    P_NRED,
    P_PRESS_CD,
    P_RAIL_ANGLE,
    P_RAIL_LEN,
    P_RHO_SCALE,
    P_ROUGH,
    P_SCOMP,
    P_SITE_ALT,
    P_SPERIOD,
    P_SRES,
    P_STATIC_CP,
    P_THRUST_SCALE,
    P_TUMBLE,
    P_WIND,
    P_XT,
    PARAM_INDEX,
    PARAM_NAMES,
)
from rocket_env.physics.tables import AeroTables


@dataclass(frozen=True)
class RocketModel:
    """The compiled-physics view of one rocket design (arrays in SI units)."""

    rocket: Rocket
    params: np.ndarray  # (N_PARAMS,) template row
    components: np.ndarray  # (n, 8) body components, see body.body_components
    fins: np.ndarray  # (n_fins, 6) fin table, see fins.F_*
    fin_geometry: tuple[FinGeometry, ...]
    pitch_damping: np.ndarray  # (n, 2) x_cg (m) -> M_Q (m^5)
    motor_t: np.ndarray  # (n,) s since ignition
    motor_f: np.ndarray  # (n,) N
    motor_impulse: np.ndarray  # (n,) N s delivered up to motor_t
    cd_mach: np.ndarray  # (n, 2) Mach -> C_D0 (one dummy row when unused)
    protuberance_cd: np.ndarray  # (n, 2) Mach -> lug / button C_D (one zero row when unused)

    @cached_property
    def tables(self) -> AeroTables:
        """The shared tables as the one bundle the compiled physics takes (built once per model)."""
        return AeroTables(
            components=self.components, fins=self.fins, pitch_damping=self.pitch_damping, motor_t=self.motor_t,
            motor_f=self.motor_f, motor_impulse=self.motor_impulse, cd_mach=self.cd_mach,
            protuberance_cd=self.protuberance_cd,
        )

    @property
    def n_params(self) -> int:
        return N_PARAMS

    def batch_params(self, n: int, **per_rocket: np.ndarray | float) -> np.ndarray:
        """(n, N_PARAMS) parameter rows: the template, with named columns replaced (scalar or (n,))."""
        rows = np.tile(self.params, (n, 1))
        for name, value in per_rocket.items():
            if name not in PARAM_INDEX:
                raise KeyError(f"unknown per-rocket parameter {name!r}; allowed: {', '.join(PARAM_NAMES)}")
            v = np.asarray(value, dtype=np.float64)
            if v.ndim > 1 or (v.ndim == 1 and v.shape[0] != n):
                raise ValueError(f"per-rocket parameter {name!r} must be a scalar or shape ({n},), got {v.shape}")
            if not np.all(np.isfinite(v)):
                raise ValueError(f"per-rocket parameter {name!r} holds non-finite values")
            rows[:, PARAM_INDEX[name]] = v
        return rows


MODEL_CACHE_SIZE = 32  # designs kept built; a tuner or a sweep flies one or a few


_models: OrderedDict[Rocket, RocketModel] = OrderedDict()


def build_model(rocket: Rocket) -> RocketModel:
    """The compiled-physics view of ``rocket`` (seed 000 §2.2 steps 1-3), built once per design.

    Models are cached on the rocket's content (a :class:`~rocket_env.config.Rocket` is a frozen,
    hashable value: two equal rockets share one model), least recently used first out beyond
    ``MODEL_CACHE_SIZE`` designs. The model's arrays are read-only, since every caller of the
    same design shares them; :meth:`RocketModel.batch_params` returns writable copies.
    """
    model = _models.get(rocket)
    if model is None:
        model = _build(rocket)
        model.params.flags.writeable = False  # the tables already are (_build)
        _models[rocket] = model
        while len(_models) > MODEL_CACHE_SIZE:
            _models.popitem(last=False)
    else:
        _models.move_to_end(rocket)
    return model


def _build(rocket: Rocket) -> RocketModel:
    b = rocket.body
    d = b.max_diameter_m
    a_ref = math.pi * d * d / 4.0
    length = b.length_m
    comps = body_mod.body_components(b.nose_shape, b.stations_m, b.nose_parameter)

    def radius(x: np.ndarray) -> np.ndarray:
        return radius_profile(b.nose_shape, b.stations_m, x, b.nose_parameter)

    mq = body_mod.pitch_damping_table(radius, length)
    xs = np.linspace(0.0, length, 4001)
    r = radius(xs)
    wetted = float(np.sum(2.0 * np.pi * 0.5 * (r[1:] + r[:-1]) * np.hypot(np.diff(r), np.diff(xs))))
    friction, pressure, base_ratio = drag_geometry(comps, wetted, length, d, a_ref)
    extended = rocket.aero.model == "extended"
    prot = np.zeros((1, 2))
    if extended:  # rocket_env.physics.aero_extended; the drag geometry above is the same in both models
        comps = ext.extended_components(comps, b.nose_shape, b.nose_parameter)
        friction += ext.fin_friction_area(rocket.fins, a_ref)
        prot = ext.protuberance_cd_table(rocket.protuberances, a_ref, rocket.aero.surface_roughness_m,
                                         rocket.environment.site_altitude_m)

    geoms = []
    fin_rows = []
    for f in rocket.fins:
        r_t = b.radius_at(f.root_le_m + 0.5 * f.root_chord_m)
        g = fin_geometry(f.root_le_m, f.root_chord_m, f.tip_le_offset_m, f.tip_chord_m, f.span_m, f.attached, r_t)
        geoms.append(g)
        # (count/2) A_fin / A_ref generalises the seed's 2 A_fin/A_ref for 4 fins (S0-GEO-6, S0-FIN-9).
        row = [g.cp_m, 0.5 * f.count * g.area_m2 / a_ref, g.aspect_ratio, math.cos(g.sweep_rad),
               g.k_tb, 1.0 if f.role == "control" else 0.0]
        if extended:  # thin-airfoil slope (in F_AR and F_KTB), mid-chord sweep, Prandtl-Glauert held at Mach 0.8
            row[3] = math.cos(ext.midchord_sweep_rad(f.root_chord_m, f.tip_le_offset_m, f.tip_chord_m, f.span_m))
            row[2] /= ext.SECTION_SLOPE_SCALE
            row[4] *= ext.SECTION_SLOPE_SCALE
            row += [1.0, ext.PG_BETA2_FLOOR]
        else:  # the seed's S0-FIN-5/8: the table's slope, 1 - M^2 cos^2(sweep) with its guard
            row += [row[3], SEED_BETA2_FLOOR]
        fin_rows.append(row)
    fins = np.array(fin_rows, dtype=np.float64).reshape(-1, N_FIN_COLS)

    motor = rocket.motor.motor
    mt = np.ascontiguousarray(motor.time_s, dtype=np.float64)
    mf = np.ascontiguousarray(motor.thrust_n, dtype=np.float64)
    mi = np.ascontiguousarray(motor.cumulative_impulse_table(), dtype=np.float64)

    aero = rocket.aero
    if aero.cd_mach is not None:
        cd_mode, cdm = CD_TABLE, np.array(aero.cd_mach, dtype=np.float64)
    else:
        cd_mode, cdm = (CD_CONSTANT if aero.cd0 is not None else CD_COMPUTED), np.zeros((1, 2))

    m, act, env, sim = rocket.mass, rocket.actuator, rocket.environment, rocket.simulation
    p = np.zeros(N_PARAMS)
    p[P_M0], p[P_M1] = m.liftoff_kg, m.burnout_kg
    p[P_I0], p[P_I1] = m.iy_liftoff_kg_m2, m.iy_burnout_kg_m2
    p[P_CG0], p[P_CG1] = m.cg_liftoff_m, m.cg_burnout_m
    p[P_THRUST_SCALE] = rocket.motor.thrust_scale
    p[P_IGN_DELAY] = rocket.motor.ignition_delay_s
    p[P_XT] = rocket.motor.mount_m
    p[P_MODE] = {"none": MODE_NONE, "tvc": MODE_TVC, "fin": MODE_FIN}[act.kind]
    p[P_DMAX] = act.max_angle_rad
    p[P_NRED] = act.reduction
    p[P_SRES] = act.servo_resolution_rad
    p[P_SPERIOD] = act.servo_period_s
    p[P_SCOMP] = act.servo_compensation
    p[P_MISALIGN] = act.misalignment_rad
    p[P_WIND] = env.wind_speed_m_s
    p[P_GUST_PERIOD] = env.gust_period_s
    p[P_SITE_ALT] = env.site_altitude_m
    p[P_RAIL_LEN] = env.rail_length_m
    p[P_RAIL_ANGLE] = env.rail_angle_rad
    p[P_G] = env.gravity_m_s2
    p[P_RHO_SCALE] = env.air_density_scale
    p[P_DAMP_SCALE] = aero.pitch_damping_scale if aero.body_pitch_damping else 0.0
    p[P_GALEJS] = aero.galejs_k
    p[P_ROUGH] = aero.surface_roughness_m / length
    p[P_FRIC], p[P_PRESS_CD], p[P_BASE_RATIO] = friction, pressure, base_ratio
    p[P_CD_MODE] = cd_mode
    p[P_CD0] = aero.cd0 if aero.cd0 is not None else 0.0
    p[P_D], p[P_AREF], p[P_L] = d, a_ref, length
    p[P_IMPULSE] = mi[-1]
    p[P_BURN_TIME] = mt[-1]
    p[P_TUMBLE] = sim.tumble_angle_rad
    p[P_AERO_EXT] = AERO_EXTENDED if extended else AERO_SEED
    # read-only before static_cp flies them: the compiled aerodynamics is then typed once, for
    # read-only tables, as every kernel sees them
    for arr in (comps, fins, mq, mt, mf, mi, cdm, prot):
        arr.flags.writeable = False
    model = RocketModel(
        rocket=rocket, params=p, components=comps, fins=fins, fin_geometry=tuple(geoms), pitch_damping=mq,
        motor_t=mt, motor_f=mf, motor_impulse=mi, cd_mach=cdm, protuberance_cd=prot,
    )
    p[P_STATIC_CP] = static_cp(model)
    return model


def static_cp(model: RocketModel, mach: float = 0.1, alpha_rad: float = 1e-4) -> float:
    """Centre of pressure (m from the nose tip) at small angle of attack, from the same compiled
    aerodynamics the simulator flies (Barrowman limit, S0-FIN-12 [REC])."""
    p = model.params
    cg = p[P_CG0]
    speed = 30.0
    u, w = speed * math.cos(alpha_rad), speed * math.sin(alpha_rad)
    res = aerodynamics(u, w, 0.0, 0.0, cg, mach, 1.2, 1.8e-5, p, model.tables)
    return res.cn_x_m / res.cn if abs(res.cn) > 1e-12 else 0.5 * p[P_L]


def static_margin_calibers(model: RocketModel, cg_m: float | None = None) -> float:
    """(x_cp - x_cg)/d: positive when the CP lies aft of the CG (statically stable)."""
    p = model.params
    cg = p[P_CG0] if cg_m is None else cg_m
    return (p[P_STATIC_CP] - cg) / p[P_D]
