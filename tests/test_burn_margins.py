"""rocket_env.linear.burn_margins: the dense margin check along the burn.

Reference: ``loop_margins`` on the python-control loops of ``rocket_env.linear.loops`` at single times,
and the closed-loop poles of k·L from python-control's ``feedback`` for the gain-interval ends.

Tolerances: both sides solve the same crossing equations to ~1e-12 in ω; the sweep evaluates the
plant from its pole-residue form, which it accepts only where it agrees with a direct solve to 1e-7
(relative), so L is off by at most that and a phase by 1e-7 rad (6e-6 deg). 1e-3 deg / 1e-3 dB and
1e-5 s leave a factor of 100 and still fail on any real disagreement (the figures are quoted to
0.01 deg / 0.01 dB).
"""

from __future__ import annotations

import dataclasses
import json
import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiments.cli import main
from experiments.margin_plots import plot_burn_margins
from rocket_env.config import with_changes
from rocket_env.flight_computer.controllers import SeedPID, StateFeedbackController
from rocket_env.linear.burn_margins import (
    BurnMargins,
    burn_check_times,
    burn_plant,
    pid_burn_margins,
    state_feedback_burn_margins,
)
from rocket_env.linear.loops import pid_loop, state_feedback_loop
from rocket_env.linear.margins import loop_margins
from rocket_env.linear.rocket_model import burn_times, linear_model, nominal_model
from rocket_env.sim import simulate
from tuners.lqr import design_lqr

TOL_DEG, TOL_DB, TOL_S = 1e-3, 1e-3, 1e-5
BAYES = {"kp": 0.8534, "ki": 0.7299, "kd": 0.1564}  # the Bayesian-tuned gains of the README's bench


@pytest.fixture(scope="module")
def plant(tvc_rocket):
    return burn_plant(tvc_rocket)


@pytest.fixture(scope="module")
def coarse_plant(tvc_rocket):
    """A sparse version (every 0.25 s) for the tests that call loop_margins at many times."""
    return burn_plant(tvc_rocket, 0.25)


@pytest.fixture(scope="module")
def lqr_controllers(tvc_rocket):
    return {"lqr": design_lqr(tvc_rocket).controller(),
            "lqr_integral": design_lqr(tvc_rocket, integral_weight=10.0).controller()}


def assert_same(bm: BurnMargins, i: int, mg) -> None:
    """The sweep's margins at time index i against loop_margins' ``mg``."""
    assert bool(bm.stable[i]) == mg.stable
    if not mg.stable:
        assert math.isnan(bm.phase_margin_deg[i]) and math.isnan(bm.gain_margin_db[i])
        return
    for ours, ref, tol in ((bm.phase_margin_deg[i], mg.phase_margin_deg, TOL_DEG),
                           (bm.gain_margin_db[i], mg.gain_margin_db, TOL_DB),
                           (bm.gain_margin_lower_db[i], mg.gain_margin_lower_db, TOL_DB),
                           (bm.delay_margin_s[i], mg.delay_margin_s, TOL_S)):
        if math.isinf(ref):
            assert ours == ref
        else:
            assert ours == pytest.approx(ref, abs=tol)


def index_of(bm_or_plant, t: float) -> int:
    """The index of the check time nearest ``t`` (s)."""
    return int(np.argmin(np.abs(bm_or_plant.t_s - t)))


# --------------------------------------------------------------------------------------------------
# Check times
# --------------------------------------------------------------------------------------------------


