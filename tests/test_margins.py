"""rocket_env.linear.margins: Nyquist-based stability margins of LTI loops.

Reference vectors: ../shared/reference/seed-002-control-estimation.md §2.5 (TV-24, TV-29, TV-30, TV-31, with
errata 23 and 31), seed-003-simulation-tools.md T14 (Ex. 3.9-1, 3.9-4, 3.9-5, 3.9-6) and
seed-000-001-physics-and-control.md B.8 (double integrator with lead) and B.10 (sample-and-hold).
"Printed precision" means half a unit in the last digit of the number as the notes print it.
"""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest
from fixtures.printed import assert_printed

from experiments.margin_plots import plot_bode, plot_nyquist, plot_root_locus
from rocket_env.linear.margins import Margins, loop_margins, margins_across, sample_rate_check

s = control.tf("s")


def closed_loop_stable(L, k: float) -> bool:
    """Independent check with python-control's own feedback()."""
    p = control.feedback(k * L, 1).poles()
    return bool(np.all(np.abs(p) < 1.0)) if L.dt else bool(np.all(p.real < 0.0))


def rocket_like_loop(dt: float = 0.01) -> control.StateSpace:
    """A ~10-state discrete loop like the rocket's: an open-loop-unstable pitch plant 40/(s^2 - 9) with a
    2nd-order servo (25 rad/s), ZOH at dt, two samples of latency, and a discrete PID (trapezoidal
    integral, filtered backward-difference derivative)."""
    plant = 40 / (s**2 - 9) * 625 / (s**2 + 2 * 0.7 * 25 * s + 625)
    Pd = control.c2d(control.ss(plant), dt, "zoh")
    z = control.tf([1, 0], [1], dt)
    kp, ki, kd, a = 0.6, 0.3, 0.12, math.exp(-30.0 * dt)
    C = kp + ki * dt / 2 * (z + 1) / (z - 1) + kd * (1 - a) / dt * (z - 1) / (z - a)
    delay = control.ss(control.tf([1], [1, 0, 0], dt))
    return control.ss(C) * delay * Pd


# --------------------------------------------------------------------------------------------------
# Seed 002 §2.5
# --------------------------------------------------------------------------------------------------


def test_tv29_ex_13_6_1_margins_and_the_dc_gain_crossing():
    G = 1.5 * (s - 4) / ((s**3 + 6 * s**2 + 3 * s + 5) * (s + 2))
    m = loop_margins(G)
    assert m.stable and m.nyquist_agrees and m.open_loop_unstable == 0
    # two gain crossovers: 0.667 rad/s (phase 115.9°, PM 64.1°) and 1.071 rad/s (erratum 23, not 1.97), PM 177°
    assert len(m.crossovers) == 2
    c1, c2 = m.crossovers
    assert_printed(c1.omega_rad_s, "0.667")
    assert_printed(c2.omega_rad_s, "1.071")
    assert_printed(c2.phase_margin_deg, "177")
    # The printed phases 115.9° and 3.36° are L evaluated at the *rounded* crossovers 0.667 and 1.071 rad/s;
    # at the exact crossovers (0.66741, 1.07130) they are 115.85° and 3.29°, so PM = 64.15° (printed 64.1,
    # one unit off) and 176.71°.
    assert_printed(math.degrees(np.angle(G(0.667j))), "115.9")
    assert_printed(math.degrees(np.angle(G(1.071j))), "3.36")
    assert_printed(c1.phase_deg, "115.85")
    assert_printed(c2.phase_deg, "3.29")
    assert_printed(c1.phase_margin_deg, "64.1", units=2)
    assert m.phase_margin_deg == c1.phase_margin_deg and m.crossover_rad_s == c1.omega_rad_s
    # python-control prints the same margins with the signed convention
    _, pm_all, _, _, wc_all, _ = control.stability_margins(G, returnall=True)
    np.testing.assert_allclose(sorted(abs(pm_all)), [c1.phase_margin_deg, c2.phase_margin_deg], rtol=1e-9)
    np.testing.assert_allclose(sorted(wc_all), [c1.omega_rad_s, c2.omega_rad_s], rtol=1e-9)
    # phase crossover 6.77 rad/s with |G| = -47.5 dB: a candidate, 47.5 dB at 6.77 rad/s ...
    far = [c for c in m.gain_candidates if c.omega_rad_s > 1]
    assert len(far) == 1
    assert_printed(far[0].omega_rad_s, "6.77")
    assert_printed(far[0].gain_db, "47.5")
    # ... but the DC gain is -0.6: the Nyquist curve starts on the negative real axis and at k = 1/0.6 a
    # closed-loop pole reaches s = 0. The real upper gain margin is 20 log10(5/3) = 4.44 dB at omega = 0.
    assert m.k_high == pytest.approx(1 / 0.6, rel=1e-12)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(1 / 0.6), rel=1e-12)
    assert m.gain_margin_rad_s == 0.0
    assert closed_loop_stable(G, m.k_high * 0.999) and not closed_loop_stable(G, m.k_high * 1.001)
    assert m.k_low == 0.0 and m.gain_margin_lower_db == -math.inf
    # closed-loop polynomial s^4 + 8s^3 + 15s^2 + 12.5s + 4: roots -5.7475, -0.7502 ± j0.6021, -0.7522
    poles = np.array(m.closed_loop_poles)
    expected = [-5.7475, -0.7522, -0.7502 - 0.6021j, -0.7502 + 0.6021j]
    for e in expected:
        assert np.min(np.abs(poles - e)) <= 5e-5 * math.sqrt(2)
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(control.feedback(G, 1).poles()), atol=1e-9)
    assert m.least_damped_pole == pytest.approx(-0.7502 + 0.6021j, abs=1e-4)
    assert m.least_damped_zeta == pytest.approx(0.7502 / abs(-0.7502 + 0.6021j), abs=1e-4)


