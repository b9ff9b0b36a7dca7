"""Software in the loop: an external flight program flies the simulated rocket (S0-SITL-1, issue 8).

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
(:func:`rocket_env.envs.core._sense`: (a_b + g_B)/g0 from the full force model, saturating at the
same full scales); alt_m = altitude above the pad; theta_deg = pitch attitude (the seed's flight
computer integrates the gyro; ``R2`` gives the attitude so flight code can be checked against the
simulator's PID exactly); t_s = simulated time. Optional Gaussian noise (:class:`SensorNoise`)
comes from a seeded Generator the caller passes. Floats are written as Python ``repr`` (the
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
partial :class:`SitlResult`.
"""

from __future__ import annotations

import copy
import math
import os
import queue
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from rocket_env.config import Rocket, with_changes
from rocket_env.physics.constants import PAD_RELEASE_ALTITUDE_M
from rocket_env.physics.model import (
    MODE_NONE,
    P_GUST_PERIOD,
    P_MODE,
    P_NRED,
    P_RAIL_LEN,
    P_WIND,
    RocketModel,
    build_model,
)
from rocket_env.sim import N_STATE, S_ONPAD, S_ONRAIL, S_Q, S_SPOS, S_TH, S_VX, S_VZ, S_X, Flight, Observation

MODES = ("lockstep", "realtime")
QUOTE_CHARS = 200  # a quoted line is cut to this many characters
MAX_LINES_PER_TICK = 10_000


# --- errors ------------------------------------------------------------------------------------


class SitlError(RuntimeError):
    """The flight program failed (S0-SITL-1): ``kind`` is ``malformed``, ``timeout``, ``exited``,
    ``handshake``, ``exception`` or ``transport``; ``line`` the offending line (or None);
    ``flight`` the flight up to the failure (None when nothing was flown) and ``result`` the
    partial :class:`SitlResult`."""

    def __init__(self, message: str, kind: str, line: str | None = None, t_s: float | None = None):
        super().__init__(message)
        self.kind = kind
        self.line = line
        self.t_s = t_s
        self.flight: Flight | None = None
        self.result: SitlResult | None = None


class TransportClosed(Exception):
    """The other end closed the link (the program exited, the serial port went away)."""


def quote(line: str | None) -> str:
    """``line`` quoted for an error message, cut to QUOTE_CHARS characters."""
    if line is None:
        return "(none)"
    s = line if len(line) <= QUOTE_CHARS else line[:QUOTE_CHARS] + f"... ({len(line)} characters)"
    return repr(s)


def fmt(x: float) -> str:
    """A float as the protocol writes it: Python repr, exact on read-back (``%.17g``-safe)."""
    return repr(float(x))


