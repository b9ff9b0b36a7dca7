"""The SITL line protocol: messages, errors, sensor samples and the program that speaks it (S0-SITL-1).

The program talks a line protocol (one ASCII line each way, ``\\n``-terminated; ``\\r`` is
ignored) on its stdin/stdout, or over a serial port for a real board:

========================  ==========================================================================
program -> simulator      meaning
========================  ==========================================================================
``A``                     handshake, first line (seed); the simulator flies at the rocket's
                          controller period
``A,PERIOD_US``           handshake with the program's own loop period in microseconds (lock-step:
                          the simulator's flight-computer period becomes this)
``R``                     sensor request (seed); reply ``gyro_deg_s,acc_x_g,acc_z_g,alt_m,``
``R2``                    extended request; reply ``gyro_deg_s,acc_x_g,acc_z_g,alt_m,theta_deg,t_s,``
``T``                     clock request; reply ``t_s``
``SERVO_DEG,PARACHUTE``   command (seed): servo angle (deg, after the reduction: u x N_red,
                          S0-CTRL-6) and 0/1; ends the program's period. ``1`` ends the flight
                          (S0-RUN-3)
``P,NAME,VALUE``          plot a variable (recorded at the current simulated time)
``# text``                a log line (kept in the result); blank lines are ignored
========================  ==========================================================================

Sensor values: gyro = pitch rate Q (deg/s); acc_x_g / acc_z_g = specific force on the body
axes in g (S0-SITL-1), computed exactly as the env core's accelerometer
(:func:`rocket_env.flight_computer.sensors.sense`: (a_b + g_B)/g0 from the full force model,
saturating at the same full scales); alt_m = altitude above the pad; theta_deg = pitch attitude
(the seed's flight computer integrates the gyro; ``R2`` gives the attitude so flight code can be
checked against the simulator's PID exactly); t_s = simulated time. Optional Gaussian noise (a
:class:`~rocket_env.flight_computer.sensors.SensorSpec`, of which the SITL flies the white-noise
SDs: :func:`rocket_env.sitl.runner.sitl_sensor_spec`) comes from a seeded Generator the caller
passes. Floats are written as Python ``repr`` (the
shortest string that reads back to the same double), so a C program's ``strtod`` gets the exact
value.

Modes. ``lockstep`` (default, for PC programs): at every flight-computer tick the simulator
answers the program's requests with the tick's sample and waits for its command line; time only
advances when the command arrives, so the program's clock is the simulated clock (from ``R2`` or
``T``: t_s = tick x period). A program that reads its time from there flies deterministically,
bit for bit. ``realtime`` (the seed's mode, for a board running its own clock): the simulator
paces itself to the wall clock at the rocket's controller period, answers each request at once
with the latest sample and holds the latest command.

Errors. A program that prints a malformed line, goes quiet for ``timeout_s`` or exits before the
flight ends stops the flight with a :class:`SitlError` that names the problem, quotes the line
and the simulated time; ``err.flight`` is the flight up to that tick (flown again with the
commands received, so it is the exact trajectory, with its final state) and ``err.result`` the
partial :class:`SitlResult`. Every wait has a deadline in both directions: a program that
stops reading its stdin fails with a timeout as well. The program's output is bounded: one line
(``max_line_bytes``), the log text (``max_log_bytes``) and the plotted points
(``max_plot_points``) in all; passing one stops the flight with an error of kind ``limit`` that
names it.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Protocol

from rocket_env.sitl.errors import (
    MAX_LOG_BYTES,
    MAX_PLOT_POINTS,
    LimitExceeded,
    SitlError,
    TransportClosed,
    TransportTimeout,
    quote,
)
from rocket_env.sitl.transports import LineTransport, ProcessTransport

MODES = ("lockstep", "realtime")
MAX_LINES_PER_TICK = 10_000


def fmt(x: float) -> str:
    """A float as the protocol writes it: Python repr, exact on read-back (``%.17g``-safe)."""
    return repr(float(x))


# --- sensors -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorSample:
    """The flight computer's sample at one tick, SI inside (converted to degrees only in the lines)."""

    t_s: float
    theta_rad: float
    q_rad_s: float
    acc_x_g: float
    acc_z_g: float
    altitude_m: float

    def seed_line(self) -> str:
        """The seed's reply to ``R``: ``gyro_deg_s,acc_x_g,acc_z_g,alt_m,`` (S0-SITL-1)."""
        return f"{fmt(math.degrees(self.q_rad_s))},{fmt(self.acc_x_g)},{fmt(self.acc_z_g)},{fmt(self.altitude_m)},"

    def extended_line(self) -> str:
        """The reply to ``R2``: the seed's four fields, then ``theta_deg,t_s,``."""
        return f"{self.seed_line()}{fmt(math.degrees(self.theta_rad))},{fmt(self.t_s)},"


# --- transports ---------------------------------------------------------------------------------