def test_tv30_ex_13_8_1_adding_a_pole():
    G = (-5 * s + 100) / (s**3 + 2 * s**2 + 100 * s)
    m = loop_margins(G)
    assert m.stable and m.open_loop_boundary == 1 and m.nyquist_agrees
    assert_printed(m.phase_margin_deg, "85.9")
    assert_printed(m.gain_margin_db, "5.19")
    assert_printed(m.crossover_rad_s, "1.011")
    assert_printed(m.gain_margin_rad_s, "9.53")
    assert m.gain_margin_lower_db == -math.inf
    mc = loop_margins(G * 0.7 / (1 + 0.14 * s))  # the 0.14 time constant: 16.27 dB and 81.6° [computed]
    assert_printed(mc.gain_margin_db, "16.27")
    assert_printed(mc.phase_margin_deg, "81.6")
    m7 = loop_margins(G * 0.7 * 7 / (s + 7))  # pole exactly at -7: 16.41 dB and 81.5°
    assert_printed(m7.gain_margin_db, "16.41")
    assert_printed(m7.phase_margin_deg, "81.5")


def tv31_loop() -> control.TransferFunction:
    """TV-31 (Ex 13.8.2): the plant G times the final controller C."""
    G = (24 * s + 1) / (s**3 + 4 * s**2 + 16 * s + 8)
    C = 0.306 * (s + 0.5) / (s**2 + 0.03 * s)
    return G * C


@pytest.mark.parametrize("form", ["tf", "ss"])
def test_tv31_ex_13_8_2_final_controller(form):
    L = tv31_loop() if form == "tf" else control.ss(tv31_loop())
    m = loop_margins(L)
    assert m.stable and m.nyquist_agrees
    assert_printed(m.phase_margin_deg, "85.38")
    assert_printed(m.gain_margin_db, "16.48")
    # the requirement list: GM > 12 dB, PM > 70°
    assert m.gain_margin_db > 12 and m.phase_margin_deg > 70


def test_tv31_ex_13_8_2_step_metrics():
    """TV-31's closed-loop step (python-control's step_info; the package has no helper for it): rise 3.98 s,
    2 % transient 7.2 s, overshoot 1.4 % (erratum 31: the book says "no overshoot")."""
    info = control.step_info(control.feedback(tv31_loop(), 1), T=np.linspace(0, 60, 60001))
    assert_printed(info["RiseTime"], "3.98")
    assert_printed(info["SettlingTime"], "7.2")
    assert_printed(info["Overshoot"], "1.4")


