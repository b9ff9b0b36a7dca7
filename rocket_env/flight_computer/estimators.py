"""Pitch-attitude estimators of a flight computer (seed 002 ch. 9-11).

What a real flight computer has is a gyro (rate + bias + noise) and an accelerometer (specific
force, :mod:`rocket_env.flight_computer.sensors`); it does not know theta. Three estimators, one compiled contract:

``EST_GYRO`` -- gyro integration: theta += (gyro - b) dt (trapezoid over the last two samples).
    b = 0, or the gyro reading at rest on the pad when ``calibrate_bias``. The error grows as the
    residual bias times t (notes 4.3: "gyro integration drifts").

``EST_COMPLEMENTARY`` -- the first-order complementary filter (notes E1/E4; the pitch-plane case of
    the Kok-Schoen/Madgwick idea, E6): theta = a (theta + (gyro - b) dt) + (1 - a) tilt_acc with
    a = tau / (tau + dt): the backward-Euler low-pass of seed 002 9.1 (notes E1) on the
    accelerometer tilt and its high-pass complement on the integrated gyro. With a zero gyro it *is* the
    backward-Euler LPF of TV-37; a step in the tilt is followed as 1 - a^k (time constant tau).

``EST_KALMAN`` -- a Kalman filter (notes E2, standard predict -> update, errata 13) on the state
    (theta, b), b the gyro bias: the gyro is the *input* of the prediction
    theta_k = theta_{k-1} + (gyro - b) dt, b_k = b_{k-1}, and the accelerometer tilt the
    measurement y = theta + v. Process noise: Q = diag((sigma_gyro dt)^2, sigma_walk^2 dt),
    sigma_gyro the gyro's white noise per sample, sigma_walk the bias random walk; R = sigma_tilt^2.

    Why Q (pitch rate) is an input, not a state (the issue's "(theta, Q, gyro bias)"): a rate state
    needs a model of dQ/dt, i.e. of the torques (TVC, aerodynamics, misalignment), which a generic
    filter does not have; as a random walk it would only low-pass the gyro, adding lag in the
    boost where the rate changes fastest. The gyro measures Q directly, faster and with less noise
    than any such model, so it drives the prediction (the usual strapdown choice), and the
    bias-corrected rate gyro - b_hat (:func:`estimator_rate`) is the rate estimate: Q, bias and
    theta are all estimated, Q without a state of its own.

The gravity-estimation caveat (notes E5 and 4.4): the accelerometer measures specific force, which
is gravity only when the rocket is not accelerating. On the pad it reads +1 g along the local
vertical and tilt = atan2(accel_z, accel_x) is the attitude; under thrust it reads mostly thrust
along the body axis (several g), in coast mostly drag (well under 1 g), and a naive g = a/|a| tilt
would be wrong by the whole attitude. Handled honestly here, in three layers:

1. magnitude band: the tilt is used only while | |f| - 1 | < ``accel_band_g`` (0.1 g);
2. hold: and only once |f| has stayed in the band for ``accel_hold_s`` (0.1 s), so the tick or two
   at which a thrust tail-off sweeps through 1 g are not trusted;
3. innovation gate (Kalman only): a reading more than ``innovation_gate_sd`` (3) predicted SDs
   (sqrt(P_theta + R)) from the prediction is rejected, the chi-square gate of a standard KF.
   It is needed at liftoff: thrust is then about the weight, so |f| stays at 1 g (1 and 2 pass)
   while its direction swings from gravity to the thrust line; the filter's pad gain (much larger
   than the complementary filter's dt / tau) would pull theta toward the thrust angle and corrupt
   the bias through P_theta,b. The complementary filter's small fixed gain keeps that error to
   hundredths of a degree without a gate.

Otherwise the complementary filter and the Kalman filter (update skipped: measurement noise
infinite, the covariance keeps growing) fall back to gyro integration with the current bias
estimate. In a rocket flight the attitude is levelled and the bias calibrated (and, for the Kalman
filter, learnt) on the pad; the burn and the coast are flown on the bias-corrected gyro. Known
limit: a *sustained* 1 g specific force that is not gravity (thrust = weight + drag, a hover)
that agrees with the prediction would pass all three layers.

The compiled contract (numba, scalars and 1-D float64 arrays only), for the env kernel:

- ``estimator_init(kind, x, p, theta0_rad, gyro_rad_s, ax_g, az_g)`` fills the state row ``x``
  (float64[N_EST_STATE]) from the first sample; ``p`` is the parameter row (float64[N_EST_PARAM]).
  theta from the accelerometer tilt when ``init_from_accel`` and the reading is within the band
  (assumed at rest: the hold time counts as already served), else ``theta0_rad`` (the prior, e.g.
  the nominal launch angle); the bias from this gyro reading when ``calibrate_bias`` (the rocket
  must be at rest; pass a pad-averaged reading for a better calibration), else 0.
- ``estimator_step(kind, x, p, gyro_rad_s, ax_g, az_g, dt_s) -> theta_hat`` advances one period
  with the new sample (dt_s > 0: the time since the previous sample).
- ``estimator_rate(kind, x, gyro_rad_s) -> rate`` is gyro - b_hat (the raw gyro when no bias is
  estimated or calibrated).

``EST_NONE`` (the true attitude) has no estimator: init fills NaN, step returns NaN and rate the raw
gyro, so a caller that forgets to use the truth for this kind fails loudly.

Angles are unwrapped (theta may pass +-pi); the accelerometer innovation is wrapped to (-pi, pi]
(:func:`wrap_angle`, TV-36).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rocket_env.flight_computer.sensors import Sensors, SensorSpec, specific_force_from_acceleration
from rocket_env.physics.constants import G0
from rocket_env.sim import SensedState, TrueState
from rocket_env.validate import nonnegative, positive

# --- kinds ---------------------------------------------------------------------------------------
EST_NONE, EST_GYRO, EST_COMPLEMENTARY, EST_KALMAN = 0, 1, 2, 3
ESTIMATOR_NAMES = {"true": EST_NONE, "gyro": EST_GYRO, "complementary": EST_COMPLEMENTARY, "kalman": EST_KALMAN}

# --- state row x (float64[N_EST_STATE]) ------------------------------------------------------------
EST_STATE_NAMES = ("theta_rad", "bias_rad_s", "p_theta_theta", "p_theta_bias", "p_bias_bias", "accel_in_band_s",
                   "gyro_prev_rad_s", "accel_used")
(XE_TH, XE_BIAS, XE_P00, XE_P01, XE_P11, XE_INBAND, XE_GPREV, XE_USED) = range(len(EST_STATE_NAMES))
N_EST_STATE = len(EST_STATE_NAMES)  # 8

# --- parameter row p (float64[N_EST_PARAM]) --------------------------------------------------------
EST_PARAM_NAMES = ("accel_band_g", "accel_hold_s", "tau_s", "gyro_noise_sd_rad_s", "bias_walk_rad_s2",
                   "accel_tilt_sd_rad", "theta0_sd_rad", "bias0_sd_rad_s", "init_from_accel", "calibrate_bias",
                   "innovation_gate_sd", "spare_11")
(PE_BAND, PE_HOLD, PE_TAU, PE_GYRO_SD, PE_WALK, PE_TILT_SD, PE_TH0_SD, PE_B0_SD, PE_INIT_ACC, PE_CAL_BIAS,
 PE_GATE, _PE_SPARE11) = range(len(EST_PARAM_NAMES))
N_EST_PARAM = len(EST_PARAM_NAMES)  # 12 (one spare slot, zero, for later additions)

DEFAULT_ACCEL_BAND_G = 0.1
DEFAULT_ACCEL_HOLD_S = 0.1


# --- compiled core -------------------------------------------------------------------------------
@njit(cache=True)
def wrap_angle(a: float) -> float:
    """a wrapped to (-pi, pi] (seed 002 14.22; TV-36: wrap(-179 deg - 179 deg) = +2 deg)."""
    two_pi = 2.0 * math.pi
    return a - two_pi * math.ceil((a - math.pi) / two_pi)


@njit(cache=True)
def accel_in_band(p: np.ndarray, ax_g: float, az_g: float) -> bool:
    """True when the specific-force magnitude is within the band around 1 g (gravity-dominated)."""
    return abs(math.hypot(ax_g, az_g) - 1.0) < p[PE_BAND]


@njit(cache=True)
def accel_tilt(ax_g: float, az_g: float) -> float:
    """Tilt (rad) of a gravity-only reading: f = (cos theta, sin theta) g on body (x, z)."""
    return math.atan2(az_g, ax_g)


@njit(cache=True)
def estimator_init(kind: int, x: np.ndarray, p: np.ndarray, theta0_rad: float, gyro_rad_s: float, ax_g: float,
                   az_g: float) -> None:
    """Fill the state row ``x`` at the first sample (see the module docstring)."""
    for j in range(x.shape[0]):
        x[j] = 0.0
    if kind == EST_NONE:
        x[XE_TH] = np.nan
        return
    if kind != EST_GYRO and kind != EST_COMPLEMENTARY and kind != EST_KALMAN:
        raise ValueError("estimator_init: unknown estimator kind (allowed 0..3)")
    in_band = accel_in_band(p, ax_g, az_g)
    from_accel = p[PE_INIT_ACC] > 0.0 and in_band
    x[XE_TH] = accel_tilt(ax_g, az_g) if from_accel else theta0_rad
    x[XE_BIAS] = gyro_rad_s if p[PE_CAL_BIAS] > 0.0 else 0.0
    x[XE_GPREV] = gyro_rad_s
    x[XE_INBAND] = p[PE_HOLD] if in_band else 0.0
    x[XE_USED] = 1.0 if from_accel else 0.0
    if kind == EST_KALMAN:
        sd0 = p[PE_TILT_SD] if from_accel else p[PE_TH0_SD]
        x[XE_P00] = sd0 * sd0
        x[XE_P01] = 0.0
        x[XE_P11] = p[PE_B0_SD] * p[PE_B0_SD]


@njit(cache=True)
def estimator_step(kind: int, x: np.ndarray, p: np.ndarray, gyro_rad_s: float, ax_g: float, az_g: float,
                   dt_s: float) -> float:
    """Advance the state row ``x`` by one period with the new sample; returns theta_hat (rad)."""
    if kind == EST_NONE:
        x[XE_GPREV] = gyro_rad_s
        return np.nan
    if not dt_s > 0.0:
        raise ValueError("estimator_step: dt_s must be > 0")
    # gate: the accelerometer tilt is trusted only after hold_s within the band around 1 g
    if accel_in_band(p, ax_g, az_g):
        x[XE_INBAND] += dt_s
    else:
        x[XE_INBAND] = 0.0
    trusted = x[XE_INBAND] > 0.0 and x[XE_INBAND] >= p[PE_HOLD] - 1e-12
    # gyro propagation (trapezoid over the previous and the new sample, bias removed)
    rate = 0.5 * (x[XE_GPREV] + gyro_rad_s) - x[XE_BIAS]
    x[XE_GPREV] = gyro_rad_s
    theta_p = x[XE_TH] + rate * dt_s
    x[XE_USED] = 0.0
    if kind == EST_GYRO:
        x[XE_TH] = theta_p
    elif kind == EST_COMPLEMENTARY:
        if trusted:
            k = dt_s / (p[PE_TAU] + dt_s)  # 1 - a, a = tau / (tau + dt) (backward Euler, notes E1)
            theta_p += k * wrap_angle(accel_tilt(ax_g, az_g) - theta_p)
            x[XE_USED] = 1.0
        x[XE_TH] = theta_p
    elif kind == EST_KALMAN:
        # predict: F = [[1, -dt], [0, 1]], Q = diag((sd_g dt)^2, walk^2 dt)
        p00, p01, p11 = x[XE_P00], x[XE_P01], x[XE_P11]
        qg = p[PE_GYRO_SD] * dt_s
        p00 = p00 - 2.0 * dt_s * p01 + dt_s * dt_s * p11 + qg * qg
        p01 = p01 - dt_s * p11
        p11 = p11 + p[PE_WALK] * p[PE_WALK] * dt_s
        b = x[XE_BIAS]
        s = p00 + p[PE_TILT_SD] * p[PE_TILT_SD]
        innov = wrap_angle(accel_tilt(ax_g, az_g) - theta_p)
        if trusted and p[PE_GATE] > 0.0 and innov * innov > p[PE_GATE] * p[PE_GATE] * s:
            trusted = False  # innovation gate: not a gravity reading (e.g. thrust ~ weight at liftoff)
        if trusted:  # update with y = tilt, C = [1, 0]
            k0 = p00 / s
            k1 = p01 / s
            theta_p += k0 * innov
            b += k1 * innov
            p11 = p11 - k1 * p01
            p00 = (1.0 - k0) * p00
            p01 = (1.0 - k0) * p01
            x[XE_USED] = 1.0
        x[XE_TH] = theta_p
        x[XE_BIAS] = b
        x[XE_P00], x[XE_P01], x[XE_P11] = p00, p01, p11
    else:
        raise ValueError("estimator_step: unknown estimator kind (allowed 0..3)")
    return x[XE_TH]


@njit(cache=True)
def estimator_rate(kind: int, x: np.ndarray, gyro_rad_s: float) -> float:
    """The bias-corrected pitch rate gyro - b_hat (rad/s)."""
    if kind == EST_NONE:
        return gyro_rad_s
    return gyro_rad_s - x[XE_BIAS]


@njit(cache=True)
def estimator_init_batch(kind, xs, ps, theta0, gyro, ax, az, theta_out, rate_out):
    """:func:`estimator_init` on every row (xs (N, N_EST_STATE), ps (N, N_EST_PARAM), inputs (N,))."""
    for i in range(xs.shape[0]):
        estimator_init(kind, xs[i], ps[i], theta0[i], gyro[i], ax[i], az[i])
        theta_out[i] = xs[i, XE_TH]
        rate_out[i] = estimator_rate(kind, xs[i], gyro[i])


@njit(cache=True)
def estimator_step_batch(kind, xs, ps, gyro, ax, az, dt_s, theta_out, rate_out):
    """:func:`estimator_step` on every row; theta_hat and the corrected rate into the outputs."""
    for i in range(xs.shape[0]):
        theta_out[i] = estimator_step(kind, xs[i], ps[i], gyro[i], ax[i], az[i], dt_s)
        rate_out[i] = estimator_rate(kind, xs[i], gyro[i])


# --- parameter rows --------------------------------------------------------------------------------
def _row(accel_band_g: float, accel_hold_s: float, init_from_accel: bool, calibrate_bias: bool, fn: str) -> np.ndarray:
    p = np.zeros(N_EST_PARAM)
    p[PE_BAND] = positive(f"{fn}: accel_band_g", accel_band_g, allowed="a number > 0 (g)")
    p[PE_HOLD] = nonnegative(f"{fn}: accel_hold_s", accel_hold_s, allowed="a number >= 0 (s)")
    p[PE_INIT_ACC] = 1.0 if init_from_accel else 0.0
    p[PE_CAL_BIAS] = 1.0 if calibrate_bias else 0.0
    return p


def gyro_params(init_from_accel: bool = True, calibrate_bias: bool = False,
                accel_band_g: float = DEFAULT_ACCEL_BAND_G) -> np.ndarray:
    """Parameter row of :data:`EST_GYRO`: level from the accelerometer at init (when it reads
    1 g +- ``accel_band_g``), and optionally take the bias from the gyro at rest; then integrate."""
    return _row(accel_band_g, 0.0, init_from_accel, calibrate_bias, "gyro_params")


def complementary_params(tau_s: float, accel_band_g: float = DEFAULT_ACCEL_BAND_G,
                         accel_hold_s: float = DEFAULT_ACCEL_HOLD_S, init_from_accel: bool = True,
                         calibrate_bias: bool = True) -> np.ndarray:
    """Parameter row of :data:`EST_COMPLEMENTARY` with time constant ``tau_s`` (s) and the
    accelerometer gate (band around 1 g, hold time)."""
    p = _row(accel_band_g, accel_hold_s, init_from_accel, calibrate_bias, "complementary_params")
    p[PE_TAU] = positive("complementary_params: tau_s", tau_s, allowed="a number > 0 (s)")
    return p


def kalman_params(gyro_noise_sd_rad_s: float, bias_walk_rad_s2: float, accel_tilt_sd_rad: float,
                  accel_band_g: float = DEFAULT_ACCEL_BAND_G, accel_hold_s: float = DEFAULT_ACCEL_HOLD_S,
                  theta0_sd_rad: float = 0.1, bias0_sd_rad_s: float | None = None, init_from_accel: bool = True,
                  calibrate_bias: bool = True, innovation_gate_sd: float = 3.0) -> np.ndarray:
    """Parameter row of :data:`EST_KALMAN`.

    ``gyro_noise_sd_rad_s``: the gyro's white noise per sample (rad/s, one sample per step);
    ``bias_walk_rad_s2``: the bias random walk (rad/s per sqrt(s)); ``accel_tilt_sd_rad``: the SD
    of the accelerometer tilt at rest (about the accelerometer noise in g, as radians);
    ``theta0_sd_rad``: the SD of the prior ``theta0_rad`` (used when not levelled from the
    accelerometer); ``bias0_sd_rad_s``: the SD of the initial bias -- by default the gyro noise
    when ``calibrate_bias`` (one reading at rest), else 2 deg/s (a MEMS turn-on offset);
    ``innovation_gate_sd``: a reading whose innovation exceeds this many of its predicted SDs
    (sqrt(P_theta + R)) is rejected as not gravity (0: no gate)."""
    fn = "kalman_params"
    p = _row(accel_band_g, accel_hold_s, init_from_accel, calibrate_bias, fn)
    p[PE_GYRO_SD] = nonnegative(f"{fn}: gyro_noise_sd_rad_s", gyro_noise_sd_rad_s, allowed="a number >= 0 (rad/s)")
    p[PE_WALK] = nonnegative(f"{fn}: bias_walk_rad_s2", bias_walk_rad_s2, allowed="a number >= 0 (rad/s/sqrt(s))")
    p[PE_TILT_SD] = positive(f"{fn}: accel_tilt_sd_rad", accel_tilt_sd_rad, allowed="a number > 0 (rad)")
    p[PE_TH0_SD] = positive(f"{fn}: theta0_sd_rad", theta0_sd_rad, allowed="a number > 0 (rad)")
    if bias0_sd_rad_s is None:
        bias0_sd_rad_s = max(p[PE_GYRO_SD], 1e-6) if calibrate_bias else math.radians(2.0)
    p[PE_B0_SD] = positive(f"{fn}: bias0_sd_rad_s", bias0_sd_rad_s, allowed="a number > 0 (rad/s)")
    p[PE_GATE] = nonnegative(f"{fn}: innovation_gate_sd", innovation_gate_sd, allowed="a number >= 0 (0: no gate)")
    return p


def kalman_params_from_spec(spec: SensorSpec, bias_walk_rad_s2: float | None = None, **kw) -> np.ndarray:
    """:func:`kalman_params` tuned from a sensor spec: the gyro noise, the tilt SD from the
    accelerometer noise and bias (radians per g), the bias walk from the spec (at least 1e-5
    rad/s/sqrt(s), so the filter keeps listening), the initial bias SD from the spec's bias SD when
    not calibrating. Keyword arguments override."""
    walk = max(spec.gyro_bias_walk_rad_s2, 1e-5) if bias_walk_rad_s2 is None else bias_walk_rad_s2
    tilt = max(math.hypot(spec.accel_noise_sd_g, spec.accel_bias_sd_g), 1e-4)
    if not kw.get("calibrate_bias", True) and "bias0_sd_rad_s" not in kw:
        kw["bias0_sd_rad_s"] = max(spec.gyro_bias_sd_rad_s, 1e-6)
    return kalman_params(spec.gyro_noise_sd_rad_s, walk, tilt, **kw)


def estimator_code(name: str | int) -> int:
    """``"true"``, ``"gyro"``, ``"complementary"``, ``"kalman"`` (or the code itself) -> EST_* code."""
    if isinstance(name, (int, np.integer)) and not isinstance(name, bool):
        if int(name) in ESTIMATOR_NAMES.values():
            return int(name)
        raise ValueError(f"unknown estimator code {name!r}; allowed: {sorted(ESTIMATOR_NAMES.values())}")
    key = str(name).strip().lower()
    if key not in ESTIMATOR_NAMES:
        raise ValueError(f"unknown estimator {name!r}; allowed: {', '.join(ESTIMATOR_NAMES)}")
    return ESTIMATOR_NAMES[key]


def default_params(kind: str | int, spec: SensorSpec | None = None) -> np.ndarray:
    """A reasonable parameter row of each kind (tau = 1 s; Kalman tuned from ``spec``)."""
    code = estimator_code(kind)
    if code in (EST_NONE, EST_GYRO):
        return gyro_params()
    if code == EST_COMPLEMENTARY:
        return complementary_params(1.0)
    from rocket_env.flight_computer.sensors import MPU6050_BMP280

    return kalman_params_from_spec(spec or MPU6050_BMP280)


# --- observer design helper (seed 002 9.3, E3) --------------------------------------------------
def observer_gain(A, C, poles) -> np.ndarray:
    """Luenberger gain L (n,) placing eig(A - L C) at ``poles`` for a single output, by the book's
    formula L = O^-1 (Atoep^T)^-1 (beta - a)^T (E3, the dual of C2): O the observability matrix,
    a and beta the open-loop and desired characteristic coefficients, Atoep the upper-triangular
    Toeplitz matrix of a. Works for continuous (A, C) and discrete (A_d, C) pairs alike (TV-26/27)."""
    A = np.atleast_2d(np.asarray(A, dtype=np.float64))
    C = np.asarray(C, dtype=np.float64).reshape(1, -1)
    n = A.shape[0]
    if A.shape != (n, n) or C.shape[1] != n or len(np.atleast_1d(poles)) != n:
        raise ValueError(f"observer_gain: A {A.shape}, C {C.shape}, {len(np.atleast_1d(poles))} poles; "
                         "allowed: A (n, n), C (1, n), n poles")
    obs = np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(n)])
    if np.linalg.matrix_rank(obs) < n:
        raise ValueError("observer_gain: (A, C) is not observable")
    a = np.real(np.poly(A))[1:]  # [a_{n-1}, ..., a_0]
    beta = np.real(np.poly(np.atleast_1d(poles)))[1:]
    toep = np.eye(n)
    for i in range(n):
        for j in range(i + 1, n):
            toep[i, j] = a[j - i - 1]
    return np.linalg.solve(obs, np.linalg.solve(toep.T, beta - a))


# --- batched Python wrapper ------------------------------------------------------------------------
class AttitudeEstimator:
    """N rows of one estimator kind. ``params``: one row (N_EST_PARAM,) for all rockets or
    (N, N_EST_PARAM). ``update(t_s, gyro, ax, az)`` initialises on its first call (with prior
    ``theta0_rad``) and steps afterwards; returns theta_hat (N,); ``rate`` holds gyro - b_hat."""

    def __init__(self, kind: str | int, params: np.ndarray | None = None, theta0_rad: float | np.ndarray = 0.0):
        self.kind = estimator_code(kind)
        self.params = default_params(self.kind) if params is None else np.asarray(params, dtype=np.float64)
        if self.params.shape[-1] != N_EST_PARAM or self.params.ndim > 2 or not np.all(np.isfinite(self.params)):
            raise ValueError(f"AttitudeEstimator: params shape {self.params.shape}; allowed: ({N_EST_PARAM},) or "
                             f"(N, {N_EST_PARAM}) finite rows built by gyro_params / complementary_params / "
                             "kalman_params")
        if self.kind == EST_COMPLEMENTARY and not np.all(self.params[..., PE_TAU] > 0.0):
            raise ValueError("AttitudeEstimator: a complementary filter needs tau_s > 0 (complementary_params)")
        if self.kind == EST_KALMAN and not np.all(self.params[..., PE_TILT_SD] > 0.0):
            raise ValueError("AttitudeEstimator: a Kalman filter needs accel_tilt_sd_rad > 0 (kalman_params)")
        self.theta0_rad = theta0_rad
        self.reset(1)

    def reset(self, n: int) -> None:
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"AttitudeEstimator.reset: n = {n!r}; allowed: an integer >= 1")
        self.n = int(n)
        if self.params.ndim == 2 and self.params.shape[0] != self.n:
            raise ValueError(f"AttitudeEstimator: {self.params.shape[0]} parameter rows for {self.n} rockets")
        self.x = np.zeros((self.n, N_EST_STATE))
        self._p = np.ascontiguousarray(np.broadcast_to(self.params, (self.n, N_EST_PARAM)))
        self.theta = np.full(self.n, np.nan)
        self.rate = np.full(self.n, np.nan)
        self.t_prev: float | None = None

    def _vec(self, name: str, v) -> np.ndarray:
        a = np.asarray(v, dtype=np.float64)
        if a.ndim > 1 or (a.ndim == 1 and a.shape[0] != self.n):
            raise ValueError(f"AttitudeEstimator: {name} has shape {a.shape}; expected ({self.n},) or a scalar")
        return np.ascontiguousarray(np.broadcast_to(a, (self.n,)))

    def initialize(self, t_s: float, gyro_rad_s, ax_g, az_g, theta0_rad=None) -> np.ndarray:
        th0 = self._vec("theta0_rad", self.theta0_rad if theta0_rad is None else theta0_rad)
        estimator_init_batch(self.kind, self.x, self._p, th0, self._vec("gyro", gyro_rad_s), self._vec("ax", ax_g),
                             self._vec("az", az_g), self.theta, self.rate)
        self.t_prev = float(t_s)
        return self.theta.copy()

    def update(self, t_s: float, gyro_rad_s, ax_g, az_g) -> np.ndarray:
        if self.t_prev is None:
            return self.initialize(t_s, gyro_rad_s, ax_g, az_g)
        dt = float(t_s) - self.t_prev
        if not dt > 0.0:
            raise ValueError(f"AttitudeEstimator.update: t_s = {t_s!r} is not after the previous sample "
                             f"({self.t_prev!r})")
        estimator_step_batch(self.kind, self.x, self._p, self._vec("gyro", gyro_rad_s), self._vec("ax", ax_g),
                             self._vec("az", az_g), dt, self.theta, self.rate)
        self.t_prev = float(t_s)
        return self.theta.copy()

    @property
    def bias(self) -> np.ndarray:
        return self.x[:, XE_BIAS].copy()

    @property
    def accel_used(self) -> np.ndarray:
        """Rows whose last step used the accelerometer tilt."""
        return self.x[:, XE_USED] > 0.0


class EstimatingController:
    """A :class:`rocket_env.sim.Controller` that flies ``inner`` on sensed, estimated attitude.

    Each tick: the :class:`~rocket_env.sim.TrueState` goes through ``sensors`` (bias, noise,
    sample-and-hold, saturation), ``estimator`` turns the gyro and accelerometer readings into
    theta_hat, and ``inner`` sees a :class:`~rocket_env.sim.SensedState` with ``theta_rad =
    theta_hat``, ``q_rad_s = gyro - b_hat`` and the barometer's ``altitude_m`` (no velocities).

    The accelerometer truth: :func:`rocket_env.sim.simulate` passes only (theta, Q, altitude, VX,
    VZ, actuator), not the full state :func:`~rocket_env.physics.dynamics.forces` needs (gusts,
    servo state), so the specific force is built from the backward difference of the velocity
    between ticks, a = (v_k - v_{k-1}) / dt, minus gravity, rotated into the body axes with the true
    theta (zero acceleration at the first tick, on the pad). It is the mean acceleration over the
    last period (half a period late, smoothing within-period changes), exact on the pad and in
    steady phases; the env kernel uses :func:`~rocket_env.flight_computer.sensors.true_specific_force` instead.
    Downrange position for GNSS is the trapezoidal integral of VZ.

    With an ``EST_NONE`` ("true") estimator the inner controller sees the unchanged, true
    observation (the sensors are still sampled and recorded): the baseline to compare against.

    ``record=True`` keeps a per-tick history (:meth:`history`) of truth, readings and estimates.
    """

    def __init__(self, inner, sensors: Sensors, estimator: AttitudeEstimator, rng: np.random.Generator,
                 gravity_m_s2: float = G0, record: bool = True, sensor_biases: dict | None = None):
        if not hasattr(inner, "act"):
            raise ValueError("EstimatingController: inner must be a Controller (reset(n), act(obs))")
        if not isinstance(sensors, Sensors) or not isinstance(estimator, AttitudeEstimator):
            raise ValueError("EstimatingController: pass a rocket_env.flight_computer.sensors.Sensors and an "
                             "AttitudeEstimator")
        if not isinstance(rng, np.random.Generator):
            raise ValueError("EstimatingController: rng must be a numpy Generator (np.random.default_rng(seed))")
        self.inner = inner
        self.sensors = sensors
        self.estimator = estimator
        self.rng = rng
        self.gravity_m_s2 = float(gravity_m_s2)
        self.record = record
        self.sensor_biases = dict(sensor_biases or {})
        self._rows: list[dict] = []

    def reset(self, n: int) -> None:
        self.sensors.reset(n, self.rng, **self.sensor_biases)
        self.estimator.reset(n)
        if hasattr(self.inner, "reset"):
            self.inner.reset(n)
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None  # (t_s, vx_m_s, vz_m_s) of the last tick
        self._z = np.zeros(n)
        self._rows = []

    def act(self, obs: TrueState) -> np.ndarray:
        t = float(obs.t_s)
        vx = np.asarray(obs.vx_m_s, dtype=np.float64)
        vz = np.asarray(obs.vz_m_s, dtype=np.float64)
        theta = np.asarray(obs.theta_rad, dtype=np.float64)
        if self._prev is None:
            a_x = np.zeros_like(vx)
            a_z = np.zeros_like(vz)
        else:
            t0, vx0, vz0 = self._prev
            dt = t - t0
            a_x = (vx - vx0) / dt
            a_z = (vz - vz0) / dt
            self._z = self._z + 0.5 * (vz + vz0) * dt
        self._prev = (t, vx.copy(), vz.copy())
        fx, fz = specific_force_from_acceleration(theta, a_x, a_z, self.gravity_m_s2)
        r = self.sensors.measure(t, obs.q_rad_s, fx, fz, obs.altitude_m, self._z, vx, vz)
        theta_hat = self.estimator.update(t, r["gyro_rad_s"], r["accel_x_g"], r["accel_z_g"])
        rate = self.estimator.rate.copy()
        if self.record:
            self._rows.append(dict(t_s=t, theta_true_rad=theta.copy(), q_true_rad_s=np.asarray(obs.q_rad_s).copy(),
                                   theta_hat_rad=theta_hat, rate_hat_rad_s=rate, bias_hat_rad_s=self.estimator.bias,
                                   accel_used=self.estimator.accel_used, **{k: r[k] for k in (
                                       "gyro_rad_s", "accel_x_g", "accel_z_g", "baro_alt_m")}))
        if self.estimator.kind == EST_NONE:  # "true": the inner controller sees the true state
            return self.inner.act(obs)
        sensed = SensedState(t_s=obs.t_s, theta_rad=theta_hat, q_rad_s=rate, actuator_rad=obs.actuator_rad,
                             active=obs.active, setpoint_rad=obs.setpoint_rad, altitude_m=r["baro_alt_m"])
        return self.inner.act(sensed)

    def history(self) -> dict[str, np.ndarray]:
        """Per-tick records: each key (T, N) (``t_s``: (T,))."""
        if not self._rows:
            return {}
        return {k: np.array([row[k] for row in self._rows]) for k in self._rows[0]}


__all__ = [
    "EST_COMPLEMENTARY", "EST_GYRO", "EST_KALMAN", "EST_NONE", "EST_PARAM_NAMES", "EST_STATE_NAMES",
    "ESTIMATOR_NAMES", "N_EST_PARAM", "N_EST_STATE", "AttitudeEstimator", "EstimatingController", "accel_in_band",
    "accel_tilt", "complementary_params", "default_params", "estimator_code", "estimator_init", "estimator_init_batch",
    "estimator_rate", "estimator_step", "estimator_step_batch", "gyro_params", "kalman_params",
    "kalman_params_from_spec", "observer_gain", "wrap_angle",
]
