"""Flight-computer sensors of N rockets: gyro, accelerometer, barometer, optional GNSS.

The one sensor model of the project. :class:`SensorSpec` says each sensor's white-noise SD,
per-flight bias (drawn from the caller's seeded Generator), sample period (sample-and-hold) and,
for the IMU, full scale where it saturates; the SITL runner is configured with it too. Two paths
read it, with one formula:

- compiled, one row at a time: :func:`sense` (the env core's and the SITL runner's sample) built
  on :func:`body_specific_force` (the accelerometer's truth) and :func:`imu_reading` (value +
  bias + SD x normal, clipped at the full scale);
- Python, batched over rows (rockets): :class:`Sensors`, whose ``sample`` takes its truth from
  :func:`true_specific_force` (the same :func:`body_specific_force`) and whose ``measure`` forms
  the IMU readings with the same :func:`imu_reading`.

Sign conventions (frames of :mod:`rocket_env.physics.dynamics`: global X up, Z downrange; theta
from the vertical, nose direction (cos theta, -sin theta) in (X, Z); body x along the nose, body z
= (sin theta, cos theta) in (X, Z)):

- gyro: the pitch rate Q = d theta / dt; positive when theta increases (the nose tilting toward
  -Z). ``gyro_rad_s`` (and ``gyro_deg_s``, the seed's SITL unit, S0-SITL-1).
- accelerometer: specific force f = (a - g) / g0, the usual IMU convention (S0-SITL-1), *not* the
  seed-002 book's "gravity positive" sign (its 10.21 is the negative of this, notes 4.1).
  ``accel_x_g`` along body x (positive toward the nose), ``accel_z_g`` along body z. At rest on
  the pad the accelerometer feels the pad's reaction, so accel_x = +cos(theta) g and accel_z =
  +sin(theta) g: +1 g on x for a vertical rocket, and tilt = atan2(accel_z, accel_x). Under
  thrust it reads thrust minus drag over mass (several g along x, gravity invisible); in
  ballistic coast only the aerodynamic force (well under 1 g). This is why an attitude filter
  may trust it only near 1 g (:mod:`rocket_env.flight_computer.estimators`).
- barometer: altitude above the pad (m), ``X`` + bias + noise (a barometer zeroed on the pad).
- GNSS (optional, ``gnss_period_s > 0``): position (X up, Z downrange, m) and velocity (m/s) in
  the global frame, each axis with its own white noise; NaN when there is no GNSS.

Timing: readings are taken at the call times ``t_s``. A sensor with period T is refreshed at the
first call at or after each multiple k T (so a 20 Hz barometer read by a 100 Hz loop is fresh
every fifth tick and held in between); period 0 refreshes it at every call. The returned
``*_fresh`` flags say which readings were refreshed by this call.

Randomness: :meth:`Sensors.reset` draws the biases and every :meth:`Sensors.measure` call draws
a fixed block of normals from the Generator given to ``reset``, whatever the periods, so the same
seed and call sequence give the same readings.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from rocket_env.physics.constants import G0
from rocket_env.physics.model import RocketModel
from rocket_env.physics.params import P_G, P_WIND
from rocket_env.sim.kernel import state_forces, wind_at
from rocket_env.sim.state import S_Q, S_TH, S_VX, S_VZ, S_X, S_Z

_DEG = math.pi / 180.0

GYRO_FULL_SCALE_RAD_S = 2000.0 * _DEG
"""Full scale of the env core's and the SITL's gyro (a common MEMS range, MPU-6050 class), rad/s."""
ACCEL_FULL_SCALE_G = 16.0
"""Full scale of the env core's and the SITL's accelerometer, g."""


@dataclass(frozen=True)
class SensorSpec:
    """Noise, bias, period and range of each sensor (SI units, radians; the accelerometer in g).

    Noise SDs are per sample; biases are drawn once per flight, N(0, SD), per axis. Periods are in
    seconds (0: refreshed at every call; ``gnss_period_s = 0``: no GNSS). ``gyro_bias_walk_rad_s2``
    is a bias random walk (rad/s per sqrt(s)). Full scales may be ``math.inf`` (no saturation).
    ``attitude_noise_sd_rad`` is the white noise of a flight computer that is told its attitude
    (:func:`sense`'s first reading: the env core without an estimator, the SITL's ``R2`` theta);
    :class:`Sensors` has no attitude reading and does not use it.
    """

    gyro_noise_sd_rad_s: float = 0.0
    gyro_bias_sd_rad_s: float = 0.0
    gyro_period_s: float = 0.0
    accel_noise_sd_g: float = 0.0
    accel_bias_sd_g: float = 0.0
    accel_period_s: float = 0.0
    baro_noise_sd_m: float = 0.0
    baro_bias_sd_m: float = 0.0
    baro_period_s: float = 0.0
    gnss_pos_sd_m: float = 0.0
    gnss_vel_sd_m_s: float = 0.0
    gnss_period_s: float = 0.0
    gyro_full_scale_rad_s: float = GYRO_FULL_SCALE_RAD_S
    accel_full_scale_g: float = ACCEL_FULL_SCALE_G
    gyro_bias_walk_rad_s2: float = 0.0
    attitude_noise_sd_rad: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            full_scale = f.name.endswith("full_scale_rad_s") or f.name.endswith("full_scale_g")
            allowed = "a number > 0 (inf: no saturation)" if full_scale else "a finite number >= 0"
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise ValueError(f"SensorSpec.{f.name} = {v!r}: not a number; allowed: {allowed}")
            v = float(v)
            ok = (v > 0.0 and not math.isnan(v)) if full_scale else (math.isfinite(v) and v >= 0.0)
            if not ok:
                raise ValueError(f"SensorSpec.{f.name} = {v!r}: out of range; allowed: {allowed}")
            object.__setattr__(self, f.name, v)

    @property
    def has_gnss(self) -> bool:
        """Whether there is a GNSS receiver (``gnss_period_s > 0``)."""
        return self.gnss_period_s > 0.0

    @property
    def has_noise(self) -> bool:
        """Whether any noise or bias SD is > 0 (the readings then need a seeded Generator)."""
        return any(getattr(self, name) > 0.0 for name in _RANDOM_FIELDS)

    @property
    def sense_noise_sd(self) -> np.ndarray:
        """The (4,) white-noise SDs in :func:`sense`'s order: attitude rad, gyro rad/s, accel x g, accel z g."""
        return np.array([self.attitude_noise_sd_rad, self.gyro_noise_sd_rad_s, self.accel_noise_sd_g,
                         self.accel_noise_sd_g])

    def replace(self, **changes: float) -> SensorSpec:
        """A copy with some fields changed (validated)."""
        names = {f.name for f in dataclasses.fields(self)}
        for k in changes:
            if k not in names:
                raise ValueError(f"SensorSpec has no field {k!r}; allowed: {', '.join(sorted(names))}")
        return dataclasses.replace(self, **changes)


