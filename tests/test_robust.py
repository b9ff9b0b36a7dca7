"""The robust observer-based design: the servo-speed axis, the loop flown, the per-segment LMI certificates,
the interior check and the flights."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from rocket_env.envs.cost import CostWeights
from rocket_env.envs.rollout import rollout
from rocket_env.envs.scenarios import load_scenarios, scenario_path
from rocket_env.flight_computer.controllers import StateFeedbackController
from rocket_env.jsonio import to_json
from rocket_env.linear.rocket_model import burn_times, linear_model, nominal_model, operating_point
from rocket_env.physics.constants import SERVO_FIT_MIN_RAD
from rocket_env.physics.servo import servo_kj
from rocket_env.sim import SensedState
from tuners.lqr import dlqr, kalman_gain, lqr_weights
from tuners.robust import (
    DEFAULT_POLYTOPE,
    closed_loop,
    design_robust,
    loop_costs,
    observer_gain,
    segment_bounds,
    stage_weight,
    vertex_models,
    zoh_batch,
)

SMALL_SEGMENTS = [1.19, 1.69, 2.40]  # two mid-burn segments: the fast design the quick tests share


@pytest.fixture(scope="module")
def nominal(tvc_rocket):
    return nominal_model(tvc_rocket)


@pytest.fixture(scope="module")
def small(nominal):
    return design_robust(nominal, segments_s=SMALL_SEGMENTS, n_check=40)


@pytest.fixture(scope="module")
def default(tvc_rocket):
    return design_robust(tvc_rocket)


def _obs(t_s: float, x: np.ndarray) -> SensedState:
    return SensedState(t_s=t_s, theta_rad=np.array([x[0]]), q_rad_s=np.array([x[1]]), actuator_rad=np.zeros(1),
                       active=np.ones(1, dtype=bool))


# --- the servo-speed keyword ---------------------------------------------------------------------------------


def test_servo_keyword_default_is_todays_small_signal_model(nominal):
    today = linear_model(nominal, 1.0, servo_delay=True)
    for same in (linear_model(nominal, 1.0, servo_delay=True, servo_move_rad=None),
                 linear_model(nominal, 1.0, servo_delay=True, servo_move_rad=SERVO_FIT_MIN_RAD)):
        assert np.array_equal(same.A, today.A) and np.array_equal(same.B, today.B)
        assert (same.servo_k, same.servo_j) == (today.servo_k, today.servo_j) == servo_kj(0.0)


def test_a_larger_servo_move_is_a_slower_servo_and_leaves_the_airframe_alone(nominal):
    fast = linear_model(nominal, 1.0, servo_delay=True)
    slow = linear_model(nominal, 1.0, servo_delay=True, servo_move_rad=math.radians(45.0))
    assert (slow.servo_k, slow.servo_j) == servo_kj(math.radians(45.0))
    assert slow.servo_k < fast.servo_k and slow.servo_j < fast.servo_j
    assert np.array_equal(slow.A[:4], fast.A[:4])  # theta, Q, w and the servo angle's rows: the airframe's
    assert slow.A[4, 3] == pytest.approx(-slow.servo_k, rel=1e-6)  # the servo's own row moves with K, J
    assert slow.A[4, 4] == pytest.approx(-slow.servo_j, rel=1e-6)
    natural = [math.sqrt(lm.servo_k) for lm in (fast, slow)]
    assert natural[1] < natural[0]


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf])
def test_servo_keyword_refuses_a_bad_move(nominal, bad):
    with pytest.raises(ValueError, match="servo_move_rad"):
        linear_model(nominal, 1.0, servo_move_rad=bad)


# --- building blocks -----------------------------------------------------------------------------------------


def test_zoh_batch_is_the_models_own_discretisation(nominal):
    op = operating_point(nominal, 1.0)
    lms = [linear_model(nominal, 1.0, servo_delay=True, point=op, mass_scale=s, servo_move_rad=m)
           for s, m in itertools.product((0.95, 1.05), (SERVO_FIT_MIN_RAD, math.radians(30)))]
    ad, bd = zoh_batch(np.array([lm.A for lm in lms]), np.array([lm.B for lm in lms]), 0.01)
    for i, lm in enumerate(lms):
        ref_a, ref_b, _, _ = lm.discrete()
        np.testing.assert_allclose(ad[i], ref_a, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(bd[i], ref_b, rtol=1e-12, atol=1e-14)


def test_observer_gain_at_unit_scale_is_the_lqr_kalman_gain(nominal):
    lm = linear_model(nominal, 2.0, servo_delay=True)
    ad, _, c, _ = lm.discrete()
    np.testing.assert_allclose(observer_gain(ad, c, lm.state_names, np.ones(lm.n_states)),
                               kalman_gain(ad, c, lm.state_names), rtol=1e-12, atol=1e-15)


def test_closed_loop_is_the_flown_controller(small, nominal):
    """The (x, x - x_hat) loop of closed_loop against StateFeedbackController.act on a plant vertex that is
    not the observer's model: the same trajectory, tick by tick."""
    seg = small.segments[0]
    ad, bd, _ = vertex_models(nominal, np.array([seg.t1_s]), {"thrust_scale": (1.05, 1.05),
                                                              "servo_move_rad": (math.radians(20), math.radians(20))})
    a, b = ad[0], bd[0][:, 0]
    ctrl = small.controller()
    ctrl.reset(1)
    c = np.zeros((2, a.shape[0]))
    c[0, 0] = c[1, 1] = 1.0
    acl = closed_loop(ad, bd, seg.K, seg.L, seg.Ad, seg.Bd, c)[0]
    x = np.array([0.01, -0.02, 0.3, 0.002, -0.01, 1e-4])
    z = None
    dt = ctrl.period_s
    for k in range(40):
        u = ctrl.act(_obs(seg.t0_s + k * dt, x))
        z_flown = np.concatenate([x, x - ctrl.x_hat[0]])
        if z is not None:
            np.testing.assert_allclose(z_flown, z, rtol=1e-9, atol=1e-12)
        z = acl @ z_flown
        x = a @ x + b * u[0]
    assert abs(u[0]) < ctrl.max_angle_rad  # the comparison stayed linear (no saturation)


