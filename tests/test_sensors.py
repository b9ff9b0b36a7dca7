"""The flight-computer sensor models: signs, truth against the env core, noise and bias
statistics, sample-and-hold, saturation, GNSS, reproducibility and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rocket_env.config import load_rocket
from rocket_env.envs.core import EP_BIAS, OUT_T, RocketBatch
from rocket_env.envs.task import make_task
from rocket_env.flight_computer.sensors import (
    ACCEL_FULL_SCALE_G,
    GYRO_FULL_SCALE_RAD_S,
    IDEAL,
    MPU6050_BMP280,
    MPU6050_BMP280_NEO6M,
    N_DRAWS,
    Sensors,
    SensorSpec,
    sense,
    sensor_spec,
    specific_force_from_acceleration,
)
from rocket_env.physics.model import build_model
from rocket_env.sim import simulate
from rocket_env.sim.state import S_Q, initial_states

CALM = ["environment.wind_speed=0", "environment.gust_sd=0"]


@pytest.fixture(scope="module")
def model():
    return build_model(load_rocket("tvc", CALM))


def _ideal(n=1, **kw):
    s = Sensors(IDEAL.replace(**kw) if kw else IDEAL)
    s.reset(n, np.random.default_rng(0))
    return s


def test_on_the_pad_the_accelerometer_reads_plus_one_g_along_the_nose(model):
    tilt = np.radians([0.0, 5.0, -10.0])
    p = model.batch_params(3, theta0_rad=tilt)
    st = initial_states(p)
    r = _ideal(3).sample(0.0, st, p, np.zeros((3, 1)), model)
    np.testing.assert_allclose(r["accel_x_g"], np.cos(tilt), atol=1e-12)
    np.testing.assert_allclose(r["accel_z_g"], np.sin(tilt), atol=1e-12)
    np.testing.assert_allclose(np.arctan2(r["accel_z_g"], r["accel_x_g"]), tilt, atol=1e-12)
    np.testing.assert_allclose(r["baro_alt_m"], 0.0)
    # the finite-difference route (EstimatingController) agrees at rest
    fx, fz = specific_force_from_acceleration(tilt, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(fx, np.cos(tilt), atol=1e-12)
    np.testing.assert_allclose(fz, np.sin(tilt), atol=1e-12)


def test_in_flight_the_truth_is_the_env_cores_sense_and_thrust_reads_positive(model):
    f = simulate(model, None, n=2, duration_s=1.0, params={"theta0_rad": np.radians([0.0, 3.0])})
    st, p = f.final_state, f.params
    gusts = np.zeros((2, 1))
    r = _ideal(2).sample(1.0, st, p, gusts, model)
    m = model
    h = np.empty(4)
    for i in range(2):
        sense(st[i], p[i], gusts[i], 1.0, np.zeros(4), np.zeros(4), 0.0, m.tables, h)
        assert r["gyro_rad_s"][i] == h[1] == st[i, S_Q]
        assert r["accel_x_g"][i] == pytest.approx(h[2], abs=1e-12)
        assert r["accel_z_g"][i] == pytest.approx(h[3], abs=1e-12)
    # F15 at 1 s: about 15.4 N on 0.64 kg minus drag -> over 2 g along the nose: gravity is invisible
    assert np.all(r["accel_x_g"] > 2.0)
    assert np.all(np.abs(np.hypot(r["accel_x_g"], r["accel_z_g"]) - 1.0) > 0.5)


class _Draws:
    """A stand-in Generator whose measure() block carries given normals in the gyro and
    accelerometer columns (0, 1, 2 of Sensors' N_DRAWS block)."""

    def __init__(self):
        self.block = None

    def standard_normal(self, shape):
        assert shape == self.block.shape
        return self.block


def test_the_env_cores_compiled_sensors_equal_sensors_measure_for_the_same_truth_bias_and_draws():
    task = make_task(wind_speed_m_s=3.0, gust_sd_m_s=1.0, gyro_noise_sd_rad_s=20.0, gyro_bias_sd_rad_s=0.5,
                     accel_noise_sd_g=6.0)  # large enough that both IMU axes saturate now and then
    n = 3
    batch = RocketBatch(task, n, parallel=False)
    batch.reset_rows(np.arange(n), [np.random.default_rng(10 + i) for i in range(n)])
    spec = SensorSpec(gyro_noise_sd_rad_s=task.gyro_noise_sd_rad_s, accel_noise_sd_g=task.accel_noise_sd_g)
    sensors = Sensors(spec)
    sensors.reset(n, np.random.default_rng(0), gyro_bias_rad_s=batch.ep[:, EP_BIAS], accel_bias_g=0.0)
    draws = _Draws()
    sensors.rng = draws
    actions = np.random.default_rng(1).uniform(-1.0, 1.0, (60, n))
    saturated = np.zeros(3, dtype=bool)
    for tick in range(61):
        if tick:
            batch.step(actions[tick - 1])
        assert not batch.done.any()
        draws.block = np.zeros((n, N_DRAWS))
        draws.block[:, 0:3] = batch.noise[:, min(tick, batch.noise.shape[1] - 1), 1:4]
        r = sensors.sample(batch.out[0, OUT_T], batch.states, batch.params, batch.gusts, task.model)
        h = batch.hist[:, 0]  # no latency: the sample of this tick (gyro, accel x, accel z in columns 1-3)
        for j, key in enumerate(("gyro_rad_s", "accel_x_g", "accel_z_g")):
            np.testing.assert_array_equal(r[key], h[:, j + 1], err_msg=f"{key} at tick {tick}")
        saturated |= np.any(np.abs(h[:, 1:4]) == [GYRO_FULL_SCALE_RAD_S, ACCEL_FULL_SCALE_G, ACCEL_FULL_SCALE_G],
                            axis=0)
    assert saturated.all()
    np.testing.assert_array_equal(spec.sense_noise_sd, task.noise_sd)


def test_gyro_is_positive_when_theta_increases(model):
    # uncontrolled and unstable, tipped either way: the two rockets tumble in opposite senses
    f = simulate(model, None, n=2, duration_s=2.0,
                 params={"theta0_rad": np.radians([2.0, -2.0]), "misalignment_rad": 0.0})
    for i in range(2):
        theta = f.channel("theta_rad", i)
        q = f.channel("q_rad_s", i)
        q_mid = 0.5 * (q[1:] + q[:-1])
        moving = np.abs(q_mid) > 1e-3
        assert moving.sum() > 20
        assert np.all(np.sign(np.diff(theta)[moving]) == np.sign(q_mid[moving]))
    assert f.channel("q_rad_s", 0)[-1] * f.channel("q_rad_s", 1)[-1] < 0.0  # mirrored flights
    st = f.final_state.copy()
    st[0, S_Q] = 0.3
    r = _ideal(2).sample(2.0, st, f.params, np.zeros((2, 1)), model)
    assert r["gyro_rad_s"][0] == 0.3 and r["gyro_deg_s"][0] == pytest.approx(math.degrees(0.3))
    assert r["gyro_rad_s"][1] == st[1, S_Q] != 0.0


def test_noise_and_bias_statistics_follow_the_spec():
    spec = SensorSpec(gyro_noise_sd_rad_s=0.01, gyro_bias_sd_rad_s=0.03, accel_noise_sd_g=0.02, accel_bias_sd_g=0.05,
                      baro_noise_sd_m=0.7, baro_bias_sd_m=2.0)
    n = 4000
    s = Sensors(spec)
    s.reset(n, np.random.default_rng(3))
    assert np.std(s.gyro_bias) == pytest.approx(0.03, rel=0.05)
    assert np.std(s.accel_bias[:, 1]) == pytest.approx(0.05, rel=0.05)
    assert np.std(s.baro_bias) == pytest.approx(2.0, rel=0.05)
    r = s.measure(0.0, 0.0, 1.0, 0.0, 10.0)
    assert np.std(r["gyro_rad_s"] - s.gyro_bias) == pytest.approx(0.01, rel=0.05)
    assert np.std(r["accel_x_g"] - 1.0 - s.accel_bias[:, 0]) == pytest.approx(0.02, rel=0.05)
    assert np.std(r["baro_alt_m"] - 10.0 - s.baro_bias) == pytest.approx(0.7, rel=0.05)
    # explicit biases override the draws without shifting the noise stream
    s2 = Sensors(spec)
    s2.reset(n, np.random.default_rng(3), gyro_bias_rad_s=0.5, accel_bias_g=np.zeros((n, 2)))
    r2 = s2.measure(0.0, 0.0, 1.0, 0.0, 10.0)
    np.testing.assert_allclose(r2["gyro_rad_s"] - 0.5, r["gyro_rad_s"] - s.gyro_bias, atol=1e-12)


def test_each_sensor_is_sampled_and_held_at_its_own_period():
    spec = SensorSpec(gyro_noise_sd_rad_s=0.01, gyro_period_s=0.001, accel_noise_sd_g=0.01, accel_period_s=0.025,
                      baro_noise_sd_m=0.5, baro_period_s=0.05)
    s = Sensors(spec)
    s.reset(1, np.random.default_rng(1))
    fresh = {"gyro": [], "accel": [], "baro": []}
    baro = []
    for k in range(21):
        r = s.measure(k * 0.01, 0.0, 1.0, 0.0, 0.0)
        for name in fresh:
            fresh[name].append(bool(r[f"{name}_fresh"][0]))
        baro.append(r["baro_alt_m"][0])
    assert all(fresh["gyro"])
    # 40 Hz read at 100 Hz: the first tick at or after each multiple of 25 ms (8 refreshes in 0.2 s)
    assert [k for k, f in enumerate(fresh["accel"]) if f] == [0, 3, 5, 8, 10, 13, 15, 18, 20]
    assert [k for k, f in enumerate(fresh["baro"]) if f] == [0, 5, 10, 15, 20]
    for k in range(21):  # held between refreshes
        assert baro[k] == baro[5 * (k // 5)]
    assert len(set(baro)) == 5


def test_saturation_at_full_scale():
    s = Sensors(MPU6050_BMP280.replace(gyro_noise_sd_rad_s=0.0, gyro_bias_sd_rad_s=0.0, accel_noise_sd_g=0.0,
                                       accel_bias_sd_g=0.0))
    s.reset(2, np.random.default_rng(0))
    r = s.measure(0.0, np.array([50.0, -50.0]), np.array([30.0, -30.0]), np.array([-20.0, 1.0]), 0.0)
    np.testing.assert_allclose(r["gyro_deg_s"], [2000.0, -2000.0])
    np.testing.assert_allclose(r["accel_x_g"], [16.0, -16.0])
    np.testing.assert_allclose(r["accel_z_g"], [-16.0, 1.0])


def test_gnss_is_nan_without_a_receiver_and_noisy_at_its_rate_with_one():
    s = Sensors(MPU6050_BMP280)
    s.reset(3, np.random.default_rng(0))
    r = s.measure(0.0, 0.0, 1.0, 0.0, 5.0, 1.0, 2.0, 3.0)
    assert np.all(np.isnan(r["gnss_x_m"])) and not np.any(r["gnss_fresh"])
    s = Sensors(MPU6050_BMP280_NEO6M)
    s.reset(2000, np.random.default_rng(0))
    fresh = []
    for k in range(41):
        r = s.measure(k * 0.01, 0.0, 1.0, 0.0, 100.0, 20.0, 30.0, -4.0)
        fresh.append(bool(r["gnss_fresh"][0]))
    assert [k for k, f in enumerate(fresh) if f] == [0, 20, 40]
    assert np.std(r["gnss_x_m"] - 100.0) == pytest.approx(5.0, rel=0.06)
    assert np.mean(r["gnss_z_m"]) == pytest.approx(20.0, abs=0.5)
    assert np.std(r["gnss_vz_m_s"] + 4.0) == pytest.approx(0.1, rel=0.06)
    with pytest.raises(ValueError, match="GNSS is on"):
        s2 = Sensors(MPU6050_BMP280_NEO6M)
        s2.reset(1, np.random.default_rng(0))
        s2.measure(0.0, 0.0, 1.0, 0.0, 0.0)


def test_same_seed_same_readings(model):
    p = model.batch_params(4)
    st = initial_states(p)

    def run(seed):
        s = Sensors(MPU6050_BMP280)
        s.reset(4, np.random.default_rng(seed))
        return np.array([s.sample(k * 0.01, st, p, np.zeros((4, 1)), model)["gyro_rad_s"] for k in range(10)])

    np.testing.assert_array_equal(run(5), run(5))
    assert not np.array_equal(run(5), run(6))


def test_bad_specs_and_calls_raise_clear_errors(model):
    with pytest.raises(ValueError, match=r"SensorSpec.gyro_noise_sd_rad_s = -1.0: out of range; allowed: a finite"):
        SensorSpec(gyro_noise_sd_rad_s=-1.0)
    with pytest.raises(ValueError, match=r"SensorSpec.baro_period_s = nan"):
        SensorSpec(baro_period_s=float("nan"))
    with pytest.raises(ValueError, match=r"SensorSpec.accel_full_scale_g = 0.0: out of range; allowed: a number > 0"):
        SensorSpec(accel_full_scale_g=0.0)
    with pytest.raises(ValueError, match="not a number"):
        SensorSpec(gyro_period_s="fast")
    with pytest.raises(ValueError, match="has no field 'gyro_sd'"):
        MPU6050_BMP280.replace(gyro_sd=1.0)
    with pytest.raises(ValueError, match="unknown sensor preset 'bno055'; allowed: ideal, mpu6050_bmp280"):
        sensor_spec("bno055")
    s = Sensors("MPU6050_BMP280")
    with pytest.raises(RuntimeError, match="reset"):
        s.measure(0.0, 0.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="n = 0"):
        s.reset(0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="Generator"):
        s.reset(2, 42)
    with pytest.raises(ValueError, match="gyro_bias_rad_s"):
        s.reset(2, np.random.default_rng(0), gyro_bias_rad_s=[1.0, 2.0, 3.0])
    s.reset(2, np.random.default_rng(0))
    s.measure(0.1, 0.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="not decreasing"):
        s.measure(0.05, 0.0, 1.0, 0.0, 0.0)
    p = model.batch_params(3)
    with pytest.raises(ValueError, match="expected 2 rows"):
        s.sample(0.2, initial_states(p), p, np.zeros((3, 1)), model)
