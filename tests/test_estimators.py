"""Attitude estimators: seed 002's worked examples (reference notes TV-26, TV-27, TV-36,
TV-37, 9.3.4, Ex 9.2.1-style statistics), gyro drift, the complementary filter's tau response, the
Kalman filter's bias convergence and consistency, the honest accelerometer gating under thrust, the
default rocket flown by the seed PID on sensed, estimated attitude, reproducibility, the compiled
contract and bad parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from rocket_env.flight_computer.controllers import SeedPID
from rocket_env.flight_computer.estimators import (
    EST_COMPLEMENTARY,
    EST_GYRO,
    EST_KALMAN,
    EST_NONE,
    N_EST_PARAM,
    N_EST_STATE,
    XE_BIAS,
    XE_P00,
    XE_P01,
    XE_P11,
    XE_TH,
    XE_USED,
    AttitudeEstimator,
    EstimatingController,
    complementary_params,
    estimator_code,
    estimator_init,
    estimator_init_batch,
    estimator_rate,
    estimator_step,
    estimator_step_batch,
    gyro_params,
    kalman_params,
    kalman_params_from_spec,
    observer_gain,
    wrap_angle,
)
from rocket_env.flight_computer.sensors import MPU6050_BMP280, Sensors, SensorSpec
from rocket_env.sim import simulate

DT = 0.01
DEG = math.pi / 180.0


def _pad(ax=1.0, az=0.0):
    return ax, az


def _tilt(theta):
    """A gravity-only accelerometer reading at attitude theta (g): (cos, sin)."""
    return math.cos(theta), math.sin(theta)


# --- seed 002 worked examples ---------------------------------------------------------------------
def test_tv36_angle_wrap():
    assert math.degrees(wrap_angle(math.radians(-179.0) - math.radians(179.0))) == pytest.approx(2.0, abs=1e-9)
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)  # (-pi, pi]
    assert wrap_angle(3.0 * math.pi / 2.0) == pytest.approx(-math.pi / 2.0)
    assert wrap_angle(0.3 + 8.0 * math.pi) == pytest.approx(0.3)


def test_tv37_complementary_filter_with_zero_gyro_is_the_books_backward_euler_lpf():
    """TV-37 (Ex 9.1.2): tau = 1, dt = 0.01, V_in = sin(0.1 t) + 0.2 sin(10 t), x0 = 0, y recorded
    before the update: y(50 s) = -0.96062, y(100 s) = -0.46498. The filter's output after the
    sample at t_k is the book's x_{k+1}, so y(t) is theta_hat one sample earlier."""
    p = complementary_params(1.0, accel_hold_s=0.0)
    x = np.zeros(N_EST_STATE)
    estimator_init(EST_COMPLEMENTARY, x, p, 0.0, 0.0, *_tilt(0.0))  # V_in(0) = 0 = x0
    out = {}
    for k in range(1, 10000):
        v = math.sin(0.1 * k * DT) + 0.2 * math.sin(10.0 * k * DT)
        out[k] = estimator_step(EST_COMPLEMENTARY, x, p, 0.0, *_tilt(v), DT)
    assert out[4999] == pytest.approx(-0.96062, abs=1e-5)
    assert out[9999] == pytest.approx(-0.46498, abs=1e-5)


def test_tv26_tv27_observer_gain_by_the_books_formula():
    # TV-26 (Ex 9.3.2): L = [5, -11]; TV-27 (Ex 13.4.1): observer poles -20, -30 -> L = [54, 379.5]
    np.testing.assert_allclose(observer_gain([[0, 1], [-8, -5]], [-8, -5], [-8, -12]), [5.0, -11.0], atol=1e-9)
    np.testing.assert_allclose(observer_gain([[1, 2], [0, 3]], [1, 0], [-20, -30]), [54.0, 379.5], atol=1e-9)
    with pytest.raises(ValueError, match="not observable"):  # Ex 9.3.1
        observer_gain([[1, 2], [0, 3]], [0, 1], [-1, -2])