# --- sensors -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorNoise:
    """Gaussian sensor-noise SDs (S0-SITL-1), SI: attitude (rad), gyro (rad/s), accelerometer (g,
    the sensor's own unit, as the env's ``accel_noise_sd_g``), barometric altitude (m)."""

    attitude_sd_rad: float = 0.0
    gyro_sd_rad_s: float = 0.0
    accel_sd_g: float = 0.0
    altitude_sd_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("attitude_sd_rad", "gyro_sd_rad_s", "accel_sd_g", "altitude_sd_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"SensorNoise: {name} = {v!r} must be a finite number >= 0")

    @property
    def any(self) -> bool:
        return any(v > 0.0 for v in (self.attitude_sd_rad, self.gyro_sd_rad_s, self.accel_sd_g, self.altitude_sd_m))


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


class LineTransport(Protocol):
    """Moves protocol lines (without their newline) between the simulator and the program."""

    description: str

    def send(self, line: str) -> None: ...

    def recv(self, timeout_s: float) -> str | None:
        """The next line, or None when none arrived within ``timeout_s``; raises TransportClosed."""
        ...

    def close(self, grace_s: float = 1.0) -> int | None:
        """End the link (stop the program); its exit code where there is one."""
        ...

    def exit_report(self) -> str:
        """Why the link closed, for error messages (e.g. 'exited with code 3')."""
        ...


_EOF = object()


def _next_line(lines: queue.Queue, timeout_s: float) -> str | None:
    """The next line a reader thread queued (None on timeout); TransportClosed after its EOF mark,
    which stays queued so later reads are closed too."""
    try:
        item = lines.get(timeout=max(timeout_s, 0.0))
    except queue.Empty:
        return None
    if item is _EOF:
        lines.put(_EOF)
        raise TransportClosed()
    return item


class ProcessTransport:
    """A flight program as a subprocess on pipes; its stdout lines and stderr tail are read by two
    daemon threads so that every wait has a timeout."""

    def __init__(self, argv: Sequence[str], cwd: str | os.PathLike | None = None, env: dict[str, str] | None = None,
                 stderr_lines: int = 20):
        if not argv:
            raise ValueError("SITL: no flight program given (e.g. rocket-env sitl -- ./flight_sitl)")
        self.argv = [str(a) for a in argv]
        self.description = " ".join(self.argv)
        try:
            self.proc = subprocess.Popen(self.argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         stderr=subprocess.PIPE, cwd=cwd, env=env)
        except OSError as exc:
            raise SitlError(f"SITL: cannot start the flight program {self.description!r}: {exc}", "exited") from None
        self._lines: queue.Queue = queue.Queue()
        self._stderr: deque[str] = deque(maxlen=stderr_lines)
        self._stdout_thread = threading.Thread(target=self._read_stdout, daemon=True)
        self._stdout_thread.start()
        self._stderr_thread = threading.Thread(target=self._read_stderr, daemon=True)
        self._stderr_thread.start()
        self._closed = False

    def _read_stdout(self) -> None:
        for raw in iter(self.proc.stdout.readline, b""):
            self._lines.put(raw.decode("utf-8", errors="replace").rstrip("\r\n"))
        self._lines.put(_EOF)

    def _read_stderr(self) -> None:
        for raw in iter(self.proc.stderr.readline, b""):
            self._stderr.append(raw.decode("utf-8", errors="replace").rstrip("\r\n"))

    def send(self, line: str) -> None:
        try:
            self.proc.stdin.write((line + "\n").encode("ascii"))
            self.proc.stdin.flush()
        except (BrokenPipeError, ValueError, OSError):
            raise TransportClosed() from None

    def recv(self, timeout_s: float) -> str | None:
        return _next_line(self._lines, timeout_s)

    def close(self, grace_s: float = 1.0) -> int | None:
        if not self._closed:
            self._closed = True
            try:
                self.proc.stdin.close()  # EOF on its stdin: the flight is over
            except OSError:
                pass
            try:
                self.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=0.5)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
            for thread, pipe in ((self._stdout_thread, self.proc.stdout), (self._stderr_thread, self.proc.stderr)):
                thread.join(timeout=0.5)
                if not thread.is_alive():  # a grandchild may still hold the pipe open
                    pipe.close()
        return self.proc.returncode

    def exit_code(self, wait_s: float = 1.0) -> int | None:
        try:
            return self.proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            return None

    @property
    def stderr_tail(self) -> str:
        self._stderr_thread.join(timeout=0.2)
        return "\n".join(self._stderr)

    def exit_report(self) -> str:
        code = self.exit_code()
        if code is None:
            what = "closed its stdout"
        elif code < 0:
            import signal

            try:
                what = f"was killed by signal {signal.Signals(-code).name} (exit code {code})"
            except ValueError:
                what = f"exited with code {code}"
        else:
            what = f"exited with code {code}"
        return what