def test_loop_costs_are_the_summed_stage_costs(nominal, tvc_rocket):
    lm = linear_model(nominal, 2.0, servo_delay=True)
    ad, bd, c, _ = lm.discrete()
    qd, rd = lqr_weights(CostWeights(), lm.n_states, 0.01, tvc_rocket.actuator.max_angle_rad)
    k = dlqr(ad, bd, qd, rd)[0]
    l_gain = kalman_gain(ad, c, lm.state_names)
    acl = closed_loop(ad[None], bd[None], k, l_gain, ad, bd[:, 0], c)
    q_cl = stage_weight(qd, rd, k)
    z0 = np.zeros((1, 12))
    z0[0, 0] = 0.03
    z, total = z0[0].copy(), 0.0
    for _ in range(20000):  # the loop decays at about 0.5 1/s: 200 s leave nothing
        total += z @ q_cl @ z
        z = acl[0] @ z
    x0 = np.zeros(6)
    x0[0] = 0.03
    u0 = -k @ x0
    assert z0[0] @ q_cl @ z0[0] == pytest.approx(x0 @ qd @ x0 + rd[0, 0] * u0**2)  # the stage weight is the cost
    assert loop_costs(acl, q_cl, z0)[0, 0] == pytest.approx(total, rel=1e-9)


def test_segment_bounds_span_the_burn_from_the_thrust_peak(tvc_rocket):
    b = segment_bounds(tvc_rocket)
    motor = tvc_rocket.motor.motor
    dt = tvc_rocket.simulation.controller_dt_s
    assert b[0] == pytest.approx(motor.time_s[int(np.argmax(motor.thrust_n))], abs=dt / 2)
    assert b[-1] == pytest.approx(burn_times(tvc_rocket)[-1])
    assert np.all(np.diff(b) > 0) and np.all(np.diff(np.diff(b)) > 0)  # longer segments later in the burn
    np.testing.assert_allclose(b / dt, np.round(b / dt), atol=1e-9)  # on controller ticks