def test_kalman_steady_state_gain_is_the_riccati_gain_and_a_luenberger_observer():
    """Notes E2 / 9.3.4: the steady-state Kalman gain equals a Luenberger L_d in predictor form.
    On the pad (constant dt, update every step) the filter's covariance converges to the discrete
    Riccati solution; L_d = A_d K places eig(A_d - L_d C), and the book's formula recovers it."""
    sd_g, walk, tilt_sd = 0.002, 1e-3, 0.004
    p = kalman_params(sd_g, walk, tilt_sd, accel_hold_s=0.0, calibrate_bias=False, bias0_sd_rad_s=0.05)
    x = np.zeros(N_EST_STATE)
    estimator_init(EST_KALMAN, x, p, 0.0, 0.0, *_pad())
    for _ in range(20000):
        estimator_step(EST_KALMAN, x, p, 0.0, *_pad(), DT)
    F = np.array([[1.0, -DT], [0.0, 1.0]])
    C = np.array([[1.0, 0.0]])
    Q = np.diag([(sd_g * DT) ** 2, walk**2 * DT])
    R = tilt_sd**2
    P_post = np.array([[x[XE_P00], x[XE_P01]], [x[XE_P01], x[XE_P11]]])
    P_pred = F @ P_post @ F.T + Q
    P_dare = solve_discrete_are(F.T, C.T, Q, np.array([[R]]))
    np.testing.assert_allclose(P_pred, P_dare, rtol=1e-6)
    K = (P_dare @ C.T / (P_dare[0, 0] + R)).ravel()
    L_d = F @ K
    poles = np.linalg.eigvals(F - np.outer(L_d, C))
    assert np.all(np.abs(poles) < 1.0)
    np.testing.assert_allclose(observer_gain(F, C, poles), L_d, rtol=1e-6)


def test_kalman_is_statistically_consistent_over_seeds():
    """Ex 9.2.1-style statistical test (notes: random noise, so RMSE over seeds): 2000 rockets at
    rest, readings from the sensor model with the filter's own noise figures; the empirical RMS
    errors of theta and bias match sqrt(P) (NEES ~ 1)."""
    n = 2000
    spec = SensorSpec(gyro_noise_sd_rad_s=0.2 * DEG, gyro_bias_sd_rad_s=1.0 * DEG, accel_noise_sd_g=0.01)
    sensors = Sensors(spec)
    sensors.reset(n, np.random.default_rng(11))
    p = kalman_params(spec.gyro_noise_sd_rad_s, 0.0, spec.accel_noise_sd_g, accel_hold_s=0.0,
                      calibrate_bias=False, bias0_sd_rad_s=spec.gyro_bias_sd_rad_s)
    est = AttitudeEstimator("kalman", p)
    est.reset(n)
    theta = 0.05
    for k in range(301):
        r = sensors.measure(k * DT, 0.0, *_tilt(theta), 0.0)
        est.update(k * DT, r["gyro_rad_s"], r["accel_x_g"], r["accel_z_g"])
    e_th = est.theta - theta
    e_b = est.bias - sensors.gyro_bias
    assert np.sqrt(np.mean(e_th**2)) / np.sqrt(est.x[0, XE_P00]) == pytest.approx(1.0, abs=0.1)
    assert np.sqrt(np.mean(e_b**2)) / np.sqrt(est.x[0, XE_P11]) == pytest.approx(1.0, abs=0.1)
    assert abs(np.mean(e_b)) < 3.0 * np.sqrt(est.x[0, XE_P11] / n)


# --- drift, tau response, convergence ----------------------------------------------------------
def test_gyro_integration_drifts_linearly_with_slope_equal_to_the_bias():
    bias = 0.7 * DEG
    p = gyro_params()
    x = np.zeros(N_EST_STATE)
    estimator_init(EST_GYRO, x, p, 0.0, bias, *_tilt(0.02))
    assert x[XE_TH] == pytest.approx(0.02)  # levelled from the accelerometer on the pad
    t = np.arange(1, 501) * DT
    th = np.array([estimator_step(EST_GYRO, x, p, bias, *_tilt(0.02), DT) for _ in t])
    np.testing.assert_allclose(th, 0.02 + bias * t, atol=1e-12)  # the accelerometer is never used
    assert np.polyfit(t, th, 1)[0] == pytest.approx(bias, rel=1e-9)
    # calibrated on the pad, the same gyro does not drift
    pc = gyro_params(calibrate_bias=True)
    estimator_init(EST_GYRO, x, pc, 0.0, bias, *_pad())
    for _ in range(100):
        th_c = estimator_step(EST_GYRO, x, pc, bias, *_pad(), DT)
    assert th_c == pytest.approx(0.0, abs=1e-15)
    assert estimator_rate(EST_GYRO, x, bias + 0.1) == pytest.approx(0.1)