class SerialTransport:
    """The protocol over a serial port with pyserial, for a real board (S0-SITL-1, 1 000 000 baud in
    the seed). Opening the port resets most Arduinos, so the handshake wait (the runner's
    ``startup_timeout_s``) should allow for the boot. Not tested on hardware."""

    def __init__(self, port: str, baudrate: int = 1_000_000, read_timeout_s: float = 0.05):
        try:
            import serial  # pyserial, optional
        except ImportError:
            raise ValueError("SITL over a serial port needs pyserial: pip install pyserial") from None
        self.description = f"serial {port} @ {baudrate} baud"
        try:
            self._ser = serial.Serial(port, baudrate, timeout=read_timeout_s)
        except Exception as exc:  # serial.SerialException and OS errors
            raise SitlError(f"SITL: cannot open {self.description}: {exc}", "transport") from None
        self._lines: queue.Queue = queue.Queue()
        self._error: str | None = None
        self._stop = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        buf = b""
        try:
            while not self._stop.is_set():
                chunk = self._ser.read(max(getattr(self._ser, "in_waiting", 0), 1))
                if not chunk:
                    continue
                buf += chunk
                while b"\n" in buf:
                    raw, buf = buf.split(b"\n", 1)
                    self._lines.put(raw.decode("ascii", errors="replace").rstrip("\r"))
        except Exception as exc:  # the port went away
            self._error = f"the serial link failed: {exc}"
        self._lines.put(_EOF)

    def send(self, line: str) -> None:
        try:
            self._ser.write((line + "\n").encode("ascii"))
        except Exception:
            raise TransportClosed() from None

    def recv(self, timeout_s: float) -> str | None:
        return _next_line(self._lines, timeout_s)

    def close(self, grace_s: float = 1.0) -> int | None:
        self._stop.set()
        try:
            self._ser.close()
        except Exception:
            pass
        return None

    def exit_report(self) -> str:
        return self._error or "the serial link closed"


# --- the flight program's side ------------------------------------------------------------------


@dataclass
class SitlRecord:
    """What the flight program said besides its commands: plotted variables and log lines."""

    plots: dict[str, tuple[list[float], list[float]]] = field(default_factory=dict)
    log: list[str] = field(default_factory=list)

    def plot(self, t_s: float, name: str, value: float) -> None:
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

    def close(self) -> int | None: ...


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

    def _recv(self, timeout_s: float, waiting: str) -> str:
        try:
            line = self.transport.recv(timeout_s)
        except TransportClosed:
            raise self._closed() from None
        if line is None:
            raise self._fail("timeout", f"no line within the {timeout_s:g} s timeout {self._where()}, waiting for "
                             f"{waiting}; last line received: {quote(self.last_line)}", self.last_line)
        self.last_line = line
        return line.strip()

    def _send(self, line: str) -> None:
        try:
            self.transport.send(line)
        except TransportClosed:
            raise self._closed() from None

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
            self.record.log.append(line[1:].strip())

    def _serve(self, line: str, sample: SensorSample | None) -> tuple[float, bool] | None:
        """Answer one line; the command it holds, if it is one. Raises SitlError on a bad line."""
        if line in ("R", "R2", "T"):
            if sample is None:  # realtime, before the first sample: the pad state
                raise self._fail("malformed", f"request {quote(line)} before the first sample {self._where()}")
            self._send(sample.seed_line() if line == "R" else sample.extended_line() if line == "R2"
                       else fmt(sample.t_s))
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
            self.record.plot(sample.t_s if sample is not None else self.t_s, parts[1].strip(), value)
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

    def close(self) -> int | None:
        self.exit_code = self.transport.close()
        return self.exit_code


# --- the controller --------------------------------------------------------------------------------


class _ParachuteStop(Exception):
    def __init__(self, tick: int):
        self.tick = tick


