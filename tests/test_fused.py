"""The compiled closed loop (rocket_env.sim.laws): the built-in controllers flown inside the
kernels give the same flights and episodes as their numpy twins flown tick by tick.

The per-tick path (``fused=False``) calls the controller's numpy ``act``; the fused path runs the
compiled law in the kernel. Both fly the seed PID with every option (S0-CTRL-2..7: anti-windup,
k-damping, torque control, derivative on error or measurement, the reduction ratio, the canard sign
flip S0-CONV-8), per-row gains, and the state feedback with its schedule, integral, observer and
reference prefilter (which also gets its own properties: steps shaped, ramps followed with no lag).
"""

from __future__ import annotations

import numpy as np
import pytest

from rocket_env.config import with_changes
from rocket_env.envs.rollout import rollout
from rocket_env.envs.task import make_task
from rocket_env.flight_computer.controllers import SeedPID, StateFeedbackController
from rocket_env.sim import simulate
from rocket_env.sim.laws import LAW_PID, ControlLaw

TOL_RAD = 1e-12  # the fused and per-tick flights agree to this (in practice bit for bit for the PID)

PID_OPTIONS = {
    "defaults": {},
    "integral, anti-windup": {"ki": 0.8},
    "no anti-windup": {"ki": 0.6, "anti_windup": False},
    "k-damping": {"k_damping": 0.04},
    "derivative on measurement": {"derivative_on": "measurement", "ki": 0.3},
    "torque controller": {"torque_controller": True, "ki": 0.5},
    "k_all": {"k_all": 0.7},
    "step setpoint": {"setpoint": "step:10@0.5", "ki": 0.5},
    "ramp setpoint, torque, measurement": {"setpoint": "ramp:15@0.5", "torque_controller": True,
                                           "derivative_on": "measurement", "ki": 0.7, "k_damping": 0.02},
    "saturating gains": {"kp": 8.0, "kd": 1.5, "ki": 3.0},
}


def _flights(rocket, make, n=3, **kw):
    """The same flight twice, fused and per tick, each with a fresh controller and Generator."""
    theta0 = np.linspace(-0.03, 0.04, n)
    out = []
    for fused in (True, False):
        out.append(simulate(rocket, make(), n=n, rng=np.random.default_rng(7), params={"theta0_rad": theta0},
                            fused=fused, **kw))
    return out