def test_complementary_filter_converges_to_the_accelerometer_tilt_with_time_constant_tau():
    tau = 0.5
    p = complementary_params(tau, accel_hold_s=0.0, init_from_accel=False, calibrate_bias=False)
    x = np.zeros(N_EST_STATE)
    target = 3.0 * DEG
    estimator_init(EST_COMPLEMENTARY, x, p, 0.0, 0.0, *_tilt(target))
    assert x[XE_TH] == 0.0  # the prior, not the accelerometer
    a = tau / (tau + DT)
    th = np.array([estimator_step(EST_COMPLEMENTARY, x, p, 0.0, *_tilt(target), DT) for _ in range(300)])
    k = np.arange(1, 301)
    np.testing.assert_allclose(th, target * (1.0 - a**k), rtol=1e-12)  # the documented step response
    assert th[49] / target == pytest.approx(1.0 - math.exp(-1.0), abs=0.005)  # 63 % after tau
    assert th[-1] == pytest.approx(target, abs=0.003 * target)  # 6 tau
    # complementary: consistent gyro and accelerometer reproduce a moving attitude (LPF + HPF = 1)
    p = complementary_params(tau, accel_hold_s=0.0, calibrate_bias=False)
    estimator_init(EST_COMPLEMENTARY, x, p, 0.0, 0.4, *_tilt(0.0))
    err = []
    for i in range(1, 400):
        t = i * DT
        err.append(estimator_step(EST_COMPLEMENTARY, x, p, 0.4 * math.cos(2.0 * t),
                                  *_tilt(0.2 * math.sin(2.0 * t)), DT) - 0.2 * math.sin(2.0 * t))
    assert np.max(np.abs(err)) < 2e-5


def test_complementary_filter_levels_a_noisy_pad_reading():
    n = 200
    sensors = Sensors(MPU6050_BMP280)
    sensors.reset(n, np.random.default_rng(2), accel_bias_g=0.0)
    est = AttitudeEstimator("complementary", complementary_params(0.5, init_from_accel=False))
    est.reset(n)
    tilt = 4.0 * DEG
    for k in range(400):
        r = sensors.measure(k * DT, 0.0, *_tilt(tilt), 0.0)
        est.update(k * DT, r["gyro_rad_s"], r["accel_x_g"], r["accel_z_g"])
    # filtered tilt noise (4 mg through tau = 0.5 s) plus the calibration error x tau: ~0.035 deg RMS
    err = est.theta - tilt
    assert np.sqrt(np.mean(err**2)) < 0.06 * DEG and np.abs(err).max() < 0.15 * DEG
    assert abs(np.mean(err)) < 0.01 * DEG
    np.testing.assert_allclose(est.bias, est.x[:, XE_BIAS])


def test_kalman_bias_converges_on_the_pad_to_the_true_bias():
    sensors = Sensors(MPU6050_BMP280)
    true_bias = np.array([1.0, -2.5, 0.3]) * DEG
    sensors.reset(3, np.random.default_rng(4), gyro_bias_rad_s=true_bias)
    p = kalman_params_from_spec(MPU6050_BMP280, calibrate_bias=False)  # learn it, do not calibrate
    est = AttitudeEstimator("kalman", p)
    est.reset(3)
    tilt = 1.5 * DEG
    for k in range(2001):  # 20 s on the pad
        r = sensors.measure(k * DT, 0.0, *_tilt(tilt), 0.0)
        est.update(k * DT, r["gyro_rad_s"], r["accel_x_g"], r["accel_z_g"])
        if k == 0:
            assert np.all(est.bias == 0.0)
    assert np.all(np.abs(est.bias - true_bias) < 0.02 * DEG)
    assert np.all(np.abs(est.bias - true_bias) < 4.0 * np.sqrt(est.x[:, XE_P11]))
    # tilt error: the accelerometer bias (0.005 g -> 0.3 deg at 1 SD) plus noise
    assert np.all(np.abs(est.theta - tilt) < 1.0 * DEG)
    # with calibration the first gyro reading is the bias
    pc = kalman_params_from_spec(MPU6050_BMP280)
    x = np.zeros(N_EST_STATE)
    estimator_init(EST_KALMAN, x, pc, 0.0, 0.02, *_pad())
    assert x[XE_BIAS] == 0.02 and x[XE_P11] == pytest.approx(MPU6050_BMP280.gyro_noise_sd_rad_s**2)