def test_tv24_ex_13_1_1_pole_placement_as_a_loop():
    A = np.array([[1.0, 0.0], [2.0, 3.0]])
    B = np.array([[5.0], [1.0]])
    C = np.array([[0.0, 1.0]])
    for K in (control.place(A, B, [-2, -3]), control.acker(A, B, [-2, -3])):
        np.testing.assert_allclose(np.ravel(K), [1.3, 2.5], atol=1e-12)
    K = np.array([[1.3, 2.5]])
    k_r = -1.0 / (C @ np.linalg.solve(A - B @ K, B)).item()
    assert_printed(k_r, "0.6667")
    # the loop broken at the plant input, L = K (sI - A)^-1 B: closed loop A - BK, open loop unstable (1, 3)
    m = loop_margins(control.ss(A, B, K, 0))
    assert m.open_loop_unstable == 2 and m.stable
    np.testing.assert_allclose(np.sort(np.real(m.closed_loop_poles)), [-3, -2], atol=1e-12)
    assert m.nyquist_encirclements == -2 and m.nyquist_closed_loop_unstable == 0 and m.nyquist_agrees
    assert m.gain_margin_lower_db < 0 < m.phase_margin_deg  # an unstable plant: a gain-reduction margin


# --------------------------------------------------------------------------------------------------
# Seed 003 T14 (§3.9)
# --------------------------------------------------------------------------------------------------


# Ex 3.9-1: the gain boundary 6K^2 - 19K - 52 = 0 and its crossing frequency
K_B = (19 + math.sqrt(19**2 + 4 * 6 * 52)) / 12
W_B = math.sqrt(13 + 6 * K_B)


def GH(K):
    """Ex 3.9-1's loop K (s + 2)(s + 4) / (s (s^2 - 4 s + 13)): open-loop unstable, conditionally stable."""
    return K * (s + 2) * (s + 4) / (s * (s**2 - 4 * s + 13))


@pytest.mark.parametrize("form", ["tf", "ss"])
def test_t14_ex_3_9_1_conditional_stability(form):
    L = GH(10) if form == "tf" else control.ss(GH(10))
    m = loop_margins(L)
    assert m.open_loop_unstable == 2 and m.open_loop_boundary == 1
    assert m.stable and m.closed_loop_unstable == 0
    # Z = P + N: two counter-clockwise encirclements of -1 cancel the two RHP poles
    assert m.nyquist_encirclements == -2 and m.nyquist_closed_loop_unstable == 0 and m.nyquist_agrees
    assert m.k_low == pytest.approx(K_B / 10, rel=1e-9)
    assert m.gain_margin_lower_db == pytest.approx(20 * math.log10(K_B / 10), rel=1e-9)
    assert m.gain_margin_lower_rad_s == pytest.approx(W_B, rel=1e-9)
    assert m.k_high == math.inf and m.gain_margin_db == math.inf
    assert m.stable_gain_intervals == ((pytest.approx(K_B / 10, rel=1e-9), math.inf),)


def test_t14_ex_3_9_1_gain_boundary_and_the_unstable_small_gain():
    assert_printed(K_B, "4.92603")
    assert_printed(W_B, "6.52351")
    assert closed_loop_stable(GH(10), 1.001 * K_B / 10) and not closed_loop_stable(GH(10), 0.999 * K_B / 10)
    # small K: Z = 2 (unstable), and the Nyquist count says the same
    m3 = loop_margins(GH(3))
    assert not m3.stable and m3.closed_loop_unstable == 2 and m3.nyquist_closed_loop_unstable == 2
    assert m3.nyquist_agrees and m3.nyquist_encirclements == 0
    assert math.isnan(m3.phase_margin_deg) and math.isnan(m3.gain_margin_db) and math.isnan(m3.gain_margin_lower_db)
    assert m3.stable_gain_intervals == ((pytest.approx(K_B / 3, rel=1e-9), math.inf),)


def test_t14_ex_3_9_4_passive_lag():
    Gp = 4000 / (s * (s + 1) * (s + 15) * (s + 20))
    zc = 0.125
    pc = zc / 6.5  # the design ratio 6.5 reproduces the check; 0.125/6.533 gives 25.12° / 11.92 dB
    m = loop_margins((pc / zc) * (s + zc) / (s + pc) * Gp)
    assert m.stable
    assert_printed(m.crossover_rad_s, "1.2687")
    assert_printed(m.phase_margin_deg, "25.02")
    assert_printed(m.gain_margin_db, "11.87")
    # uncompensated: PM -7.19°, GM -3.34 dB (unstable: the gain must drop by 3.34 dB)
    mu = loop_margins(Gp)
    assert not mu.stable and mu.nyquist_agrees and mu.closed_loop_unstable == 2
    (xo,) = mu.crossovers
    assert_printed(((xo.phase_deg + 180) + 180) % 360 - 180, "-7.19")  # the signed classical PM
    assert_printed(xo.phase_margin_deg, "7.19")
    ((lo, hi),) = mu.stable_gain_intervals
    assert lo == 0.0
    assert_printed(20 * math.log10(hi), "-3.34")


