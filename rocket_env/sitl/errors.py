"""Errors of a SITL flight and how they quote the program's lines."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the error carries the partial flight and result; only their types are needed here
    from rocket_env.sim.simulate import Flight
    from rocket_env.sitl.runner import SitlResult

QUOTE_CHARS = 200  # a quoted line is cut to this many characters


# --- errors ------------------------------------------------------------------------------------


class SitlError(RuntimeError):
    """The flight program failed (S0-SITL-1): ``kind`` is ``malformed``, ``timeout``, ``exited``,
    ``handshake``, ``exception``, ``transport`` or ``limit`` (a line, the log or the plots passed
    their bound); ``line`` the offending line (or None);
    ``flight`` the flight up to the failure (None when nothing was flown) and ``result`` the
    partial :class:`SitlResult`."""

    def __init__(self, message: str, kind: str, line: str | None = None, t_s: float | None = None):
        super().__init__(message)
        self.kind = kind
        self.line = line
        self.t_s = t_s
        self.flight: Flight | None = None
        self.result: SitlResult | None = None


def quote(line: str | None) -> str:
    """``line`` quoted for an error message, cut to QUOTE_CHARS characters."""
    if line is None:
        return "(none)"
    s = line if len(line) <= QUOTE_CHARS else line[:QUOTE_CHARS] + f"... ({len(line)} characters)"
    return repr(s)


class TransportClosed(Exception):
    """The other end closed the link (the program exited, the serial port went away)."""


class TransportTimeout(Exception):
    """The other end did not take a line within the timeout (a program that does not read its stdin)."""


class LimitExceeded(Exception):
    """The program passed one of the SITL's bounds; the message names the limit, the value and the
    argument / flag that sets it (e.g. ``a line of more than 65536 bytes (max_line_bytes /
    --max-line-bytes)``)."""


MAX_LINE_BYTES = 64 * 1024
"""Default bound on one protocol line from the program (bytes, without the newline)."""
MAX_LOG_BYTES = 4 * 1024 * 1024
"""Default bound on the ``# log`` text kept in a flight's result (bytes, all lines together)."""
MAX_PLOT_POINTS = 2_000_000
"""Default bound on the ``P,NAME,VALUE`` points kept in a flight's result (all names together)."""


def line_limit(limit: int) -> LimitExceeded:
    """The error for a line longer than ``limit`` bytes."""
    return LimitExceeded(f"a line of more than {limit} bytes without a newline (the limit max_line_bytes / "
                         "--max-line-bytes)")