def _assert_same_flight(a, b):
    assert a.meta["fused"] and not b.meta["fused"]
    assert a.log.shape == b.log.shape
    np.testing.assert_array_equal(a.n_ticks, b.n_ticks)
    np.testing.assert_array_equal(a.events, b.events)
    assert np.max(np.abs(a.channel("theta_rad") - b.channel("theta_rad"))) <= TOL_RAD
    np.testing.assert_allclose(a.log, b.log, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(a.final_state, b.final_state, rtol=0.0, atol=1e-9)


@pytest.mark.parametrize("option", list(PID_OPTIONS))
@pytest.mark.parametrize("name", ["tvc", "active_fins"])
def test_fused_pid_flight_equals_the_per_tick_flight(rockets, name, option):
    # tvc: reduction 5; active_fins: canards ahead of the CG, so the gains flip sign (S0-CONV-8)
    rocket = rockets[name]
    a, b = _flights(rocket, lambda: SeedPID.for_rocket(rocket, **PID_OPTIONS[option]))
    _assert_same_flight(a, b)
    assert np.max(np.abs(a.channel("actuator_cmd_rad"))) > 0.0  # the controller did fly the rocket


def test_fused_pid_with_a_reduction_ratio_and_per_rocket_gains(tvc_rocket):
    rocket = with_changes(tvc_rocket, actuator={"reduction": 3.0})
    kp, ki, kd = np.array([0.3, 0.8, 1.6]), np.array([0.0, 0.7, 1.1]), np.array([0.1, 0.15, 0.3])
    a, b = _flights(rocket, lambda: SeedPID.for_rocket(rocket, kp=kp, ki=ki, kd=kd))
    _assert_same_flight(a, b)
    # per-row gains: three different flights
    assert len({round(float(x), 9) for x in a.channel("theta_rad")[:, 150]}) == 3


def test_fused_flight_without_a_controller_and_without_logs(tvc_rocket):
    a, b = _flights(tvc_rocket, lambda: None)
    _assert_same_flight(a, b)
    c, d = _flights(tvc_rocket, lambda: SeedPID.for_rocket(tvc_rocket), log=False)
    assert c.log.shape == d.log.shape == (3, 0, c.log.shape[2])
    np.testing.assert_array_equal(c.n_ticks, d.n_ticks)
    np.testing.assert_array_equal(c.final_state, d.final_state)


def test_fused_flight_stops_like_the_per_tick_flight(tvc_rocket):
    # stop at apogee / tumble: the rows end at different ticks and the log is trimmed the same way
    rocket = with_changes(tvc_rocket, simulation={"stop_at_apogee": True, "stop_on_tumble": True})
    a, b = _flights(rocket, lambda: SeedPID.for_rocket(rocket, kp=0.05, kd=0.0), n=4)
    _assert_same_flight(a, b)
    assert len(set(a.n_ticks.tolist())) > 1


def _state_feedback(rocket, k_i: float, prefilter_rad_s: float = 0.0):
    from tuners.lqr import design_lqr

    c = design_lqr(rocket).controller()
    return StateFeedbackController(c.times_s, c.K, c.Ad, c.Bd, c.C, c.L, c.max_angle_rad, c.period_s,
                                   k_i=np.full(c.times_s.shape[0], k_i), ignition_delay_s=c.ignition_delay_s,
                                   prefilter_rad_s=prefilter_rad_s)


@pytest.mark.parametrize("k_i", [0.0, 0.4])
def test_fused_state_feedback_flight_equals_the_per_tick_flight(tvc_rocket, k_i):
    ctrl = _state_feedback(tvc_rocket, k_i)
    a, b = _flights(tvc_rocket, lambda: ctrl)
    _assert_same_flight(a, b)


def test_fused_single_point_state_feedback(tvc_rocket):
    c = _state_feedback(tvc_rocket, 0.2)
    one = StateFeedbackController(c.times_s[3:4], c.K[3:4], c.Ad[3:4], c.Bd[3:4], c.C, c.L[3:4], c.max_angle_rad,
                                  c.period_s, k_i=c.k_i[3:4])
    a, b = _flights(tvc_rocket, lambda: one)
    _assert_same_flight(a, b)


# --- through the env core --------------------------------------------------------------------------


def _rollouts(task, make, seeds, tasks=None, **kw):
    return [rollout(task, make(), seeds, tasks=tasks, fused=fused, **kw) for fused in (True, False)]


def _assert_same_rollout(a, b):
    assert a.meta["fused"] and not b.meta["fused"]
    assert a.theta_rad.shape == b.theta_rad.shape
    np.testing.assert_array_equal(a.steps, b.steps)
    np.testing.assert_array_equal(a.events, b.events)
    np.testing.assert_array_equal(a.failed, b.failed)
    assert np.max(np.abs(a.theta_rad - b.theta_rad)) <= TOL_RAD
    for field in ("q_rad_s", "setpoint_rad", "actuator_rad", "action"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(a.episode_cost, b.episode_cost, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.cost_components, b.cost_components, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("option", ["defaults", "integral, anti-windup", "derivative on measurement",
                                    "ramp setpoint, torque, measurement", "saturating gains"])
def test_fused_pid_rollout_equals_the_per_tick_rollout(track_task, option):
    seeds = list(range(12))
    a, b = _rollouts(track_task, lambda: SeedPID.for_rocket(track_task.rocket, **PID_OPTIONS[option]), seeds)
    _assert_same_rollout(a, b)


def test_fused_rollout_with_per_row_gains_tasks_sensors_and_an_estimator():
    task = make_task(rocket="tvc", task="track", setpoint="random", wind_speed_m_s=(0.0, 4.0),
                     gust_sd_m_s=(0.0, 0.5), gyro_noise_sd_rad_s=0.002, gyro_bias_sd_rad_s=0.001,
                     accel_noise_sd_g=0.01, sensor_latency_steps=1, attitude_estimator="kalman")
    hold = make_task(rocket="tvc", task="hold", setpoint="zero", gyro_noise_sd_rad_s=0.002,
                     gyro_bias_sd_rad_s=0.001, accel_noise_sd_g=0.01, sensor_latency_steps=1,
                     attitude_estimator="kalman", after_burnout_s=0.5)
    tasks = [task, hold] * 5
    seeds = list(range(100, 110))
    kp = np.linspace(0.2, 1.5, 10)
    a, b = _rollouts(task, lambda: SeedPID.for_rocket(task.rocket, kp=kp, ki=0.6), seeds, tasks=tasks)
    _assert_same_rollout(a, b)


def test_fused_state_feedback_rollout_equals_the_per_tick_rollout(track_task):
    ctrl = _state_feedback(track_task.rocket, 0.3)
    a, b = _rollouts(track_task, lambda: ctrl, list(range(8)))
    _assert_same_rollout(a, b)


# --- the state feedback's reference prefilter ---------------------------------------------------------

PREFILTER_RAD_S = 8.0


def _max_command_change(ro):
    return float(np.max(np.abs(np.diff(ro.action, axis=1))))


@pytest.mark.parametrize("setpoint", ["step:10@0.5", "ramp:8@0.4"])
def test_fused_state_feedback_with_the_prefilter_equals_the_per_tick_rollout(setpoint):
    task = make_task(rocket="tvc", task="track", setpoint=setpoint)
    seeds = list(range(4))
    ctrl = _state_feedback(task.rocket, 0.3, prefilter_rad_s=PREFILTER_RAD_S)
    a, b = _rollouts(task, lambda: ctrl, seeds)
    _assert_same_rollout(a, b)
    # the filter shapes the setpoint's jump (of the angle or of the rate): no command spike
    raw = rollout(task, _state_feedback(task.rocket, 0.3), seeds)
    assert _max_command_change(a) < 0.7 * _max_command_change(raw)


def test_a_prefilter_of_zero_or_of_vanishing_time_constant_flies_the_raw_setpoint():
    # prefilter 0 is the setpoint as is; a filter far faster than the period (w dt = 100) follows it
    # within e^-100: the same flights
    task = make_task(rocket="tvc", task="track", setpoint="random")
    seeds = list(range(6))
    off = rollout(task, _state_feedback(task.rocket, 0.3), seeds)
    fast = rollout(task, _state_feedback(task.rocket, 0.3, prefilter_rad_s=1e4), seeds)
    assert np.max(np.abs(off.theta_rad - fast.theta_rad)) <= TOL_RAD
    np.testing.assert_array_equal(off.action, fast.action)


def _reference_trace(setpoint, w_rad_s, t_end_s=2.0):
    """The prefilter's reference (t, sp, r, r') fed a setpoint program tick by tick, with its rate
    as the env's observation carries it (column 3)."""
    from rocket_env.config import parse_setpoint
    from rocket_env.sim import SensedState

    ctrl = _state_feedback(make_task(rocket="tvc").rocket, 0.0, prefilter_rad_s=w_rad_s)
    prog = parse_setpoint(setpoint)
    dt = ctrl.period_s
    rows = []
    for k in range(int(round(t_end_s / dt))):
        t = k * dt
        sp = float(prog.at(t))
        rate = prog.value if prog.kind == "ramp" and t >= prog.t_s else 0.0
        feats = np.zeros((1, 4))
        feats[0, 3] = rate
        ctrl.act(SensedState(t_s=t, theta_rad=np.zeros(1), q_rad_s=np.zeros(1), actuator_rad=np.zeros(1),
                             active=np.ones(1, bool), setpoint_rad=np.array([sp]), features=feats))
        rows.append((t, sp, float(ctrl.r[0]), float(ctrl.r_dot[0])))
    return np.array(rows)


def test_the_prefilter_follows_a_ramp_with_no_steady_lag():
    w = PREFILTER_RAD_S
    tr = _reference_trace("ramp:8@0.3", w)
    t, sp, r = tr[:, 0], tr[:, 1], tr[:, 2]
    rate = np.radians(8.0)
    lag_without_feedforward = 2.0 * rate / w  # a critically damped filter on sp alone lags a ramp by 2 a / w
    late = t >= 0.3 + 12.0 / w
    assert np.max(np.abs(r[late] - sp[late])) < 1e-3 * lag_without_feedforward
    np.testing.assert_allclose(tr[late, 3], rate, rtol=1e-3)
    assert np.max(np.abs(r[t < 0.3])) == 0.0  # nothing moves before the program does


def test_the_prefilter_shapes_a_step_without_overshoot():
    w = PREFILTER_RAD_S
    tr = _reference_trace("step:10@0.5", w)
    t, sp, r, r_dot = tr.T
    step = np.radians(10.0)
    after = t >= 0.5
    assert np.all(np.diff(r) >= 0.0) and np.all(r <= sp + 1e-15)  # critically damped: monotone, no overshoot
    assert r[after][0] < 0.01 * step  # the first tick sees the jump shaped, not the jump
    assert np.max(np.abs(np.diff(r_dot))) < 1.1 * step * w**2 * 0.01  # r'' <= w^2 step: no rate spike
    assert abs(r[-1] - step) < 1e-4 * step


def test_a_negative_prefilter_is_refused(tvc_rocket):
    c = _state_feedback(tvc_rocket, 0.0)
    with pytest.raises(ValueError, match="prefilter_rad_s = -1.0"):
        StateFeedbackController(c.times_s, c.K, c.Ad, c.Bd, c.C, c.L, c.max_angle_rad, c.period_s,
                                prefilter_rad_s=-1.0)


def test_chunked_rollout_equals_one_batch_and_logs_can_be_dropped(track_task):
    seeds = list(range(11))
    pid = SeedPID.for_rocket(track_task.rocket, kp=np.linspace(0.3, 1.2, 11))
    whole = rollout(track_task, pid, seeds)
    chunked = rollout(track_task, pid, seeds, chunk_rows=4, parallel=False)
    bare = rollout(track_task, pid, seeds, logs=False)
    np.testing.assert_array_equal(whole.theta_rad, chunked.theta_rad)
    np.testing.assert_array_equal(whole.episode_cost, chunked.episode_cost)
    np.testing.assert_array_equal(whole.episode_cost, bare.episode_cost)
    np.testing.assert_array_equal(whole.events, bare.events)
    with pytest.raises(ValueError, match="logs=False"):
        bare.metrics(0)


# --- errors ---------------------------------------------------------------------------------------


def test_fused_true_refuses_a_controller_without_a_compiled_law(tvc_rocket, hold_task):
    class Plain:
        def reset(self, n):
            pass

        def act(self, obs):
            return np.zeros(obs.theta_rad.shape[0])

    with pytest.raises(ValueError, match="Plain has no compiled law"):
        simulate(tvc_rocket, Plain(), rng=np.random.default_rng(0), duration_s=0.1, fused=True)
    with pytest.raises(ValueError, match="Plain has no compiled law"):
        rollout(hold_task, Plain(), [0], fused=True)
    with pytest.raises(ValueError, match="fused = 'yes'"):
        simulate(tvc_rocket, None, rng=np.random.default_rng(0), duration_s=0.1, fused="yes")


def test_a_law_that_returns_a_non_finite_command_is_a_clear_error(tvc_rocket, hold_task):
    class Broken:
        def reset(self, n):
            pass

        def compiled_law(self, n, tick_times_s):
            law = SeedPID.for_rocket(tvc_rocket).compiled_law(n, tick_times_s)
            law.row_params[:] = np.nan
            return law

    with pytest.raises(ValueError, match=r"non-finite commands for rockets \[0, 1\] at t=0 s"):
        simulate(tvc_rocket, Broken(), n=2, rng=np.random.default_rng(0), duration_s=0.1)
    with pytest.raises(ValueError, match=r"non-finite commands for rows \[0\] at t=0 s"):
        rollout(hold_task, Broken(), [0])


def test_per_rocket_gains_of_the_wrong_length_are_refused(tvc_rocket):
    pid = SeedPID.for_rocket(tvc_rocket, kp=np.array([0.3, 0.4]))
    with pytest.raises(ValueError, match="kp has 2 values for 3 rockets"):
        pid.compiled_law(3, np.zeros(10))
    law = pid.compiled_law(2, np.arange(5) * 0.01)
    assert isinstance(law, ControlLaw) and law.kind == LAW_PID and law.row_params.shape == (2, 5)