@pytest.mark.parametrize(
    ("K", "zc", "pm", "gm"),
    [(1, 0.142, "42.28", None), (3, 0.142, "50.00", "22.44"), (13, 0.31, "44.99", None)],
)
def test_t14_ex_3_9_5_passive_lead(K, zc, pm, gm):
    m = loop_margins((s + zc) / (s + 10 * zc) * K / (s**2 * (s + 5)))  # p/z = 10 exactly (z = 0.142, p = 1.42)
    assert m.stable and m.open_loop_boundary == 2 and m.nyquist_agrees
    assert_printed(m.phase_margin_deg, pm)
    if gm is not None:
        assert_printed(m.gain_margin_db, gm)


def test_t14_ex_3_9_6_lead_in_the_feedback_path():
    K, z, p = 106, 0.93, 9.3
    ap = np.array([[0, 1, 0], [0, 0, 1], [0, 0, -5.0]])
    plant = control.ss(ap, [[0], [0], [K * z / p]], [[1, 0, 0]], 0)
    comp = control.ss(-p, p / z, z - p, p / z)
    m = loop_margins(comp * plant)
    assert m.stable and m.nyquist_agrees
    assert_printed(m.phase_margin_deg, "30.01")
    assert_printed(m.gain_margin_db, "13.02")


# --------------------------------------------------------------------------------------------------
# Seed 000/001 B.8 (double integrator + lead) and the discrete-time checks
# --------------------------------------------------------------------------------------------------


def lead_double_integrator():
    wz, wp = 3 * 2 * math.pi, 100 * 2 * math.pi
    return 120 * math.pi**2 / s**2 * (s / wz + 1) / (s / wp + 1)


def test_b8_double_integrator_with_lead():
    m = loop_margins(lead_double_integrator())
    assert m.stable and m.open_loop_boundary == 2 and m.nyquist_agrees
    assert_printed(m.crossover_hz, "10.356")
    assert_printed(m.crossovers[0].phase_deg, "-112.068")
    assert_printed(m.phase_margin_deg, "67.93")
    assert m.gain_margin_db == math.inf and m.gain_margin_lower_db == -math.inf
    poles = np.sort_complex(np.array(m.closed_loop_poles))
    np.testing.assert_allclose(poles, [-560.220, -34.049 - 12.999j, -34.049 + 12.999j], atol=1e-3)


def test_zoh_discretised_loop_loses_half_a_sample_of_phase():
    Lc = lead_double_integrator()
    mc = loop_margins(Lc)
    # small dt: the same margins
    md = loop_margins(control.c2d(control.ss(Lc), 1e-5, "zoh"))
    assert md.dt == 1e-5 and md.stable and md.nyquist_agrees and md.open_loop_boundary == 2
    assert md.phase_margin_deg == pytest.approx(mc.phase_margin_deg, abs=0.05)
    assert md.crossover_hz == pytest.approx(mc.crossover_hz, rel=1e-3)
    # coarse dt: PM drops by about omega_c dt / 2 (the ZOH delay), growing with dt
    drops = []
    for dt in (1e-3, 2e-3, 5e-3):
        md = loop_margins(control.c2d(control.ss(Lc), dt, "zoh"))
        assert md.stable and md.nyquist_agrees
        expected = math.degrees(mc.crossover_rad_s * dt / 2)
        drop = mc.phase_margin_deg - md.phase_margin_deg
        assert drop == pytest.approx(expected, rel=0.1)
        assert math.isfinite(md.gain_margin_db)  # the delay creates a phase crossover below π/dt
        drops.append(drop)
    assert drops == sorted(drops)


