"""Line transports to a flight program: a child process's pipes or a serial port.

Both read through one line-queue reader thread, so a program that goes quiet is detected with a
timeout, and both expose the :class:`LineTransport` protocol that
:class:`rocket_env.sitl.protocol.LineProgram` drives.
"""

from __future__ import annotations

import os
import queue
import subprocess
import threading
from collections import deque
from collections.abc import Sequence
from typing import IO, Protocol

from rocket_env.sitl.errors import SitlError, TransportClosed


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
        # all three are PIPE above, so Popen opened all three
        assert self.proc.stdin is not None and self.proc.stdout is not None and self.proc.stderr is not None
        self._to_program: IO[bytes] = self.proc.stdin
        self._from_program: IO[bytes] = self.proc.stdout
        self._program_errors: IO[bytes] = self.proc.stderr
        self._lines: queue.Queue = queue.Queue()
        self._stderr: deque[str] = deque(maxlen=stderr_lines)
        self._stdout_thread = threading.Thread(target=self._read_stdout, daemon=True)
        self._stdout_thread.start()
        self._stderr_thread = threading.Thread(target=self._read_stderr, daemon=True)
        self._stderr_thread.start()
        self._closed = False

    def _read_stdout(self) -> None:
        for raw in iter(self._from_program.readline, b""):
            self._lines.put(raw.decode("utf-8", errors="replace").rstrip("\r\n"))
        self._lines.put(_EOF)

    def _read_stderr(self) -> None:
        for raw in iter(self._program_errors.readline, b""):
            self._stderr.append(raw.decode("utf-8", errors="replace").rstrip("\r\n"))

    def send(self, line: str) -> None:
        try:
            self._to_program.write((line + "\n").encode("ascii"))
            self._to_program.flush()
        except (BrokenPipeError, ValueError, OSError):
            raise TransportClosed() from None

    def recv(self, timeout_s: float) -> str | None:
        return _next_line(self._lines, timeout_s)

    def close(self, grace_s: float = 1.0) -> int | None:
        if not self._closed:
            self._closed = True
            try:
                self._to_program.close()  # EOF on its stdin: the flight is over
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
            pipes = ((self._stdout_thread, self._from_program), (self._stderr_thread, self._program_errors))
            for thread, pipe in pipes:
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