@dataclass
class SitlRecord:
    """What the flight program said besides its commands: plotted variables and log lines, kept
    up to ``max_log_bytes`` of log text and ``max_plot_points`` plotted points (beyond them
    :meth:`add_log` / :meth:`plot` raise :class:`~rocket_env.sitl.errors.LimitExceeded`)."""

    plots: dict[str, tuple[list[float], list[float]]] = field(default_factory=dict)
    log: list[str] = field(default_factory=list)
    max_log_bytes: int = MAX_LOG_BYTES
    max_plot_points: int = MAX_PLOT_POINTS
    log_bytes: int = 0
    plot_points: int = 0

    def add_log(self, text: str) -> None:
        """Keep one log line, within ``max_log_bytes`` of log text in all."""
        n = len(text.encode("utf-8", errors="replace"))
        if self.log_bytes + n > self.max_log_bytes:
            raise LimitExceeded(f"its log lines passed {self.max_log_bytes} bytes in all (the limit max_log_bytes / "
                                "--max-log-bytes)")
        self.log_bytes += n
        self.log.append(text)

    def plot(self, t_s: float, name: str, value: float) -> None:
        """Keep one plotted point, within ``max_plot_points`` in all."""
        if self.plot_points >= self.max_plot_points:
            raise LimitExceeded(f"it plotted more than {self.max_plot_points} points in all (the limit "
                                "max_plot_points / --max-plot-points)")
        self.plot_points += 1
        ts, vs = self.plots.setdefault(name, ([], []))
        ts.append(float(t_s))
        vs.append(float(value))


class FlightLink(Protocol):
    """One side of the loop: a line-protocol program or a Python flight module."""

    description: str

    def open(self, record: SitlRecord) -> float | None:
        """Start the program (handshake); its own loop period (s) if it declares one."""
        ...

    def exchange(self, tick: int, sample: SensorSample) -> tuple[float, bool]:
        """Lock-step: serve the program at tick ``tick`` until its command (servo rad, parachute)."""
        ...

    def close(self) -> int | None:
        """End the program; its exit code where there is one."""
        ...


def _parse_command(line: str) -> tuple[float, bool] | None:
    """``servo_deg,parachute`` -> (servo rad, parachute), None when the line is not a command."""
    parts = line.split(",")
    if len(parts) == 3 and parts[2].strip() == "":  # tolerate a trailing comma, as the sensor lines have
        parts = parts[:2]
    if len(parts) != 2:
        return None
    try:
        servo_deg = float(parts[0])
        chute = float(parts[1])
    except ValueError:
        return None
    if not math.isfinite(servo_deg) or chute not in (0.0, 1.0):
        return None
    return math.radians(servo_deg), chute == 1.0