class SitlController:
    """Controller (protocol of :func:`rocket_env.sim.simulate`, N = 1) whose commands come from a
    flight program (S0-SITL-1): at each flight-computer tick it samples the sensors from the true
    state and exchanges them for the program's servo command, which it converts to the mount or
    fin angle the simulator takes (servo angle / N_red, S0-CTRL-6, S0-ACT-9).

    ``p`` is the rocket's parameter row and ``gusts`` the gust sequence the simulation flies
    (:func:`run_sitl` reproduces it from a copy of the Generator), so the accelerometer sees the
    same wind as the physics.
    """

    def __init__(self, link: FlightLink, model: RocketModel, p: np.ndarray, gusts: np.ndarray,
                 noise: SensorNoise | None = None, noise_rng: np.random.Generator | None = None,
                 mode: str = "lockstep"):
        if mode not in MODES:
            raise ValueError(f"SITL: mode = {mode!r}; allowed: {', '.join(MODES)}")
        self.noise = noise or SensorNoise()
        if self.noise.any and noise_rng is None:
            raise ValueError("SITL: sensor noise is on, so pass noise_rng=np.random.default_rng(seed)")
        if mode == "realtime" and not isinstance(link, LineProgram):
            raise ValueError("SITL: realtime mode needs a line-protocol program (a Python flight module runs in "
                             "simulated time only)")
        self.link, self.model, self.mode = link, model, mode
        self.p = np.ascontiguousarray(p, dtype=np.float64)
        self.gust = np.ascontiguousarray(gusts, dtype=np.float64)
        self.noise_rng = noise_rng
        self.sd = np.array([self.noise.attitude_sd_rad, self.noise.gyro_sd_rad_s, self.noise.accel_sd_g,
                            self.noise.accel_sd_g])
        self.nred = float(self.p[P_NRED])
        self.period_s = model.rocket.simulation.controller_dt_s
        self.reset(1)

    def reset(self, n: int) -> None:
        if n != 1:
            raise ValueError(f"SITL flies one rocket at a time (n = {n})")
        self.tick = 0
        self.on_pad = True
        self.on_rail = self.p[P_RAIL_LEN] > 0.0
        self.rows: list[tuple[float, ...]] = []  # t, sensed theta, q, acc x, acc z, alt, wind, servo cmd, chute
        self.commands: list[float] = []  # actuator command (rad, before the reduction) per tick
        self.latest: SensorSample | None = None
        self.t0_wall: float | None = None
        self.max_lag_s = 0.0

    def sample(self, obs: Observation) -> tuple[SensorSample, float]:
        """The sensor sample at this tick (and the wind it saw), from the true state (S0-SITL-1)."""
        from rocket_env.envs.core import _sense
        from rocket_env.sim import _wind_at

        x = float(obs.altitude_m[0])
        th = float(obs.theta_rad[0])
        # the pad and rail flags, as the kernel clears them (S0-RUN-1): on the rail the rocket moves
        # along its fixed axis, so its distance from the pad is x / cos(theta)
        if self.on_rail and x / max(math.cos(th), 1e-12) >= self.p[P_RAIL_LEN]:
            self.on_rail = False
            self.on_pad = False
        if self.on_pad and x > PAD_RELEASE_ALTITUDE_M:
            self.on_pad = False
        st = np.zeros(N_STATE)
        st[S_X], st[S_VX], st[S_VZ], st[S_TH], st[S_Q] = x, obs.vx_m_s[0], obs.vz_m_s[0], th, obs.q_rad_s[0]
        st[S_SPOS] = float(obs.actuator_rad[0]) * self.nred if self.p[P_MODE] != MODE_NONE else 0.0
        st[S_ONPAD], st[S_ONRAIL] = float(self.on_pad), float(self.on_rail)
        nz = self.noise_rng.standard_normal(5) if self.noise.any else np.zeros(5)
        h = np.empty(4)
        m = self.model
        _sense(st, self.p, self.gust, float(obs.t_s), nz[:4], self.sd, 0.0, m.components, m.fins, m.pitch_damping,
               m.motor_t, m.motor_f, m.motor_impulse, m.cd_mach, h)
        alt = x + self.noise.altitude_sd_m * nz[4]
        wind = float(_wind_at(float(obs.t_s), self.p, self.gust, float(self.p[P_WIND])))
        return SensorSample(float(obs.t_s), float(h[0]), float(h[1]), float(h[2]), float(h[3]), alt), wind

    def act(self, obs: Observation) -> np.ndarray:
        """Sample, exchange with the program, return the actuator command (rad, before the reduction)."""
        tick = self.tick
        t = float(obs.t_s)
        if self.mode == "realtime":
            now = time.monotonic()
            if self.t0_wall is None:
                self.t0_wall = now - t
            deadline = self.t0_wall + t
            self.max_lag_s = max(self.max_lag_s, now - deadline)
            servo_rad, chute = self.link.serve_until(deadline, tick, t, self.latest)
            sample, wind = self.sample(obs)
            self.latest = sample
        else:
            sample, wind = self.sample(obs)
            servo_rad, chute = self.link.exchange(tick, sample)
        self.rows.append((t, sample.theta_rad, sample.q_rad_s, sample.acc_x_g, sample.acc_z_g, sample.altitude_m,
                          wind, servo_rad, float(chute)))
        self.tick += 1
        if chute:
            raise _ParachuteStop(tick)
        cmd = servo_rad / self.nred  # servo angle -> mount / fin angle (S0-ACT-9)
        self.commands.append(cmd)
        return np.array([cmd])