_RANDOM_FIELDS = ("attitude_noise_sd_rad", "gyro_noise_sd_rad_s", "gyro_bias_sd_rad_s", "gyro_bias_walk_rad_s2",
                  "accel_noise_sd_g", "accel_bias_sd_g", "baro_noise_sd_m", "baro_bias_sd_m", "gnss_pos_sd_m",
                  "gnss_vel_sd_m_s")  # the SensorSpec fields that draw random numbers

# --- presets ------------------------------------------------------------------------------------
IDEAL = SensorSpec(gyro_full_scale_rad_s=math.inf, accel_full_scale_g=math.inf)
"""Truth: no noise, no bias, refreshed at every call, no saturation, no GNSS."""

MPU6050_BMP280 = SensorSpec(
    # MPU-6050 gyro: 0.005 deg/s/sqrt(Hz), datasheet total RMS noise 0.05 deg/s at 100 Hz bandwidth;
    # turn-on zero-rate offset: datasheet tolerance +-20 deg/s, a few deg/s on typical modules
    # (take 2 deg/s, 1 SD) -- the estimators calibrate it on the pad; 1 kHz output rate, +-2000 deg/s.
    gyro_noise_sd_rad_s=0.05 * _DEG,
    gyro_bias_sd_rad_s=2.0 * _DEG,
    gyro_period_s=0.001,
    # accelerometer: 400 ug/sqrt(Hz) -> about 4 mg RMS at a 44 Hz DLPF; zero-g offset +-50 mg raw,
    # about 5 mg after a six-position bench calibration (what is modelled: 0.3 deg of tilt);
    # 1 kHz, +-16 g.
    accel_noise_sd_g=0.004,
    accel_bias_sd_g=0.005,
    accel_period_s=0.001,
    # BMP280: relative precision about +-1 m (seed 002 notes 4.5), zeroed on the pad; 20 Hz
    baro_noise_sd_m=0.5,
    baro_bias_sd_m=0.0,
    baro_period_s=0.05,
    gyro_full_scale_rad_s=2000.0 * _DEG,
    accel_full_scale_g=16.0,
)
"""A hobby flight computer's IMU and barometer (MPU-6050 + BMP280), no GNSS."""

