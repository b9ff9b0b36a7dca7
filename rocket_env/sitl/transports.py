"""Line transports to a flight program: a child process's pipes or a serial port.

Both expose the :class:`LineTransport` protocol that :class:`rocket_env.sitl.protocol.LineProgram`
drives, with a deadline on every wait in both directions (a program that goes quiet, or stops
reading what it is sent, is detected within the timeout) and a bound on the length of one line
(a program that prints without newlines is stopped before its output fills the memory).
"""

from __future__ import annotations

import os
import queue
import selectors
import signal
import subprocess
import threading
import time
from collections import deque
from collections.abc import Sequence
from typing import Protocol

from rocket_env.sitl.errors import MAX_LINE_BYTES, SitlError, TransportClosed, TransportTimeout, line_limit


class LineTransport(Protocol):
    """Moves protocol lines (without their newline) between the simulator and the program."""

    description: str

    def send(self, line: str, timeout_s: float | None = None) -> None:
        """Send one line; raises TransportClosed, or TransportTimeout when the other end has not
        taken it within ``timeout_s`` (None: wait as long as it takes)."""
        ...

    def recv(self, timeout_s: float) -> str | None:
        """The next line, or None when none arrived within ``timeout_s``; raises TransportClosed,
        or :class:`~rocket_env.sitl.errors.LimitExceeded` for a line over the transport's bound."""
        ...

    def close(self, grace_s: float = 1.0) -> int | None:
        """End the link (stop the program, after ``grace_s`` to exit by itself); its exit code where there is one."""
        ...

    def exit_report(self) -> str:
        """Why the link closed, for error messages (e.g. 'exited with code 3')."""
        ...


_EOF = object()
_TOO_LONG = object()


def _positive_int(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"SITL: {name} = {value!r}; allowed: a whole number of bytes > 0")
    return value


def _next_line(lines: queue.Queue, timeout_s: float, max_line_bytes: int) -> str | None:
    """The next line a reader thread queued (None on timeout); TransportClosed after its EOF mark,
    which stays queued so later reads are closed too (likewise the too-long mark)."""
    try:
        item = lines.get(timeout=max(timeout_s, 0.0))
    except queue.Empty:
        return None
    if item is _EOF or item is _TOO_LONG:
        lines.put(item)
        if item is _TOO_LONG:
            raise line_limit(max_line_bytes)
        raise TransportClosed()
    return item


