"""Flight-code export: the seed PID with tuned gains as C and an Arduino sketch (S0-CTRL-1..9).

The simulated gains only hold if the flight computer runs exactly the simulator's controller
(seed 000 §2.5), so the export writes the structure of :class:`rocket_env.flight_computer.controllers.SeedPID`
line for line in C, in double precision: saturations, reduction ratio, torque scaling with the
motor's thrust curve, trapezoidal integral, conditional-integration anti-windup, the setpoint
program. Every number is taken from the ``SeedPID`` the simulator would fly (so the canard sign
flip, S0-CONV-8, is the same) and written as its Python ``repr``, which a C compiler reads back
to the same double.

Files (``lang="c"``): ``rocket_pid.h``, ``rocket_pid.c`` (the controller and ``ROCKET_PID_TUNED``),
``flight_sitl.c`` (an example flight program speaking the SITL protocol on stdin/stdout);
``lang="arduino"``: the sketch folder ``rocket_pid/`` (``rocket_pid.ino`` with copies of the
header and source); ``lang="all"``: both.

Gains come from a tune-result JSON (``{"gains": {"kp": .., "ki": .., "kd": .., ...}}``, radians,
before the reduction, as the tuners write it; a plain ``{"kp": ..}`` object also works) and
replace the rocket file's ``[controller]`` values; the limits (max angle, reduction, period,
thrust curve) come from the rocket file.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from string import Template
from typing import Any

import numpy as np

from rocket_env.config import DATA_DIR, ControllerConfig, Rocket, parse_setpoint

TEMPLATE_DIR = DATA_DIR / "flight_code"
LANGS = ("c", "arduino", "all")
GAIN_KEYS = tuple(f.name for f in fields(ControllerConfig))
_NUMBER_KEYS = ("kp", "ki", "kd", "k_all", "k_damping", "reference_thrust_n")
_BOOL_KEYS = ("anti_windup", "torque_controller")
REQUIRED_GAIN_KEYS = ("kp", "ki", "kd")
ROCKET_KEYS = ("rocket_file", "rocket")


class GainsFileError(ValueError):
    """A tune-result (gains) file that cannot be exported; the message names the file and key."""


def validate_gains(raw: Any, source: str = "<gains>") -> dict[str, Any]:
    """The controller settings of a tune result (``{"gains": {...}}`` or a plain gains object),
    checked: numbers finite (``reference_thrust_n`` > 0), switches true/false, ``derivative_on``
    ``error`` or ``measurement``, ``setpoint`` parseable; kp, ki and kd required."""
    if not isinstance(raw, Mapping):
        raise GainsFileError(f"{source}: the top level must be a JSON object with a 'gains' object "
                             f"(got {type(raw).__name__})")
    prefix = "gains."
    gains = raw.get("gains")
    if gains is None:
        if not any(k in raw for k in GAIN_KEYS):
            raise GainsFileError(f"{source}: no 'gains' object (and no kp/ki/kd at the top level); expected "
                                 '{"gains": {"kp": 0.6, "ki": 0.05, "kd": 0.2, ...}}')
        gains, prefix = {k: v for k, v in raw.items() if k in GAIN_KEYS}, ""
    if not isinstance(gains, Mapping):
        raise GainsFileError(f"{source}: 'gains' must be an object of gains (got {type(gains).__name__})")
    out: dict[str, Any] = {}
    for key, value in gains.items():
        where = f"{source}: {prefix}{key} = {value!r}"
        if key not in GAIN_KEYS:
            raise GainsFileError(f"{source}: unknown key {prefix}{key}; allowed: {', '.join(GAIN_KEYS)}")
        if key in _NUMBER_KEYS:
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise GainsFileError(f"{where}: must be a finite number")
            if key == "reference_thrust_n" and not value > 0.0:
                raise GainsFileError(f"{where}: must be a number > 0 (N)")
            out[key] = float(value)
        elif key in _BOOL_KEYS:
            if not isinstance(value, bool):
                raise GainsFileError(f"{where}: must be true or false")
            out[key] = value
        elif key == "derivative_on":
            if value not in ("error", "measurement"):
                raise GainsFileError(f"{where}: allowed: 'error', 'measurement'")
            out[key] = value
        elif key == "setpoint":
            try:
                parse_setpoint(value if isinstance(value, str) else "?")
            except ValueError as exc:
                raise GainsFileError(f"{where}: {exc}") from None
            out[key] = value
    missing = [k for k in REQUIRED_GAIN_KEYS if k not in out]
    if missing:
        raise GainsFileError(f"{source}: missing {', '.join(prefix + k for k in missing)} (the tuned gains)")
    return out


def load_gains(path: str | Path) -> tuple[dict[str, Any], str | None, list[str]]:
    """(gains, rocket reference or None, rocket-file overrides) from a tune-result JSON file."""
    p = Path(path)
    try:
        raw = json.loads(p.read_text())
    except FileNotFoundError:
        raise GainsFileError(f"{p}: no such gains file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise GainsFileError(f"{p}: cannot read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise GainsFileError(f"{p}: not valid JSON: {exc}") from None
    gains = validate_gains(raw, str(p))
    rocket_ref = None
    for key in ROCKET_KEYS:
        ref = raw.get(key)
        if ref is None:
            continue
        if not isinstance(ref, str):
            raise GainsFileError(f"{p}: {key} = {ref!r}: must be a rocket file path or built-in name")
        rel = p.parent / ref
        rocket_ref = str(rel) if not Path(ref).is_absolute() and rel.is_file() else ref
        break
    overrides = raw.get("overrides", [])
    if not (isinstance(overrides, list) and all(isinstance(o, str) for o in overrides)):
        raise GainsFileError(f"{p}: overrides = {overrides!r}: must be a list of 'SECTION.FIELD=VALUE' strings")
    return gains, rocket_ref, list(overrides)


@dataclass(frozen=True)
class FlightCodeSettings:
    """Everything the flight code needs, SI and radians, taken from the simulator's SeedPID."""

    kp: float
    ki: float
    kd: float
    k_all: float
    k_damping: float
    max_angle_rad: float
    reduction: float
    period_s: float
    anti_windup: bool
    derivative_on: str
    torque_controller: bool
    reference_thrust_n: float
    setpoint_kind: str
    setpoint_value: float
    setpoint_t_s: float
    thrust_time_s: tuple[float, ...]
    thrust_n: tuple[float, ...]
    ignition_delay_s: float
    thrust_scale: float
    canard_flip: bool
    rocket_name: str
    rocket_source: str
    motor_name: str
    setpoint_text: str