MPU6050_BMP280_NEO6M = MPU6050_BMP280.replace(
    gnss_pos_sd_m=5.0,  # NEO-6M: 2.5 m CEP horizontal, worse vertically (notes 4.5: +-10-20 m)
    gnss_vel_sd_m_s=0.1,
    gnss_period_s=0.2,  # 5 Hz
)
"""As :data:`MPU6050_BMP280` with a NEO-6M GNSS receiver (seed 002's hardware, 5 Hz)."""

PRESETS = {"ideal": IDEAL, "mpu6050_bmp280": MPU6050_BMP280, "mpu6050_bmp280_neo6m": MPU6050_BMP280_NEO6M}


def sensor_spec(name: str | SensorSpec) -> SensorSpec:
    """A preset by name (case-insensitive) or a spec passed through."""
    if isinstance(name, SensorSpec):
        return name
    key = str(name).lower()
    if key not in PRESETS:
        raise ValueError(f"unknown sensor preset {name!r}; allowed: {', '.join(PRESETS)}")
    return PRESETS[key]


# --- the compiled kernel -------------------------------------------------------------------------
@njit(cache=True)
def body_specific_force(t_s, st, p, gust, tables):
    """True specific force (a - g) / g0 on body (x, z) of one state row at ``t_s``, in g.

    The body accelerations of :func:`rocket_env.sim.kernel.state_forces` (gravity included, zero on the pad while
    thrust < weight) plus the gravity components g cos(theta), g sin(theta) (S0-SITL-1). The one
    place the accelerometer's truth is computed from the force model: :func:`sense`,
    :func:`true_specific_force` and :meth:`Sensors.sample` all read it from here.

    Parameters
    ----------
    t_s : time (s).
    st, p, gust : one state row (S_*), parameter row (P_*) and gust row.
    tables : the design's :class:`~rocket_env.physics.tables.AeroTables` (``RocketModel.tables``).

    Returns
    -------
    (accel_x_g, accel_z_g) : float, float
        Along body x (toward the nose) and body z, in g.
    """
    r = state_forces(t_s, st, p, wind_at(t_s, p, gust, p[P_WIND]), tables)
    g = p[P_G]
    return (r.a_xb_m_s2 + g * math.cos(st[S_TH])) / G0, (r.a_zb_m_s2 + g * math.sin(st[S_TH])) / G0


@njit(cache=True)
def imu_reading(value, bias, noise_sd, z, full_scale):
    """One IMU reading: ``value + bias + noise_sd * z`` clipped to [-full_scale, full_scale].

    ``z`` is a standard normal draw; the units are the sensor's (rad/s for the gyro, g for the
    accelerometer). The one formula of the gyro and accelerometer, for :func:`sense` and
    :meth:`Sensors.measure`."""
    return min(max(value + bias + noise_sd * z, -full_scale), full_scale)


@njit(cache=True)
def imu_readings(values, biases, noise_sd, z, full_scale, out):
    """:func:`imu_reading` of each row into ``out`` (N,): ``values``, ``biases`` and ``z`` (N,),
    ``noise_sd`` and ``full_scale`` scalars."""
    for i in range(values.shape[0]):
        out[i] = imu_reading(values[i], biases[i], noise_sd, z[i], full_scale)


