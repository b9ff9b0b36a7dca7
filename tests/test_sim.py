"""Physical properties of the simulated flight and the batch simulator's contracts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from rocket_env.config import load_rocket
from rocket_env.flight_computer.controllers import SeedPID
from rocket_env.physics.dynamics import aerodynamics
from rocket_env.physics.model import build_model, static_margin_calibers
from rocket_env.physics.params import P_AREF
from rocket_env.sim import simulate
from rocket_env.sim.state import E_APOGEE, E_BURNOUT, E_CRASH, E_MACH, E_NONFINITE, E_TUMBLE

CALM = ["environment.wind_speed=0", "environment.gust_sd=0", "actuator.misalignment=0"]


def _fly(name, sets=(), controller="pid", seed=0, **kw):
    rocket = load_rocket(name, list(sets))
    ctrl = SeedPID.for_rocket(rocket) if controller == "pid" and rocket.actuator.kind != "none" else None
    return simulate(rocket, ctrl, rng=np.random.default_rng(seed), **kw)


def test_calm_air_zero_misalignment_stays_exactly_vertical():
    for name in ("tvc", "passive", "active_fins"):
        f = _fly(name, CALM, duration_s=4.0)
        assert np.all(f.channel("theta_rad", 0) == 0.0), name
        assert np.all(f.channel("downrange_m", 0) == 0.0), name
        assert f.channel("altitude_m", 0).max() > 20.0


def test_mirrored_wind_gives_mirrored_flight():
    sets = ["environment.gust_sd=0.3", "actuator.misalignment=0"]
    for name in ("tvc", "passive"):
        a = _fly(name, sets + ["environment.wind_speed=3"], seed=4, duration_s=5.0)
        rocket = load_rocket(name, sets + ["environment.wind_speed=-3"])
        model = build_model(rocket)
        ctrl = SeedPID.for_rocket(rocket) if rocket.actuator.kind != "none" else None
        # the same gust draws, mirrored: simulate() draws N(0, sd) with the seeded Generator
        b = simulate(model, ctrl, rng=_Negated(np.random.default_rng(4)), duration_s=5.0)
        for ch, sign in (("theta_rad", -1), ("downrange_m", -1), ("altitude_m", 1), ("q_rad_s", -1),
                         ("actuator_rad", -1)):
            np.testing.assert_allclose(b.channel(ch, 0), sign * a.channel(ch, 0), atol=1e-9, err_msg=f"{name} {ch}")
        assert np.abs(a.channel("theta_rad", 0)).max() > 1e-3


class _Negated:
    """A Generator stand-in whose normal draws are the negated draws of another (mirrored gusts)."""

    def __init__(self, rng):
        self.rng = rng

    def standard_normal(self, size):
        return -self.rng.standard_normal(size)


def test_vacuum_vertical_flight_matches_integral_of_thrust_over_mass_minus_g():
    f = _fly("passive", CALM + ["environment.air_density_scale=0"], duration_s=3.4)
    rocket = f.model.rocket
    motor, m = rocket.motor.motor, rocket.mass
    g = rocket.environment.gravity_m_s2

    def mass(t):
        return m.liftoff_kg + (m.burnout_kg - m.liftoff_kg) * motor.burnt_fraction(t)

    t_lift = brentq(lambda t: motor.thrust(t) - mass(t) * g, 1e-4, 0.148)
    sol = solve_ivp(lambda t, y: [y[1], motor.thrust(t) / mass(t) - g], (t_lift, 3.4), [0.0, 0.0],
                    rtol=1e-11, atol=1e-11, dense_output=True, max_step=0.005)
    t = f.channel("t_s", 0)
    late = t > 0.5
    x_ref = sol.sol(t[late])
    np.testing.assert_allclose(f.channel("altitude_m", 0)[late], x_ref[0], rtol=2e-4)
    np.testing.assert_allclose(f.channel("vx_m_s", 0)[late], x_ref[1], rtol=2e-4)


def test_stable_finned_rocket_turns_into_the_wind():
    f = _fly("passive", ["environment.wind_speed=3", "environment.gust_sd=0"], duration_s=3.0)
    theta = f.channel("theta_rad", 0)
    # wind blows toward +Z; the nose turns toward -Z, which is positive theta (S0-CONV-3/7)
    t = f.channel("t_s", 0)
    assert theta[-1] > math.radians(1.0)
    # in the first half second the airspeed is mostly crossflow (alpha near -90 deg) and the body
    # lift moves the CP forward; once the rocket has speed, it weathercocks into the wind
    assert np.all(theta[t > 0.8] > 0.0)


def test_nose_slope_is_2_per_rad_and_cylinder_adds_only_body_lift():
    rocket = load_rocket("tvc")
    model = build_model(rocket)
    p = model.params.copy()
    comps = model.components
    nose_only = comps[:1]
    no_fins = model.fins[:0]

    def cn(components, alpha):
        u, w = 30.0 * math.cos(alpha), 30.0 * math.sin(alpha)
        tables = model.tables._replace(components=components, fins=no_fins)
        return aerodynamics(u, w, 0.0, 0.0, 0.55, 0.1, 1.2, 1.8e-5, p, tables).cn

    a = 1e-4
    assert -cn(nose_only, a) / a == pytest.approx(2.0, rel=1e-3)
    for alpha in (math.radians(3), math.radians(20)):
        extra = cn(comps, alpha) - cn(nose_only, alpha)
        tube_plan = 0.8 * 0.066
        # the cylinder (split at the CG) adds exactly the Galejs term
        assert extra == pytest.approx(-1.1 * tube_plan / p[P_AREF] * math.sin(alpha) ** 2, rel=1e-9)


def test_passive_rocket_cp_aft_of_cg_and_tvc_rocket_unstable():
    assert static_margin_calibers(build_model(load_rocket("passive"))) > 1.0
    assert static_margin_calibers(build_model(load_rocket("tvc"))) < 0.0


def test_same_seed_same_flight_different_seed_different_gusts():
    a = _fly("tvc", seed=11, duration_s=3.0)
    b = _fly("tvc", seed=11, duration_s=3.0)
    c = _fly("tvc", seed=12, duration_s=3.0)
    np.testing.assert_array_equal(a.log, b.log)
    assert not np.array_equal(a.channel("theta_rad", 0), c.channel("theta_rad", 0))


def _step(dt_s, integrator="rk4", name="passive"):
    sets = ["environment.wind_speed=3", "environment.gust_sd=0", f"simulation.physics_dt_s={dt_s}",
            f'simulation.integrator="{integrator}"']
    return _fly(name, sets, duration_s=3.0)


def test_rk4_1ms_and_01ms_agree():
    a, b = _step(0.001), _step(0.0001)
    np.testing.assert_allclose(a.channel("theta_rad", 0), b.channel("theta_rad", 0), atol=2e-5)
    np.testing.assert_allclose(a.channel("altitude_m", 0), b.channel("altitude_m", 0), rtol=1e-4, atol=2e-3)


@pytest.mark.slow
def test_seed_integrator_converges_to_rk4():
    ref = _step(0.0001)
    errors = []
    for dt in (0.002, 0.001, 0.0005):
        f = _step(dt, "seed")
        errors.append(np.abs(f.channel("altitude_m", 0) - ref.channel("altitude_m", 0)).max())
    # first order (S0-INT-2): the error about halves with the step
    assert errors[0] > errors[1] > errors[2]
    assert errors[1] / errors[2] > 1.6
    assert errors[2] < 0.05


def test_batch_equals_single_flights_and_parallel_equals_serial():
    rocket = load_rocket("tvc")
    model = build_model(rocket)
    n = 9
    params = dict(mass_liftoff_kg=np.linspace(0.6, 0.7, n), misalignment_rad=np.linspace(-0.03, 0.03, n),
                  theta0_rad=np.linspace(-0.05, 0.05, n), servo_compensation=np.linspace(1.5, 2.5, n))
    batch = simulate(model, SeedPID.for_rocket(rocket), n=n, rng=np.random.default_rng(3), params=params,
                     duration_s=2.0, parallel=True)
    serial = simulate(model, SeedPID.for_rocket(rocket), n=n, rng=np.random.default_rng(3), params=params,
                      duration_s=2.0, parallel=False)
    np.testing.assert_array_equal(batch.log, serial.log)
    gusts = np.random.default_rng(3).standard_normal((n, 22))
    i = 4
    single = simulate(model, SeedPID.for_rocket(rocket), n=1, rng=_Fixed(gusts[i:i + 1]),
                      params={k: v[i] for k, v in params.items()}, duration_s=2.0)
    np.testing.assert_array_equal(single.log[0], batch.log[i])


class _Fixed:
    def __init__(self, draws):
        self.draws = draws

    def standard_normal(self, size):
        assert size == self.draws.shape
        return self.draws


def test_events_burnout_apogee_and_summary():
    f = _fly("passive", duration_s=15.0)
    ev = f.events[0]
    assert ev[E_BURNOUT] == pytest.approx(3.45, abs=1.5e-3)
    alt = f.channel("altitude_m", 0)
    t = f.channel("t_s", 0)
    assert ev[E_APOGEE] == pytest.approx(t[np.argmax(alt)], abs=0.011)
    s = f.summary(0)
    assert s["apogee_m"] == alt.max() and s["stop_reason"] in ("duration", "crash")


def test_crash_stops_the_flight_and_log_stays_finite():
    f = _fly("passive", duration_s=40.0)
    assert f.events[0, E_CRASH] > 0
    assert f.stop_reason(0) == "crash"
    assert np.all(np.isfinite(f.log))
    assert f.channel("t_s", 0)[-1] < 40.0


def test_unstable_tvc_rocket_without_control_tumbles():
    f = _fly("tvc", controller=None, duration_s=4.0)
    assert f.events[0, E_TUMBLE] > 0
    f2 = _fly("tvc", ["simulation.stop_on_tumble=true"], controller=None, duration_s=4.0)
    assert f2.stop_reason(0) == "tumble"
    assert f2.channel("t_s", 0)[-1] == pytest.approx(f2.events[0, E_TUMBLE], abs=0.011)


def test_mach_above_model_limit_is_flagged():
    f = _fly("passive", CALM + ['motor.file="AeroTech_I366R"'], duration_s=3.0)
    assert f.events[0, E_MACH] > 0
    assert f.summary(0)["max_mach"] > 0.6


def test_non_finite_state_stops_that_rocket_only():
    model = build_model(load_rocket("tvc", CALM))
    iy = np.array([0.0662, 1e-300])  # a pitch inertia that overflows Qdot
    f = simulate(model, None, n=2, params={"iy_liftoff_kg_m2": iy, "iy_burnout_kg_m2": iy,
                                           "misalignment_rad": 0.05}, duration_s=1.0)
    assert f.events[0, E_NONFINITE] < 0 and f.events[1, E_NONFINITE] > 0
    assert f.stop_reason(1) == "nonfinite"
    assert np.all(np.isfinite(f.log)) and np.all(np.isfinite(f.final_state))


def test_controller_returning_nan_is_a_clear_error():
    with pytest.raises(ValueError, match="non-finite commands"):
        simulate(load_rocket("tvc"), lambda obs: np.full(1, np.nan), rng=np.random.default_rng(0), duration_s=0.1)


def test_gusts_need_a_generator():
    with pytest.raises(ValueError, match="rng"):
        simulate(load_rocket("tvc"), None, duration_s=0.1)


def test_launch_rail_holds_attitude_until_exit():
    f = _fly("passive", ["environment.rail_length=1.5", "environment.rail_angle=5", "environment.wind_speed=4",
                         "environment.gust_sd=0"], duration_s=2.0)
    exit_t = f.event_times(0)["rail_exit"]
    t = f.channel("t_s", 0)
    on_rail = t < exit_t - 0.01
    np.testing.assert_allclose(f.channel("theta_rad", 0)[on_rail], math.radians(5), atol=1e-12)
    x, z = f.channel("altitude_m", 0)[on_rail], f.channel("downrange_m", 0)[on_rail]
    moving = x > 1e-3
    np.testing.assert_allclose(-z[moving] / x[moving], math.tan(math.radians(5)), rtol=1e-9)
    assert not np.allclose(f.channel("theta_rad", 0)[t > exit_t + 0.3], math.radians(5))


def test_mass_inertia_cg_follow_burnt_fraction():
    f = _fly("tvc", duration_s=4.0)
    rocket = f.model.rocket
    t = f.channel("t_s", 0)
    frac = rocket.motor.motor.burnt_fraction(t)
    np.testing.assert_allclose(f.channel("mass_kg", 0), 0.65 - 0.05 * frac, atol=1e-12)
    np.testing.assert_allclose(f.channel("cg_m", 0), 0.55 - 0.04 * frac, atol=1e-12)
    assert f.channel("thrust_n", 0)[t > 3.46].max() == 0.0  # no hidden thrust floor after burnout


def test_zero_lift_drag_override_constant_and_mach_table():
    base = _fly("passive", CALM, duration_s=12.0).summary(0)["apogee_m"]
    low = _fly("passive", CALM + ["aero.cd0=0.2"], duration_s=12.0).summary(0)["apogee_m"]
    high = _fly("passive", CALM + ["aero.cd0=1.0"], duration_s=12.0).summary(0)["apogee_m"]
    assert low > high
    table = _fly("passive", CALM + ["aero.cd_mach=[[0.0, 1.0], [0.6, 1.0]]"], duration_s=12.0).summary(0)["apogee_m"]
    assert table == pytest.approx(high, rel=1e-12)  # a flat table is the constant
    assert low > base > high  # the computed C_D0 of this rocket lies between 0.2 and 1.0


def test_actuator_never_passes_its_mechanical_stop():
    f = _fly("tvc", duration_s=6.0)  # saturates hard after burnout; the servo overshoots its command
    assert np.abs(f.channel("actuator_rad", 0)).max() <= math.radians(10.0)
    assert np.abs(f.channel("servo_rad", 0)).max() > math.radians(50.0)