@pytest.mark.filterwarnings("ignore:Badly conditioned filter coefficients")  # control.tf(L) of the 8-state loop
def test_discrete_open_loop_unstable_loop():
    L = rocket_like_loop()
    assert L.nstates >= 8 and L.dt == 0.01
    m = loop_margins(L)
    assert m.open_loop_unstable == 1 and m.open_loop_boundary == 1  # e^{3 dt} and the PID integrator z = 1
    assert m.stable and m.nyquist_agrees and m.nyquist_encirclements == -1
    np.testing.assert_allclose(
        np.sort_complex(np.array(m.closed_loop_poles)), np.sort_complex(control.feedback(L, 1).poles()), atol=1e-9
    )
    assert 0 < m.k_low < 1 < m.k_high < math.inf
    assert m.gain_margin_lower_db < 0 < m.gain_margin_db
    for k in (m.k_low, m.k_high):  # interval ends: python-control's closed loop changes stability there
        inside, outside = (k * 1.001, k * 0.999) if k < 1 else (k * 0.999, k * 1.001)
        assert closed_loop_stable(L, inside) and not closed_loop_stable(L, outside)
    # python-control's frd margins agree on the values (it cannot say which gain limit is which)
    gm_all, pm_all, *_ = control.stability_margins(L, returnall=True, method="frd")
    assert min(abs(pm_all)) == pytest.approx(m.phase_margin_deg, abs=0.01)
    assert m.k_low == pytest.approx(min(gm_all), rel=1e-4) and m.k_high == pytest.approx(sorted(gm_all)[1], rel=1e-4)
    # discrete poles mapped by s = ln(z)/dt
    s_pole = np.log(m.least_damped_pole) / L.dt
    assert m.least_damped_wn_rad_s == pytest.approx(abs(s_pole)) and m.least_damped_zeta == pytest.approx(
        -s_pole.real / abs(s_pole)
    )
    assert m.least_damped_zeta == min(m.closed_loop_zeta)
    # the same loop as a transfer function
    mt = loop_margins(control.tf(L))
    assert mt.stable and mt.nyquist_agrees
    assert mt.phase_margin_deg == pytest.approx(m.phase_margin_deg, abs=1e-6)
    assert mt.gain_margin_db == pytest.approx(m.gain_margin_db, abs=1e-6)


@pytest.mark.parametrize("as_tf", [False, True], ids=["L", "tf(L)"])
def test_multiple_integrator_poles_at_z_1_are_on_the_boundary(as_tf):
    dt = 0.01
    z = control.tf([1, 0], [1], dt)
    pid = 2.0 + 0.5 * dt / 2 * (z + 1) / (z - 1) + 0.8 * (z - 1) / (dt * z)
    L = pid * control.c2d(control.ss(10 / s**2), dt, "zoh")
    # as a polynomial, (z - 1)^3 comes out as 1 + 1.5e-5 e^{2πjk/3}
    m = loop_margins(control.tf(L) if as_tf else L)
    assert m.open_loop_unstable == 0 and m.open_loop_boundary == 3
    assert m.stable and m.nyquist_agrees


def test_simple_loops():
    m = loop_margins(1 / s)
    assert m.stable and m.phase_margin_deg == pytest.approx(90) and m.crossover_rad_s == pytest.approx(1)
    assert m.delay_margin_s == pytest.approx(math.pi / 2)
    assert m.gain_margin_db == math.inf and m.gain_margin_lower_db == -math.inf
    m = loop_margins(2 / (s - 1))  # P = 1, one counter-clockwise encirclement, k > 1/2
    assert m.stable and m.open_loop_unstable == 1 and m.nyquist_encirclements == -1 and m.nyquist_agrees
    assert m.k_low == pytest.approx(0.5) and m.phase_margin_deg == pytest.approx(60)
    m = loop_margins(4 / s**2)  # closed-loop poles ±2j on the boundary: not stable
    assert not m.stable and m.closed_loop_unstable == 2 and m.nyquist_agrees
    m = loop_margins(control.tf([-1], [1]))  # 1 + D = 0
    assert not m.well_posed and not m.stable
    m = loop_margins(control.tf([2], [1]))  # a static gain: nothing to cross
    assert m.stable and m.phase_margin_deg == math.inf and m.gain_margin_db == math.inf
    m = loop_margins(-3 * (s + 1) / (s + 2))  # L(0) = -1.5, L(∞) = -3: stable for k < 1/3 and k > 2/3
    assert m.stable and m.stable_gain_intervals == ((0.0, pytest.approx(1 / 3)), (pytest.approx(2 / 3), math.inf))
    assert m.k_low == pytest.approx(2 / 3) and m.gain_margin_rad_s != m.gain_margin_rad_s  # NaN: no upper end