# --- the gravity-estimation caveat: thrust-dominated readings are ignored -------------------------
@pytest.mark.parametrize("kind", ["gyro", "complementary", "kalman"])
def test_thrust_dominated_reading_is_ignored_and_the_gyro_followed(kind):
    code = estimator_code(kind)
    p = {"gyro": gyro_params(calibrate_bias=True), "complementary": complementary_params(0.3),
         "kalman": kalman_params(0.001, 1e-4, 0.005)}[kind]
    x = np.zeros(N_EST_STATE)
    bias = 0.01
    estimator_init(code, x, p, 0.0, bias, *_tilt(0.01))
    th0, b0 = x[XE_TH], x[XE_BIAS]
    rate = 0.2  # rad/s, true
    # boost: 2.6 g along the nose with a transverse component; its "tilt" is 4.4 deg
    th = [estimator_step(code, x, p, rate + bias, 2.6, 0.2, DT) for _ in range(100)]
    # trapezoid: the first period averages the rest reading and the first moving one
    expected = th0 + (bias - b0) * DT * np.arange(1, 101) + rate * DT * (np.arange(1, 101) - 0.5)
    np.testing.assert_allclose(th, expected, atol=1e-12)
    assert x[XE_BIAS] == b0
    # coast: drag only (0.3 g): still not gravity
    th_c = estimator_step(code, x, p, rate + bias, -0.3, 0.0, DT)
    assert th_c == pytest.approx(th[-1] + rate * DT, abs=1e-12)


def test_a_brief_pass_through_one_g_is_not_trusted_but_a_sustained_one_is():
    p = complementary_params(0.2, accel_hold_s=0.1)
    x = np.zeros(N_EST_STATE)
    estimator_init(EST_COMPLEMENTARY, x, p, 0.0, 0.0, 2.5, 0.0)  # launched: not in the band
    assert x[XE_TH] == 0.0
    used = []
    for k in range(40):
        reading = _tilt(0.1) if 5 <= k < 8 or k >= 20 else (2.5, 0.0)  # 3 ticks in band, then from tick 20
        estimator_step(EST_COMPLEMENTARY, x, p, 0.0, *reading, DT)
        used.append(bool(x[XE_USED] > 0.0))
    assert not any(used[:29])  # the 3-tick dip and the first 0.1 s of the sustained reading
    assert all(used[29:])
    assert 0.0 < x[XE_TH] < 0.1


def test_kalman_innovation_gate_rejects_a_one_g_reading_along_the_thrust_line():
    p = kalman_params(0.001, 1e-4, 0.005)
    x = np.zeros(N_EST_STATE)
    estimator_init(EST_KALMAN, x, p, 0.0, 0.0, *_tilt(3.0 * DEG))
    for _ in range(20):
        estimator_step(EST_KALMAN, x, p, 0.0, *_tilt(3.0 * DEG), DT)
    th = x[XE_TH]
    # liftoff: thrust ~ weight, along the body axis -> (1.02, 0) g: in the band, tilt 0, 3 deg off
    estimator_step(EST_KALMAN, x, p, 0.0, 1.02, 0.0, DT)
    assert x[XE_USED] == 0.0 and x[XE_TH] == th
    p_open = kalman_params(0.001, 1e-4, 0.005, innovation_gate_sd=0.0)
    estimator_init(EST_KALMAN, x, p_open, 0.0, 0.0, *_tilt(3.0 * DEG))
    for _ in range(20):
        estimator_step(EST_KALMAN, x, p_open, 0.0, *_tilt(3.0 * DEG), DT)
    estimator_step(EST_KALMAN, x, p_open, 0.0, 1.02, 0.0, DT)
    assert x[XE_USED] == 1.0 and x[XE_TH] < th - 0.05 * DEG


# --- the default rocket on sensed, estimated attitude ----------------------------------------------
GYRO_BIAS = np.array([1.0, -1.0, 0.5]) * DEG


def _fly_estimated(rocket, kind, params, seed=7, gust_seed=1, spec=MPU6050_BMP280):
    """Fly ``rocket`` (3 rows) on the seed PID fed by the ``kind`` estimator from biased sensors."""
    ctrl = EstimatingController(SeedPID.for_rocket(rocket), Sensors(spec), AttitudeEstimator(kind, params),
                                np.random.default_rng(seed),
                                sensor_biases=dict(gyro_bias_rad_s=GYRO_BIAS, accel_bias_g=0.005))
    flight = simulate(rocket, ctrl, n=3, rng=np.random.default_rng(gust_seed), duration_s=4.0)
    h = ctrl.history()
    ev = flight.event_times(0)
    t = h["t_s"]
    burn = (t >= ev["liftoff"]) & (t <= ev["burnout"])
    return flight, h, t, burn


