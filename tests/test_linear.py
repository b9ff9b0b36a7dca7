"""rocket_env.linear.numerical: trim, numerical linearisation, ZOH discretisation.

Reference vectors from ../shared/reference/seed-003-simulation-tools.md (transport aircraft, §4.1/4.2;
T2 Table 3.6-1, T3, T4 Example 3.7-1, T5 Example 3.8-5; algorithms §1.6 trim, §1.7 LINZE, pitfalls 8
and 9) and seed-002-control-estimation.md (M11, TV-23: Example 4.4.1). "Printed precision" means half a
unit in the last printed digit of the number as the notes give it.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import scipy.linalg
import scipy.signal
from fixtures.printed import assert_matrix_printed, assert_printed
from fixtures.transport import CBAR, CDCLS, CLA, CMADOT, IYY, MASS, RTOD, S, adc, transp

from rocket_env.linear.numerical import LinearModel, discretize_zoh, linearize, poles, trim

# --- the transport aircraft (notes §4.1), trimmed as TRIM.m does it (§1.6) -----------------------------


def trim_transport(vt: float, h: float, gamma_deg: float, **kw):
    """TRIM.m / Example 3.6-1: free throttle, elevator and alpha; theta = alpha + gamma, q = 0; cost
    VT'^2 + 100 alpha'^2 + 10 q'^2; initial guess [0.1, -10 deg, 0.1 rad]; clean, xcg = 0.25."""
    gamma = gamma_deg / RTOD

    def assign(x, u):
        x = x.copy()
        x[2] = x[1] + gamma
        x[3] = 0.0
        return x, u

    return trim(
        transp,
        [vt, 0.1, 0.1 + gamma, 0.0, h, 0.0],
        [0.1, -10.0, 0.25, 0.0],
        free_x=[1],
        free_u=[0, 1],
        targets=[0, 1, 3],
        weights=[1.0, 100.0, 10.0],
        assign=assign,
        **kw,
    )


