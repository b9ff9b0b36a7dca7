"""Flight-computer controllers. The seed PID exactly as the flight code must run it (S0-CTRL-1..9).

Radians in and out. The PID's output u is the mount or fin angle; the flight computer sends
u x N_red to the servo (S0-CTRL-6). :meth:`SeedPID.act` returns the angle before the reduction
(what the simulator's actuator takes); :meth:`SeedPID.servo_command` gives the servo angle the
flight code would write, for comparison with the reference vectors.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from rocket_env.config import ControllerConfig, Rocket, Setpoint, parse_setpoint
from rocket_env.sim import Controller, SensedState, TrueState
from rocket_env.sim.laws import (
    LAW_MPC,
    LAW_PID,
    LAW_STATE_FEEDBACK,
    MPC_DU,
    MPC_HORIZON,
    MPC_NA,
    MPC_QP,
    MPC_SAT_TOL,
    MS_ITERS,
    MS_POLISHED,
    MS_SOLVES,
    N_TICK_COLS,
    PID_CONSTS,
    PID_ROW,
    PID_STATE,
    R_KALL,
    R_KD,
    R_KDAMP,
    R_KI,
    R_KP,
    SF_HEADER,
    SF_STATE0,
    TICK_SETPOINT,
    TICK_THRUST,
    ControlLaw,
    mpc_offsets,
    mpc_state_offsets,
    prefilter_matrix,
    sf_offsets,
)
from rocket_env.sim.qp import (
    QP_SETTINGS,
    QW_POLISHED,
    QPSettings,
    qp_first_command,
    qp_shift,
    qp_solution,
    qp_work_size,
    solve_qp,
)

THRUST_FLOOR_N = 1e-3  # S0-CTRL-7 [CODE]: the torque controller divides by max(thrust, 1 mN)


class SeedPID:
    """Seed 000's PID (Fig 2.15), batched over N rockets.

    Structure, in order: e = (theta_sp - theta) k_all (S0-CTRL-2); derivative on the error with the
    actual period T_p (or on the measurement); trapezoidal integral with conditional integration
    (anti-windup, S0-CTRL-4) and the first saturation; u = out - k_damping Q and the second
    saturation (S0-CTRL-5); x N_red (S0-CTRL-6); optionally x T_ref/T and the third saturation
    (S0-CTRL-7).
    """

    def __init__(
        self,
        kp: float,
        ki: float,
        kd: float,
        max_angle_rad: float,
        reduction: float = 1.0,
        k_all: float = 1.0,
        k_damping: float = 0.0,
        anti_windup: bool = True,
        derivative_on: str = "error",
        torque_controller: bool = False,
        reference_thrust_n: float = 28.0,
        thrust_n: Callable[[float], float] | None = None,
        setpoint: Setpoint | str = "zero",
        period_s: float = 0.01,
    ):
        for name, v in (("kp", kp), ("ki", ki), ("kd", kd), ("k_all", k_all), ("k_damping", k_damping)):
            if not np.all(np.isfinite(np.asarray(v, dtype=float))):
                raise ValueError(f"SeedPID: {name} = {v!r} must be finite (a number, or one per rocket)")
        if not max_angle_rad > 0.0:
            raise ValueError(f"SeedPID: max_angle_rad = {max_angle_rad!r} must be > 0")
        if derivative_on not in ("error", "measurement"):
            raise ValueError(f"SeedPID: derivative_on = {derivative_on!r}; allowed: 'error', 'measurement'")
        if torque_controller and thrust_n is None:
            raise ValueError("SeedPID: torque_controller needs thrust_n(t), the thrust the flight computer knows")
        # gains are numbers or (N,) arrays: one gain set per rocket of the batch (the tuners fly
        # a generation of candidates x scenarios as one batch)
        def gain(v):
            return np.asarray(v, dtype=float) if np.ndim(v) else float(v)

        self.kp, self.ki, self.kd = gain(kp), gain(ki), gain(kd)
        self.k_all, self.k_damping = gain(k_all), gain(k_damping)
        self.max_angle_rad = max_angle_rad
        self.reduction = reduction
        self.anti_windup = anti_windup
        self.derivative_on = derivative_on
        self.torque_controller = torque_controller
        self.reference_thrust_n = reference_thrust_n
        self.thrust_n = thrust_n
        self.setpoint = parse_setpoint(setpoint) if isinstance(setpoint, str) else setpoint
        self.period_s = period_s
        self.reset(1)

    @classmethod
    def for_rocket(cls, rocket: Rocket, config: ControllerConfig | None = None, /, **overrides: Any) -> SeedPID:
        """The PID of ``rocket``'s [controller] section, with the rocket's actuator limits, its
        motor's thrust curve for the torque controller, and the sign flip for canards ahead of
        the CG (S0-CONV-8). ``config`` (positional only) replaces that section; ``overrides``
        (keyword arguments of :class:`SeedPID`: gains as numbers or one per rocket, ``setpoint``...)
        replace single settings."""
        cfg = config or rocket.controller
        values: dict[str, Any] = dict(
            kp=cfg.kp, ki=cfg.ki, kd=cfg.kd, k_all=cfg.k_all, k_damping=cfg.k_damping,
            anti_windup=cfg.anti_windup, derivative_on=cfg.derivative_on, torque_controller=cfg.torque_controller,
            reference_thrust_n=cfg.reference_thrust_n, setpoint=cfg.setpoint,
        )
        values.update(overrides)
        if canards_ahead_of_cg(rocket):
            values["k_all"] = -values["k_all"]
            values["k_damping"] = -values["k_damping"]
        motor = rocket.motor
        return cls(
            max_angle_rad=rocket.actuator.max_angle_rad, reduction=rocket.actuator.reduction,
            thrust_n=lambda t: float(motor.motor.thrust(t - motor.ignition_delay_s)) * motor.thrust_scale,
            period_s=rocket.simulation.controller_dt_s, **values,
        )

    def reset(self, n: int) -> None:
        self.integral = np.zeros(n)
        self.e_prev = np.zeros(n)
        self.meas_prev: np.ndarray | None = None
        self.t_prev: float | None = None

    def servo_command(self, t_s: float, theta_rad: np.ndarray, q_rad_s: np.ndarray,
                      setpoint_rad: np.ndarray | None = None) -> np.ndarray:
        """Servo angle command u x N_red (rad) at one tick, updating the PID state (S0-CTRL-2..7).

        ``setpoint_rad`` (per rocket) replaces the PID's own setpoint program when given."""
        theta = np.asarray(theta_rad, dtype=np.float64)
        q = np.asarray(q_rad_s, dtype=np.float64)
        if self.integral.shape != theta.shape:
            self.reset(theta.shape[0])
        tp = self.period_s if self.t_prev is None else t_s - self.t_prev
        sp = self.setpoint.at(t_s) if setpoint_rad is None else setpoint_rad
        e = (sp - theta) * self.k_all
        if self.derivative_on == "error":
            de = (e - self.e_prev) / tp
        else:
            meas = -theta * self.k_all
            de = np.zeros_like(e) if self.meas_prev is None else (meas - self.meas_prev) / tp
            self.meas_prev = meas
        dmax = self.max_angle_rad
        out = self.kp * e + self.ki * self.integral + self.kd * de
        if self.anti_windup:  # conditional integration, then the first saturation (S0-CTRL-4)
            ok = np.abs(out) < dmax
            self.integral = np.where(ok, self.integral + 0.5 * (self.e_prev + e) * tp, self.integral)
            out = np.where(ok, self.kp * e + self.ki * self.integral + self.kd * de, out)
            out = np.clip(out, -dmax, dmax)
        else:
            self.integral = self.integral + 0.5 * (self.e_prev + e) * tp
            out = self.kp * e + self.ki * self.integral + self.kd * de
        u = np.clip(out - self.k_damping * q, -dmax, dmax)  # second saturation (S0-CTRL-5)
        u_servo = u * self.reduction  # S0-CTRL-6
        if self.torque_controller:  # S0-CTRL-7, third saturation
            assert self.thrust_n is not None  # __init__ refuses torque_controller without thrust_n
            thrust = max(self.thrust_n(t_s), THRUST_FLOOR_N)
            u_servo = np.clip(u_servo * self.reference_thrust_n / thrust, -dmax * self.reduction,
                              dmax * self.reduction)
        self.e_prev = e
        self.t_prev = t_s
        return u_servo

    def act(self, obs: TrueState | SensedState) -> np.ndarray:
        """Actuator command (mount or fin angle, rad, before the reduction) for the simulator."""
        return self.servo_command(obs.t_s, obs.theta_rad, obs.q_rad_s, obs.setpoint_rad) / self.reduction

    def compiled_law(self, n: int, tick_times_s: np.ndarray) -> ControlLaw:
        """This PID as the compiled kernels fly it (:mod:`rocket_env.sim.laws`) on ``n`` rockets at
        the ticks ``tick_times_s`` (s): per-rocket gains, its setpoint program and the thrust the
        flight computer knows at each tick, and a fresh state (this object is reset too)."""
        gains = np.empty((n, PID_ROW))
        for col, name in ((R_KP, "kp"), (R_KI, "ki"), (R_KD, "kd"), (R_KALL, "k_all"), (R_KDAMP, "k_damping")):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.ndim and v.shape != (n,) and v.shape != (1,):
                raise ValueError(f"SeedPID: {name} has {v.shape[0]} values for {n} rockets; allowed: one number "
                                 "or one per rocket")
            gains[:, col] = v
        consts = np.zeros(PID_CONSTS)
        consts[:] = (self.max_angle_rad, self.reduction, float(self.anti_windup),
                     float(self.derivative_on == "measurement"), float(self.torque_controller),
                     self.reference_thrust_n, self.period_s)
        times = np.asarray(tick_times_s, dtype=np.float64).reshape(-1)
        per_tick = np.zeros((max(times.shape[0], 1), N_TICK_COLS))
        if times.shape[0]:
            per_tick[:, TICK_SETPOINT] = self.setpoint.at(times)
            if self.torque_controller:
                assert self.thrust_n is not None  # __init__ refuses torque_controller without thrust_n
                per_tick[:, TICK_THRUST] = [max(self.thrust_n(float(t)), THRUST_FLOOR_N) for t in times]
        self.reset(n)
        return ControlLaw(kind=LAW_PID, row_params=gains, consts=consts, per_tick=per_tick,
                          state=np.zeros((n, PID_STATE)))