class _Replay:
    """The commands a SITL flight received, flown again to rebuild the flight up to a stop."""

    def __init__(self, commands: Sequence[float]):
        self.commands = list(commands)
        self.k = 0

    def reset(self, n: int) -> None:
        self.k = 0

    def act(self, obs: Observation) -> np.ndarray:
        c = self.commands[self.k]
        self.k += 1
        return np.array([c])


# --- results and the runner ---------------------------------------------------------------------

SENSOR_COLUMNS = ("t_s", "theta_rad", "q_rad_s", "acc_x_g", "acc_z_g", "altitude_m", "wind_m_s", "servo_cmd_rad",
                  "parachute")


@dataclass
class SitlResult:
    """A SITL flight: the simulator's :class:`~rocket_env.sim.Flight`, what the program was sent and
    answered at each tick (``ticks``: SENSOR_COLUMNS, SI), its plotted variables and log lines."""

    flight: Flight | None
    rocket: Rocket
    program: str
    mode: str
    period_s: float
    stop_reason: str
    ticks: dict[str, np.ndarray]
    plots: dict[str, tuple[np.ndarray, np.ndarray]]
    log: list[str]
    exit_code: int | None = None
    stderr_tail: str = ""
    max_lag_s: float = 0.0

    def summary(self) -> dict[str, Any]:
        """The flight summary (:meth:`Flight.summary`) with the SITL stop reason."""
        if self.flight is None:
            return {"stop_reason": self.stop_reason}
        s = self.flight.summary(0)
        s["stop_reason"] = self.stop_reason
        return s


def _as_link(program: Any, timeout_s: float, startup_timeout_s: float) -> FlightLink:
    if isinstance(program, LineProgram):
        return program
    if hasattr(program, "setup") and hasattr(program, "loop"):
        from rocket_env.sitl_python import PythonFlight

        return PythonFlight(program)
    if hasattr(program, "open") and hasattr(program, "exchange"):
        return program
    if hasattr(program, "send") and hasattr(program, "recv"):
        return LineProgram(program, timeout_s, startup_timeout_s)
    if isinstance(program, str | os.PathLike):
        program = [program]
    if isinstance(program, Sequence):
        return LineProgram(ProcessTransport(program), timeout_s, startup_timeout_s)
    raise TypeError(f"SITL: cannot fly {program!r}: give a command line (list of str), a LineTransport, "
                    "or a flight module with setup()/loop()")


def _with_period(rocket: Rocket, period_s: float | None) -> Rocket:
    """The rocket flown at the program's own loop period (lock-step), checked against the physics step."""
    sim = rocket.simulation
    if period_s is None or abs(period_s - sim.controller_dt_s) <= 1e-12:
        return rocket
    ratio = period_s / sim.physics_dt_s
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
        raise SitlError(f"SITL: the program's loop period {period_s * 1e6:g} us is not a whole multiple of the "
                        f"physics step {sim.physics_dt_s * 1e6:g} us", "handshake")
    return with_changes(rocket, simulation={"controller_dt_s": period_s})


