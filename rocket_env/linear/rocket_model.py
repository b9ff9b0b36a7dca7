"""Linear pitch-plane models of a rocket at any time of its nominal flight.

The operating point is read from a nominal flight of the same simulator (calm air, no
misalignment, the rocket's own PID), frozen at time t: speed, altitude, thrust, mass, inertia
and CG. The model's state is

    x = (theta rad, Q rad/s, w m/s, delta rad, delta_dot rad/s [, Pade state])

with w the body-z airspeed (alpha = atan(w/u) at the frozen body-x speed u), delta the mount
(TVC) or fin angle and the servo's small-signal second-order dynamics K/(s^2 + J s + K) at the
bottom of the SG90 fit (S0-ACT-3: a move of less than 10 deg / compensation). The input is the
actuator command (rad, before the reduction); the outputs are theta and Q (what the flight
computer measures). A and B are finite differences (:func:`rocket_env.linear.numerical.linearize`) of the
very functions the simulator integrates (:func:`rocket_env.physics.dynamics.forces`), so the model
is "the simulator, linearised", not a textbook approximation.

Delays (seed 000 caveat 2, doc 001 section 3.4): the servo latches commands every servo period
(+1 ms), an average hold delay of half that period, added as a first-order Pade section when
``servo_delay=True``; the flight computer's own sample-and-hold is exactly the ZOH of
:meth:`RocketLinearModel.discrete` at the controller period (the simulator applies each command
at the tick it is computed, so there is no extra compute delay).

Every public function takes the rocket as a :class:`~rocket_env.config.Rocket` or as the compiled
:class:`~rocket_env.physics.model.RocketModel` of :func:`nominal_model`; a Rocket is converted on entry,
once, and the model is what is passed down. Callers that make many linear models of one rocket convert
it once with :func:`nominal_model` and pass that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rocket_env.config import Rocket, with_changes
from rocket_env.linear.numerical import discretize_zoh, linearize
from rocket_env.physics.constants import SERVO_LATCH_DESYNC_S
from rocket_env.physics.dynamics import forces
from rocket_env.physics.model import RocketModel, build_model
from rocket_env.physics.params import P_CG0, P_CG1, P_I0, P_I1, P_M0, P_M1, P_THRUST_SCALE
from rocket_env.physics.servo import servo_kj

STATE_NAMES = ("theta_rad", "q_rad_s", "w_m_s", "actuator_rad", "actuator_rate_rad_s")
PADE_STATE = "servo_delay_state"
OUTPUT_NAMES = ("theta_rad", "q_rad_s")


@dataclass(frozen=True)
class OperatingPoint:
    """The nominal flight frozen at ``t_s`` (SI)."""

    t_s: float
    altitude_m: float
    u_m_s: float  # body-x airspeed
    theta_rad: float
    thrust_n: float
    mass_kg: float
    iy_kg_m2: float
    cg_m: float
    mach: float
    dynamic_pressure_pa: float
    cp_m: float


@dataclass(frozen=True)
class RocketLinearModel:
    """Continuous-time linear model at one operating point (state, input and outputs as the
    module docstring). ``offset`` is f(x0, u0), the part of the nominal motion the deviation
    model leaves out (gravity turn, speed change)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    point: OperatingPoint
    state_names: tuple[str, ...]
    servo_k: float  # 1/s^2
    servo_j: float  # 1/s
    servo_delay_s: float
    controller_dt_s: float
    max_angle_rad: float
    offset: np.ndarray = field(repr=False)

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    def discrete(self, dt_s: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """ZOH discretisation (Ad, Bd, C, D) at the controller period (or ``dt_s``); computed once
        per period and model (the tuners' margin checks ask for it once per candidate): Ad and Bd
        are shared and read-only, C and D copies."""
        dt = float(self.controller_dt_s if dt_s is None else dt_s)
        cache = self.__dict__.setdefault("_zoh", {})  # a frozen dataclass: the cache lives in its __dict__
        if dt not in cache:
            ad, bd = discretize_zoh(self.A, self.B, dt)
            ad.flags.writeable = False  # kept as computed (views of one exponential): their layout sets the
            bd.flags.writeable = False  # rounding of the products the designs take of them
            cache[dt] = (ad, bd)
        ad, bd = cache[dt]
        return ad, bd, self.C.copy(), self.D.copy()

    def statespace(self, discrete: bool = False):
        """A python-control ``StateSpace`` (continuous, or ZOH at the controller period)."""
        import control

        names = dict(states=list(self.state_names), inputs=["actuator_cmd_rad"], outputs=list(OUTPUT_NAMES))
        if discrete:
            ad, bd, c, d = self.discrete()
            return control.ss(ad, bd, c, d, self.controller_dt_s, **names)
        return control.ss(self.A, self.B, self.C, self.D, **names)

    def poles(self, discrete: bool = False) -> np.ndarray:
        a = self.discrete()[0] if discrete else self.A
        return np.sort_complex(np.linalg.eigvals(a))

    def zeros(self, output: str = "theta_rad") -> np.ndarray:
        """Transmission zeros from the command to one output (continuous)."""
        import control

        k = OUTPUT_NAMES.index(output)
        sys = control.ss(self.A, self.B, self.C[k : k + 1], self.D[k : k + 1])
        return np.sort_complex(control.zeros(sys))


# What the nominal flight leaves out: wind, gusts and motor misalignment; and it flies on past a tumble.
_NOMINAL_CHANGES: dict[str, dict[str, Any]] = {"environment": {"wind_speed_m_s": 0.0, "gust_sd_m_s": 0.0},
                    "actuator": {"misalignment_rad": 0.0}, "simulation": {"stop_on_tumble": False}}


def nominal_rocket(rocket: Rocket) -> Rocket:
    """The rocket in calm air without motor misalignment: the flight the models are taken along."""
    return with_changes(rocket, **_NOMINAL_CHANGES)


def nominal_model(rocket: Rocket | RocketModel) -> RocketModel:
    """The compiled model of :func:`nominal_rocket`, which every linear model here is taken along.

    Parameters
    ----------
    rocket : a Rocket (converted here), or a RocketModel: returned as it is when its rocket is already
        nominal (as this function's results are), else rebuilt from its rocket's nominal version.

    Returns
    -------
    The RocketModel to pass to :func:`operating_point`, :func:`linear_model`, :func:`tilt_response`.
    """
    if isinstance(rocket, RocketModel):
        r = rocket.rocket
        if all(getattr(getattr(r, sec), name) == value for sec, kv in _NOMINAL_CHANGES.items()
               for name, value in kv.items()):
            return rocket
        rocket = r
    return build_model(nominal_rocket(rocket))


def operating_point(rocket: Rocket | RocketModel, t_s: float) -> OperatingPoint:
    """Fly the nominal flight (calm air, no misalignment, the rocket's PID) to ``t_s`` and freeze it.

    ``rocket``: a Rocket or its :func:`nominal_model`. ``t_s``: time since launch (s), >= 0.
    """
    from rocket_env.flight_computer.controllers import SeedPID
    from rocket_env.sim import simulate

    if not (math.isfinite(t_s) and t_s >= 0.0):
        raise ValueError(f"t_s = {t_s!r}; allowed: a time >= 0 s")
    model = nominal_model(rocket)
    nom = model.rocket
    dt = nom.simulation.controller_dt_s
    flight = simulate(model, SeedPID.for_rocket(nom), duration_s=max(round(t_s / dt) * dt, dt))
    k = int(round(t_s / dt))
    last = int(flight.n_ticks[0]) - 1
    if k > last:  # the flight ended (landed) before t_s: no operating point to linearise about
        t_end = float(flight.channel("t_s")[0, last])
        raise ValueError(f"t_s = {t_s!r}: past the end of the nominal flight (it ends at {t_end:g} s); "
                         f"allowed: a time in [0, {t_end:g}] s")

    def ch(name: str) -> float:
        return float(flight.channel(name)[0, k])

    theta = ch("theta_rad")
    vx, vz = ch("vx_m_s"), ch("vz_m_s")
    u = math.cos(theta) * vx - math.sin(theta) * vz
    return OperatingPoint(
        t_s=ch("t_s"), altitude_m=ch("altitude_m"), u_m_s=u, theta_rad=theta, thrust_n=ch("thrust_n"),
        mass_kg=ch("mass_kg"), iy_kg_m2=ch("iy_kg_m2"), cg_m=ch("cg_m"), mach=ch("mach"),
        dynamic_pressure_pa=ch("dynamic_pressure_pa"), cp_m=ch("cp_m"),
    )


def _pitch_rhs(model: RocketModel, p: np.ndarray, op: OperatingPoint, u_m_s: float):
    tables = model.tables

    def f(x: np.ndarray, delta: float) -> np.ndarray:
        theta, q, w = x[0], x[1], x[2]
        c, s = math.cos(theta), math.sin(theta)
        vx = c * u_m_s + s * w  # body (u, w) to global (X up, Z downrange), calm air
        vz = -s * u_m_s + c * w
        r = forces(op.t_s, op.altitude_m, 0.0, vx, vz, theta, q, delta, 0.0, False, False, p, tables)
        # body-frame velocity derivative: w' = a_zb + Q u (the frame rotates with the rocket)
        return np.array([q, r.q_dot_rad_s2, r.a_zb_m_s2 + q * u_m_s])

    return f


def linear_model(
    rocket: Rocket | RocketModel,
    t_s: float,
    *,
    servo_delay: bool = False,
    point: OperatingPoint | None = None,
    mass_scale: float = 1.0,
    inertia_scale: float = 1.0,
    cg_offset_m: float = 0.0,
    thrust_scale: float = 1.0,
    speed_scale: float = 1.0,
    servo_move_rad: float | None = None,
) -> RocketLinearModel:
    """The rocket's linear model at time ``t_s`` (s since launch) of the nominal flight (module docstring).

    ``rocket`` is a Rocket or its :func:`nominal_model`; ``point`` an operating point already flown
    (default: :func:`operating_point` at ``t_s``). The scale arguments move the plant inside a
    robustness polytope (mass, inertia, CG, thrust, speed) around the same operating point, for
    robust design and margin checks.

    ``servo_move_rad`` sets the servo's speed: the compensated servo-horn move (rad; compensation x
    |command - position|, what :func:`~rocket_env.physics.servo.servo_step` takes K and J at, S0-ACT-3/5)
    the second-order K, J are evaluated at, clamped to the 10-90 deg fit. Larger moves (or a larger
    compensation) give a slower servo; None (the default) is the small-signal servo, the bottom of
    the fit, as a move of less than 10 deg / compensation sees it.
    """
    model = nominal_model(rocket)
    nom = model.rocket
    op = point or operating_point(model, t_s)
    p = model.params.copy()
    p[P_M0] *= mass_scale
    p[P_M1] *= mass_scale
    p[P_I0] *= inertia_scale
    p[P_I1] *= inertia_scale
    p[P_CG0] += cg_offset_m
    p[P_CG1] += cg_offset_m
    p[P_THRUST_SCALE] *= thrust_scale
    u_body = max(op.u_m_s * speed_scale, 0.0)
    rigid = _pitch_rhs(model, p, op, u_body)
    act = nom.actuator
    # small-signal servo: the bottom of the fit (moves below 10 deg / compensation), S0-ACT-3/5
    if servo_move_rad is None:
        k_s, j_s = servo_kj(0.0)  # clamped to the 10 deg end of the fit
    elif math.isfinite(servo_move_rad) and servo_move_rad >= 0.0:
        k_s, j_s = servo_kj(float(servo_move_rad))
    else:
        raise ValueError(f"servo_move_rad = {servo_move_rad!r}; allowed: None or a move >= 0 rad")
    delay = 0.5 * (act.servo_period_s + SERVO_LATCH_DESYNC_S) if servo_delay else 0.0

    def full(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        dx = np.empty(x.shape[0])
        dx[:3] = rigid(x[:3], x[3])
        dx[3] = x[4]
        cmd = u[0]
        if servo_delay:  # first-order Pade e^{-sT} ~ (1 - sT/2)/(1 + sT/2): y = -cmd + (4/T) xp
            xp = x[5]
            dx[5] = -(2.0 / delay) * xp + cmd
            cmd = -cmd + (4.0 / delay) * xp
        dx[4] = k_s * (cmd - x[3]) - j_s * x[4]
        return dx

    n = 6 if servo_delay else 5
    x0 = np.zeros(n)
    x0[0] = op.theta_rad
    steps = np.array([1e-4, 1e-3, 1e-3, 1e-4, 1e-3, 1e-4][:n])
    lm = linearize(full, x0, np.zeros(1), abs_step=np.concatenate([steps, [1e-4]]), rel_step=1e-3, warn=False)
    c = np.zeros((2, n))
    c[0, 0] = 1.0
    c[1, 1] = 1.0
    names = STATE_NAMES + ((PADE_STATE,) if servo_delay else ())
    return RocketLinearModel(
        A=np.array(lm.A), B=np.array(lm.B), C=c, D=np.zeros((2, 1)), point=op, state_names=names, servo_k=k_s,
        servo_j=j_s, servo_delay_s=delay, controller_dt_s=nom.simulation.controller_dt_s,
        max_angle_rad=act.max_angle_rad, offset=np.array(lm.info.f0),
    )


def tilt_response(rocket: Rocket | RocketModel, t_s: float, dtheta_rad: float = 0.005,
                  horizon_s: float = 0.2) -> dict[str, np.ndarray]:
    """The nonlinear simulator's answer to a small tilt at ``t_s``, for checking a linear model.

    The nominal flight is flown to ``t_s`` (as :func:`operating_point`), then continued twice with
    the actuator command held at zero: as it is, and tilted by ``dtheta_rad`` (same velocity, so
    the body sees w = u dtheta more). Returns per controller period the time since ``t_s`` and the
    differences in theta and Q, with the linear model's prediction Ad^k dx0 beside them."""
    from rocket_env.flight_computer.controllers import SeedPID
    from rocket_env.sim import simulate
    from rocket_env.sim.kernel import SimRows, StepOptions, advance_serial
    from rocket_env.sim.state import INTEGRATORS, N_EVENTS, N_LOG, S_TH

    model = nominal_model(rocket)
    nom = model.rocket
    sim = nom.simulation
    dt_c = sim.controller_dt_s
    k0 = int(round(t_s / dt_c))
    flight = simulate(model, SeedPID.for_rocket(nom), duration_s=max(k0, 1) * dt_c)
    states = np.repeat(flight.final_state[:1], 2, axis=0)
    params = np.repeat(flight.params[:1], 2, axis=0)
    states[1, S_TH] += dtheta_rad
    gusts = np.zeros((2, 1))
    events = np.full((2, N_EVENTS), -1.0)
    log = np.zeros((2, N_LOG))
    n_ticks = int(round(horizon_s / dt_c))
    out = np.zeros((n_ticks + 1, 2))
    # zero command and calm air, no stopping rules: both rockets fly the whole horizon
    rows = SimRows(states=states, params=params, gusts=gusts, cmds=np.zeros(2), winds=np.zeros(2), events=events,
                   log=log)
    opts = StepOptions(dt_s=float(sim.physics_dt_s), integrator=INTEGRATORS[sim.integrator], stop_on_tumble=False,
                       stop_at_apogee=False)
    for k in range(1, n_ticks + 1):  # the bundles as plain tuples, as simulate() passes them
        advance_serial(tuple(rows), (k0 + k - 1) * sim.substeps, sim.substeps, False, tuple(opts), tuple(model.tables))
        out[k] = states[1, S_TH:S_TH + 2] - states[0, S_TH:S_TH + 2]
    out[0] = (dtheta_rad, 0.0)
    lm = linear_model(model, k0 * dt_c)
    ad = lm.discrete()[0]
    x = np.zeros(lm.n_states)
    x[0] = dtheta_rad
    x[2] = lm.point.u_m_s * dtheta_rad
    pred = np.zeros((n_ticks + 1, 2))
    for k in range(n_ticks + 1):
        pred[k] = x[:2]
        x = ad @ x
    return {"t_s": np.arange(n_ticks + 1) * dt_c, "dtheta_rad": out[:, 0], "dq_rad_s": out[:, 1],
            "linear_dtheta_rad": pred[:, 0], "linear_dq_rad_s": pred[:, 1]}


def burn_times(rocket: Rocket | RocketModel, n: int = 8, start_s: float = 0.2, margin_s: float = 0.05) -> np.ndarray:
    """``n`` times (s since launch) spread over the powered flight (from ``start_s`` after ignition to
    ``margin_s`` before burnout). ``rocket``: a Rocket or a RocketModel."""
    m = (rocket.rocket if isinstance(rocket, RocketModel) else rocket).motor
    t0 = m.ignition_delay_s + start_s
    t1 = m.burnout_s - margin_s
    if t1 <= t0:
        raise ValueError(f"the burn ({m.motor.burn_time_s:g} s) is too short for a schedule starting at {start_s:g} s")
    return np.linspace(t0, t1, n)


__all__ = ["OperatingPoint", "RocketLinearModel", "burn_times", "linear_model", "nominal_model", "nominal_rocket",
           "operating_point", "tilt_response"]