class StateFeedbackController:
    """Gain-scheduled state feedback with an observer, as a flight computer would run it.

    The flight computer measures only theta (its attitude estimate) and Q (gyro); the rest of the
    linear model's state (airspeed w, servo position and rate, delay states) is estimated by a
    current-estimator observer on the same scheduled discrete model (predict with the command it
    sent, correct with theta and Q). The law is u = -K (x_hat - x_ref) - k_i z, with x_ref =
    (r, r', 0, ...) and z the integral of (theta - r) (optional, with conditional integration at
    saturation). The reference (r, r') is the setpoint and its rate (the rate from the env's
    observation when flown through the env core, else 0), or with ``prefilter_rad_s`` = w > 0 the
    state of the critically damped prefilter r'' = w^2 (sp - r) + 2 w (sp_rate - r') stepped once per
    period (:mod:`rocket_env.sim.laws`): steps are shaped, ramps fed forward with no lag. Matrices
    are interpolated linearly in time since ignition between the schedule points and held outside
    them. Batched over N rockets; radians.
    """

    def __init__(
        self,
        times_s: np.ndarray,
        K: np.ndarray,
        Ad: np.ndarray,
        Bd: np.ndarray,
        C: np.ndarray,
        L: np.ndarray,
        max_angle_rad: float,
        period_s: float,
        k_i: np.ndarray | None = None,
        ignition_delay_s: float = 0.0,
        name: str = "state feedback",
        prefilter_rad_s: float = 0.0,
    ):
        self.times_s = np.atleast_1d(np.asarray(times_s, dtype=float))
        m = self.times_s.shape[0]
        self.K = np.asarray(K, dtype=float).reshape(m, -1)
        n = self.K.shape[1]
        self.Ad = np.asarray(Ad, dtype=float).reshape(m, n, n)
        self.Bd = np.asarray(Bd, dtype=float).reshape(m, n)
        self.C = np.asarray(C, dtype=float).reshape(2, n)
        self.L = np.asarray(L, dtype=float).reshape(m, n, 2)
        self.k_i = np.zeros(m) if k_i is None else np.asarray(k_i, dtype=float).reshape(m)
        for label, arr in (("K", self.K), ("Ad", self.Ad), ("Bd", self.Bd), ("L", self.L), ("k_i", self.k_i)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"StateFeedbackController: {label} holds non-finite values")
        if m > 1 and np.any(np.diff(self.times_s) <= 0.0):
            raise ValueError("StateFeedbackController: times_s must increase")
        if not max_angle_rad > 0.0:
            raise ValueError(f"StateFeedbackController: max_angle_rad = {max_angle_rad!r} must be > 0")
        self.max_angle_rad = float(max_angle_rad)
        self.period_s = float(period_s)
        self.ignition_delay_s = float(ignition_delay_s)
        self.name = name
        self.prefilter_rad_s = float(prefilter_rad_s)
        self.prefilter_phi = prefilter_matrix(self.prefilter_rad_s, self.period_s)  # refuses w < 0
        self.reset(1)

    @property
    def n_states(self) -> int:
        return self.K.shape[1]

    def reset(self, n: int) -> None:
        self.x_hat = np.zeros((n, self.n_states))
        self.z = np.zeros(n)
        self.u_prev = np.zeros(n)
        self.r = np.zeros(n)  # the prefilter's reference (rad) and its rate (rad/s)
        self.r_dot = np.zeros(n)
        self.started = False

    def _schedule_point(self, t_s: float) -> tuple[int, float]:
        """(j, f): the schedule interval and fraction at ``t_s`` (s since launch); held outside it."""
        t = t_s - self.ignition_delay_s
        ts = self.times_s
        if ts.shape[0] == 1 or t <= ts[0]:
            return 0, 0.0
        if t >= ts[-1]:
            return ts.shape[0] - 2, 1.0
        j = int(np.searchsorted(ts, t) - 1)
        return j, float((t - ts[j]) / (ts[j + 1] - ts[j]))

    def _at(self, t_s: float):
        ts = self.times_s
        j, f = self._schedule_point(t_s)
        if ts.shape[0] == 1:
            return self.K[0], self.Ad[0], self.Bd[0], self.L[0], self.k_i[0]

        def mix(a):
            return (1.0 - f) * a[j] + f * a[j + 1]

        return mix(self.K), mix(self.Ad), mix(self.Bd), mix(self.L), mix(self.k_i)

    class Schedule(NamedTuple):
        """The scheduled matrices at one time (or stacked along a leading time axis): gain K (n,), observer
        model Ad (n, n) and Bd (n,), observer gain L (n, 2) and integral gain k_i (a number)."""

        K: np.ndarray
        Ad: np.ndarray
        Bd: np.ndarray
        L: np.ndarray
        k_i: np.ndarray | float

    def schedule_at(self, t_s: float | np.ndarray) -> StateFeedbackController.Schedule:
        """The matrices this controller flies with at ``t_s`` (s since launch, a number or an array of
        times): linear in time since ignition between the schedule points, held outside them (as
        :meth:`act`). For an array of m times each field gets a leading axis of length m. For linear
        analysis of the loop as flown (:mod:`rocket_env.linear`)."""
        t = np.asarray(t_s, dtype=float) - self.ignition_delay_s
        ts = self.times_s
        if ts.shape[0] == 1:
            j, f = np.zeros(t.shape, dtype=int), np.zeros(t.shape)
        else:
            j = np.clip(np.searchsorted(ts, t) - 1, 0, ts.shape[0] - 2)
            f = np.clip((t - ts[j]) / (ts[j + 1] - ts[j]), 0.0, 1.0)
        j1 = np.minimum(j + 1, ts.shape[0] - 1)

        def mix(a: np.ndarray) -> np.ndarray:
            w = f.reshape(f.shape + (1,) * (a.ndim - 1))
            return (1.0 - w) * a[j] + w * a[j1]

        k_i = mix(self.k_i)
        return self.Schedule(mix(self.K), mix(self.Ad), mix(self.Bd), mix(self.L), float(k_i) if k_i.ndim == 0 else k_i)

    def _observe(self, obs: TrueState | SensedState, Ad: np.ndarray, Bd: np.ndarray, L: np.ndarray) -> np.ndarray:
        """Observer update at one tick (x_hat from the command sent last period and the measured
        theta, Q; the first tick starts from the measurement); returns theta (rad)."""
        theta = np.asarray(obs.theta_rad, dtype=float)
        y = np.stack([theta, np.asarray(obs.q_rad_s, dtype=float)], axis=1)
        if self.started:  # predict with the command sent last period, then correct
            pred = self.x_hat @ Ad.T + self.u_prev[:, None] * Bd[None, :]
        else:
            pred = np.zeros_like(self.x_hat)
            pred[:, 0], pred[:, 1] = y[:, 0], y[:, 1]
        self.x_hat = pred + (y - pred @ self.C.T) @ L.T
        return theta

    def _reference(self, obs: TrueState | SensedState) -> tuple[np.ndarray, np.ndarray]:
        """The reference (r rad, r' rad/s) at this tick: the setpoint and its rate, or the
        prefilter's state stepped one period (``compiled_law``'s law, :mod:`rocket_env.sim.laws`)."""
        theta = np.asarray(obs.theta_rad, dtype=float)
        sp = np.zeros_like(theta) if obs.setpoint_rad is None else np.asarray(obs.setpoint_rad, dtype=float)
        # the setpoint program's own rate (the env's observation column 3): a finite difference
        # would turn a step into a one-period rate spike; without features, steps are assumed
        feats = getattr(obs, "features", None)
        sp_rate = np.asarray(feats[:, 3], dtype=float) if feats is not None else np.zeros_like(sp)
        if self.prefilter_rad_s <= 0.0:
            return sp, sp_rate
        if not self.started:
            r, r_dot = sp.copy(), sp_rate.copy()
        else:
            (p00, p01), (p10, p11) = self.prefilter_phi
            e0 = self.r - (sp - sp_rate * self.period_s)
            e1 = self.r_dot - sp_rate
            r = sp + (p00 * e0 + p01 * e1)
            r_dot = sp_rate + (p10 * e0 + p11 * e1)
        self.r, self.r_dot = r, r_dot
        return r, r_dot

    def _tracking_error(self, obs: TrueState | SensedState):
        """One tick's observer update and reference: (K, k_i, theta, r, x_hat - x_ref), shared with
        :class:`MPCController`, which flies the same observer and reference."""
        K, Ad, Bd, L, k_i = self._at(obs.t_s)
        theta = self._observe(obs, Ad, Bd, L)
        r, r_dot = self._reference(obs)
        x_err = self.x_hat.copy()
        x_err[:, 0] -= r
        x_err[:, 1] -= r_dot
        return K, k_i, theta, r, x_err

    def act(self, obs: TrueState | SensedState) -> np.ndarray:
        if self.x_hat.shape[0] != np.shape(obs.theta_rad)[0]:
            self.reset(np.shape(obs.theta_rad)[0])
        K, k_i, theta, r, x_err = self._tracking_error(obs)
        u_raw = -(x_err @ K) - k_i * self.z
        u = np.clip(u_raw, -self.max_angle_rad, self.max_angle_rad)
        dz = (theta - r) * self.period_s
        # conditional integration: hold z while saturated and integrating would push further
        pushing = (np.abs(u_raw) >= self.max_angle_rad) & (np.sign(-k_i * dz) == np.sign(u_raw))
        self.z = np.where(pushing, self.z, self.z + dz)
        self.u_prev = u
        self.started = True
        return u

    def compiled_law(self, n: int, tick_times_s: np.ndarray) -> ControlLaw:
        """This controller as the compiled kernels fly it (:mod:`rocket_env.sim.laws`) on ``n``
        rockets: the schedule and observer tables shared, a fresh state per rocket (this object is
        reset too). ``tick_times_s`` is not needed: the schedule is interpolated in the kernel."""
        m, k = self.K.shape
        o_t, o_k, o_a, o_b, o_c, o_l, o_i, end = sf_offsets(m, k)
        consts = np.zeros(end)
        consts[:SF_HEADER] = (m, k, self.max_angle_rad, self.period_s, self.ignition_delay_s, self.prefilter_rad_s,
                              *self.prefilter_phi.ravel())
        consts[o_t:o_k] = self.times_s
        consts[o_k:o_a] = self.K.ravel()
        consts[o_a:o_b] = self.Ad.ravel()
        consts[o_b:o_c] = self.Bd.ravel()
        consts[o_c:o_l] = self.C.ravel()
        consts[o_l:o_i] = self.L.ravel()
        consts[o_i:end] = self.k_i
        self.reset(n)
        return ControlLaw(kind=LAW_STATE_FEEDBACK, row_params=np.zeros((n, 1)), consts=consts,
                          per_tick=np.zeros((1, N_TICK_COLS)), state=np.zeros((n, SF_STATE0 + 2 * k)))