@pytest.fixture(scope="module")
def t3_trim():
    return trim_transport(250.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def t4_trim():
    return trim_transport(200.0, 0.0, 15.0)


# T2 (Table 3.6-1): book values (3 significant figures) and the notes' reimplementation (4 decimals).
T2_ROWS = [
    # h, V, book throttle, elevator, alpha | notes throttle, elevator, alpha
    (0.0, 170.0, "0.297", "-25.7", "22.1", "0.2965", "-25.7323", "22.0936"),
    (0.0, 500.0, "0.293", "2.46", "0.580", "0.2927", "2.4607", "0.5798"),
    (30000.0, 500.0, "0.204", "-4.10", "5.43", "0.2038", "-4.0992", "5.4334"),
]


@pytest.mark.parametrize("method", ["auto", "nelder-mead"])
@pytest.mark.parametrize("row", T2_ROWS, ids=["h0_V170", "h0_V500", "h30k_V500"])
def test_t2_transport_level_trims_table_3_6_1(row, method):
    """T2 (Table 3.6-1, notes §1.6): level, clean, xcg = 0.25; final cost < 1e-20 with either solver."""
    h, v, thr, el, al, n_thr, n_el, n_al = row
    r = trim_transport(v, h, 0.0, method=method)
    assert r.success and r.cost < 1e-20
    assert r.method == ("least_squares" if method == "auto" else "nelder-mead")
    assert r.iterations > 0 and r.nfev > r.iterations
    assert_printed(r.u[0], thr)
    assert_printed(r.u[1], el)
    assert_printed(math.degrees(r.x[1]), al)
    assert_printed(r.u[0], n_thr)
    assert_printed(r.u[1], n_el)
    assert_printed(math.degrees(r.x[1]), n_al)
    assert r.x[2] == r.x[1] and r.x[3] == 0.0  # theta = alpha + gamma, q = 0 by assignment
    np.testing.assert_allclose(r.residual, r.xdot[[0, 1, 3]], rtol=0, atol=0)


@pytest.mark.parametrize(("h", "v", "printed"), [(0.0, 170.0, "1.93"), (0.0, 500.0, "16.5"), (30000.0, 500.0, "0.92")],
                         ids=["h0_V170", "h0_V500", "h30k_V500"])
def test_t2_initial_costs_are_the_notes_not_the_books(h, v, printed):
    """T2: the book's initial costs (28.9, 3.54, 10.8) are not reproducible (notes T2); the listing's guess
    gives the notes' 1.93, 16.5 and 0.92 (clean). Recorded so that nobody uses the book's as test values."""
    xd = transp([v, 0.1, 0.1, 0.0, h, 0.0], [0.1, -10.0, 0.25, 0.0])
    assert_printed(xd[0] ** 2 + 100 * xd[1] ** 2 + 10 * xd[3] ** 2, printed)


def test_t3_transport_trim_250fps(t3_trim):
    """T3 (Examples 3.6-3/3.6-4/3.8-5): U = [0.1845, -9.2184], X = [250, 0.16192, 0.16192, 0, 0]."""
    r = t3_trim
    assert r.success and r.cost < 1e-20
    assert_printed(r.u[0], "0.1845")
    assert_printed(r.u[1], "-9.2184")
    assert_printed(r.x[1], "0.16192")
    assert_printed(r.x[2], "0.16192")
    assert_printed(r.u[0], "0.18450")  # notes
    assert_printed(r.u[1], "-9.21842")
    assert_printed(r.x[1], "0.1619194")


def test_t4_transport_trim_climb_15deg(t4_trim):
    """T4 (Example 3.7-1): V = 200, h = 0, gamma = 15 deg: alpha 13.9 deg, throttle 1.01 (beyond full power);
    notes: 13.9094 deg, 1.01370, elevator -12.3225 deg."""
    r = t4_trim
    assert r.success and r.cost < 1e-20
    assert_printed(math.degrees(r.x[1]), "13.9")
    assert_printed(r.u[0], "1.01")
    assert_printed(math.degrees(r.x[1]), "13.9094")
    assert_printed(r.u[0], "1.01370")
    assert_printed(r.u[1], "-12.3225")


# T4 matrices as printed (Example 3.7-1).
T4_ALGEBRAIC_A = [
    ["-2.7337E-02", "1.6853E+01", "-3.1074E+01", "0.0000E+00"],
    ["-1.4167E-03", "-5.1234E-01", "-4.1631E-02", "1.0000E+00"],
    ["0.0000E+00", "0.0000E+00", "0.0000E+00", "1.0000E+00"],
    ["-1.1415E-04", "-4.9581E-01", "4.8119E-03", "-4.2381E-01"],
]
T4_NUMERICAL_A = [
    ["-2.7337E-02", "1.6852E+01", "-3.1073E+01", "0.0000E+00"],
    ["-1.4168E-03", "-5.1232E-01", "-4.1630E-02", "1.0000E+00"],
    ["0.0000E+00", "0.0000E+00", "0.0000E+00", "1.0000E+00"],
    ["-1.1415E-04", "-4.9583E-01", "4.8118E-03", "-4.2381E-01"],
]
T4_B = [  # identical in both printings
    ["1.0173E+01", "0.0000E+00"],
    ["-1.2596E-02", "0.0000E+00"],
    ["0.0000E+00", "0.0000E+00"],
    ["2.7017E-02", "-7.0452E-03"],
]


@pytest.fixture(scope="module")
def t4_model(t4_trim) -> LinearModel:
    return linearize(transp, t4_trim.x, t4_trim.u, states=[0, 1, 2, 3], inputs=[0, 1])


def test_t4_linearisation_matches_algebraic_jacobian_to_printed_digits(t4_model):
    """T4 (Example 3.7-1, notes §1.7): states [vT, alpha, theta, q], inputs [throttle, elevator]; every entry
    within half a unit of the 5th digit of the algebraic E^-1 A and E^-1 B (the exact Jacobian)."""
    lm = t4_model
    assert lm.A.shape == (4, 4) and lm.B.shape == (4, 2)
    assert_matrix_printed(lm.A, T4_ALGEBRAIC_A)
    assert_matrix_printed(lm.B, T4_B)
    np.testing.assert_array_equal(lm.A[2], [0.0, 0.0, 0.0, 1.0])  # theta' = q exactly
    assert lm.A[0, 3] == 0.0 and lm.B[0, 1] == 0.0 and lm.B[1, 1] == 0.0
    assert lm.info.converged and all(c.scheme == "central" and c.reason == "smooth" for c in lm.info.columns)
    order = [(c.variable, c.index) for c in lm.info.columns]
    assert order == [("x", 0), ("x", 1), ("x", 2), ("x", 3), ("u", 0), ("u", 1)]
    np.testing.assert_allclose(lm.info.f0[[0, 1, 3]], 0.0, atol=1e-12)  # a trim point


def test_t4_linearisation_vs_the_books_numerical_matrix(t4_model):
    """T4: the book's *numerical* A differs from its algebraic one by "2 in the fifth digit" (seed 003 text
    after Example 3.7-1). Ours equals the algebraic one, so it can only match the numerical one to about
    2 units of the 5th digit (largest: A[1,1] -0.512342 vs -0.51232, 2.2 units): tested at 2.5 units
    (5 half-units), not at printed precision, and the failure at printed precision is asserted."""
    assert_matrix_printed(t4_model.A, T4_NUMERICAL_A, units=5.0)
    with pytest.raises(AssertionError):  # at printed precision it does not match: documented, not hidden
        assert_matrix_printed(t4_model.A, T4_NUMERICAL_A)


def test_t4_modes_unstable_phugoid(t4_model):
    """T4 (notes, derived from the printed numerical A): -0.49510 +- j0.71671 and +0.01337 +- j0.15844.
    Our A differs from the printed one by ~1e-5 relative, hence the 5e-5 tolerance on the real parts."""
    p = poles(t4_model.A)
    np.testing.assert_allclose(p[[0, 1]], [-0.49510 - 0.71671j, -0.49510 + 0.71671j], atol=5e-5)
    np.testing.assert_allclose(p[[2, 3]], [0.01337 - 0.15844j, 0.01337 + 0.15844j], atol=5e-5)
    assert np.all(p[2:].real > 0)  # climbing at 15 deg and 1.01 throttle the phugoid is unstable


# T5 (Example 3.8-5).
T5_A = [
    ["-1.6096E-02", "1.8832E+01", "-3.2170E+01", "0.0000E+00", "5.4E-05"],
    ["-1.0189E-03", "-6.3537E-01", "0.0000E+00", "1.0000E+00", "3.7E-06"],
    ["0.0000E+00", "0.0000E+00", "0.0000E+00", "1.0000E+00", "0.0000E+00"],
    ["1.0744E-04", "-7.7544E-01", "0.0000E+00", "-5.2977E-01", "-4.1E-07"],
    ["0.0000E+00", "-2.5000E+02", "2.5000E+02", "0.0000E+00", "0.0000E+00"],
]
T5_B_THROTTLE = ["9.968E+00", "-6.5130E-03", "0.0", "2.5575E-02", "0.0"]  # reconstructed in the notes (OCR)


@pytest.fixture(scope="module")
def t5_model(t3_trim) -> LinearModel:
    return linearize(transp, t3_trim.x, t3_trim.u, states=[0, 1, 2, 3, 4], inputs=[0, 1])


def test_t5_jacobian_at_t3_trim(t5_model):
    """T5 (Example 3.8-5): the 4x4 block and the throttle column to printed precision; the elevator column
    as the notes give it (-1.10081e-2 per deg); vT' and alpha' altitude entries to their 2 printed digits."""
    lm = t5_model
    A = lm.A
    assert_matrix_printed(A[:5, :4], [row[:4] for row in T5_A])
    for i, p in enumerate(T5_B_THROTTLE):
        assert_printed(lm.B[i, 0], p if "E" in p else "0.0000E+00")
    np.testing.assert_allclose(lm.B[:, 1], [0, 0, 0, -1.10081e-2, 0], rtol=5e-6, atol=1e-12)
    assert_printed(A[0, 4], "5.4E-05")
    assert_printed(A[1, 4], "3.7E-06")
    assert A[2, 4] == 0.0 and A[4, 4] == 0.0
    # the notes' own numbers for the altitude column
    np.testing.assert_allclose(A[:4, 4], [5.35236e-5, 3.71016e-6, 0.0, -4.03774e-7], rtol=5e-6)
    assert lm.info.converged


def test_t5_altitude_column_against_the_chain_rule(t3_trim, t5_model):
    """T5: the altitude column in closed form. Level trim, q = 0, alpha' = 0: only the density changes,
    rho'/rho = -4.14 x 0.703e-5 (notes §4.2), and q' also sees it through C_m_alphadot x alpha'_h.

    The book prints q'_h = -4.1E-07; the closed form gives -4.0377e-07 (1.5 % lower), as does our LINZE.
    The vT' and alpha' entries match the book's 2 digits, the pitch one does not: most likely the book's
    single-precision or otherwise rounded value (it prints the whole column to 2 digits only). Tested
    here at 2 % against the book, and at 1e-6 against the closed form."""
    x, u = t3_trim.x, t3_trim.u
    vt, alpha = x[0], x[1]
    _, qbar = adc(vt, 0.0)
    k = -4.14 * 0.703e-5
    cl = 0.20 + CLA * RTOD * alpha  # clean C_L0 = 0.20, C_D0 = 0.016 (notes §4.1)
    cd = 0.016 + CDCLS * cl**2
    vt_h = -qbar * S * cd / MASS * k
    alpha_h = -qbar * S * cl / (MASS * vt) * k
    thrust = (6.0e4 - 38.0 * vt) * u[0]
    cm_total = -thrust * 2.0 / (qbar * S * CBAR)  # trimmed: qS c (Cm + D) + T zE = 0
    q_h = (qbar * S * CBAR * cm_total * k + qbar * S * CBAR * 0.5 * CBAR * CMADOT * alpha_h / vt) / IYY
    A = t5_model.A
    np.testing.assert_allclose(A[[0, 1, 3], 4], [vt_h, alpha_h, q_h], rtol=1e-6)
    assert A[3, 4] == pytest.approx(-4.1e-7, rel=0.02)
    with pytest.raises(AssertionError):
        assert_printed(A[3, 4], "-4.1E-07")


def _siso_zeros(A: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Transmission zeros as a generalised eigenvalue problem (notes §1.3/pitfall 11), not polynomial roots."""
    n = A.shape[0]
    M = np.block([[A, b[:, None]], [c[None, :], np.zeros((1, 1))]])
    N = np.block([[np.eye(n), np.zeros((n, 1))], [np.zeros((1, n + 1))]])
    z = scipy.linalg.eigvals(M, N)
    return np.sort_complex(z[np.isfinite(z)])


def test_t5_throttle_to_speed_transfer_functions(t5_model):
    """T5 transfer functions (1) and (3). Without altitude: gain 9.968, zeros 0.0601, -0.6065 +- j0.8811,
    poles -2.277E-4 +- j0.1567, -0.5904 +- j0.8811, dc gain -24.81, all to printed precision except the
    phugoid real part, to 0.1 % (ours -2.2758e-4; the printed A gives -2.2774e-4, notes T5). With
    altitude: the short-period roots to printed precision, the NMP zeros to 0.1 % and the altitude-related
    poles to 20 %, as the notes advise (they hinge on the book's 2-digit altitude column, see the previous
    test); the dc gain turns positive (the sign flip)."""
    lm = t5_model
    A4, b4, c4 = lm.A[:4, :4], lm.B[:4, 0], np.array([1.0, 0, 0, 0])
    assert_printed(c4 @ b4, "9.968")
    z = _siso_zeros(A4, b4, c4)
    assert len(z) == 3
    assert_printed(z[2].real, "0.0601")
    assert_printed(z[0].real, "-0.6065")
    assert_printed(abs(z[0].imag), "0.8811")
    p = poles(A4)
    assert_printed(p[0].real, "-0.5904")
    assert_printed(abs(p[0].imag), "0.8811")
    assert p[2].real == pytest.approx(-2.277e-4, rel=1e-3)  # a small difference of large terms
    assert_printed(abs(p[2].imag), "0.1567")
    assert_printed(-c4 @ np.linalg.solve(A4, b4), "-24.81")

    A5, b5, c5 = lm.A, lm.B[:, 0], np.array([1.0, 0, 0, 0, 0])
    z5 = _siso_zeros(A5, b5, c5)
    assert len(z5) == 4
    assert_printed(z5[0].real, "-0.6066")
    assert_printed(abs(z5[0].imag), "0.8814")
    np.testing.assert_allclose(np.sort(z5[2:].real), [0.01506, 0.04528], rtol=1e-3)
    p5 = poles(A5)
    assert_printed(p5[0].real, "-0.5905")
    assert_printed(abs(p5[0].imag), "0.8813")
    phugoid = p5[np.abs(p5.imag - 0.1588) < 0.01][0]
    assert_printed(phugoid.imag, "0.1588")
    assert phugoid.real == pytest.approx(-6.788e-5, rel=0.2)
    altitude = p5[np.abs(p5.imag) < 1e-12]
    assert len(altitude) == 1 and altitude[0].real == pytest.approx(-3.305e-5, rel=0.2)
    assert -c5 @ np.linalg.solve(A5, b5) > 0  # Example 3.8-5: the altitude state flips the dc-gain sign


# --- seed 002 Example 4.4.1 (TV-23, notes M11) --------------------------------------------------------


def f_441(x, u):
    return np.array([-x[0] * x[1] + np.log(u[0]), x[0] * u[0] - u[0] ** x[0] / x[1]])


def test_tv23_example_4_4_1_affine_linearisation():
    """TV-23: at x* = [0, 1], u* = 4, A = [[-1, 0], [2.6137, 1]] and, on u_aug = [u, 1] (eq. 4.24/4.25),
    B = [[0.25, 0.3863], [0, -2]]. (x*, u*) is not an equilibrium: f(x*, u*) = [ln 4, -1], which is why the
    seed keeps the affine column. Printed precision, and the analytic Jacobian to 1e-6 (the tolerance)."""
    lm = linearize(f_441, [0.0, 1.0], [4.0])
    assert_matrix_printed(lm.A, [["-1", "0"], ["2.6137", "1"]])
    assert_matrix_printed(lm.augmented_B(), [["0.25", "0.3863"], ["0", "-2"]])
    ln4 = math.log(4.0)
    np.testing.assert_allclose(lm.A, [[-1.0, 0.0], [4.0 - ln4, 1.0]], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(lm.B, [[0.25], [0.0]], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(lm.offset, [ln4 - 1.0, -2.0], rtol=1e-6)
    np.testing.assert_allclose(lm.info.f0, [ln4, -1.0], rtol=1e-15)
    assert lm.info.converged
    # the affine model reproduces f to first order around (x*, u*)
    dx, du = np.array([1e-4, -2e-4]), np.array([3e-4])
    approx = lm.A @ (lm.x0 + dx) + lm.augmented_B() @ np.r_[lm.u0 + du, 1.0]
    np.testing.assert_allclose(approx, f_441(lm.x0 + dx, lm.u0 + du), atol=1e-6)


# --- analytic checks ---------------------------------------------------------------------------------


def test_linear_f_gives_exact_A_B_C_D():
    """A linear f (and g) is differentiated exactly: the central difference has no truncation error."""
    rng = np.random.default_rng(3)
    A, B = rng.normal(size=(5, 5)), rng.normal(size=(5, 2))
    C, D = rng.normal(size=(3, 5)), rng.normal(size=(3, 2))
    x0, u0 = rng.normal(size=5), rng.normal(size=2)
    lm = linearize(lambda x, u: A @ x + B @ u, x0, u0, g=lambda x, u: C @ x + D @ u)
    for got, want in ((lm.A, A), (lm.B, B), (lm.C, C), (lm.D, D)):
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)
    assert all(c.scheme == "central" and c.converged and c.halvings == 1 for c in lm.info.columns)
    np.testing.assert_allclose(lm.offset, 0.0, atol=1e-12)  # an affine f through the origin
    assert not lm.A.flags.writeable


def test_default_outputs_are_the_selected_states():
    lm = linearize(lambda x, u: np.array([x[1], -x[0] + u[0], 0.0]), [0.0, 0.0, 5.0], [0.0], states=[1, 0])
    np.testing.assert_allclose(lm.A, [[0.0, -1.0], [1.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(lm.B, [[1.0], [0.0]], atol=1e-12)
    np.testing.assert_array_equal(lm.C, np.eye(2))
    np.testing.assert_array_equal(lm.D, np.zeros((2, 1)))
    assert lm.info.states == (1, 0) and lm.info.inputs == (0,)


def f_kinks(x, u):
    """|x0| (a kink at 0) and clip(u0, -1, 1) (a clamp at 1), plus smooth terms."""
    return np.array([abs(x[0]) + 2.0 * x[1], float(np.clip(u[0], -1.0, 1.0)) + x[0] ** 2 + 3.0 * x[1]])


def test_kink_at_the_point_uses_one_sided_differences_and_says_so():
    """Notes pitfall 8: a kink or clamp at the point breaks central differences (|x| gives 0, the average of
    the two slopes). Forward and backward slopes disagree while each is self-consistent: the column is
    estimated one-sided (default forward) and reported."""
    lm = linearize(f_kinks, [0.0, 0.5], [1.0], warn=False)
    cx0, cx1, cu0 = lm.info.columns
    assert (cx0.scheme, cx0.reason, cx0.converged, cx0.kink_rows) == ("forward", "kink", True, (0,))
    assert (cu0.scheme, cu0.reason, cu0.converged, cu0.kink_rows) == ("forward", "kink", True, (1,))
    assert (cx1.scheme, cx1.reason) == ("central", "smooth")
    np.testing.assert_allclose(lm.A, [[1.0, 2.0], [0.0, 3.0]], atol=1e-9)
    np.testing.assert_allclose(lm.B, [[0.0], [0.0]], atol=1e-9)  # clamped side of the saturation
    assert lm.info.one_sided == (cx0, cu0)

    back = linearize(f_kinks, [0.0, 0.5], [1.0], kink_side="backward")
    assert [c.scheme for c in back.info.columns] == ["backward", "central", "backward"]
    np.testing.assert_allclose(back.A, [[-1.0, 2.0], [0.0, 3.0]], atol=1e-9)
    np.testing.assert_allclose(back.B, [[0.0], [1.0]], atol=1e-9)  # unsaturated side


def test_kink_near_but_not_at_the_point_is_resolved_by_halving():
    """A kink 3e-3 away from x0 is straddled by the first steps only; halving brings the stencil inside one
    piece and the central difference converges to the true slope."""
    lm = linearize(f_kinks, [0.003, 0.5], [0.2])
    c = lm.info.columns[0]
    assert (c.scheme, c.reason, c.converged) == ("central", "smooth", True) and c.halvings > 3
    np.testing.assert_allclose(lm.A[:, 0], [1.0, 0.006], rtol=1e-9)


def test_transport_throttle_clamp_at_zero_throttle(t3_trim):
    """The transport's max(throttle, 0) at throttle 0: a central difference would give half the thrust
    derivative; the lineariser detects the kink and takes the forward (powered) side."""
    u = t3_trim.u.copy()
    u[0] = 0.0
    lm = linearize(transp, t3_trim.x, u, states=[0, 1, 2, 3], inputs=[0, 1])
    col = lm.info.columns[4]
    assert (col.variable, col.index, col.scheme, col.reason, col.converged) == ("u", 0, "forward", "kink", True)
    vt, alpha = t3_trim.x[0], t3_trim.x[1]
    _, qbar = adc(vt, 0.0)
    dthrust = 6.0e4 - 38.0 * vt  # d thrust / d throttle on the powered side
    b_alpha = -dthrust * math.sin(alpha) / (MASS * vt)
    b_q = (dthrust * 2.0 + qbar * S * CBAR * 0.5 * CBAR * CMADOT * b_alpha / vt) / IYY  # zE = 2, alpha-dot damping
    np.testing.assert_allclose(lm.B[:, 0], [dthrust * math.cos(alpha) / MASS, b_alpha, 0.0, b_q], rtol=1e-9, atol=1e-15)
    central = linearize(transp, t3_trim.x, u, states=[0], inputs=[0], kink_tol=1e9)  # kink test disabled
    np.testing.assert_allclose(central.B[0, 0], 0.5 * lm.B[0, 0], rtol=1e-9)  # the average of the two sides


def f_half_line(x, u):
    """Defined only for x0 >= 0 (NaN below), like a table that does not extend below the pad."""
    return np.array([2.0 * x[0] + x[0] ** 2 + u[0] if x[0] >= 0 else math.nan])


def test_bound_forces_one_sided_differences():
    """A user bound at the point: the forward 3-point difference, reason 'bound'; without the bound the
    NaN below the pad is an error that names the perturbed variable and suggests bounds=."""
    lm = linearize(f_half_line, [0.0], [1.0], bounds=([0.0, -np.inf], [np.inf, np.inf]))
    c = lm.info.columns[0]
    assert (c.scheme, c.reason, c.converged) == ("forward", "bound", True)
    np.testing.assert_allclose(lm.A, [[2.0]], rtol=1e-9)
    np.testing.assert_allclose(lm.B, [[1.0]], rtol=1e-9)
    upper = linearize(f_half_line, [1.0], [1.0], bounds=([0.0, -np.inf], [1.05, np.inf]))
    assert upper.info.columns[0].scheme == "backward" and upper.info.columns[0].reason == "bound"
    np.testing.assert_allclose(upper.A, [[4.0]], rtol=1e-9)
    with pytest.raises(ValueError, match=r"perturbed point x\[0\] = -0\.1.*non-finite.*bounds="):
        linearize(f_half_line, [0.0], [1.0])


def stiff(k: float):
    """exp(k x1) and sin(1.5 k x1): curvature scale 1/k, far below the first step (0.1) for large k."""

    def f(x, u):
        return np.array(
            [
                -1.0e3 * x[0] + np.exp(k * x[1]) * u[0],
                x[0] * x[1] - 50.0 * np.sin(1.5 * k * x[1]) + u[0] ** 3 / (1.0 + x[0] ** 2),
            ]
        )

    def jac(x, u):
        a, b, v = x[0], x[1], u[0]
        A = np.array(
            [
                [-1.0e3, k * np.exp(k * b) * v],
                [b - 2.0 * a * v**3 / (1.0 + a**2) ** 2, a - 75.0 * k * np.cos(1.5 * k * b)],
            ]
        )
        return A, np.array([[np.exp(k * b)], [3.0 * v**2 / (1.0 + a**2)]])

    return f, jac


def test_step_halving_converges_on_a_stiff_nonlinear_f():
    """notes §1.7: the first step (0.1) is far too large for exp(40 x) and sin(60 x); halving until successive
    (4-point, 3.7-4) estimates agree to 1e-6 gives the analytic Jacobian to 1e-6 relative, entry by entry."""
    f, jac = stiff(40.0)
    x0, u0 = np.array([0.3, 0.05]), np.array([1.5])
    A_true, B_true = jac(x0, u0)
    lm = linearize(f, x0, u0)
    assert lm.info.converged and lm.info.columns[1].halvings >= 5
    np.testing.assert_allclose(lm.A, A_true, rtol=1e-6)
    np.testing.assert_allclose(lm.B, B_true, rtol=1e-6)


def test_the_books_plain_estimate_needs_more_than_2_to_the_9():
    """The book's LINZE compares plain central differences (richardson=False): on exp(20 x), sin(30 x) its
    limit of 9 halvings from 0.1 is not enough; the column is reported and warned about. Allowing more
    halvings, or a smaller abs_step, converges to 1e-6."""
    f, jac = stiff(20.0)
    x0, u0 = np.array([0.3, 0.05]), np.array([1.5])
    A_true, B_true = jac(x0, u0)
    with pytest.warns(RuntimeWarning, match=r"column x\[1\] did not converge"):
        short = linearize(f, x0, u0, richardson=False)
    assert [c.converged for c in short.info.columns] == [True, False, True]
    for kw in ({"max_halvings": 16}, {"abs_step": 1e-3}):
        lm = linearize(f, x0, u0, richardson=False, **kw)
        assert lm.info.converged
        np.testing.assert_allclose(lm.A, A_true, rtol=1e-6)
        np.testing.assert_allclose(lm.B, B_true, rtol=1e-6)


def test_non_convergence_is_reported_and_warned():
    """A jump (not a kink) has no derivative: nothing converges; the column says so and a warning is given
    (the book's LINZE prints "not converged")."""
    with pytest.warns(RuntimeWarning, match=r"column x\[0\] did not converge"):
        lm = linearize(lambda x, u: np.array([np.sign(x[0])]), [0.0], np.zeros(0))
    assert not lm.info.converged and not lm.info.columns[0].converged
    assert lm.B.shape == (1, 0)


def test_output_function_gives_C_and_D():
    def g(x, u):
        return np.array([x[0] * u[0], np.sin(x[1]), u[0] ** 2])

    lm = linearize(lambda x, u: -x, [2.0, 0.3], [3.0], g=g)
    np.testing.assert_allclose(lm.C, [[3.0, 0.0], [0.0, math.cos(0.3)], [0.0, 0.0]], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(lm.D, [[2.0], [0.0], [6.0]], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(lm.info.y0, g(np.array([2.0, 0.3]), np.array([3.0])))


# --- trim: targets, fallback, failure ----------------------------------------------------------------


def test_trim_to_nonzero_targets():
    """Targets may be values, not only zero: xdot[1] = 0.5 with xdot[0] = 0."""

    def f(x, u):
        return np.array([u[0] - x[0] ** 2, x[0] - 2.0])

    r = trim(f, [1.0, 7.0], [0.0], free_x=[0], free_u=[0], targets={0: 0.0, 1: 0.5})
    assert r.success and r.method == "least_squares" and r.targets == (0, 1)
    np.testing.assert_allclose(r.x, [2.5, 7.0], rtol=1e-10)
    np.testing.assert_allclose(r.u, [6.25], rtol=1e-10)
    np.testing.assert_allclose(r.residual, 0.0, atol=1e-10)


def test_trim_falls_back_to_nelder_mead(t3_trim):
    """notes §1.6: least squares that runs out of evaluations hands over to the simplex, which finishes the
    T3 trim (cost <= 1e-10, the book's threshold) from the least-squares point."""
    r = trim_transport(250.0, 0.0, 0.0, max_nfev=2)
    assert r.method == "nelder-mead" and r.success and r.cost <= 1e-10
    assert "least_squares: status 0" in r.message
    np.testing.assert_allclose(r.u[:2], t3_trim.u[:2], rtol=1e-5)
    np.testing.assert_allclose(r.x[1], t3_trim.x[1], rtol=1e-5)


def test_trim_that_cannot_succeed_says_so():
    r = trim(lambda x, u: np.array([x[0] ** 2 + 1.0]), [0.5], np.zeros(0), free_x=[0], free_u=[])
    assert not r.success and r.cost == pytest.approx(1.0, abs=1e-8)
    np.testing.assert_allclose(r.x, [0.0], atol=1e-4)


def test_trim_respects_bounds():
    r = trim(lambda x, u: np.array([x[0] ** 2 - 4.0]), [1.0], np.zeros(0), free_x=[0], free_u=[], bounds=([0], [10]))
    np.testing.assert_allclose(r.x, [2.0], rtol=1e-10)
    r = trim(
        lambda x, u: np.array([x[0] ** 2 - 4.0]),
        [-1.0],
        np.zeros(0),
        free_x=[0],
        free_u=[],
        bounds=([-10], [0]),
        method="nelder-mead",
    )
    assert r.success and r.method == "nelder-mead"
    np.testing.assert_allclose(r.x, [-2.0], rtol=1e-5)


# --- discretisation and poles -------------------------------------------------------------------------


@pytest.mark.parametrize("system", ["random", "t5_transport"])
@pytest.mark.parametrize("dt", [0.001, 0.02, 0.5])
def test_discretize_zoh_matches_scipy(dt, system, t5_model):
    """Eq. (3.2-10/11) by the block exponential, against scipy.signal.cont2discrete(method='zoh'), on a
    random system and on the T5 transport Jacobian (which has a near-zero altitude pole)."""
    if system == "random":
        rng = np.random.default_rng(7)
        A, B = rng.normal(size=(4, 4)), rng.normal(size=(4, 2))
    else:
        A, B = t5_model.A, t5_model.B
    Ad, Bd = discretize_zoh(A, B, dt)
    ref = scipy.signal.cont2discrete((A, B, np.eye(A.shape[0]), np.zeros_like(B)), dt, method="zoh")
    np.testing.assert_allclose(Ad, ref[0], rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(Bd, ref[1], rtol=1e-10, atol=1e-13)


def test_discretize_zoh_singular_A_double_integrator():
    Ad, Bd = discretize_zoh([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], 0.1)
    np.testing.assert_allclose(Ad, [[1.0, 0.1], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(Bd, [[0.005], [0.1]], atol=1e-15)


def test_poles_sorted():
    """Notes T15: Problem 3.2-7's A has eigenvalues -1 and -1 +- j1."""
    p = poles([[0, 1, 0], [0, 0, 1], [-2, -4, -3]])
    np.testing.assert_allclose(p, [-1 - 1j, -1 + 0j, -1 + 1j], atol=1e-9)


# --- bad input ----------------------------------------------------------------------------------------


def f2(x, u):
    return np.array([x[1], -x[0] + u[0]])


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: linearize(f2, [0.0, math.nan], [0.0]), r"x0\[1\] = nan .*allowed: finite"),
        (lambda: linearize(f2, [[0.0, 1.0]], [0.0]), r"x0 has shape \(1, 2\).*1-D"),
        (lambda: linearize(f2, [0.0, 1.0], [[0.0]]), r"u0 has shape \(1, 1\)"),
        (lambda: linearize(f2, [0.0, 1.0, 2.0], [0.0]), r"returned shape \(2,\).*shape \(3,\), one entry per state"),
        (lambda: linearize(lambda x, u: np.array([math.inf, 0.0]), [0.0, 1.0], [0.0]), r"operating point.*non-fin"),
        (lambda: linearize(f2, [0.0, 1.0], [0.0], states=[0, 2]), r"states = \[0, 2\].*entry 2.*ints 0\.\.1"),
        (lambda: linearize(f2, [0.0, 1.0], [0.0], inputs=[0, 0]), r"inputs = \[0, 0\]: repeated"),
        (lambda: linearize(f2, [0.0, 1.0], [0.0], tol=0.0), r"tol = 0\.0: allowed: a finite number > 0"),
        (lambda: linearize(f2, [0.0, 1.0], [0.0], max_halvings=0), r"max_halvings = 0"),
        (lambda: linearize(f2, [0.0, 1.0], [0.0], abs_step=[0.1, 0.1]), r"abs_step has shape \(2,\).*\(3,\)"),
        (lambda: linearize(f2, [0.0, 1.0], [0.0], bounds=([0, 0], [1, 1])), r"bounds\[0\] \(lower\) has shape \(2,\)"),
        (lambda: linearize(f2, [0.0, 2.0], [0.0], bounds=([0, 0, 0], [1, 1, 1])), r"x0\[1\] = 2\.0 lies outside"),
        (lambda: linearize(f2, [0.0, 1.0], [0.0], kink_side="left"), r"kink_side = 'left'"),
        (lambda: discretize_zoh(np.eye(2), np.ones((3, 1)), 0.1), r"B has shape \(3, 1\), A has shape \(2, 2\)"),
        (lambda: discretize_zoh(np.ones((2, 3)), np.ones((2, 1)), 0.1), r"A has shape \(2, 3\).*square"),
        (lambda: discretize_zoh(np.eye(2), np.ones((2, 1)), -0.1), r"dt = -0\.1: allowed: a finite number > 0"),
        (lambda: poles([[1.0, math.nan], [0.0, 1.0]]), r"A has non-finite"),
        (lambda: trim(f2, [0.0, 1.0], [0.0], free_x=[3], free_u=[]), r"free_x = \[3\]"),
        (lambda: trim(f2, [0.0, 1.0], [0.0], free_x=[], free_u=[]), r"nothing to trim"),
        (lambda: trim(f2, [0.0, 1.0], [0.0], free_x=[0], free_u=[0], targets=[5]), r"targets = \[5\]"),
        (lambda: trim(f2, [0.0, 1.0], [0.0], free_x=[0], free_u=[0], weights=[1.0]), r"weights = \[1\.0\].*2 pos"),
        (lambda: trim(lambda x, u: x * math.nan, [0.0, 1.0], [0.0], free_x=[0], free_u=[]), r"the guess.*non-finite"),
        (lambda: trim(f2, [0.0, 1.0], [0.0], free_x=[0], free_u=[], bounds=([1], [2])), r"outside bounds"),
    ],
)
def test_bad_input_raises_value_error_naming_it(call, message):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=message):
            call()