def run_sitl(
    rocket: Rocket | RocketModel,
    program: Sequence[str] | LineTransport | FlightLink | Any,
    *,
    rng: np.random.Generator | None = None,
    noise: SensorNoise | None = None,
    noise_rng: np.random.Generator | None = None,
    mode: str = "lockstep",
    timeout_s: float = 5.0,
    startup_timeout_s: float = 10.0,
    duration_s: float | None = None,
    params: dict[str, Any] | None = None,
) -> SitlResult:
    """Fly ``rocket`` with a flight program in the loop (S0-SITL-1); see the module docstring.

    ``program``: a command line (``["./flight_sitl"]``), a :class:`LineTransport` (e.g.
    :class:`SerialTransport`), or a Python flight module / object with ``setup(api)`` and
    ``loop(api)`` (:mod:`rocket_env.sitl_python`). ``rng`` seeds the gusts exactly as
    :func:`~rocket_env.sim.simulate` (the same Generator state flies the same flight with the
    Python PID); ``noise`` / ``noise_rng`` add sensor noise. Raises :class:`SitlError` (with
    ``err.flight`` kept up to the failure) when the program misbehaves.
    """
    from rocket_env.sim import draw_gusts, simulate

    if mode not in MODES:
        raise ValueError(f"SITL: mode = {mode!r}; allowed: {', '.join(MODES)}")
    base = rocket.rocket if isinstance(rocket, RocketModel) else rocket
    if base.actuator.kind == "none":
        raise ValueError(f"SITL: rocket {base.name!r} has no actuator (actuator.kind = 'none') to fly")
    link = _as_link(program, timeout_s, startup_timeout_s)
    record = SitlRecord()
    ctl: SitlController | None = None
    flown: Rocket = base
    period = base.simulation.controller_dt_s
    try:
        try:
            declared = link.open(record)
            if mode == "lockstep":
                flown = _with_period(base, declared)
            model = rocket if isinstance(rocket, RocketModel) and flown is base else build_model(flown)
            period = flown.simulation.controller_dt_s
            duration = flown.simulation.duration_s if duration_s is None else float(duration_s)
            p = model.batch_params(1, **(params or {}))
            sd = flown.environment.gust_sd_m_s
            if sd > 0.0 and rng is None:
                raise ValueError("SITL: gusts are on (gust SD > 0), so pass rng=np.random.default_rng(seed)")
            replay_rng = copy.deepcopy(rng)
            # the gusts simulate() will draw, drawn from a copy of the same Generator state
            gusts = (draw_gusts(copy.deepcopy(rng), 1, duration, float(p[0, P_GUST_PERIOD]), sd)[0] if sd > 0.0
                     else np.zeros(1))
            ctl = SitlController(link, model, p[0], gusts, noise, noise_rng, mode)
            stop = "duration"
            try:
                flight = simulate(model, ctl, n=1, rng=rng, params=params, duration_s=duration)
                stop = flight.stop_reason(0)
            except _ParachuteStop as chute:
                flight = _replay(model, ctl, chute.tick, replay_rng, params)
                stop = "parachute"
        except SitlError as err:
            err.flight = None
            if ctl is not None and ctl.commands:
                err.flight = _replay(model, ctl, len(ctl.commands), replay_rng, params)
            err.result = _result(err.flight, flown, link, mode, period, "error: " + err.kind, ctl, record)
            raise
    finally:
        exit_code = link.close()
        if err_result := getattr(sys.exc_info()[1], "result", None):
            _finish(err_result, link, exit_code)
    return _finish(_result(flight, flown, link, mode, period, stop, ctl, record), link, exit_code)


def _finish(res: SitlResult, link: FlightLink, exit_code: int | None) -> SitlResult:
    res.exit_code = exit_code
    if isinstance(link, LineProgram) and isinstance(link.transport, ProcessTransport):
        res.stderr_tail = link.transport.stderr_tail
    return res


def _replay(model: RocketModel, ctl: SitlController, ticks: int, rng: np.random.Generator | None,
            params: dict[str, Any] | None) -> Flight | None:
    """The flight up to tick ``ticks`` (the state at t = ticks x period), flown again with the
    commands the program sent; bit-identical to the interrupted run."""
    from rocket_env.sim import simulate

    if ticks <= 0:
        return None
    return simulate(model, _Replay(ctl.commands[:ticks]), n=1, rng=rng, params=params,
                    duration_s=ticks * model.rocket.simulation.controller_dt_s)


def _result(flight: Flight | None, rocket: Rocket, link: FlightLink, mode: str, period: float, stop: str,
            ctl: SitlController | None, record: SitlRecord) -> SitlResult:
    rows = np.array(ctl.rows, dtype=np.float64).reshape(-1, len(SENSOR_COLUMNS)) if ctl is not None else \
        np.zeros((0, len(SENSOR_COLUMNS)))
    ticks = {name: rows[:, j].copy() for j, name in enumerate(SENSOR_COLUMNS)}
    plots = {k: (np.array(ts), np.array(vs)) for k, (ts, vs) in record.plots.items()}
    return SitlResult(flight=flight, rocket=rocket, program=link.description, mode=mode, period_s=period,
                      stop_reason=stop, ticks=ticks, plots=plots, log=list(record.log),
                      max_lag_s=ctl.max_lag_s if ctl is not None else 0.0)


__all__ = [
    "LineProgram", "LineTransport", "MODES", "ProcessTransport", "SensorNoise", "SensorSample", "SerialTransport",
    "SitlController", "SitlError", "SitlRecord", "SitlResult", "TransportClosed", "run_sitl",
]