class MPCController:
    """Linear model-predictive control on the scheduled model, as a flight computer would run it.

    The observer, the reference prefilter and the integral z (with conditional integration) are
    those of ``linear``, the :class:`StateFeedbackController` the unconstrained MPC equals; at
    each tick the condensed QP (``H`` (m, N, N), ``F`` (m, N, n_a) per schedule point, f = F x0 on
    the design state x0 = (x_hat - x_ref [, z])) is solved under the travel and the rate limit
    (``rate_limit_rad_s`` of the command, the mount angle before the reduction) and the first
    command flown; the QP is scaled to the travel and solved by the compiled ADMM of
    :mod:`rocket_env.sim.qp` (``settings``), warm-started from the last tick. Batched; radians.
    Built by :func:`tuners.mpc.design_mpc`.
    """

    def __init__(
        self,
        linear: StateFeedbackController,
        H: np.ndarray,
        F: np.ndarray,
        rate_limit_rad_s: float,
        settings: QPSettings | None = None,
        name: str = "MPC",
    ):
        m = linear.times_s.shape[0]
        self.H = np.asarray(H, dtype=float)
        self.F = np.asarray(F, dtype=float)
        if self.H.ndim != 3 or self.H.shape[0] != m or self.H.shape[1] != self.H.shape[2]:
            raise ValueError(f"MPCController: H has shape {self.H.shape}; allowed: ({m}, N, N), one per schedule point")
        hz = self.H.shape[1]
        n = linear.n_states
        if self.F.shape not in ((m, hz, n), (m, hz, n + 1)):
            raise ValueError(f"MPCController: F has shape {self.F.shape}; allowed: ({m}, {hz}, {n}) or "
                             f"({m}, {hz}, {n + 1}) with the integral")
        for label, arr in (("H", self.H), ("F", self.F)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"MPCController: {label} holds non-finite values")
        if not (rate_limit_rad_s > 0.0):
            raise ValueError(f"MPCController: rate_limit_rad_s = {rate_limit_rad_s!r}; allowed: > 0 (inf: none)")
        self.linear = linear
        self.rate_limit_rad_s = float(rate_limit_rad_s)
        self.settings = settings or QPSettings()
        self._settings = self.settings.as_array()
        self.name = name
        # the QP in units of the travel v = u / u_max, scaled to a unit mean diagonal (one factor for
        # the whole schedule, so the interpolation in time commutes with it)
        umax = linear.max_angle_rad
        scale = float(np.mean(np.einsum("mii->m", self.H))) / hz * umax**2
        self._h = np.ascontiguousarray(self.H * (umax**2 / scale))
        self._f = np.ascontiguousarray(self.F * (umax / scale))
        self._du = min(self.rate_limit_rad_s * linear.period_s / umax, 4.0)  # 2 is already no limit on [-1, 1]
        self._law: ControlLaw | None = None
        self.reset(1)

    @property
    def horizon(self) -> int:
        return self.H.shape[1]

    @property
    def integral(self) -> bool:
        """Whether the design state holds the integral z."""
        return self.F.shape[2] > self.linear.n_states

    def reset(self, n: int) -> None:
        self.linear.reset(n)
        self.work = np.zeros((n, qp_work_size(self.horizon)))
        self.iterations = 0
        self.solves = 0
        self.polished = 0
        self._law = None

    def _qp_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The scaled H and F at ``t_s`` (interpolated as the law's other tables)."""
        if self.linear.times_s.shape[0] == 1:
            return self._h[0], self._f[0]
        j, f = self.linear._schedule_point(t_s)
        return (1.0 - f) * self._h[j] + f * self._h[j + 1], (1.0 - f) * self._f[j] + f * self._f[j + 1]

    def solve(self, t_s: float, x0: np.ndarray, u_prev_rad: float,
              settings: QPSettings | None = None) -> tuple[np.ndarray, bool]:
        """The compiled solver, cold-started, on the QP at time ``t_s`` (s, since launch) for the
        design state ``x0`` and the last command ``u_prev_rad``: the horizon's commands (rad) and
        whether the polish made them exact. ``settings`` replaces the controller's."""
        h, fm = self._qp_at(t_s)
        umax = self.linear.max_angle_rad
        w = np.zeros(qp_work_size(self.horizon))
        st = self._settings if settings is None else settings.as_array()
        solve_qp(np.ascontiguousarray(h).reshape(-1), np.ascontiguousarray(fm @ np.asarray(x0, dtype=float)),
                 self.horizon, 1.0, self._du, float(u_prev_rad) / umax, st, w)
        out = np.zeros(self.horizon)
        qp_solution(w, self.horizon, out)
        return out * umax, bool(w[QW_POLISHED])

    def act(self, obs: TrueState | SensedState) -> np.ndarray:
        lin = self.linear
        n = np.shape(obs.theta_rad)[0]
        if lin.x_hat.shape[0] != n or self.work.shape[0] != n:
            self.reset(n)
        _, k_i, theta, r, x0 = lin._tracking_error(obs)
        if self.integral:
            x0 = np.concatenate([x0, lin.z[:, None]], axis=1)
        h, fm = self._qp_at(obs.t_s)
        h = np.ascontiguousarray(h).reshape(-1)
        f = x0 @ fm.T
        umax = lin.max_angle_rad
        v = np.empty(theta.shape[0])
        for i in range(theta.shape[0]):
            w = self.work[i]
            if lin.started:
                qp_shift(w, self.horizon)
            up = lin.u_prev[i] / umax
            self.iterations += solve_qp(h, np.ascontiguousarray(f[i]), self.horizon, 1.0, self._du, up,
                                        self._settings, w)
            self.polished += int(w[QW_POLISHED])
            v[i] = qp_first_command(w, self.horizon, 1.0, self._du, up)
        self.solves += theta.shape[0]
        dz = (theta - r) * lin.period_s
        # conditional integration: hold z while at the travel limit and integrating would push further
        pushing = (np.abs(v) >= 1.0 - MPC_SAT_TOL) & (np.sign(-k_i * dz) == np.sign(v))
        lin.z = np.where(pushing, lin.z, lin.z + dz)
        u = v * umax
        lin.u_prev = u
        lin.started = True
        return u

    def compiled_law(self, n: int, tick_times_s: np.ndarray) -> ControlLaw:
        """This controller as the compiled kernels fly it (:mod:`rocket_env.sim.laws`, ``LAW_MPC``)
        on ``n`` rockets: the schedule, observer and QP tables shared, a fresh state per rocket (this
        object is reset too, and keeps the law to report its solver statistics)."""
        lin = self.linear
        m, k = lin.K.shape
        hz, na = self.horizon, self.F.shape[2]
        o_t, o_a, o_b, o_c, o_l, o_i, o_h, o_f, end = mpc_offsets(m, k, hz, na)
        consts = np.zeros(end)
        consts[:SF_HEADER] = (m, k, lin.max_angle_rad, lin.period_s, lin.ignition_delay_s, lin.prefilter_rad_s,
                              *lin.prefilter_phi.ravel())
        consts[MPC_HORIZON], consts[MPC_NA], consts[MPC_DU] = hz, na, self._du
        consts[MPC_QP:MPC_QP + QP_SETTINGS] = self._settings
        consts[o_t:o_a] = lin.times_s
        consts[o_a:o_b] = lin.Ad.ravel()
        consts[o_b:o_c] = lin.Bd.ravel()
        consts[o_c:o_l] = lin.C.ravel()
        consts[o_l:o_i] = lin.L.ravel()
        consts[o_i:o_h] = lin.k_i
        consts[o_h:o_f] = self._h.ravel()
        consts[o_f:end] = self._f.ravel()
        self.reset(n)
        law = ControlLaw(kind=LAW_MPC, row_params=np.zeros((n, 1)), consts=consts,
                         per_tick=np.zeros((1, N_TICK_COLS)), state=np.zeros((n, mpc_state_offsets(k, hz, na)[-1])))
        self._law = law
        return law

    def solver_stats(self) -> dict[str, float]:
        """The QP solver over the last flight (compiled or tick by tick): solves (rocket-ticks), mean
        ADMM iterations per solve and the fraction of solves the polish made exact."""
        if self._law is not None:
            st = self._law.state
            iters, solves, polished = (float(np.sum(st[:, c])) for c in (MS_ITERS, MS_SOLVES, MS_POLISHED))
        else:
            iters, solves, polished = float(self.iterations), float(self.solves), float(self.polished)
        return {"solves": solves, "mean_iterations": iters / solves if solves else float("nan"),
                "polished_fraction": polished / solves if solves else float("nan")}


def canards_ahead_of_cg(rocket: Rocket) -> bool:
    """True when the control fins' CP lies ahead of the liftoff CG: the PID gains must flip sign
    (S0-CONV-8) or the loop has positive feedback."""
    fins = rocket.control_fins
    if fins is None:
        return False
    from rocket_env.physics.fins import fin_geometry

    g = fin_geometry(fins.root_le_m, fins.root_chord_m, fins.tip_le_offset_m, fins.tip_chord_m, fins.span_m,
                     fins.attached, rocket.body.radius_at(fins.root_le_m + 0.5 * fins.root_chord_m))
    return g.cp_m < rocket.mass.cg_liftoff_m


__all__ = ["Controller", "MPCController", "SeedPID", "StateFeedbackController", "canards_ahead_of_cg"]