def test_check_times_cover_the_powered_flight(tvc_rocket, plant):
    times = plant.times
    t = times.t_s
    dt = tvc_rocket.simulation.controller_dt_s
    assert np.all(np.diff(t) > 0) and np.max(np.diff(t)) <= 0.025 + 1e-12
    assert np.allclose(t / dt, np.round(t / dt), atol=1e-9)  # at controller ticks
    for special in (times.thrust_peak_s, times.steepest_thrust_change_s, times.tail_off_start_s):
        assert np.min(np.abs(t - special)) < 1e-12
    # starts at the first tick off the pad, ends at the tail-off start, before burnout
    model = nominal_model(tvc_rocket)
    ev = simulate(model, SeedPID.for_rocket(model.rocket), duration_s=3.5).event_times()
    assert times.start_s == t[0] and times.end_s == t[-1] == times.tail_off_start_s
    assert ev["liftoff"] <= times.start_s < ev["liftoff"] + dt
    motor = tvc_rocket.motor.motor
    assert times.end_s < motor.burn_time_s
    # the thrust peak: the table's largest thrust, to the tick
    assert abs(times.thrust_peak_s - motor.time_s[np.argmax(motor.thrust_n)]) <= dt / 2
    # the steepest change: no check time sees the thrust change faster
    h = 1e-5

    def rate(x):
        return np.abs(motor.thrust(np.asarray(x) + h) - motor.thrust(np.asarray(x) - h)) / (2 * h)

    assert rate(times.steepest_thrust_change_s) >= np.max(rate(t)) * (1 - 1e-9)
    # the tail-off: from its start the thrust only falls, at least 10x faster than over the second before
    after = np.linspace(times.tail_off_start_s, motor.burn_time_s, 50)
    assert np.all(np.diff(motor.thrust(after)) <= 1e-12)
    fall = motor.thrust(times.tail_off_start_s) / (motor.burn_time_s - times.tail_off_start_s)
    before = (motor.thrust(times.tail_off_start_s - 1.0) - motor.thrust(times.tail_off_start_s)) / 1.0
    assert fall > 10 * before


def test_check_times_of_a_drawn_thrust_curve(tvc_rocket):
    """A curve drawn for the definitions: a 100 N/s rise to a peak at 0.4 s, a sustain falling slowly,
    a knee at 2.5 s (a 200 N/s fall, then 27 N/s to burnout at 2.7 s); and one that ends without falling."""
    f15 = tvc_rocket.motor.motor
    drawn = dataclasses.replace(f15, time_s=np.array([0.0, 0.2, 0.4, 1.0, 2.5, 2.55, 2.7]),
                                thrust_n=np.array([0.0, 20.0, 30.0, 16.0, 14.0, 4.0, 0.0]))
    rocket = with_changes(tvc_rocket, motor={"motor": drawn})
    times = burn_check_times(rocket)
    assert times.thrust_peak_s == pytest.approx(0.4) and times.tail_off_start_s == pytest.approx(2.5)
    assert times.end_s == pytest.approx(2.5)
    assert times.start_s <= times.steepest_thrust_change_s <= 0.2  # the rise: the steepest before the knee
    tail = burn_check_times(rocket, through_tail_off=True)
    assert tail.end_s == pytest.approx(2.69) and tail.steepest_thrust_change_s == pytest.approx(2.525, abs=0.006)
    flat = dataclasses.replace(f15, time_s=np.array([0.0, 0.1, 2.0]), thrust_n=np.array([0.0, 15.0, 15.0]))
    times = burn_check_times(with_changes(tvc_rocket, motor={"motor": flat}))
    assert times.tail_off_start_s == times.end_s == pytest.approx(1.99)


def test_check_times_refuse_a_spacing_below_the_controller_period(tvc_rocket):
    with pytest.raises(ValueError, match=r"spacing_s = 0.001: allowed: a time >= the controller period"):
        burn_check_times(tvc_rocket, 0.001)
    times = burn_check_times(tvc_rocket, 0.01)
    assert np.allclose(np.diff(times.t_s), 0.01)


# --------------------------------------------------------------------------------------------------
# Against loop_margins at single times
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("gains", [BAYES, {}, {"torque_controller": True}, {"kp": 0.5, "ki": 0.0, "kd": 0.05},
                                   {"kp": 0.6, "ki": 0.3, "kd": 0.0, "k_damping": 0.02}])
def test_pid_sweep_matches_loop_margins(tvc_rocket, plant, gains):
    pid = SeedPID.for_rocket(tvc_rocket, **gains)
    bm = pid_burn_margins(plant, pid)
    times = plant.times
    checks = {times.start_s, times.thrust_peak_s, times.steepest_thrust_change_s, times.end_s, 1.5, 2.5}
    checks |= {x for x in (bm.min_phase_margin_t_s, bm.worst_lower_gain_margin_t_s) if math.isfinite(x)}
    for t in sorted(checks):
        i = index_of(plant, t)
        assert_same(bm, i, loop_margins(pid_loop(plant.models[i], pid)))
    assert not np.any(bm.fallback)


