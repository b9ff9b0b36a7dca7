"""Python flight code in the loop, in simulated time (S0-SITL-1).

A flight module is any module or object with ``setup(api)`` and ``loop(api)`` (Arduino style),
and optionally ``LOOP_PERIOD_S``, its own loop period (default: the rocket's controller period).
:func:`rocket_env.sitl.runner.run_sitl` calls ``setup`` once before liftoff and ``loop`` once per period
with the simulated clock stopped at the tick: within ``loop`` the API reads that tick's sample and
the last :meth:`FlightAPI.command` before it returns is the tick's command (the previous one is
held when it gives none). The API speaks the protocol's units (degrees, g, metres), so a module is
a line-for-line port of flight code, and the runner converts once at this edge::

    from rocket_env.sitl.python_flight import FlightAPI

    LOOP_PERIOD_S = 0.01

    def setup(api: FlightAPI) -> None:
        api.print("hello")

    def loop(api: FlightAPI) -> None:
        s = api.read_sensors()                      # gyro_deg_s, acc_x_g, acc_z_g, alt_m, theta_deg, t_s
        api.command(-0.5 * s.theta_deg, parachute=False)
        api.plot("theta_deg", s.theta_deg)
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import math
import sys
import traceback
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from rocket_env.sitl.errors import LimitExceeded
from rocket_env.sitl.protocol import SensorSample, SitlError, SitlRecord

FLIGHT_FUNCTIONS = ("setup", "loop")
"""The functions a flight module defines, each called with the :class:`FlightAPI` as its one argument."""


class SensorReading(NamedTuple):
    """One sensor sample in the protocol's units (the reply to ``R2``), what
    :meth:`FlightAPI.read_sensors` returns (the sensor model itself is
    :mod:`rocket_env.flight_computer.sensors`)."""

    gyro_deg_s: float
    acc_x_g: float
    acc_z_g: float
    alt_m: float
    theta_deg: float
    t_s: float


class FlightAPI:
    """The Arduino-like API a Python flight module sees (millis, micros, sensors, command, plot)."""

    def __init__(self, record: SitlRecord):
        self._record = record
        self._sample: SensorSample | None = None
        self._t_s = 0.0
        self._command: tuple[float, bool] = (0.0, False)

    def millis(self) -> int:
        """Simulated time since the flight started, ms (Arduino ``millis()``)."""
        return self.micros() // 1000

    def micros(self) -> int:
        """Simulated time since the flight started, us (Arduino ``micros()``)."""
        return int(round(self._t_s * 1e6))

    def time_s(self) -> float:
        """Simulated time, s, exactly as the simulator holds it (t = tick x period)."""
        return self._t_s

    def read_sensors(self) -> SensorReading:
        """This tick's sample (the ``R2`` fields: gyro deg/s, accelerometer g, altitude m, attitude deg)."""
        s = self._sample
        if s is None:
            raise RuntimeError("read_sensors() is only available inside loop()")
        return SensorReading(math.degrees(s.q_rad_s), s.acc_x_g, s.acc_z_g, s.altitude_m, math.degrees(s.theta_rad),
                             s.t_s)

    def command(self, servo_deg: float, parachute: bool = False) -> None:
        """Servo angle (deg, after the reduction: u x N_red, S0-CTRL-6) and the parachute flag
        (True ends the flight, S0-RUN-3)."""
        v = float(servo_deg)
        if not math.isfinite(v):
            raise ValueError(f"command(): servo_deg = {servo_deg!r} must be finite")
        self._command = (math.radians(v), bool(parachute))

    def plot(self, name: str, value: float) -> None:
        """Record a variable against the simulated time (returned in ``SitlResult.plots``)."""
        self._record.plot(self._t_s, str(name), float(value))

    def print(self, *args: Any) -> None:
        """A log line (``SitlResult.log``), like ``Serial.println``."""
        self._record.add_log(" ".join(str(a) for a in args))


class PythonFlight:
    """A flight module as a SITL :class:`~rocket_env.sitl.runner.FlightLink`, in simulated time."""

    def __init__(self, module: Any, name: str | None = None):
        self.description = (name or getattr(module, "__file__", None) or getattr(module, "__name__", None)
                            or type(module).__name__)
        check_flight_module(module, self.description)
        self.module = module
        self.api: FlightAPI | None = None

    def _call(self, fn: str, t_s: float, tick: int) -> None:
        try:
            getattr(self.module, fn)(self.api)
        except LimitExceeded as exc:
            raise SitlError(f"SITL: flight module {self.description!r}: {exc} at t = {t_s:.3f} s (tick {tick})",
                            "limit", None, t_s) from None
        except (Exception, SystemExit, KeyboardInterrupt) as exc:  # sys.exit() in a flight module is a failed flight
            tb = "".join(traceback.format_exception(exc)[-6:]).rstrip()
            raise SitlError(f"SITL: flight module {self.description!r}: {fn}() raised {type(exc).__name__}: {exc} "
                            f"at t = {t_s:.3f} s (tick {tick})\n{tb}", "exception", None, t_s) from exc

    def open(self, record: SitlRecord) -> float | None:
        self.api = FlightAPI(record)
        self._call("setup", 0.0, 0)
        period = getattr(self.module, "LOOP_PERIOD_S", None)
        if period is None:
            return None
        if not (isinstance(period, int | float) and math.isfinite(period) and period > 0.0):
            raise SitlError(f"SITL: flight module {self.description!r}: LOOP_PERIOD_S = {period!r} must be a "
                            "number > 0 (s)", "handshake")
        return float(period)

    def exchange(self, tick: int, sample: SensorSample) -> tuple[float, bool]:
        api = self.api
        assert api is not None  # the runner opens the link before the first exchange
        api._sample, api._t_s = sample, sample.t_s
        self._call("loop", sample.t_s, tick)
        api._sample = None
        return api._command

    def close(self) -> int | None:
        return None