@njit(cache=True)
def sense(st, p, gust, t, nz, sd, bias, tables, h):
    """The flight computer's sample of one rocket at time ``t`` (s) into ``h`` (4,): (attitude rad,
    gyro rad/s, accel x g, accel z g); the env core's and the SITL runner's sensors.

    Parameters
    ----------
    st, p, gust : the state row (S_*), parameter row (P_*) and gust row.
    t : time (s).
    nz : (4,) standard normals, one per reading.
    sd : (4,) white-noise SDs (attitude rad, gyro rad/s, accel x g, accel z g).
    bias : the gyro bias (rad/s); the accelerometer has none here.
    tables : the design's :class:`~rocket_env.physics.tables.AeroTables`.
    h : (4,) output.

    The attitude is the true angle plus white noise (a flight computer without an estimator);
    the gyro and the accelerometer are :func:`imu_reading` of the true pitch rate and of
    :func:`body_specific_force` (S0-SITL-1), saturating at :data:`GYRO_FULL_SCALE_RAD_S` and
    :data:`ACCEL_FULL_SCALE_G`."""
    fx, fz = body_specific_force(t, st, p, gust, tables)
    h[0] = st[S_TH] + sd[0] * nz[0]
    h[1] = imu_reading(st[S_Q], bias, sd[1], nz[1], GYRO_FULL_SCALE_RAD_S)
    h[2] = imu_reading(fx, 0.0, sd[2], nz[2], ACCEL_FULL_SCALE_G)
    h[3] = imu_reading(fz, 0.0, sd[3], nz[3], ACCEL_FULL_SCALE_G)


@njit(cache=True)
def true_specific_force(t_s, states, params, gusts, tables, out):
    """True specific force (a - g) / g0 on body (x, z) of each row into ``out`` (N, 2), in g
    (:func:`body_specific_force` of each row: the env core's accelerometer truth)."""
    for i in range(states.shape[0]):
        out[i, 0], out[i, 1] = body_specific_force(t_s, states[i], params[i], gusts[i], tables)


def specific_force_from_acceleration(theta_rad, ax_global_m_s2, az_global_m_s2, gravity_m_s2: float = G0):
    """Body (x, z) specific force in g from the global acceleration (a_X, a_Z) and theta:
    f = a - g with g = (-gravity, 0) in (X, Z), projected on body x = (cos, -sin), z = (sin, cos)."""
    c = np.cos(theta_rad)
    s = np.sin(theta_rad)
    fx = np.asarray(ax_global_m_s2, dtype=np.float64) + gravity_m_s2
    fz = np.asarray(az_global_m_s2, dtype=np.float64)
    return (c * fx - s * fz) / G0, (s * fx + c * fz) / G0


def _due(t_s: float, period_s: float, last_slot: int) -> tuple[bool, int]:
    """Sample-and-hold: (refresh now?, slot index) for a sensor of period ``period_s``."""
    if period_s <= 0.0:
        return True, int(last_slot + 1)
    slot = int(math.floor(t_s / period_s + 1e-9))
    return slot > last_slot, slot


N_DRAWS = 9  # normals per row per measure() call: gyro, accel x, accel z, baro, gnss x, z, vx, vz, bias walk


