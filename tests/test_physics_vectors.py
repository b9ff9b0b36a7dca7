"""Seed 000 test vectors (reference notes A.18, S0-ACT-3/4/6, S0-ATM-2), equation by equation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rocket_env.config import radius_profile
from rocket_env.physics.atmosphere import isa
from rocket_env.physics.body import (
    barrowman_cn,
    body_components,
    galejs_cn,
    pitch_damping_coefficient,
    pitch_damping_table,
)
from rocket_env.physics.drag import skin_friction_cf
from rocket_env.physics.fins import (
    CL_ALPHA_RAD,
    CL_VALUE,
    diederich_cn_alpha,
    fin_coefficients,
    fin_geometry,
    section_coefficients,
)
from rocket_env.physics.servo import servo_kj, servo_step_response, step_metrics, tustin

D = 0.066
A_REF = math.pi * 0.033**2


# --- S0-ATM-2 -----------------------------------------------------------------------------------


def test_isa_sea_level_standard_r():
    t, p, rho, a, mu = isa(0.0)
    assert t == 288.15 and p == 101325.0
    assert rho == pytest.approx(1.2250, abs=5e-5)
    assert a == pytest.approx(340.29, abs=5e-3)
    assert mu == pytest.approx(1.7893e-5, rel=1e-4)


def test_isa_1000m_both_gas_constants():
    t, p, rho, *_ = isa(1000.0)
    assert t == pytest.approx(281.65, abs=1e-9)
    assert p == pytest.approx(89874.6, abs=0.05)
    assert rho == pytest.approx(1.11164, abs=5e-6)
    _, p2, rho2, a2, _ = isa(1000.0, 287.0)
    assert p2 == pytest.approx(89872.6, abs=0.05)
    assert rho2 == pytest.approx(1.11182, abs=5e-6)
    assert isa(0.0, 287.0)[2] == pytest.approx(1.2252, abs=5e-5)
    assert isa(0.0, 287.0)[3] == pytest.approx(340.26, abs=5e-3)


def test_mach_06_at_sea_level():
    assert 0.6 * isa(0.0)[3] == pytest.approx(204.2, abs=0.05)


def test_isa_layers_are_continuous_and_decreasing():
    hs = np.linspace(-1000, 46000, 2000)
    rho = np.array([isa(h)[2] for h in hs])
    assert np.all(np.diff(rho) < 0)
    for h in (11000.0, 20000.0, 32000.0):
        assert isa(h - 1e-6)[1] == pytest.approx(isa(h + 1e-6)[1], rel=1e-9)


# --- body (S0-BODY-1..4) --------------------------------------------------------------------------


def test_barrowman_cone_nose_5deg():
    assert barrowman_cn(A_REF, A_REF, math.radians(5)) == pytest.approx(0.174311, abs=1e-6)


def test_galejs_cone_nose_and_tube_5deg():
    nose = galejs_cn(1.1, 0.2 * 0.033, A_REF, math.radians(5))
    assert nose == pytest.approx(0.0161195, abs=1e-7)
    assert nose + barrowman_cn(A_REF, A_REF, math.radians(5)) == pytest.approx(0.190431, abs=1e-6)
    tube = galejs_cn(1.1, 0.8 * 0.066, A_REF, math.radians(5))
    assert tube == pytest.approx(0.128956, abs=1e-6)


def test_component_table_cone_and_ogive():
    cone = body_components("cone", ((0.2, 0.066), (1.0, 0.066)))
    assert cone[0, 5] == pytest.approx(0.0066)  # plan area l r
    assert cone[0, 6] == pytest.approx(0.2 * 2 / 3)  # triangle centroid
    assert cone[0, 7] == pytest.approx(A_REF)
    assert cone[1, 7] == 0.0  # a cylinder has no Barrowman term
    ogive = body_components("ogive", ((0.2, 0.066), (1.0, 0.066)))
    assert ogive[0, 5] == pytest.approx(2 / 3 * 0.2 * 0.066)  # S0-GEO-1
    assert ogive[0, 6] == pytest.approx(0.4625 * 0.2)


def test_pitch_damping_eq_2_11():
    def cyl(x):
        return np.where((x >= 0) & (x <= 1.0), 0.033, 0.0)

    # each side of the CG is eq 2.11, M_Q = 0.275 r l^4
    assert 0.275 * 0.033 * 0.55**4 == pytest.approx(8.30419e-4, rel=1e-5)
    assert 0.275 * 0.033 * 0.45**4 == pytest.approx(3.72132e-4, rel=1e-5)
    assert pitch_damping_coefficient(cyl, 0.55, 1.0) == pytest.approx(8.30419e-4 + 3.72132e-4, rel=1e-6)
    table = pitch_damping_table(cyl, 1.0)
    cg = 0.5123
    exact = 0.275 * 0.033 * (cg**4 + (1 - cg) ** 4)
    assert np.interp(cg, table[:, 0], table[:, 1]) == pytest.approx(exact, rel=1e-4)


def test_tangent_ogive_profile():
    st = ((0.2, 0.066), (1.0, 0.066))
    r = radius_profile("ogive", st, np.array([0.0, 0.1, 0.2, 0.5, 1.0, 1.1]))
    assert r[0] == pytest.approx(0.0, abs=1e-15) and r[2] == pytest.approx(0.033) and r[3] == 0.033 and r[5] == 0.0
    # tangent at the shoulder: slope -> 0
    x = np.array([0.2 - 1e-5, 0.2])
    assert np.diff(radius_profile("ogive", st, x))[0] / 1e-5 == pytest.approx(0.0, abs=1e-3)


# --- fins (S0-FIN-2..10) --------------------------------------------------------------------------


def test_2d_rotation_eq_2_12():
    a = math.radians(10)
    cl, cd = 0.8, 0.05
    assert cl * math.cos(a) + cd * math.sin(a) == pytest.approx(0.796529, abs=1e-6)
    assert -cl * math.sin(a) + cd * math.cos(a) == pytest.approx(-0.0896782, abs=1e-7)


@pytest.mark.parametrize(
    ("deg", "cn", "slope"),
    # 5 deg: the notes' C_l 0.4945 reads 3e-4 above a linear interpolation of their own table
    # (0.7739 * 5 / 7.83 = 0.49419); the table is the spec, so the tolerance covers the rounding.
    [(5.0, 0.4973, 5.698), (10.0, 0.8017, 4.593), (45.0, 1.5303, None), (90.0, 1.8029, None)],
)
def test_section_tables(deg, cn, slope):
    _, _, c_n, _ = section_coefficients(math.radians(deg))
    assert c_n == pytest.approx(cn, abs=5e-4)
    if slope is not None:
        assert c_n / math.radians(deg) == pytest.approx(slope, abs=5e-3)


def test_cl_table_antisymmetric_about_90():
    for a in np.linspace(0, math.pi, 181):
        cl = np.interp(a, CL_ALPHA_RAD, CL_VALUE)
        assert cl == pytest.approx(-np.interp(math.pi - a, CL_ALPHA_RAD, CL_VALUE), abs=1e-12)


@pytest.mark.parametrize(
    ("a0", "ar", "sweep_deg", "mach", "expected"),
    [
        (2 * math.pi, 1, 0, 0, 1.4833),
        (2 * math.pi, 2, 0, 0, 2.6026),
        (2 * math.pi, 4, 0, 0, 3.8832),
        (2 * math.pi, 1e6, 0, 0, 6.2832),
        (5.65, 2, 0, 0, 2.5177),
        (5.65, 2, 30, 0, 2.3913),
        (5.65, 2, 30, 0.5, 2.4838),
    ],
)
def test_diederich_table(a0, ar, sweep_deg, mach, expected):
    assert diederich_cn_alpha(a0, ar, math.cos(math.radians(sweep_deg)), mach) == pytest.approx(expected, abs=1e-4)


def test_diederich_limits_and_not_the_garbled_form():
    # slender-wing limit pi AR / 2 as AR -> 0 (S0-FIN-8 reason ii); garbled eq 2.18 gives 3.1416 at AR 2
    assert diederich_cn_alpha(2 * math.pi, 1e-4, 1.0, 0.0) == pytest.approx(math.pi * 1e-4 / 2, rel=1e-3)
    assert diederich_cn_alpha(2 * math.pi, 2, 1.0, 0.0) != pytest.approx(math.pi, abs=0.1)


def test_fin_geometry_vector():
    g = fin_geometry(0.0, 0.1, 0.02, 0.06, 0.017, True, 0.033)
    assert g.area_m2 == pytest.approx(1.36e-3)
    assert g.aspect_ratio == pytest.approx(0.4250, abs=1e-4)
    assert math.degrees(g.sweep_rad) == pytest.approx(30.47, abs=5e-3)
    assert g.k_tb == pytest.approx(1.6600, abs=1e-4)
    # MAC quarter chord (S0-GEO-4); the notes print 0.029578, the formula gives 0.0295833
    assert g.cp_m == pytest.approx(0.029578, abs=1e-5)
    d = fin_geometry(0.0, 0.1, 0.02, 0.06, 0.017, False, 0.033)
    assert d.aspect_ratio == pytest.approx(0.2656, abs=1e-4)
    assert d.k_tb == 1.0  # no interference on detached fins (S0-FIN-7)


def test_fin_coefficients_sign_symmetry_and_zero():
    ar, cs = 2.0, 1.0
    for deg in (1, 5, 30, 89, 120, 179):
        a = math.radians(deg)
        cn_p, ca_p = fin_coefficients(a, ar, cs, 0.1)
        cn_m, ca_m = fin_coefficients(-a, ar, cs, 0.1)
        assert cn_p < 0 < cn_m  # positive alpha -> negative C_N (S0-CONV-6)
        assert cn_p == -cn_m and ca_p == ca_m  # C_a does not change sign (S0-FIN-4)
    cn0, _ = fin_coefficients(0.0, ar, cs, 0.1)
    assert cn0 == 0.0
    small = 1e-6
    slope = -fin_coefficients(small, ar, cs, 0.0)[0] / small
    assert slope == pytest.approx(diederich_cn_alpha(5.65, ar, cs, 0.0), rel=2e-2)  # 5.65 /rad at 0


# --- drag (S0-DRAG) -------------------------------------------------------------------------------


def test_skin_friction_regimes():
    ratio = 60e-6 / 1.0
    assert skin_friction_cf(5e4, ratio, 0.0) == pytest.approx(1.48e-2)
    re = 1e6
    assert skin_friction_cf(re, ratio, 0.0) == pytest.approx(1 / (1.5 * math.log(re) - 5.6) ** 2)
    re_crit = 51 * ratio**-1.039
    assert skin_friction_cf(re_crit * 2, ratio, 0.0) == pytest.approx(0.032 * ratio**0.2)
    assert skin_friction_cf(re, ratio, 0.5) == pytest.approx(skin_friction_cf(re, ratio, 0.0) * (1 - 0.025))


# --- servo (S0-ACT-3..8) ----------------------------------------------------------------------------


@pytest.mark.parametrize(("deg", "k", "j"), [(10, 4603.79, 103.80), (30, 2071.09, 69.48), (90, 382.18, 24.11)])
def test_servo_trend_lines(deg, k, j):
    kk, jj = servo_kj(math.radians(deg))
    assert kk == pytest.approx(k, abs=0.01) and jj == pytest.approx(j, abs=0.01)


def test_servo_fit_range_is_clamped():
    assert servo_kj(math.radians(2)) == servo_kj(math.radians(10))
    assert servo_kj(math.radians(150)) == servo_kj(math.radians(90))


def test_tustin_vector_and_scipy():
    k, j = servo_kj(math.radians(10))
    a00, a01, a10, a11, b0, b1 = tustin(k, j, 0.001)
    assert (a00, a01, a10, a11) == pytest.approx((0.99781407, 9.4962092e-4, -4.3718519, 0.89924185), rel=1e-7)
    assert (b0, b1) == pytest.approx((1.0929630e-3, 2.1859259), rel=1e-7)
    from scipy.signal import cont2discrete, ss2tf

    ad, bd, cd, dd, _ = cont2discrete((np.array([[0, 1], [-k, -j]]), np.array([[0], [k]]), np.eye(2),
                                       np.zeros((2, 1))), 0.001, method="bilinear")
    ours = ss2tf(np.array([[a00, a01], [a10, a11]]), np.array([[b0], [b1]]),
                 np.array([[a00 + 1, a01], [a10, a11 + 1]]), np.array([[b0], [b1]]))
    theirs = ss2tf(ad, bd, cd, dd)
    np.testing.assert_allclose(ours[0], theirs[0], atol=1e-9)
    np.testing.assert_allclose(ours[1], theirs[1], atol=1e-12)


@pytest.mark.parametrize(
    ("deg", "comp", "rise"),
    # S0-ACT-6 regression values from the reference notes' re-implementation (10-90 %)
    [(10, 1.45, 0.036), (30, 1.45, 0.052), (60, 1.45, 0.073), (10, 2.1, 0.038), (30, 2.1, 0.064), (60, 2.1, 0.087)],
)
def test_servo_rise_times(deg, comp, rise):
    resp = servo_step_response(math.radians(deg), compensation=comp)
    r, overshoot = step_metrics(resp[:, 0], resp[:, 2], math.radians(deg))
    # 2.5 ms: the notes do not say how they located the 10 % and 90 % crossings between 1 ms samples
    assert r == pytest.approx(rise, abs=2.5e-3)
    assert 0.4 < overshoot < 2.5


def test_servo_latch_and_resolution():
    resp = servo_step_response(math.radians(30.4), compensation=1.45, resolution_rad=math.radians(1.0))
    moving = np.flatnonzero(resp[:, 2] != 0.0)
    assert resp[moving[0], 0] == pytest.approx(0.021)  # first latch at 20 ms + 1 ms (S0-ACT-7)
    assert resp[-1, 1] == pytest.approx(math.radians(30.0))  # rounded to the 1 deg definition
    assert resp[-1, 2] == pytest.approx(math.radians(30.0), abs=1e-4)