# --- the certificates ----------------------------------------------------------------------------------------


def test_certificate_holds_on_every_vertex_recomputed(small, nominal, tvc_rocket):
    """Rebuild each segment's vertex models with linear_model(...).discrete() and check the certificate's
    inequalities numerically: A' P A <= rho^2 P (the decay) and A' P A + Q_cl <= lam P (the cost bound)."""
    dt = tvc_rocket.simulation.controller_dt_s
    qd, rd = lqr_weights(CostWeights(), 6, dt, tvc_rocket.actuator.max_angle_rad)
    c = np.zeros((2, 6))
    c[0, 0] = c[1, 1] = 1.0
    keys = list(small.polytope)
    for seg in small.segments:
        assert seg.feasible and seg.decay_per_s > 0.0
        models = [linear_model(nominal, t, servo_delay=True, **dict(zip(keys, corner, strict=True))).discrete()
                  for t in (seg.t0_s, seg.t1_s)
                  for corner in itertools.product(*(small.polytope[k] for k in keys))]
        assert len(models) == seg.n_vertices == 2 * 2 ** len(keys)
        acl = closed_loop(np.array([m[0] for m in models]), np.array([m[1] for m in models]), seg.K, seg.L, seg.Ad,
                          seg.Bd, c)
        ti = np.linalg.inv(seg.T)
        a = seg.T @ acl @ ti
        p = seg.P
        rho2 = math.exp(-2.0 * seg.decay_per_s * dt)
        for ai in a:
            gap = np.linalg.eigvalsh(ai.T @ p @ ai - rho2 * p)
            assert gap.max() <= 1e-9 * np.linalg.eigvalsh(p).max()
        q = ti.T @ stage_weight(qd, rd, seg.K) @ ti
        li = np.linalg.inv(np.linalg.cholesky(p))
        lam = max(np.linalg.eigvalsh(li @ (ai.T @ p @ ai + q) @ li.T).max() for ai in a)
        rho_p2 = max(np.linalg.eigvalsh(li @ ai.T @ p @ ai @ li.T).max() for ai in a)
        factor = lam + max(lam - 1.0, 0.0) * rho_p2 / (1.0 - rho_p2)
        z0 = np.zeros(12)
        z0[0] = small.initial_tilt_rad
        zc = seg.T @ z0
        assert seg.cost_bounds[0] == pytest.approx(zc @ p @ zc * factor, rel=1e-6)
        # the bound holds for the frozen vertex loops, and for a plant that jumps between vertices every tick
        frozen = loop_costs(acl, stage_weight(qd, rd, seg.K), z0[None])[:, 0]
        assert np.all(frozen <= seg.cost_bounds[0])
        rng = np.random.default_rng(1)
        z, v0, total = zc.copy(), zc @ p @ zc, 0.0
        for k in range(3000):
            total += z @ q @ z
            z = a[rng.integers(a.shape[0])] @ z
            assert z @ p @ z <= v0 * rho2 ** (k + 1) * (1.0 + 1e-9)
        assert total <= seg.cost_bounds[0]


def test_flown_controller_reproduces_the_segment_gains(small):
    ctrl = small.controller()
    segs = small.segments
    ign = small.schedule.ignition_delay_s
    for j, seg in enumerate(segs):
        for row in (2 * j, 2 * j + 1):  # two schedule points per segment, equal matrices
            np.testing.assert_array_equal(ctrl.K[row], seg.K)
            np.testing.assert_array_equal(ctrl.L[row], seg.L)
            np.testing.assert_array_equal(ctrl.Ad[row], seg.Ad)
            np.testing.assert_array_equal(ctrl.Bd[row], seg.Bd)
        assert ctrl.times_s[2 * j] == pytest.approx(seg.t0_s - ign)
        assert seg.t1_s - ign - 1e-5 < ctrl.times_s[2 * j + 1] < seg.t1_s - ign
        # flying: ticks from the segment's start (the switch tick included) act as that segment's own controller
        alone = StateFeedbackController(np.array([0.0]), seg.K[None], seg.Ad[None], seg.Bd[None], ctrl.C,
                                        seg.L[None], ctrl.max_angle_rad, ctrl.period_s)
        ctrl.reset(1)
        alone.reset(1)
        dt = ctrl.period_s
        for k in range(int(round((seg.t1_s - seg.t0_s) / dt))):
            x = np.array([0.01 * math.sin(0.3 * k), 0.02 * math.cos(0.2 * k), 0.0, 0.0, 0.0, 0.0])
            obs = _obs(round(seg.t0_s / dt + k) * dt, x)
            np.testing.assert_allclose(ctrl.act(obs), alone.act(obs), rtol=1e-12)  # (1 - f) a + f a: rounding