def test_input_validation():
    with pytest.raises(TypeError):
        loop_margins(np.array([1.0]))
    with pytest.raises(ValueError, match="SISO"):
        loop_margins(control.ss(np.eye(2) * -1, np.eye(2), np.eye(2), 0))
    with pytest.raises(ValueError, match="improper"):
        loop_margins(control.tf([1, 0, 0], [1, 1]))
    with pytest.raises(ValueError, match="dt=True"):
        loop_margins(control.tf([1], [1, -0.5], True))
    with pytest.raises(ValueError, match="omega"):
        loop_margins(1 / (s + 1), omega=[-1.0, 2.0])


def test_user_grid_and_as_dict():
    G = (-5 * s + 100) / (s**3 + 2 * s**2 + 100 * s)
    m = loop_margins(G, omega=np.logspace(-2, 3, 300))
    assert_printed(m.phase_margin_deg, "85.9")
    assert isinstance(m, Margins)
    with pytest.raises(AttributeError):
        m.stable = False  # frozen
    d = m.as_dict()
    json.dumps(d, allow_nan=False)
    assert d["gain_margin_lower_db"] == "-inf" and d["k_low"] == 0.0
    assert d["closed_loop_poles"][0] == [m.closed_loop_poles[0].real, m.closed_loop_poles[0].imag]
    assert d["crossovers"][0]["phase_margin_deg"] == m.phase_margin_deg
    unstable = loop_margins(4000 / (s * (s + 1) * (s + 15) * (s + 20))).as_dict()
    json.dumps(unstable, allow_nan=False)
    assert unstable["phase_margin_deg"] is None and unstable["stable"] is False


# --------------------------------------------------------------------------------------------------
# Sample rates, across the burn, plots
# --------------------------------------------------------------------------------------------------


def test_sample_rate_check():
    r = sample_rate_check(2.0, {"controller": 100.0, "servo": 50.0})
    assert r["controller"]["ratio"] == 50 and r["controller"]["status"] == "good" and r["controller"]["ok"]
    assert r["servo"]["ratio"] == 25 and r["servo"]["status"] == "acceptable" and not r["servo"]["warnings"]
    # B.10: at a 2 Hz crossover the 10 ms controller costs 3.6° of hold phase, the 20 ms servo 7.2°
    assert r["controller"]["hold_phase_lag_deg"] == pytest.approx(3.6)
    assert r["servo"]["hold_phase_lag_deg"] == pytest.approx(7.2)
    assert sample_rate_check(1.0, {"c": 100.0})["c"]["status"] == "ideal"
    slow = sample_rate_check(8.0, {"servo": 50.0})["servo"]
    assert slow["status"] == "too_slow" and not slow["ok"] and len(slow["warnings"]) == 1
    alias = sample_rate_check(30.0, {"servo": 50.0})["servo"]
    assert alias["status"] == "above_nyquist" and len(alias["warnings"]) == 2 and "Nyquist" in alias["warnings"][1]
    assert sample_rate_check(math.nan, {"c": 100.0})["c"]["status"] == "no_crossover"
    with pytest.raises(ValueError):
        sample_rate_check(1.0, {"c": 0.0})


def test_margins_across():
    loops = [rocket_like_loop(), rocket_like_loop() * 1.5]
    rows = margins_across([0.5, 1.0], loops, rates_hz={"controller": 100.0, "servo": 50.0})
    assert [r["t_s"] for r in rows] == [0.5, 1.0]
    assert rows[1]["k_high"] == pytest.approx(rows[0]["k_high"] / 1.5, rel=1e-6)
    assert rows[0]["sample_rate"]["controller"]["ratio"] == pytest.approx(100.0 / rows[0]["max_crossover_hz"])
    json.dumps(rows, allow_nan=False)
    with pytest.raises(ValueError):
        margins_across([0.0], loops)


@pytest.mark.parametrize("which", ["continuous", "discrete"])
def test_plots_write_pngs(tmp_path, which):
    L = 10 * (s + 2) * (s + 4) / (s * (s**2 - 4 * s + 13)) if which == "continuous" else rocket_like_loop()
    for fn, name in ((plot_bode, "bode.png"), (plot_nyquist, "nyquist.png"), (plot_root_locus, "rl.png")):
        p = fn(L, tmp_path / which / name)
        assert p == tmp_path / which / name
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    p = plot_root_locus(L, tmp_path / "rl2.png", gains=np.logspace(-1, 1, 50))
    assert p.stat().st_size > 5000