@pytest.mark.parametrize("kind,params", [("complementary", complementary_params(1.0)),
                                         ("kalman", kalman_params_from_spec(MPU6050_BMP280))])
def test_default_rocket_flies_on_the_filtered_attitude_within_one_degree(tvc_rocket, kind, params):
    flight, h, t, burn = _fly_estimated(tvc_rocket, kind, params)
    err = h["theta_hat_rad"] - h["theta_true_rad"]
    assert burn.sum() > 300
    max_err = np.abs(err[burn]).max(axis=0)
    assert np.all(max_err < 1.0 * DEG), np.degrees(max_err)  # figures: about 0.3-0.6 deg
    # the accelerometer was used on the pad and ignored in the boost (Kalman: not at all)
    assert np.all(h["accel_used"][t < 0.12].sum(axis=0) >= 10)
    assert np.all(h["accel_used"][burn].sum(axis=0) <= (0 if kind == "kalman" else 3))
    np.testing.assert_allclose(h["bias_hat_rad_s"][-1], GYRO_BIAS, atol=0.15 * DEG)  # pad calibration
    # the rate handed to the PID is the bias-corrected gyro
    np.testing.assert_allclose(h["rate_hat_rad_s"], h["gyro_rad_s"] - h["bias_hat_rad_s"], atol=1e-15)
    assert np.all(np.abs(h["theta_true_rad"][burn]).max(axis=0) < 3.0 * DEG)
    assert flight.summary(0)["apogee_m"] > 100.0  # climbed past 100 m in the 4 s flown


def test_default_rocket_on_plain_gyro_integration_drifts_at_the_bias(tvc_rocket):
    flight, h, t, burn = _fly_estimated(tvc_rocket, "gyro", gyro_params())
    err = h["theta_hat_rad"] - h["theta_true_rad"]
    slopes = np.array([np.polyfit(t[burn], err[burn, i], 1)[0] for i in range(3)])
    np.testing.assert_allclose(slopes, GYRO_BIAS, rtol=0.03)  # figures: 0.990, -1.003, 0.500 deg/s
    assert np.abs(err[burn][-1]).max() > 1.5 * DEG
    assert np.all(h["bias_hat_rad_s"] == 0.0)


def test_true_kind_flies_exactly_the_plain_pid(tvc_rocket):
    rocket = tvc_rocket
    plain = simulate(rocket, SeedPID.for_rocket(rocket), n=2, rng=np.random.default_rng(1), duration_s=2.0)
    ctrl = EstimatingController(SeedPID.for_rocket(rocket), Sensors(MPU6050_BMP280), AttitudeEstimator("true"),
                                np.random.default_rng(0))
    wrapped = simulate(rocket, ctrl, n=2, rng=np.random.default_rng(1), duration_s=2.0)
    np.testing.assert_array_equal(wrapped.log, plain.log)
    assert np.all(np.isnan(ctrl.history()["theta_hat_rad"]))


def test_estimated_flights_are_reproducible_from_the_seed(tvc_rocket):
    p = kalman_params_from_spec(MPU6050_BMP280)
    a = _fly_estimated(tvc_rocket, "kalman", p, seed=3)[1]
    b = _fly_estimated(tvc_rocket, "kalman", p, seed=3)[1]
    c = _fly_estimated(tvc_rocket, "kalman", p, seed=4)[1]
    for key in ("theta_hat_rad", "theta_true_rad", "gyro_rad_s", "accel_x_g"):
        np.testing.assert_array_equal(a[key], b[key])
    assert not np.array_equal(a["theta_hat_rad"], c["theta_hat_rad"])


# --- the compiled contract --------------------------------------------------------------------------
def test_est_none_is_loud_and_codes_are_stable():
    assert (EST_NONE, EST_GYRO, EST_COMPLEMENTARY, EST_KALMAN) == (0, 1, 2, 3)
    assert (N_EST_STATE, N_EST_PARAM) == (8, 12)
    assert [estimator_code(s) for s in ("true", "gyro", "complementary", "Kalman")] == [0, 1, 2, 3]
    x = np.zeros(N_EST_STATE)
    estimator_init(EST_NONE, x, gyro_params(), 0.0, 0.1, *_pad())
    assert math.isnan(x[XE_TH])
    assert math.isnan(estimator_step(EST_NONE, x, gyro_params(), 0.1, *_pad(), DT))
    assert estimator_rate(EST_NONE, x, 0.1) == 0.1