class Sensors:
    """Batched sensors of N rockets, one :class:`SensorSpec` for the batch.

    ``reset(n, rng)`` draws each rocket's biases; ``sample(t_s, states, params, gusts, model)``
    (simulator state rows) or ``measure(t_s, truth...)`` (true quantities given) returns the
    readings as a dict of (N,) float64 arrays (see the module docstring for signs and timing).
    """

    def __init__(self, spec: SensorSpec | str = "mpu6050_bmp280"):
        self.spec = sensor_spec(spec)
        self.n = 0
        self.rng: np.random.Generator | None = None

    def reset(self, n: int, rng: np.random.Generator, *, gyro_bias_rad_s=None, accel_bias_g=None,
              baro_bias_m=None) -> None:
        """Start a flight of ``n`` rockets: biases drawn from ``rng`` (N(0, SD) per axis), or set
        (scalar, (n,), or for the accelerometer (n, 2) = (x, z)) by the keyword arguments."""
        if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
            raise ValueError(f"Sensors.reset: n = {n!r}; allowed: an integer >= 1")
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"Sensors.reset: rng = {rng!r}; allowed: a numpy Generator (np.random.default_rng(seed))")
        n = int(n)
        s = self.spec
        self.n = n
        self.rng = rng
        z = rng.standard_normal((n, 4))  # always drawn, so overrides do not shift the noise stream
        self.gyro_bias = s.gyro_bias_sd_rad_s * z[:, 0]
        self.accel_bias = s.accel_bias_sd_g * z[:, 1:3]
        self.baro_bias = s.baro_bias_sd_m * z[:, 3]
        if gyro_bias_rad_s is not None:
            self.gyro_bias = _per_row("gyro_bias_rad_s", gyro_bias_rad_s, n)
        if accel_bias_g is not None:
            b = np.asarray(accel_bias_g, dtype=np.float64)
            if b.ndim == 2:
                if b.shape != (n, 2) or not np.all(np.isfinite(b)):
                    raise ValueError(f"Sensors.reset: accel_bias_g has shape {b.shape}; allowed: scalar, ({n},) "
                                     f"or ({n}, 2), finite")
                self.accel_bias = b.copy()
            else:
                self.accel_bias = np.repeat(_per_row("accel_bias_g", b, n)[:, None], 2, axis=1)
        if baro_bias_m is not None:
            self.baro_bias = _per_row("baro_bias_m", baro_bias_m, n)
        nan = np.full(n, np.nan)
        self._held = {k: nan.copy() for k in ("gyro", "ax", "az", "baro", "gx", "gz", "gvx", "gvz")}
        self._slots = {k: -1 for k in ("gyro", "accel", "baro", "gnss")}
        self._t_prev: float | None = None

    # -- readings ---------------------------------------------------------------------------------
    def sample(self, t_s: float, states: np.ndarray, params: np.ndarray, gusts: np.ndarray,
               model: RocketModel) -> dict[str, np.ndarray]:
        """Readings at time ``t_s`` from simulator state rows (N, N_STATE), parameter rows
        (N, N_PARAMS), gust rows (N, K) and the model's tables (the env core's ``sense`` truth)."""
        states = np.ascontiguousarray(states, dtype=np.float64)
        params = np.ascontiguousarray(params, dtype=np.float64)
        gusts = np.ascontiguousarray(gusts, dtype=np.float64)
        if states.ndim != 2 or states.shape[0] != self.n or params.shape[0] != self.n or gusts.shape[0] != self.n:
            raise ValueError(f"Sensors.sample: states {states.shape}, params {params.shape}, gusts {gusts.shape}; "
                             f"expected {self.n} rows each (reset(n, rng) first)")
        f = np.empty((self.n, 2))
        true_specific_force(float(t_s), states, params, gusts, model.tables, f)
        return self.measure(t_s, states[:, S_Q], f[:, 0], f[:, 1], states[:, S_X], states[:, S_Z],
                            states[:, S_VX], states[:, S_VZ])

    def measure(self, t_s: float, q_rad_s, accel_x_g, accel_z_g, x_m, z_m=None, vx_m_s=None,
                vz_m_s=None) -> dict[str, np.ndarray]:
        """Readings at ``t_s`` from the true pitch rate (rad/s), body specific force (g), altitude
        above the pad (m) and, for GNSS, downrange position and velocity, each (N,) or scalar."""
        if self.rng is None:
            raise RuntimeError("Sensors: call reset(n, rng) before sampling")
        t_s = float(t_s)
        if not math.isfinite(t_s) or (self._t_prev is not None and t_s < self._t_prev):
            raise ValueError(f"Sensors: t_s = {t_s!r}; allowed: finite and not decreasing (last {self._t_prev})")
        n, s, h = self.n, self.spec, self._held
        nz = self.rng.standard_normal((n, N_DRAWS))
        if self._t_prev is not None and s.gyro_bias_walk_rad_s2 > 0.0:
            self.gyro_bias = self.gyro_bias + s.gyro_bias_walk_rad_s2 * math.sqrt(t_s - self._t_prev) * nz[:, 8]
        self._t_prev = t_s

        def arr(v):
            return np.broadcast_to(np.asarray(v, dtype=np.float64), (n,))

        def imu(value, bias, noise_sd, z, full_scale):  # the compiled kernel's formula, row by row
            out = np.empty(n)
            imu_readings(np.ascontiguousarray(arr(value)), np.ascontiguousarray(bias), noise_sd,
                         np.ascontiguousarray(z), full_scale, out)
            return out

        fresh = {}
        due, slot = _due(t_s, s.gyro_period_s, self._slots["gyro"])
        if due:
            self._slots["gyro"] = slot
            h["gyro"] = imu(q_rad_s, self.gyro_bias, s.gyro_noise_sd_rad_s, nz[:, 0], s.gyro_full_scale_rad_s)
        fresh["gyro_fresh"] = due
        due, slot = _due(t_s, s.accel_period_s, self._slots["accel"])
        if due:
            self._slots["accel"] = slot
            fs = s.accel_full_scale_g
            h["ax"] = imu(accel_x_g, self.accel_bias[:, 0], s.accel_noise_sd_g, nz[:, 1], fs)
            h["az"] = imu(accel_z_g, self.accel_bias[:, 1], s.accel_noise_sd_g, nz[:, 2], fs)
        fresh["accel_fresh"] = due
        due, slot = _due(t_s, s.baro_period_s, self._slots["baro"])
        if due:
            self._slots["baro"] = slot
            h["baro"] = arr(x_m) + self.baro_bias + s.baro_noise_sd_m * nz[:, 3]
        fresh["baro_fresh"] = due
        due = False
        if s.has_gnss:
            due, slot = _due(t_s, s.gnss_period_s, self._slots["gnss"])
            if due:
                if z_m is None or vx_m_s is None or vz_m_s is None:
                    raise ValueError("Sensors.measure: GNSS is on, so pass z_m, vx_m_s and vz_m_s")
                self._slots["gnss"] = slot
                h["gx"] = arr(x_m) + s.gnss_pos_sd_m * nz[:, 4]
                h["gz"] = arr(z_m) + s.gnss_pos_sd_m * nz[:, 5]
                h["gvx"] = arr(vx_m_s) + s.gnss_vel_sd_m_s * nz[:, 6]
                h["gvz"] = arr(vz_m_s) + s.gnss_vel_sd_m_s * nz[:, 7]
        fresh["gnss_fresh"] = due
        out = {
            "gyro_rad_s": h["gyro"].copy(),
            "gyro_deg_s": h["gyro"] / _DEG,
            "accel_x_g": h["ax"].copy(),
            "accel_z_g": h["az"].copy(),
            "baro_alt_m": h["baro"].copy(),
            "gnss_x_m": h["gx"].copy(),
            "gnss_z_m": h["gz"].copy(),
            "gnss_vx_m_s": h["gvx"].copy(),
            "gnss_vz_m_s": h["gvz"].copy(),
        }
        for k, v in fresh.items():
            out[k] = np.full(n, bool(v))
        return out


def _per_row(name: str, value, n: int) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64)
    if v.ndim > 1 or (v.ndim == 1 and v.shape[0] != n) or not np.all(np.isfinite(v)):
        raise ValueError(f"Sensors.reset: {name} = {value!r}; allowed: a finite scalar or shape ({n},)")
    return np.broadcast_to(v, (n,)).copy()


__all__ = ["ACCEL_FULL_SCALE_G", "GYRO_FULL_SCALE_RAD_S", "IDEAL", "MPU6050_BMP280", "MPU6050_BMP280_NEO6M", "PRESETS",
           "SensorSpec", "Sensors", "body_specific_force", "imu_reading", "imu_readings", "sense", "sensor_spec",
           "specific_force_from_acceleration", "true_specific_force"]
