"""Rocket linear models, the loops with the PID and state feedback, and the LQR (robust design: test_robust.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.signal import cont2discrete

from experiments.cli import main
from rocket_env.envs.cost import CostWeights
from rocket_env.envs.rollout import rollout
from rocket_env.flight_computer.controllers import SeedPID, StateFeedbackController
from rocket_env.linear.loops import pid_loop, state_feedback_loop
from rocket_env.linear.margins import loop_margins
from rocket_env.linear.rocket_model import linear_model, nominal_model, tilt_response
from rocket_env.physics.constants import G0
from rocket_env.sim import SensedState
from tuners.lqr import design_lqr, dlqr, lqr_weights


@pytest.fixture(scope="module")
def tvc_1s(tvc_rocket):
    return linear_model(tvc_rocket, 1.0)


@pytest.fixture(scope="module")
def tvc_lqr(tvc_rocket):
    """The scheduled LQR of the TVC rocket (8 points; between them gains and observer are interpolated)."""
    return design_lqr(tvc_rocket)


def test_model_entries_have_their_physical_meaning(tvc_1s, tvc_rocket, fins_rocket):
    lm, op = tvc_1s, tvc_1s.point
    a = lm.A
    assert a[0, 1] == pytest.approx(1.0) and np.allclose(a[0, [0, 2, 3, 4]], 0.0, atol=1e-9)  # theta' = Q
    # the TVC moment per rad of mount angle: T (x_t - x_cg) / Iy
    m = tvc_rocket.motor
    assert a[1, 3] == pytest.approx(op.thrust_n * (m.mount_m - op.cg_m) / op.iy_kg_m2, rel=1e-4)
    assert a[2, 3] == pytest.approx(op.thrust_n / op.mass_kg, rel=1e-4)  # side force per rad
    assert a[2, 0] == pytest.approx(-G0, rel=1e-6)  # gravity into w
    # the rotating frame, w' = ... + Q u, plus the small lift from the pitch rate's local angles of attack
    assert a[2, 1] == pytest.approx(op.u_m_s, rel=0.01)
    assert a[1, 2] > 0.0  # CP ahead of the CG: the finless TVC rocket is aerodynamically unstable
    # the servo: K/(s^2 + J s + K) at the small-move end of the SG90 fit
    assert a[4, 3] == pytest.approx(-lm.servo_k) and a[4, 4] == pytest.approx(-lm.servo_j)
    assert lm.B[4, 0] == pytest.approx(lm.servo_k) and np.allclose(lm.B[:4, 0], 0.0)
    assert np.any(lm.poles().real > 0.0)  # open-loop unstable
    fins = linear_model(fins_rocket, 2.0)
    assert fins.A[1, 2] < 0.0  # the fin-stabilised rocket: restoring moment from w
    assert fins.A[1, 3] < 0.0  # canards ahead of the CG: a positive fin angle pitches down (S0-CONV-8)


@pytest.mark.parametrize(("name", "t_s"), [("tvc", 1.0), ("tvc", 2.5), ("active_fins", 2.0)])
def test_linear_model_predicts_the_simulators_tilt_response(rockets, name, t_s):
    r = tilt_response(rockets[name], t_s, dtheta_rad=0.005, horizon_s=0.2)
    growth = r["dtheta_rad"] - r["dtheta_rad"][0]
    lin = r["linear_dtheta_rad"] - r["linear_dtheta_rad"][0]
    np.testing.assert_allclose(r["linear_dtheta_rad"], r["dtheta_rad"], rtol=0.02)
    # the growth of the tilt within 10 %: the model freezes the speed, the rocket accelerates ~20 % in 0.2 s
    assert np.max(np.abs(lin - growth)) <= 0.10 * np.max(np.abs(growth)) + 1e-6
    np.testing.assert_allclose(r["linear_dq_rad_s"], r["dq_rad_s"], rtol=0.15, atol=2e-4)


def test_the_rocket_is_converted_once_and_the_model_passed_down(tvc_1s, tvc_rocket, tvc_model, monkeypatch):
    import importlib

    rocket_model = importlib.import_module("rocket_env.linear.rocket_model")
    simulate = importlib.import_module("rocket_env.sim.simulate")  # the module, not the function of that name

    model = nominal_model(tvc_rocket)
    assert nominal_model(model) is model  # a nominal model is used as it is
    assert model.rocket.environment.wind_speed_m_s == 0.0 and model.rocket.actuator.misalignment_rad == 0.0
    rebuilt = nominal_model(tvc_model)  # the windy, misaligned rocket's model: rebuilt nominal
    assert rebuilt.rocket.environment.wind_speed_m_s == 0.0 and np.array_equal(rebuilt.params, model.params)
    lm = linear_model(model, 1.0)
    assert np.array_equal(lm.A, tvc_1s.A) and np.array_equal(lm.B, tvc_1s.B) and lm.point == tvc_1s.point
    built = []
    for module in (rocket_model, simulate):
        monkeypatch.setattr(module, "build_model", lambda r, f=module.build_model: built.append(r) or f(r))
    design_lqr(tvc_rocket, n_points=2)
    assert len(built) == 1  # once, at the entry; every linear model and nominal flight reuses it
    built.clear()
    design_lqr(model, n_points=2)
    assert built == []


def test_discrete_model_is_the_zoh_of_the_continuous_one(tvc_1s, tvc_rocket):
    ad, bd, c, d = tvc_1s.discrete()
    ref = cont2discrete((tvc_1s.A, tvc_1s.B, tvc_1s.C, tvc_1s.D), 0.01, method="zoh")
    np.testing.assert_allclose(ad, ref[0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(bd, ref[1], rtol=1e-9, atol=1e-12)
    ss = tvc_1s.statespace(discrete=True)
    assert ss.dt == 0.01 and ss.nstates == 5 and ss.ninputs == 1 and ss.noutputs == 2
    delayed = linear_model(tvc_rocket, 1.0, servo_delay=True)
    assert delayed.n_states == 6 and delayed.servo_delay_s == pytest.approx(0.5 * 0.021)


def test_pid_loop_closed_loop_poles_equal_the_explicit_closed_loop(tvc_1s, tvc_rocket):
    kp, kd = 0.6, 0.2
    pid = SeedPID(kp=kp, ki=0.0, kd=kd, max_angle_rad=tvc_rocket.actuator.max_angle_rad)
    m = loop_margins(pid_loop(tvc_1s, pid))
    ad, bd, c, _ = tvc_1s.discrete()
    n, dt = ad.shape[0], 0.01
    # state (x, theta_{k-1}); u_k = -(kp theta_k + kd (theta_k - theta_{k-1}) / dt)
    k_row = np.zeros(n + 1)
    k_row[0] = kp + kd / dt
    k_row[n] = -kd / dt
    a_big = np.zeros((n + 1, n + 1))
    a_big[:n, :n] = ad
    a_big[n, 0] = 1.0
    b_big = np.concatenate([bd[:, 0], [0.0]])
    cl = np.sort_complex(np.linalg.eigvals(a_big - np.outer(b_big, k_row)))
    got = np.sort_complex(np.array(m.closed_loop_poles))
    big = np.abs(cl) > 1e-9  # the explicit form has a pole at 0 the loop's realisation may lack
    assert np.allclose(np.sort_complex(cl[big]), np.sort_complex(got[np.abs(got) > 1e-9]), atol=1e-6)
    assert m.stable and m.nyquist_agrees and m.open_loop_unstable >= 1
    assert 20.0 < m.phase_margin_deg < 80.0 and m.gain_margin_db > 3.0 and m.gain_margin_lower_db < -3.0


def test_lqr_weights_are_the_shared_cost():
    w = CostWeights(attitude=300.0, rate=2.0, actuator=0.5)
    q, r = lqr_weights(w, 5, 0.01, 0.2)
    assert q[0, 0] == pytest.approx(3.0) and q[1, 1] == pytest.approx(0.02) and np.count_nonzero(q) == 2
    assert r[0, 0] == pytest.approx(0.01 * 0.5 / 0.04)
    qc, rc = w.lqr_weights(0.2)  # the cost module's continuous twin
    assert q[0, 0] == pytest.approx(0.01 * qc[0, 0]) and r[0, 0] == pytest.approx(0.01 * rc[0, 0])


def test_dlqr_solves_the_riccati_equation(tvc_1s, rng):
    ad, bd, _, _ = tvc_1s.discrete()
    q, r = lqr_weights(CostWeights(), 5, 0.01, 0.17)
    k = dlqr(ad, bd, q, r)
    assert np.max(np.abs(np.linalg.eigvals(ad - bd @ k))) < 1.0
    # optimality: any perturbation of K raises the cost-to-go from a tilt
    from scipy.linalg import solve_discrete_lyapunov

    x0 = np.eye(5)[0] * 0.05

    def cost(kk):
        acl = ad - bd @ kk
        p = solve_discrete_lyapunov(acl.T, q + kk.T @ r @ kk)
        return float(x0 @ p @ x0)

    base = cost(k)
    for _ in range(5):
        assert cost(k + 0.02 * rng.standard_normal(k.shape) * np.abs(k)) > base


def test_state_feedback_reads_only_theta_q_setpoint_and_clock(tvc_rocket):
    sched = design_lqr(tvc_rocket, n_points=3)
    ctrl = sched.controller()
    ctrl.reset(2)
    obs = SensedState(t_s=0.5, theta_rad=np.array([0.01, -0.02]), q_rad_s=np.zeros(2), actuator_rad=None, active=None,
                      setpoint_rad=np.zeros(2))
    u = ctrl.act(obs)
    assert u.shape == (2,) and np.all(np.isfinite(u)) and u[0] < 0.0 < u[1]  # pushes back toward vertical
    with pytest.raises(ValueError, match="times_s must increase"):
        StateFeedbackController([1.0, 0.5], sched.K[:2], sched.Ad[:2], sched.Bd[:2], sched.C, sched.L[:2], 0.17, 0.01)


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["TVCHold-v0", "TVCTrack-v0"])
def test_scheduled_lqr_flies_hold_and_track_and_beats_the_seed_pid_on_hold(tvc_lqr, tasks, env_id):
    task = tasks[env_id]
    seeds = range(500, 516)
    lqr = rollout(task, tvc_lqr.controller(), seeds)
    assert not lqr.failed.any()
    if env_id == "TVCHold-v0":
        pid = rollout(task, SeedPID.for_rocket(task.rocket), seeds)
        assert lqr.episode_cost.mean() < pid.episode_cost.mean()


@pytest.mark.parametrize("t_s", [0.5, 1.5, 2.5])
def test_scheduled_lqr_loop_has_margins_across_the_burn(tvc_lqr, tvc_rocket, t_s):
    lm = linear_model(tvc_rocket, t_s, servo_delay=True)
    m = loop_margins(state_feedback_loop(lm, tvc_lqr.controller(), t_s))
    assert m.stable and m.phase_margin_deg > 15.0 and m.gain_margin_db > 2.0


def test_cli_linearize_writes_json_and_plots(tmp_path, capsys):
    j = tmp_path / "lin.json"
    rc = main(["linearize", "--t", "1.0", "--across-burn", "3", "--json", str(j), "--plot", str(tmp_path / "p")])
    out = capsys.readouterr().out
    assert rc == 0 and "phase margin" in out and "controller rate 100 Hz" in out
    doc = json.loads(j.read_text())
    for key in ("A", "B", "C", "D", "open_loop_poles", "closed_loop_poles", "phase_margin_deg", "gain_margin_db",
                "crossover_hz"):
        assert key in doc, key
    assert np.array(doc["A"]).shape == (6, 6) and doc["stable"] is True and len(doc["across_burn"]) == 3
    for name in ("bode.png", "nyquist.png", "root_locus.png"):
        assert (tmp_path / "p" / name).stat().st_size > 1000
    rc = main(["linearize", "--lqr", "--t", "2.0", "--json", str(j)])
    assert rc == 0 and json.loads(j.read_text())["controller"]["name"] == "scheduled LQR"
    assert main(["linearize", "--t", "-1"]) == 2


def test_a_time_past_the_end_of_the_flight_is_refused():
    from rocket_env.config import load_rocket
    from rocket_env.linear.rocket_model import operating_point

    with pytest.raises(ValueError, match=r"^t_s = 50.0: past the end of the nominal flight \(it ends at [0-9.]+ s\); "
                                         r"allowed: a time in \[0, [0-9.]+\] s$"):
        operating_point(load_rocket("tvc"), 50.0)
