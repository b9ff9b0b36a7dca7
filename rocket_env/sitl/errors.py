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


def quote(line: str | None) -> str:
    """``line`` quoted for an error message, cut to QUOTE_CHARS characters."""
    if line is None:
        return "(none)"
    s = line if len(line) <= QUOTE_CHARS else line[:QUOTE_CHARS] + f"... ({len(line)} characters)"
    return repr(s)


class TransportClosed(Exception):
    """The other end closed the link (the program exited, the serial port went away)."""