def check_flight_module(module: Any, name: str) -> None:
    """Check that ``module`` (called ``name`` in the message) has ``setup(api)`` and ``loop(api)``:
    each a callable taking the API as its one argument; a one-line ValueError otherwise."""
    expected = "expected setup(api) and loop(api), functions taking the FlightAPI (rocket_env.sitl.python_flight)"
    for fn in FLIGHT_FUNCTIONS:
        f = getattr(module, fn, None)
        if f is None:
            raise ValueError(f"flight module {name!r}: no {fn}() function; {expected}")
        if not callable(f):
            raise ValueError(f"flight module {name!r}: {fn} = {f!r} is not a function ({type(f).__name__}); "
                             f"{expected}")
        try:
            sig = inspect.signature(f)
        except (TypeError, ValueError):  # no signature to read (some builtins): the call will tell
            continue
        try:
            sig.bind(None)
        except TypeError:
            raise ValueError(f"flight module {name!r}: {fn}{sig} cannot be called as {fn}(api); {expected}") from None


def load_flight_module(spec: str | Path) -> Any:
    """A flight module from a ``.py`` file path or a dotted module name, checked by
    :func:`check_flight_module`; a module that fails to import gives a one-line ValueError."""
    path = Path(spec)
    if path.suffix == ".py":
        if not path.is_file():
            raise ValueError(f"flight module {str(path)!r}: no such file")
        name = f"rocket_env_flight_{path.stem}"
        mod_spec = importlib.util.spec_from_file_location(name, path)
        assert mod_spec is not None and mod_spec.loader is not None  # a .py path always gets a source loader
        module = importlib.util.module_from_spec(mod_spec)
        sys.modules[name] = module
        try:
            mod_spec.loader.exec_module(module)
        except (Exception, SystemExit, KeyboardInterrupt) as exc:
            sys.modules.pop(name, None)
            raise ValueError(f"flight module {str(path)!r}: importing it raised {_one_line(exc, path)}") from None
    else:
        try:
            module = importlib.import_module(str(spec))
        except ImportError as exc:
            raise ValueError(f"flight module {str(spec)!r}: {exc}") from None
        except (Exception, SystemExit, KeyboardInterrupt) as exc:
            raise ValueError(f"flight module {str(spec)!r}: importing it raised {_one_line(exc, None)}") from None
    check_flight_module(module, str(spec))
    return module


def _one_line(exc: BaseException, path: Path | None) -> str:
    """``Type: message (line N)``: the line of a syntax error, or of the last frame in ``path``."""
    line = getattr(exc, "lineno", None) if isinstance(exc, SyntaxError) else None
    if line is None and path is not None and exc.__traceback__ is not None:
        here = [fr.lineno for fr in traceback.extract_tb(exc.__traceback__)
                if Path(fr.filename).resolve() == path.resolve()]
        line = here[-1] if here else None
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" + (f" (line {line})" if line is not None else "")


class SeedPIDFlight:
    """The seed PID (:class:`rocket_env.flight_computer.controllers.SeedPID`) as a Python flight module: reads the
    ``R2`` attitude and gyro, flies the rocket file's PID, commands the servo. In lock-step it
    equals :func:`rocket_env.sim.simulate` with the same PID (tested to 1e-9 rad)."""

    def __init__(self, rocket: Any, **overrides: Any):
        from rocket_env.flight_computer.controllers import SeedPID

        self.pid = SeedPID.for_rocket(rocket, **overrides)
        self.LOOP_PERIOD_S = self.pid.period_s

    def setup(self, api: FlightAPI) -> None:
        self.pid.reset(1)

    def loop(self, api: FlightAPI) -> None:
        s = api.read_sensors()
        servo = self.pid.servo_command(api.time_s(), np.array([math.radians(s.theta_deg)]),
                                       np.array([math.radians(s.gyro_deg_s)]))
        api.command(math.degrees(float(servo[0])))


__all__ = ["FLIGHT_FUNCTIONS", "FlightAPI", "PythonFlight", "SeedPIDFlight", "SensorReading", "check_flight_module",
           "load_flight_module"]
