"""The seed PID against the controller vectors of the reference notes (A.18, S0-CTRL-3..7)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rocket_env.flight_computer.controllers import SeedPID, canards_ahead_of_cg

DMAX = math.radians(10)


def _pid(**kw):
    args = dict(kp=0.6, ki=0.05, kd=0.2, max_angle_rad=DMAX, reduction=5.0, period_s=0.01)
    args.update(kw)
    return SeedPID(**args)


def _run(pid, errors, thrusts=None):
    out = []
    for k, e in enumerate(errors):
        t = 0.01 * (k + 1)
        if thrusts is not None:
            pid.thrust_n = lambda _t, f=thrusts[k]: f
        out.append((float(pid.servo_command(t, np.array([-e]), np.zeros(1))[0]), float(pid.integral[0])))
    return out


def test_anti_windup_vector():
    res = _run(_pid(), [0.1] * 4)
    expected = [(0.872665, 0.0), (0.30025, 0.001), (0.3005, 0.002), (0.30075, 0.003)]
    for (u, i), (u_ref, i_ref) in zip(res, expected, strict=True):
        assert u == pytest.approx(u_ref, abs=1e-6)
        assert i == pytest.approx(i_ref, abs=1e-12)


def test_torque_controller_vector():
    pid = _pid(torque_controller=True, reference_thrust_n=30.0, thrust_n=lambda t: 15.0)
    res = _run(pid, [0.02] * 3, thrusts=[15.0, 15.0, 60.0])
    for (u, _), ref in zip(res, [0.872665, 0.1201, 0.03005], strict=True):
        assert u == pytest.approx(ref, abs=1e-6)


def test_without_anti_windup_integrates_always_and_only_the_damping_saturation_clips():
    pid = _pid(anti_windup=False)
    res = _run(pid, [0.1] * 3)
    assert [i for _, i in res] == pytest.approx([0.0005, 0.0015, 0.0025])
    assert res[0][0] == pytest.approx(DMAX * 5)  # the second saturation still applies (S0-CTRL-5)


def test_k_damping_and_second_saturation():
    pid = _pid(ki=0.0, kd=0.0, k_damping=0.1)
    u = pid.servo_command(0.01, np.array([0.0]), np.array([0.5]))
    assert u[0] == pytest.approx(-0.05 * 5)
    u = pid.servo_command(0.02, np.array([0.0]), np.array([50.0]))
    assert u[0] == pytest.approx(-DMAX * 5)


def test_derivative_on_measurement_has_no_setpoint_kick():
    on_err = _pid(ki=0.0, setpoint="step:5@0.0")
    on_meas = _pid(ki=0.0, setpoint="step:5@0.0", derivative_on="measurement")
    zero = np.zeros(1)
    assert abs(on_err.servo_command(0.01, zero, zero)[0]) == pytest.approx(DMAX * 5)  # derivative kick
    assert on_meas.servo_command(0.01, zero, zero)[0] == pytest.approx(0.6 * math.radians(5) * 5)


def test_setpoint_program_and_batch_independence():
    pid = _pid(setpoint="ramp:15@0.5")
    theta = np.array([0.0, 0.01, -0.01])
    u = pid.servo_command(0.4, theta, np.zeros(3))
    assert u == pytest.approx(_pid().servo_command(0.4, theta, np.zeros(3)))
    single = _pid(setpoint="ramp:15@0.5")
    single.servo_command(0.4, theta[1:2], np.zeros(1))
    np.testing.assert_allclose(pid.servo_command(0.8, theta, np.zeros(3))[1],
                               single.servo_command(0.8, theta[1:2], np.zeros(1))[0])


def test_canards_flip_the_gain_sign(fins_rocket, tvc_rocket):
    assert canards_ahead_of_cg(fins_rocket)
    pid = SeedPID.for_rocket(fins_rocket)
    assert pid.k_all == -1.0
    assert not canards_ahead_of_cg(tvc_rocket)
    assert SeedPID.for_rocket(tvc_rocket).k_all == 1.0


def test_bad_gains_are_rejected():
    with pytest.raises(ValueError, match="kp"):
        _pid(kp=float("nan"))
    with pytest.raises(ValueError, match="derivative_on"):
        _pid(derivative_on="rate")
    with pytest.raises(ValueError, match="thrust"):
        SeedPID(kp=1, ki=0, kd=0, max_angle_rad=0.1, torque_controller=True)