class ProcessTransport:
    """A flight program as a subprocess on pipes, in a process group of its own.

    All three pipes are non-blocking and every wait goes through a selector with a deadline, so a
    program that goes quiet (:meth:`recv`) or stops reading its stdin (:meth:`send`) is detected
    within the timeout. Stdout is read in chunks into at most ``max_line_bytes`` of pending line;
    stderr is drained whenever the transport waits and only its last ``stderr_bytes`` are kept.
    The program starts a new session (``start_new_session``), so :meth:`close` ends it together
    with every process it started (a shell script's ``sleep``): SIGTERM to the group, SIGKILL
    after ``kill_grace_s``.
    """

    CHUNK = 64 * 1024
    POLL_S = 0.05  # how often a wait checks whether the program itself has exited

    def __init__(self, argv: Sequence[str], cwd: str | os.PathLike | None = None, env: dict[str, str] | None = None,
                 stderr_lines: int = 20, max_line_bytes: int = MAX_LINE_BYTES, stderr_bytes: int = 8192,
                 kill_grace_s: float = 0.2):
        if not argv:
            raise ValueError("SITL: no flight program given (e.g. rocket-env sitl -- ./flight_sitl)")
        self.max_line_bytes = _positive_int("max_line_bytes", max_line_bytes)
        self.argv = [str(a) for a in argv]
        self.description = " ".join(self.argv)
        self.stderr_lines, self.stderr_bytes, self.kill_grace_s = stderr_lines, stderr_bytes, kill_grace_s
        try:
            self.proc = subprocess.Popen(self.argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         stderr=subprocess.PIPE, cwd=cwd, env=env, bufsize=0,
                                         start_new_session=True)
        except OSError as exc:
            raise SitlError(f"SITL: cannot start the flight program {self.description!r}: {exc}", "exited") from None
        self.pgid = self.proc.pid  # a new session: the program leads its own process group
        # all three are PIPE above, so Popen opened all three
        assert self.proc.stdin is not None and self.proc.stdout is not None and self.proc.stderr is not None
        self._stdin, self._stdout, self._stderr_pipe = self.proc.stdin, self.proc.stdout, self.proc.stderr
        self._in, self._out, self._err = self._stdin.fileno(), self._stdout.fileno(), self._stderr_pipe.fileno()
        for fd in (self._in, self._out, self._err):
            os.set_blocking(fd, False)
        self._lines: deque = deque()  # complete lines read, not yet returned (then _EOF / _TOO_LONG)
        self._partial = bytearray()  # stdout after its last newline, at most max_line_bytes
        self._stderr = bytearray()  # the last stderr_bytes of stderr
        self._rsel = selectors.DefaultSelector()
        self._rsel.register(self._out, selectors.EVENT_READ)
        self._rsel.register(self._err, selectors.EVENT_READ)
        self._wsel = selectors.DefaultSelector()
        self._wsel.register(self._in, selectors.EVENT_WRITE)
        self._wsel.register(self._err, selectors.EVENT_READ)
        self._out_open = self._err_open = True
        self._closed = False

    # reading --------------------------------------------------------------------------------------
    def _read_stdout(self) -> bool:
        """Read one chunk of stdout into lines; False when nothing was there."""
        try:
            chunk = os.read(self._out, self.CHUNK)
        except BlockingIOError:
            return False
        except OSError:
            chunk = b""
        if not chunk:
            if self._partial:
                self._lines.append(self._decode(bytes(self._partial)))
                self._partial.clear()
            self._stop_stdout(_EOF)
            return True
        self._partial += chunk
        *complete, rest = self._partial.split(b"\n")
        for raw in complete:
            if len(raw) > self.max_line_bytes:
                self._stop_stdout(_TOO_LONG)
                return True
            self._lines.append(self._decode(raw))
        self._partial = bytearray(rest)
        if len(self._partial) > self.max_line_bytes:  # no newline in sight: stop before it fills the memory
            self._stop_stdout(_TOO_LONG)
        return True

    @staticmethod
    def _decode(raw: bytes | bytearray) -> str:
        return raw.decode("utf-8", errors="replace").rstrip("\r")

    def _stop_stdout(self, mark: object) -> None:
        if self._out_open:
            self._out_open = False
            self._rsel.unregister(self._out)
            self._partial.clear()
            self._lines.append(mark)

    def _read_stderr(self, max_chunks: int = 16) -> None:
        """Drain what stderr holds (at most ``max_chunks`` reads, so a flood cannot hold the caller)."""
        if not self._err_open:
            return
        for _ in range(max_chunks):
            try:
                chunk = os.read(self._err, self.CHUNK)
            except BlockingIOError:
                return
            except OSError:
                chunk = b""
            if not chunk:
                self._err_open = False
                self._rsel.unregister(self._err)
                self._wsel.unregister(self._err)
                return
            self._stderr += chunk
            if len(self._stderr) > self.stderr_bytes:
                del self._stderr[: len(self._stderr) - self.stderr_bytes]

    def _wait(self, sel: selectors.BaseSelector, timeout_s: float) -> bool:
        """One selector wait (stderr drained on the way); True when the pipe the caller waits on is ready."""
        ready = False
        for key, _ in sel.select(max(timeout_s, 0.0)) if sel.get_map() else ():
            if key.fd == self._err:
                self._read_stderr()
            else:
                ready = True
        return ready

    def recv(self, timeout_s: float) -> str | None:
        deadline = time.monotonic() + max(timeout_s, 0.0)
        while True:
            if self._lines:
                item = self._lines[0]
                if item is _TOO_LONG:
                    raise line_limit(self.max_line_bytes)
                if item is _EOF:
                    raise TransportClosed()
                return self._lines.popleft()
            remaining = deadline - time.monotonic()
            if self._wait(self._rsel, min(max(remaining, 0.0), self.POLL_S)):  # at least one look
                self._read_stdout()
            elif self.proc.poll() is not None and not self._read_stdout():
                # the program has exited and said nothing more; a process it started may still hold
                # its stdout open, but the flight program itself is gone
                self._stop_stdout(_EOF)
            elif remaining <= 0.0:
                return None

    # writing --------------------------------------------------------------------------------------
    def send(self, line: str, timeout_s: float | None = None) -> None:
        data = memoryview((line + "\n").encode("ascii"))
        deadline = None if timeout_s is None else time.monotonic() + max(timeout_s, 0.0)
        while data:
            try:
                data = data[os.write(self._in, data):]
                continue
            except BlockingIOError:
                pass
            except (BrokenPipeError, ValueError, OSError):
                raise TransportClosed() from None
            if self.proc.poll() is not None:
                raise TransportClosed()
            remaining = self.POLL_S if deadline is None else deadline - time.monotonic()
            if remaining <= 0.0:
                raise TransportTimeout()
            self._wait(self._wsel, min(remaining, self.POLL_S))

    # ending ---------------------------------------------------------------------------------------
    def close(self, grace_s: float = 1.0) -> int | None:
        """EOF on the program's stdin (the flight is over), ``grace_s`` for it to exit, then its
        whole process group ended; the program's exit code."""
        if not self._closed:
            self._closed = True
            try:
                self._stdin.close()
            except OSError:
                pass
            try:
                self.proc.wait(timeout=max(grace_s, 0.0))
            except subprocess.TimeoutExpired:
                pass
            self._end_group()
            self.proc.wait()
            self._read_stderr()
            for sel in (self._rsel, self._wsel):
                sel.close()
            self._stdout.close()
            self._stderr_pipe.close()
        return self.proc.returncode

    def _end_group(self) -> None:
        """SIGTERM to the program's process group, SIGKILL to what is left after ``kill_grace_s``."""
        try:
            os.killpg(self.pgid, signal.SIGTERM)
        except (ProcessLookupError, PermissionError):
            return  # nothing left of the group
        deadline = time.monotonic() + self.kill_grace_s
        while time.monotonic() < deadline:
            self.proc.poll()  # reap the program itself
            try:
                os.killpg(self.pgid, 0)
            except (ProcessLookupError, PermissionError):
                return
            time.sleep(0.005)
        try:
            os.killpg(self.pgid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass

    def exit_code(self, wait_s: float = 0.5) -> int | None:
        try:
            return self.proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            return None

    @property
    def stderr_tail(self) -> str:
        """The last ``stderr_lines`` lines of the program's stderr (of at most ``stderr_bytes``)."""
        if not self._closed:
            self._read_stderr()
        lines = self._stderr.decode("utf-8", errors="replace").splitlines()
        return "\n".join(line.rstrip("\r") for line in lines[-self.stderr_lines:])

    def exit_report(self) -> str:
        code = self.exit_code()
        if code is None:
            what = "closed its stdout"
        elif code < 0:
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

    def __init__(self, port: str, baudrate: int = 1_000_000, read_timeout_s: float = 0.05,
                 max_line_bytes: int = MAX_LINE_BYTES):
        try:
            import serial  # pyserial, optional
        except ImportError:
            raise ValueError("SITL over a serial port needs pyserial: pip install pyserial") from None
        self.max_line_bytes = _positive_int("max_line_bytes", max_line_bytes)
        self._write_timeout_error = getattr(serial, "SerialTimeoutException", ())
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
                *complete, buf = (buf + chunk).split(b"\n")
                for raw in complete:
                    if len(raw) > self.max_line_bytes:
                        break
                    self._lines.put(raw.decode("ascii", errors="replace").rstrip("\r"))
                else:
                    if len(buf) <= self.max_line_bytes:
                        continue
                self._lines.put(_TOO_LONG)  # stays queued: every later read reports it
                return
        except Exception as exc:  # the port went away
            self._error = f"the serial link failed: {exc}"
        self._lines.put(_EOF)

    def send(self, line: str, timeout_s: float | None = None) -> None:
        try:
            self._ser.write_timeout = timeout_s
            self._ser.write((line + "\n").encode("ascii"))
        except self._write_timeout_error:
            raise TransportTimeout() from None
        except Exception:
            raise TransportClosed() from None

    def recv(self, timeout_s: float) -> str | None:
        return _next_line(self._lines, timeout_s, self.max_line_bytes)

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