@pytest.mark.parametrize("which", ["lqr", "lqr_integral"])
def test_state_feedback_sweep_matches_loop_margins(plant, lqr_controllers, which):
    ctrl = lqr_controllers[which]
    bm = state_feedback_burn_margins(plant, ctrl)
    times = plant.times
    for t in sorted({times.start_s, times.thrust_peak_s, 1.0, 2.0, times.end_s, bm.min_gain_margin_t_s}):
        i = index_of(plant, t)
        assert_same(bm, i, loop_margins(state_feedback_loop(plant.models[i], ctrl, float(plant.t_s[i]))))


@settings(max_examples=25, deadline=None)
@given(kp=st.floats(0.2, 3.0), ki=st.one_of(st.just(0.0), st.floats(1e-6, 2.0)),
       kd=st.one_of(st.just(0.0), st.floats(1e-6, 0.5)), k_damping=st.floats(0.0, 0.1), pick=st.floats(0.0, 1.0))
def test_pid_sweep_matches_loop_margins_for_drawn_gains(tvc_rocket, coarse_plant, kp, ki, kd, k_damping, pick):
    """Drawn gains, one drawn time. A vanishing but nonzero ki (a denormal) is left out: its
    closed-loop pole sits within the 1e-9 boundary tolerance of z = 1 (not stable here), where
    python-control's transfer-function arithmetic drops the integrator from the reference loop."""
    pid = SeedPID.for_rocket(tvc_rocket, kp=kp, ki=ki, kd=kd, k_damping=k_damping)
    bm = pid_burn_margins(coarse_plant, pid)
    i = int(round(pick * (coarse_plant.t_s.size - 1)))
    assert_same(bm, i, loop_margins(pid_loop(coarse_plant.models[i], pid)))