def flight_code_settings(rocket: Rocket, gains: Mapping[str, Any] | None = None) -> FlightCodeSettings:
    """The settings of ``SeedPID.for_rocket(rocket, **gains)``, the controller the simulator flies."""
    from rocket_env.flight_computer.controllers import SeedPID, canards_ahead_of_cg

    if rocket.actuator.kind == "none":
        raise ValueError(f"export: rocket {rocket.name!r} has no actuator (actuator.kind = 'none')")
    pid = SeedPID.for_rocket(rocket, **dict(gains or {}))
    motor = rocket.motor
    return FlightCodeSettings(
        kp=float(pid.kp), ki=float(pid.ki), kd=float(pid.kd), k_all=float(pid.k_all),
        k_damping=float(pid.k_damping), max_angle_rad=float(pid.max_angle_rad), reduction=float(pid.reduction),
        period_s=float(pid.period_s), anti_windup=bool(pid.anti_windup), derivative_on=pid.derivative_on,
        torque_controller=bool(pid.torque_controller), reference_thrust_n=float(pid.reference_thrust_n),
        setpoint_kind=pid.setpoint.kind, setpoint_value=float(pid.setpoint.value),
        setpoint_t_s=float(pid.setpoint.t_s),
        thrust_time_s=tuple(float(v) for v in np.asarray(motor.motor.time_s)),
        thrust_n=tuple(float(v) for v in np.asarray(motor.motor.thrust_n)),
        ignition_delay_s=float(motor.ignition_delay_s), thrust_scale=float(motor.thrust_scale),
        canard_flip=canards_ahead_of_cg(rocket), rocket_name=rocket.name, rocket_source=str(rocket.source),
        motor_name=motor.motor.name, setpoint_text=pid.setpoint.describe(),
    )