class LineProgram:
    """A flight program behind a :class:`LineTransport`, driven through the line protocol."""

    EXPECTED = ("a command 'servo_deg,parachute' (e.g. '12.5,0'), or 'R', 'R2', 'T', 'P,name,value' "
                "or '# text'")

    def __init__(self, transport: LineTransport, timeout_s: float = 5.0, startup_timeout_s: float = 10.0):
        if not (timeout_s > 0.0 and startup_timeout_s > 0.0):
            raise ValueError(f"SITL: timeouts must be > 0 (timeout_s={timeout_s!r}, "
                             f"startup_timeout_s={startup_timeout_s!r})")
        self.transport = transport
        self.description = transport.description
        self.timeout_s = timeout_s
        self.startup_timeout_s = startup_timeout_s
        self.last_line: str | None = None
        self.t_s = 0.0
        self.tick = 0
        self.record = SitlRecord()
        self.held = (0.0, False)
        self.exit_code: int | None = None
        self._last_seen: float | None = None

    # errors --------------------------------------------------------------------------------------
    def _where(self) -> str:
        return f"at t = {self.t_s:.3f} s (tick {self.tick})"

    def _fail(self, kind: str, what: str, line: str | None = None) -> SitlError:
        return SitlError(f"SITL: flight program {self.description!r}: {what}", kind, line, self.t_s)

    def _closed(self) -> SitlError:
        msg = (f"{self.transport.exit_report()} {self._where()}, before the flight ended; last line received: "
               f"{quote(self.last_line)}")
        if isinstance(self.transport, ProcessTransport):
            tail = self.transport.stderr_tail
            msg += f"; its stderr ends:\n{tail}" if tail else "; nothing on its stderr"
        return self._fail("exited", msg, self.last_line)

    def _limit(self, exc: LimitExceeded) -> SitlError:
        return self._fail("limit", f"{exc} {self._where()}; last line received: {quote(self.last_line)}",
                          self.last_line)

    def _recv(self, timeout_s: float, waiting: str) -> str:
        try:
            line = self.transport.recv(timeout_s)
        except TransportClosed:
            raise self._closed() from None
        except LimitExceeded as exc:
            raise self._limit(exc) from None
        if line is None:
            raise self._fail("timeout", f"no line within the {timeout_s:g} s timeout {self._where()}, waiting for "
                             f"{waiting}; last line received: {quote(self.last_line)}", self.last_line)
        self.last_line = line
        return line.strip()

    def _send(self, line: str, request: str) -> None:
        try:
            self.transport.send(line, self.timeout_s)
        except TransportClosed:
            raise self._closed() from None
        except TransportTimeout:
            raise self._fail("timeout", f"it did not read its stdin: the reply to {quote(request)} was not taken "
                             f"within the {self.timeout_s:g} s timeout {self._where()}", request) from None

    # protocol ------------------------------------------------------------------------------------
    def open(self, record: SitlRecord) -> float | None:
        """Wait for the handshake ``A`` or ``A,PERIOD_US`` (S0-SITL-1); comment lines may precede it."""
        self.record = record
        while True:
            line = self._recv(self.startup_timeout_s, "the handshake 'A' (or 'A,PERIOD_US')")
            if line == "" or line.startswith("#"):
                self._note(line)
                continue
            if line == "A":
                return None
            head, _, rest = line.partition(",")
            if head == "A" and rest.strip().isdigit() and int(rest) > 0:
                return int(rest) / 1e6
            raise self._fail("handshake", f"malformed handshake {quote(self.last_line)} {self._where()}; expected "
                             "'A' or 'A,PERIOD_US' (the program's loop period in microseconds, e.g. 'A,10000')",
                             self.last_line)

    def _note(self, line: str) -> None:
        if line.startswith("#"):
            try:
                self.record.add_log(line[1:].strip())
            except LimitExceeded as exc:
                raise self._limit(exc) from None

    def _serve(self, line: str, sample: SensorSample | None) -> tuple[float, bool] | None:
        """Answer one line; the command it holds, if it is one. Raises SitlError on a bad line."""
        if line in ("R", "R2", "T"):
            if sample is None:  # realtime, before the first sample: the pad state
                raise self._fail("malformed", f"request {quote(line)} before the first sample {self._where()}")
            self._send(sample.seed_line() if line == "R" else sample.extended_line() if line == "R2"
                       else fmt(sample.t_s), line)
            return None
        if line == "" or line.startswith("#"):
            self._note(line)
            return None
        if line.startswith("P,"):
            parts = line.split(",")
            try:
                value = float(parts[2]) if len(parts) == 3 and parts[1].strip() else None
            except ValueError:
                value = None
            if value is None:
                raise self._fail("malformed", f"malformed plot line {quote(self.last_line)} {self._where()}; "
                                 "expected 'P,NAME,VALUE' (e.g. 'P,theta_sp_deg,2.5')", self.last_line)
            try:
                self.record.plot(sample.t_s if sample is not None else self.t_s, parts[1].strip(), value)
            except LimitExceeded as exc:
                raise self._limit(exc) from None
            return None
        if line.startswith("A"):
            raise self._fail("malformed", f"a second handshake {quote(self.last_line)} {self._where()} (did the "
                             "board reset?)", self.last_line)
        cmd = _parse_command(line)
        if cmd is None:
            raise self._fail("malformed", f"malformed line {quote(self.last_line)} {self._where()}; expected "
                             f"{self.EXPECTED}", self.last_line)
        return cmd

    def exchange(self, tick: int, sample: SensorSample) -> tuple[float, bool]:
        """Lock-step tick: answer requests with this tick's sample until the command line."""
        self.tick, self.t_s = tick, sample.t_s
        waiting = "its request ('R', 'R2') or command ('servo_deg,parachute')"
        for _ in range(MAX_LINES_PER_TICK):
            line = self._recv(self.timeout_s, waiting)
            cmd = self._serve(line, sample)
            if cmd is not None:
                self.held = cmd
                return cmd
            if line in ("R", "R2", "T"):
                waiting = f"a command 'servo_deg,parachute' after its request {quote(line)}"
        raise self._fail("malformed", f"{MAX_LINES_PER_TICK} lines without a command {self._where()}; last line "
                         f"received: {quote(self.last_line)}", self.last_line)

    def serve_until(self, deadline: float, tick: int, t_s: float, sample: SensorSample | None) -> tuple[float, bool]:
        """Realtime: answer every line that arrives before the wall-clock ``deadline`` with the
        latest sample; returns the latest command (held between commands)."""
        self.tick, self.t_s = tick, t_s
        if self._last_seen is None:
            self._last_seen = time.monotonic()
        while True:
            now = time.monotonic()
            if now >= deadline:
                return self.held
            try:
                line = self.transport.recv(min(deadline - now, self.timeout_s))
            except TransportClosed:
                raise self._closed() from None
            except LimitExceeded as exc:
                raise self._limit(exc) from None
            if line is None:
                if time.monotonic() - self._last_seen >= self.timeout_s:
                    raise self._fail("timeout", f"no line within the {self.timeout_s:g} s timeout {self._where()}; "
                                     f"last line received: {quote(self.last_line)}", self.last_line)
                continue
            self._last_seen = time.monotonic()
            self.last_line = line
            cmd = self._serve(line.strip(), sample)
            if cmd is not None:
                self.held = cmd
                if cmd[1]:
                    return cmd

    def close(self, grace_s: float = 1.0) -> int | None:
        """End the program: EOF, ``grace_s`` to exit by itself, then stopped (with what it started)."""
        self.exit_code = self.transport.close(grace_s)
        return self.exit_code


# --- the controller --------------------------------------------------------------------------------