def test_compiled_step_runs_on_arrays(rng):
    """A speed sanity check (no timing assertion): the njit kernels compile and run on batches."""
    n = 4096
    gyro = 0.01 + 0.001 * rng.standard_normal(n)
    ax = 1.0 + 0.004 * rng.standard_normal(n)
    az = 0.004 * rng.standard_normal(n)
    th = np.empty(n)
    rate = np.empty(n)
    for code, p in ((EST_GYRO, gyro_params()), (EST_COMPLEMENTARY, complementary_params(1.0)),
                    (EST_KALMAN, kalman_params_from_spec(MPU6050_BMP280))):
        xs = np.zeros((n, N_EST_STATE))
        ps = np.ascontiguousarray(np.broadcast_to(p, (n, N_EST_PARAM)))
        estimator_init_batch(code, xs, ps, np.zeros(n), gyro, ax, az, th, rate)
        for _ in range(100):
            estimator_step_batch(code, xs, ps, gyro, ax, az, DT, th, rate)
        assert np.all(np.isfinite(th)) and np.all(np.isfinite(rate))
        if code == EST_KALMAN:
            assert np.all(xs[:, XE_P00] > 0.0) and np.all(xs[:, XE_P00] * xs[:, XE_P11] > xs[:, XE_P01] ** 2)
    for f in (estimator_init, estimator_step, estimator_rate, estimator_step_batch):
        assert f.signatures, f  # compiled by numba


# --- bad parameters ----------------------------------------------------------------------------------
@pytest.mark.parametrize(("call", "match"), [
    (lambda: complementary_params(0.0), r"complementary_params: tau_s = 0.0: out of range; allowed: a number > 0"),
    (lambda: complementary_params(1.0, accel_band_g=-0.1), r"accel_band_g = -0.1: out of range"),
    (lambda: kalman_params(0.001, 1e-4, 0), r"kalman_params: accel_tilt_sd_rad = 0"),
    (lambda: kalman_params(float("nan"), 1e-4, 0.01), r"kalman_params: gyro_noise_sd_rad_s = nan"),
    (lambda: kalman_params(0.001, "x", 0.01), r"bias_walk_rad_s2 = 'x': not a number"),
    (lambda: estimator_code("ekf"), r"unknown estimator 'ekf'; allowed: true, gyro, complementary, kalman"),
    (lambda: estimator_code(7), r"unknown estimator code 7"),
    (lambda: AttitudeEstimator("kalman", np.zeros(5)), r"params shape \(5,\)"),
    (lambda: AttitudeEstimator("complementary", gyro_params()), "tau_s > 0"),
    (lambda: estimator_step(EST_GYRO, np.zeros(N_EST_STATE), gyro_params(), 0.0, 1.0, 0.0, 0.0), "dt_s must be > 0"),
    (lambda: estimator_init(9, np.zeros(N_EST_STATE), gyro_params(), 0.0, 0.0, 1.0, 0.0), "unknown estimator kind"),
    (lambda: EstimatingController(SeedPID(0.6, 0.0, 0.2, 0.17), Sensors(), AttitudeEstimator("gyro"), 42),
     "Generator"),
], ids=["tau_zero", "accel_band_negative", "kalman_tilt_sd_zero", "kalman_gyro_sd_nan", "kalman_walk_not_number",
        "unknown_name", "unknown_code", "params_shape", "complementary_with_gyro_params", "step_dt_zero",
        "init_unknown_kind", "rng_not_a_generator"])
def test_bad_parameters_raise_clear_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_bad_samples_raise_clear_errors():
    est = AttitudeEstimator("gyro", gyro_params())
    est.reset(2)
    est.update(0.0, np.zeros(2), np.ones(2), np.zeros(2))
    with pytest.raises(ValueError, match="not after the previous sample"):
        est.update(0.0, np.zeros(2), np.ones(2), np.zeros(2))
    with pytest.raises(ValueError, match=r"gyro has shape \(3,\)"):
        est.update(0.01, np.zeros(3), np.ones(2), np.zeros(2))