def _c(x: float) -> str:
    """A double literal that reads back to exactly ``x`` (Python repr)."""
    if not math.isfinite(x):
        raise ValueError(f"export: non-finite value {x!r}")
    return repr(float(x))


def _comment(text: str) -> str:
    """Text safe inside a C block or line comment."""
    return " ".join(str(text).split()).replace("*/", "* /")


def _table(values: tuple[float, ...], per_line: int = 6) -> str:
    rows = [", ".join(_c(v) for v in values[i:i + per_line]) for i in range(0, len(values), per_line)]
    return ",\n".join("    " + r for r in rows)


_SETPOINT_KINDS = {"zero": "ROCKET_PID_SETPOINT_ZERO", "step": "ROCKET_PID_SETPOINT_STEP",
                   "ramp": "ROCKET_PID_SETPOINT_RAMP"}


def render_flight_code(settings: FlightCodeSettings, gains_source: str = "the rocket file") -> dict[str, str]:
    """The generated files: relative path -> text."""
    s = settings
    values = {
        "rocket_name": _comment(s.rocket_name), "rocket_source": _comment(s.rocket_source),
        "gains_source": _comment(gains_source), "motor_name": _comment(s.motor_name),
        "thrust_points": str(len(s.thrust_time_s)), "thrust_time_s": _table(s.thrust_time_s),
        "thrust_n": _table(s.thrust_n), "kp": _c(s.kp), "ki": _c(s.ki), "kd": _c(s.kd), "k_all": _c(s.k_all),
        "k_all_note": ", sign flipped: canards ahead of the CG (S0-CONV-8)" if s.canard_flip else "",
        "k_damping": _c(s.k_damping), "max_angle_rad": _c(s.max_angle_rad),
        "max_angle_deg": f"{math.degrees(s.max_angle_rad):g}", "reduction": _c(s.reduction),
        "period_s": _c(s.period_s), "anti_windup": str(int(s.anti_windup)),
        "derivative_on_measurement": str(int(s.derivative_on == "measurement")),
        "torque_controller": str(int(s.torque_controller)), "reference_thrust_n": _c(s.reference_thrust_n),
        "setpoint_kind": _SETPOINT_KINDS[s.setpoint_kind], "setpoint_text": _comment(s.setpoint_text),
        "setpoint_value": _c(s.setpoint_value), "setpoint_t_s": _c(s.setpoint_t_s),
        "ignition_delay_s": _c(s.ignition_delay_s), "thrust_scale": _c(s.thrust_scale),
    }

    def fill(name: str) -> str:
        return Template((TEMPLATE_DIR / f"{name}.in").read_text()).substitute(values)

    header, source = fill("rocket_pid.h"), fill("rocket_pid.c")
    return {"rocket_pid.h": header, "rocket_pid.c": source, "flight_sitl.c": fill("flight_sitl.c"),
            "rocket_pid/rocket_pid.ino": fill("rocket_pid.ino"), "rocket_pid/rocket_pid.h": header,
            "rocket_pid/rocket_pid.c": source}


def export_flight_code(rocket: Rocket, out_dir: str | Path, gains: Mapping[str, Any] | None = None,
                       lang: str = "c", gains_source: str = "the rocket file") -> list[Path]:
    """Write the flight code for ``rocket`` with ``gains`` (validated like a tune result) into
    ``out_dir``; the paths written."""
    if lang not in LANGS:
        raise ValueError(f"export: --lang {lang!r}; allowed: {', '.join(LANGS)}")
    if gains is not None:
        gains = validate_gains({"gains": dict(gains)}, gains_source)
    files = render_flight_code(flight_code_settings(rocket, gains), gains_source)
    wanted = [k for k in files if (lang in ("c", "all") and "/" not in k) or (lang in ("arduino", "all") and "/" in k)]
    out = Path(out_dir)
    written = []
    for rel in wanted:
        path = out / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(files[rel])
        written.append(path)
    return written


__all__ = [
    "FlightCodeSettings", "GAIN_KEYS", "GainsFileError", "LANGS", "export_flight_code", "flight_code_settings",
    "load_gains", "render_flight_code", "validate_gains",
]