def test_infeasible_requests_give_a_clear_result(nominal):
    res = design_robust(nominal, segments_s=SMALL_SEGMENTS[:2], decay_per_s=5.0, n_check=0)
    assert not res.feasible and not res.segments[0].feasible
    assert "contracts" in res.status and math.isnan(res.certified_decay_per_s)
    assert res.certificate_text().startswith("Certified on 0 of 1 segments")
    with pytest.raises(ValueError, match="no certified robust controller"):
        res.controller()
    res.controller(uncertified_ok=True)  # still flyable, for studying what the certificate misses
    for kw, match in (({"polytope": {"colour": (0.0, 1.0)}}, "polytope axes"),
                      ({"polytope": {"mass_scale": (1.1, 0.9)}}, "mass_scale"),
                      ({"segments_s": [1.0]}, "segments_s"), ({"segments_s": [2.0, 1.0]}, "segments_s"),
                      ({"decay_per_s": -1.0}, "decay_per_s"), ({"n_check": -1}, "n_check")):
        with pytest.raises(ValueError, match=match):
            design_robust(nominal, **kw)


def test_result_reports_each_segment_and_serialises(small):
    doc = json.loads(json.dumps(to_json(small.as_dict())))
    assert doc["feasible"] and len(doc["segments"]) == len(SMALL_SEGMENTS) - 1
    for seg, (t0, t1) in zip(doc["segments"], itertools.pairwise(SMALL_SEGMENTS), strict=True):
        assert (seg["t0_s"], seg["t1_s"]) == pytest.approx((t0, t1))
        assert seg["certified_decay_per_s"] > 0.0 and seg["status"] in ("Solved", "AlmostSolved")
        assert seg["certified_decay_per_s"] <= seg["worst_vertex_decay_per_s"]
    assert set(doc["polytope"]) == set(DEFAULT_POLYTOPE)
    text = small.certificate_text()
    for phrase in ("the loop actually flown", "time variation", "Not covered", "servo_move_rad", "1.19 s"):
        assert phrase in text
    check = doc["interior_check"]
    assert check["n_models"] >= 40 and check["all_stable"]


# --- the default design (slow: the whole burn, 1000 interior models) -----------------------------------------


@pytest.mark.slow
def test_default_design_certifies_the_burn_and_checks_1000_interior_models(default, tvc_rocket):
    assert default.feasible, default.status
    segs = default.segments
    assert segs[0].t0_s == pytest.approx(segment_bounds(tvc_rocket)[0]) and len(segs) == 6
    assert all(a.t1_s == b.t0_s for a, b in itertools.pairwise(segs))
    assert all(0.0 < s.decay_per_s <= s.spectral_decay_per_s for s in segs)
    check = default.interior_check
    assert check["n_models"] >= 1000 and check["n_in_certified_segments"] == check["n_models"]
    assert check["all_stable"] and check["n_within_certified_decay"] == check["n_models"]
    assert sum(s["n_models"] for s in check["segments"]) == check["n_models"]


@pytest.mark.slow
def test_default_robust_controller_flies_the_validation_episodes(default, tvc_rocket):
    scen = load_scenarios(scenario_path(None, tvc_rocket), rocket="tvc")
    tasks, seeds, _ = scen.rows("validation")
    flown = rollout(tasks[0], default.controller(), seeds, tasks=tasks)  # as the bench flies its rows
    assert not flown.failed.any()
    assert np.all(np.isfinite(flown.episode_cost))