def test_fallback_to_loop_margins_where_the_grid_misses_a_crossing(tvc_rocket, coarse_plant):
    """A grid cut off at 3 rad/s misses the lower phase crossovers (0.5-1.8 rad/s): the
    open-loop-unstable loop then has no lower gain limit, which cannot be, so each time is handed to
    loop_margins and the figures stay right."""
    j = int(np.searchsorted(coarse_plant.omega_rad_s, 3.0))
    cut = dataclasses.replace(coarse_plant, omega_rad_s=coarse_plant.omega_rad_s[j:],
                              response=coarse_plant.response[:, j:], pid_basis=coarse_plant.pid_basis[:, :, j:])
    pid = SeedPID.for_rocket(tvc_rocket)
    bm = pid_burn_margins(cut, pid)
    assert np.all(bm.fallback)
    for i in (0, cut.t_s.size // 2, cut.t_s.size - 1):
        assert_same(bm, i, loop_margins(pid_loop(cut.models[i], pid)))


# --------------------------------------------------------------------------------------------------
# The gain interval: just inside stable, just outside unstable
# --------------------------------------------------------------------------------------------------


def cl_stable(L, k: float) -> bool:
    return bool(np.all(np.abs(control.feedback(k * L, 1).poles()) < 1.0))


@pytest.mark.parametrize("gains", [BAYES, {}])
def test_gain_interval_ends_are_stability_boundaries_at_the_worst_times(tvc_rocket, plant, gains):
    pid = SeedPID.for_rocket(tvc_rocket, **gains)
    bm = pid_burn_margins(plant, pid)
    assert bm.all_stable
    for t, field, side in ((bm.min_gain_margin_t_s, "gain_margin_db", +1),
                           (bm.worst_lower_gain_margin_t_s, "gain_margin_lower_db", -1),
                           (bm.min_phase_margin_t_s, "gain_margin_db", +1),
                           (bm.min_phase_margin_t_s, "gain_margin_lower_db", -1)):
        i = index_of(plant, t)
        L = pid_loop(plant.models[i], pid)
        k_end = 10 ** (getattr(bm, field)[i] / 20)
        assert cl_stable(L, 1.0)
        assert cl_stable(L, k_end * (1 - side * 1e-3)) and not cl_stable(L, k_end * (1 + side * 1e-3))


def test_state_feedback_gain_interval_at_the_thrust_peak(plant, lqr_controllers):
    ctrl = lqr_controllers["lqr_integral"]
    bm = state_feedback_burn_margins(plant, ctrl)
    i = index_of(plant, bm.min_gain_margin_t_s)
    L = state_feedback_loop(plant.models[i], ctrl, float(plant.t_s[i]))
    for field, side in (("gain_margin_db", +1), ("gain_margin_lower_db", -1)):
        k_end = 10 ** (getattr(bm, field)[i] / 20)
        assert cl_stable(L, k_end * (1 - side * 1e-3)) and not cl_stable(L, k_end * (1 + side * 1e-3))


@settings(max_examples=10, deadline=None)
@given(u=st.floats(0.05, 0.95))
def test_scaling_every_gain_shifts_both_gain_margins(tvc_rocket, coarse_plant, u):
    """k·L is the loop of the PID with every gain times k: its gain margins are those of L less
    20 log10 k, at every time, for any k inside the interval."""
    base = pid_burn_margins(coarse_plant, SeedPID.for_rocket(tvc_rocket, **BAYES))
    lo, hi = base.worst_lower_gain_margin_db, base.min_gain_margin_db
    db = lo + u * (hi - lo)
    k = 10 ** (db / 20)
    scaled = pid_burn_margins(coarse_plant, SeedPID.for_rocket(
        tvc_rocket, kp=k * BAYES["kp"], ki=k * BAYES["ki"], kd=k * BAYES["kd"]))
    assert scaled.all_stable
    np.testing.assert_allclose(scaled.gain_margin_db, base.gain_margin_db - db, atol=1e-6)
    np.testing.assert_allclose(scaled.gain_margin_lower_db, base.gain_margin_lower_db - db, atol=1e-6)


# --------------------------------------------------------------------------------------------------
# What the dense check finds
# --------------------------------------------------------------------------------------------------


def test_the_tuned_pid_has_its_smallest_margins_near_the_thrust_peak(tvc_rocket, plant):
    pid = SeedPID.for_rocket(tvc_rocket, **BAYES)
    bm = pid_burn_margins(plant, pid)
    assert bm.all_stable
    assert 0.35 <= bm.min_phase_margin_t_s <= 0.575 and 0.35 <= bm.min_gain_margin_t_s <= 0.575
    assert abs(bm.min_phase_margin_t_s - plant.times.thrust_peak_s) <= 0.05
    # the minima are loop_margins' at their times, and smaller than at the six times the sparse check used
    i = index_of(plant, bm.min_phase_margin_t_s)
    assert_same(bm, i, loop_margins(pid_loop(plant.models[i], pid)))
    sparse = [loop_margins(pid_loop(linear_model(tvc_rocket, float(t), servo_delay=True), pid))
              for t in burn_times(tvc_rocket, 6, margin_s=0.3)]
    assert bm.min_phase_margin_deg < min(m.phase_margin_deg for m in sparse) - 5.0
    assert bm.min_gain_margin_db < min(m.gain_margin_db for m in sparse) - 1.0
    assert bm.min_phase_margin_deg == np.min(bm.phase_margin_deg)
    assert bm.worst_lower_gain_margin_db == np.max(bm.gain_margin_lower_db) < 0.0


def test_unstable_times_have_no_margins_and_the_summary_says_so(tvc_rocket, plant):
    pd = SeedPID.for_rocket(tvc_rocket, kp=0.5, ki=0.0, kd=0.05)
    bm = pid_burn_margins(plant, pd)
    assert not bm.all_stable and 0 < bm.unstable_t_s.size < plant.t_s.size
    bad = ~bm.stable
    assert np.all(np.isnan(bm.phase_margin_deg[bad])) and np.all(np.isnan(bm.gain_margin_lower_db[bad]))
    assert np.all(np.isnan(bm.delay_margin_s[bad]))
    assert bm.min_phase_margin_deg == np.min(bm.phase_margin_deg[bm.stable])
    i = index_of(plant, float(bm.unstable_t_s[0]))
    assert not loop_margins(pid_loop(plant.models[i], pd)).stable
    doc = json.loads(json.dumps(bm.as_dict(), allow_nan=False))
    assert doc["all_stable"] is False and doc["phase_margin_deg"][i] is None


def test_as_dict_is_json_safe_and_keeps_infinities(tvc_rocket, plant):
    bm = pid_burn_margins(plant, SeedPID.for_rocket(tvc_rocket, kp=0.6, ki=0.0, kd=0.0))
    doc = json.loads(json.dumps(bm.as_dict(), allow_nan=False))
    assert len(doc["t_s"]) == plant.t_s.size
    full = pid_burn_margins(plant, SeedPID.for_rocket(tvc_rocket))
    doc = json.loads(json.dumps(full.as_dict(), allow_nan=False))
    assert doc["min_phase_margin_t_s"] == full.min_phase_margin_t_s
    assert json.loads(json.dumps(plant.times.as_dict()))["thrust_peak_s"] == plant.times.thrust_peak_s


def test_bad_inputs_are_refused(tvc_rocket, plant, lqr_controllers):
    with pytest.raises(ValueError, match=r"SeedPID.kp = .*: allowed: one gain"):
        pid_burn_margins(plant, SeedPID.for_rocket(tvc_rocket, kp=np.array([0.5, 0.6])))
    ctrl = lqr_controllers["lqr"]
    small = StateFeedbackController(ctrl.times_s, ctrl.K[:, :5], ctrl.Ad[:, :5, :5], ctrl.Bd[:, :5], ctrl.C[:, :5],
                                    ctrl.L[:, :5], ctrl.max_angle_rad, ctrl.period_s)
    with pytest.raises(ValueError, match="the controller's model has 5 states, the plant 6"):
        state_feedback_burn_margins(plant, small)


# --------------------------------------------------------------------------------------------------
# The controller's schedule, the CLI and the plot
# --------------------------------------------------------------------------------------------------


def test_schedule_at_interpolates_in_time_since_ignition_and_holds_outside():
    rng = np.random.default_rng(3)
    m, n = 3, 4
    K, Ad, Bd, L, k_i = (rng.normal(size=s) for s in ((m, n), (m, n, n), (m, n), (m, n, 2), (m,)))
    ctrl = StateFeedbackController(np.array([0.5, 1.0, 2.0]), K, Ad, Bd, np.eye(2, n), L, 0.2, 0.01, k_i=k_i,
                                   ignition_delay_s=0.3)
    s = ctrl.schedule_at(0.3 + 1.5)
    np.testing.assert_allclose(s.K, 0.5 * (K[1] + K[2]))
    np.testing.assert_allclose(s.Ad, 0.5 * (Ad[1] + Ad[2]))
    np.testing.assert_allclose(s.L, 0.5 * (L[1] + L[2]))
    assert s.k_i == pytest.approx(0.5 * (k_i[1] + k_i[2])) and isinstance(s.k_i, float)
    np.testing.assert_allclose(ctrl.schedule_at(0.0).Bd, Bd[0])
    np.testing.assert_allclose(ctrl.schedule_at(9.0).Bd, Bd[2])
    np.testing.assert_allclose(ctrl.schedule_at(1.3).K, K[1])
    ts = np.array([0.0, 1.3, 1.8, 9.0])
    stacked = ctrl.schedule_at(ts)
    assert stacked.Ad.shape == (4, n, n) and stacked.k_i.shape == (4,)
    for j, t in enumerate(ts):
        one = ctrl.schedule_at(float(t))
        for a, b in zip(one, stacked, strict=True):
            np.testing.assert_allclose(a, b[j])


def test_cli_linearize_across_burn_prints_the_minima_and_writes_them(tmp_path, capsys):
    j = tmp_path / "lin.json"
    rc = main(["linearize", "--t", "0.42", "--kp", str(BAYES["kp"]), "--ki", str(BAYES["ki"]), "--kd",
               str(BAYES["kd"]), "--across-burn", "--json", str(j), "--plot", str(tmp_path / "p")])
    out = capsys.readouterr().out
    assert rc == 0 and "along the burn: " in out and "min phase margin" in out and "worst lower gain margin" in out
    doc = json.loads(j.read_text())
    burn = doc["burn_margins"]
    assert burn["all_stable"] is True and 0.35 <= burn["min_phase_margin_t_s"] <= 0.575
    assert burn["check_times"]["thrust_peak_s"] == burn["min_phase_margin_t_s"]
    assert f"min phase margin {burn['min_phase_margin_deg']:.2f} deg at {burn['min_phase_margin_t_s']:g} s" in out
    assert {r["t_s"] for r in doc["across_burn"]} >= {burn["min_phase_margin_t_s"], burn["worst_lower_gain_margin_t_s"]}
    assert (tmp_path / "p" / "burn_margins.png").stat().st_size > 1000
    assert main(["linearize", "--across-burn", "-2"]) == 2


def test_plot_burn_margins_marks_unstable_times(tmp_path, tvc_rocket, plant):
    bm = pid_burn_margins(plant, SeedPID.for_rocket(tvc_rocket, kp=0.5, ki=0.0, kd=0.05))
    path = plot_burn_margins(bm, tmp_path / "b.png", times=plant.times, title="PD")
    assert path.stat().st_size > 1000
