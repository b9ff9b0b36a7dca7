"""Solid-motor thrust curves: RASP ``.eng`` and thrustcurve.org CSV files (S0-RUN-2).

A :class:`Motor` holds a thrust table ``(time_s, thrust_n)`` in seconds since ignition and newtons,
and the curve rule is (S0-RUN-2):

* thrust is exactly 0 before ignition (``t < 0``) and after burnout (``t > burn_time_s``);
* inside ``[0, burn_time_s]`` it is the linear interpolation of the table, with no hidden floor;
* ``burn_time_s`` is the last table time. The thrustcurve.org CSV README says "after the last row
  the motor has burnt out", so nothing is appended after the last row: if that row's thrust is not
  zero the curve steps to zero just after it (all six shipped motors end at zero thrust);
* thrust before the first row is zero, so a table whose first row lies at ``t > 0`` gets a
  ``(0, 0)`` point prepended. A first row at ``t = 0`` is kept as the file gives it (the AeroTech
  E15W file starts at 0.029 N), so ``time_s[0] == 0.0`` always and ``thrust_n[0]`` is 0 unless the
  file itself gives a row at ``t = 0``;
* impulse is the exact integral of that piecewise-linear curve, and the propellant burnt is in
  proportion to the impulse delivered (``burnt_fraction``).

The simulator's compiled core reproduces thrust and burnt fraction from ``time_s``, ``thrust_n``
and :meth:`Motor.cumulative_impulse_table` (``I[0] = 0``,
``I[i] = I[i-1] + (F[i-1] + F[i]) / 2 * (t[i] - t[i-1])``); inside segment ``i`` the impulse is
``I[i] + F[i] dt + (F[i+1] - F[i]) / (t[i+1] - t[i]) dt^2 / 2``.

RASP format: ``;`` comment lines, a header ``NAME DIAMETER_MM LENGTH_MM DELAYS PROPELLANT_KG
TOTAL_KG MAKER`` (exactly 7 fields; delays like ``3-5-7``, ``0`` or ``P``), then ``time thrust``
rows, optionally followed by ``;`` comments. One extension: a header field may be ``-`` for a
figure that is not published (or could not be sourced): diameter and length then read as 0.0,
masses as ``None`` and delays as ``""``. Such a file is not readable by other RASP readers.
:func:`read_eng` reads a single-motor file (a rocket's ``[motor] file``); :func:`read_eng_all` reads
a motor library of many entries, and :func:`find_motor` looks a motor up by maker and designation
in libraries and the built-in motors.

thrustcurve.org CSV: quoted ``"key:","value"`` lines (``motor``, ``contributor``, ``details``), a
blank line, a ``"Time (s)","Thrust (N)"`` header, then ``time,thrust`` rows. It carries no masses
(``None``), no delays (``""``) and no dimensions: diameter and length are 0.0, meaning unknown.

Every problem with a file raises :class:`MotorFileError` naming the file path, the line number
where there is one, the offending value and what is allowed. Values are held to the plausibility
limits of :data:`rocket_env.validate.PLAUSIBLE`: thrust <= 50 kN, times <= 60 s, diameter <= 0.5 m,
length <= 5 m, masses <= 100 kg.
"""

from __future__ import annotations

import csv
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rocket_env.validate import PLAUSIBLE

__all__ = [
    "BUILTIN_MOTOR_DIR",
    "Motor",
    "MotorFileError",
    "builtin_motors",
    "load_motor",
    "MANUFACTURER_ALIASES",
    "eng_text",
    "find_motor",
    "read_eng",
    "read_eng_all",
    "read_motor",
    "read_thrustcurve_csv",
]

BUILTIN_MOTOR_DIR = Path(__file__).resolve().parent.parent / "data" / "motors"
"""Folder of the built-in motor files (``rocket_env/data/motors``)."""

_READERS_BY_SUFFIX = (".eng", ".csv")
_UNKNOWN = "-"
_DELAYS_RE = re.compile(r"^(P|\d+(\.\d+)?([-,]\d+(\.\d+)?)*([-,]P)?)$", re.IGNORECASE)
_COMMON_NAME_RE = re.compile(r"[A-O]\d+", re.IGNORECASE)


class MotorFileError(ValueError):
    """A motor file is missing or holds a value that is not allowed (S0-RUN-2)."""


ArrayLike = float | np.ndarray


# ---------------------------------------------------------------------------------------------
# Motor
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Motor:
    """A solid motor's thrust curve and catalogue data, in SI units (S0-RUN-2).

    ``time_s`` (s since ignition) starts at 0.0 and is strictly increasing; ``thrust_n`` (N) is
    >= 0. Both are read-only float64 arrays. ``diameter_m`` and ``length_m`` are 0.0 when unknown
    (CSV files), the masses ``None``. ``source`` is the file the motor was read from.
    """

    name: str
    manufacturer: str
    diameter_m: float
    length_m: float
    delays: str
    propellant_mass_kg: float | None
    total_mass_kg: float | None
    time_s: np.ndarray
    thrust_n: np.ndarray
    source: str
    _impulse: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        src = self.source or "<motor>"
        t = np.array(self.time_s, dtype=np.float64).reshape(-1)
        f = np.array(self.thrust_n, dtype=np.float64).reshape(-1)
        if t.shape != f.shape or t.size == 0:
            raise MotorFileError(
                f"{src}: time and thrust tables have {t.size} and {f.size} values; "
                "they must have the same, non-zero length"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(f))):
            raise MotorFileError(f"{src}: the thrust table holds NaN or inf; values must be finite")
        if t[0] < 0.0:
            raise MotorFileError(f"{src}: first time {float(t[0])!r} s is negative; time must be >= 0")
        if np.any(np.diff(t) <= 0.0):
            i = int(np.argmax(np.diff(t) <= 0.0)) + 1
            raise MotorFileError(
                f"{src}: time {float(t[i])!r} s follows {float(t[i - 1])!r} s; "
                "time must be strictly increasing"
            )
        if np.any(f < 0.0):
            i = int(np.argmax(f < 0.0))
            raise MotorFileError(f"{src}: thrust {float(f[i])!r} N is negative; thrust must be >= 0")
        if t[0] > 0.0:  # thrust before the first row is zero
            t = np.concatenate(([0.0], t))
            f = np.concatenate(([0.0], f))
        impulse = np.concatenate(([0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(t))))
        if not impulse[-1] > 0.0:
            raise MotorFileError(
                f"{src}: total impulse {float(impulse[-1])!r} N s (thrust is zero throughout); "
                "a motor needs a positive total impulse"
            )
        for name, value in (("diameter", self.diameter_m), ("length", self.length_m)):
            if not (math.isfinite(value) and value >= 0.0):
                raise MotorFileError(f"{src}: {name} {value!r} m is not allowed; it must be finite and >= 0")
        for name, mass in (("propellant mass", self.propellant_mass_kg), ("total mass", self.total_mass_kg)):
            if mass is not None and not (math.isfinite(mass) and mass >= 0.0):
                raise MotorFileError(f"{src}: {name} {mass!r} kg is not allowed; it must be finite and >= 0")
        if (
            self.propellant_mass_kg is not None
            and self.total_mass_kg is not None
            and self.propellant_mass_kg > self.total_mass_kg
        ):
            raise MotorFileError(
                f"{src}: propellant mass {self.propellant_mass_kg!r} kg exceeds total mass "
                f"{self.total_mass_kg!r} kg; propellant must be <= total"
            )
        for arr in (t, f, impulse):
            arr.setflags(write=False)
        object.__setattr__(self, "time_s", t)
        object.__setattr__(self, "thrust_n", f)
        object.__setattr__(self, "_impulse", impulse)

    def _key(self) -> tuple[object, ...]:
        return (
            self.name, self.manufacturer, self.diameter_m, self.length_m, self.delays,
            self.propellant_mass_kg, self.total_mass_kg, self.source,
            self.time_s.tobytes(), self.thrust_n.tobytes(),
        )  # fmt: skip

    def __eq__(self, other: object) -> bool:
        """Equal when every field, and the tables point by point, are equal."""
        if not isinstance(other, Motor):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        return (
            f"Motor({self.manufacturer} {self.name}: {self.total_impulse_ns:.4g} N s over "
            f"{self.burn_time_s:g} s, {self.time_s.size} points, source={self.source!r})"
        )

    # -- summary figures ---------------------------------------------------------------------

    @property
    def burn_time_s(self) -> float:
        """Burnout time (s since ignition): the last table time."""
        return float(self.time_s[-1])

    @property
    def total_impulse_ns(self) -> float:
        """Total impulse (N s): exact integral of the piecewise-linear curve."""
        return float(self._impulse[-1])

    @property
    def peak_thrust_n(self) -> float:
        """Largest table thrust (N)."""
        return float(self.thrust_n.max())

    @property
    def average_thrust_n(self) -> float:
        """Total impulse over the full burn time (N); not the NFPA 1125 5 % threshold figure."""
        return self.total_impulse_ns / self.burn_time_s

    # -- curve evaluation (vectorised) -------------------------------------------------------

    def thrust(self, t_s: ArrayLike) -> ArrayLike:
        """Thrust (N) at ``t_s`` s since ignition: linear interpolation of the table inside
        ``[0, burn_time_s]``, exactly 0 before ignition and after burnout (S0-RUN-2).

        Accepts a scalar (returns a float) or an array (returns an array of the same shape).
        NaN times give NaN.
        """
        t = np.asarray(t_s, dtype=np.float64)
        f = np.interp(t, self.time_s, self.thrust_n)
        f = np.where((t < 0.0) | (t > self.time_s[-1]), 0.0, f)
        return float(f) if f.ndim == 0 else f

    def impulse(self, t_s: ArrayLike) -> ArrayLike:
        """Impulse (N s) delivered from ignition to ``t_s``: exact integral of the piecewise-linear
        curve; 0 before ignition and the total impulse from burnout on. Scalar or array."""
        t = np.asarray(t_s, dtype=np.float64)
        tt, ff, ii = self.time_s, self.thrust_n, self._impulse
        tc = np.clip(t, 0.0, tt[-1])  # a valid table has >= 2 points (positive impulse)
        k = np.clip(np.searchsorted(tt, tc, side="right") - 1, 0, tt.size - 2)
        dt = tc - tt[k]
        slope = (ff[k + 1] - ff[k]) / (tt[k + 1] - tt[k])
        out = ii[k] + ff[k] * dt + 0.5 * slope * dt * dt
        out = np.where(tc >= tt[-1], ii[-1], out)  # exactly the total from burnout on
        out = np.where(np.isnan(t), np.nan, out)
        return float(out) if out.ndim == 0 else out

    def burnt_fraction(self, t_s: ArrayLike) -> ArrayLike:
        """Fraction of the propellant burnt at ``t_s`` (0 to 1): impulse delivered over total
        impulse, clipped to [0, 1] (S0-RUN-2). Scalar or array."""
        frac = np.clip(np.asarray(self.impulse(t_s)) / self._impulse[-1], 0.0, 1.0)
        return float(frac) if frac.ndim == 0 else frac

    def cumulative_impulse_table(self) -> np.ndarray:
        """Impulse (N s) delivered up to each ``time_s`` point (read-only float64, same length;
        trapezoid sums, so exact for the piecewise-linear curve and equal to :meth:`impulse`
        at the table times)."""
        return self._impulse


# ---------------------------------------------------------------------------------------------
# Readers
# ---------------------------------------------------------------------------------------------


def _number(token: str, path: Path, lineno: int, what: str, unit: str) -> float:
    """Parse ``token`` as a finite float or raise a MotorFileError naming ``what``."""
    try:
        value = float(token)
    except ValueError:
        raise MotorFileError(
            f"{path} line {lineno}: {what} {token!r} is not a number; {what} must be a number in {unit}"
        ) from None
    if not math.isfinite(value):
        raise MotorFileError(
            f"{path} line {lineno}: {what} {token!r} is not finite; NaN and inf are not allowed"
        )
    return value


_EngRow = tuple[int, str, str, str]  # line number, the line, time token, thrust token
_EngEntry = tuple[tuple[int, list[str]], list[_EngRow]]  # (header line number, header fields), data rows


def _check_rows(rows: list[_EngRow], path: Path, after_line: int) -> tuple[list[float], list[float]]:
    """Validate (line number, line, time token, thrust token) rows: two finite numbers, t >= 0,
    F >= 0, t strictly increasing, some F > 0."""
    if not rows:
        raise MotorFileError(
            f"{path} line {after_line}: no data rows follow; at least one 'time thrust' row is required"
        )
    times: list[float] = []
    thrusts: list[float] = []
    for lineno, line, t_tok, f_tok in rows:
        for tok, what in ((t_tok, "time"), (f_tok, "thrust")):
            try:
                float(tok)
            except ValueError:
                raise MotorFileError(
                    f"{path} line {lineno}: {line!r} does not parse as two numbers ({what} {tok!r}); "
                    "a data row must be 'time_s thrust_N'"
                ) from None
        t = _number(t_tok, path, lineno, "time", "s")
        f = _number(f_tok, path, lineno, "thrust", "N")
        if t < 0.0:
            raise MotorFileError(f"{path} line {lineno}: time {t_tok} s is negative; time must be >= 0")
        if f < 0.0:
            raise MotorFileError(f"{path} line {lineno}: thrust {f_tok} N is negative; thrust must be >= 0")
        f_max, t_max = PLAUSIBLE["thrust_n"][1], PLAUSIBLE["burn_time_s"][1]
        if f > f_max:
            raise MotorFileError(f"{path} line {lineno}: thrust {f_tok} N is out of range; allowed: "
                                 f"0 <= thrust <= {f_max:g} N")
        if t > t_max:
            raise MotorFileError(f"{path} line {lineno}: time {t_tok} s is out of range; allowed: "
                                 f"0 <= time <= {t_max:g} s (the burn)")
        if times and t <= times[-1]:
            raise MotorFileError(
                f"{path} line {lineno}: time {t_tok} s is not after the previous time {times[-1]!r} s; "
                "time must be strictly increasing"
            )
        times.append(t)
        thrusts.append(f)
    if not any(f > 0.0 for f in thrusts):
        raise MotorFileError(
            f"{path}: every thrust value is 0 N (total impulse 0 N s); a motor needs a positive total impulse"
        )
    return times, thrusts


def _read_text(path: Path) -> list[str]:
    try:
        return path.read_text(encoding="utf-8-sig").splitlines()
    except FileNotFoundError:
        raise MotorFileError(f"{path}: file not found") from None
    except UnicodeDecodeError as exc:
        raise MotorFileError(f"{path}: not UTF-8 text ({exc}); motor files must be plain text") from None
    except OSError as exc:
        raise MotorFileError(f"{path}: cannot be read ({exc})") from None


def _eng_entries(path: Path, single: bool) -> list[_EngEntry]:
    """The RASP entries of ``path``: each header line (the first line that is not a ``;`` comment,
    and with ``single`` False every later line not of two fields that follows a data row) with its
    ``time thrust`` rows. With ``single`` a line after the comment that ends the data is refused.
    """
    lines = _read_text(path)
    entries: list[_EngEntry] = []
    ended_at = 0  # single: line of the first comment after the data, 0 while in the data
    for lineno, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith(";"):
            if single and entries and entries[-1][1] and not ended_at:
                ended_at = lineno
            continue
        if ended_at:
            raise MotorFileError(
                f"{path} line {lineno}: {line!r} follows the end comment on line {ended_at}; "
                "only one motor entry per file is allowed"
            )
        parts = line.split()
        if not entries or (not single and len(parts) != 2 and entries[-1][1]):
            entries.append(((lineno, parts), []))
            continue
        if len(parts) != 2:
            raise MotorFileError(
                f"{path} line {lineno}: {line!r} does not parse as two numbers; "
                "a data row must be 'time_s thrust_N'"
            )
        entries[-1][1].append((lineno, line, parts[0], parts[1]))
    if not entries:
        raise MotorFileError(
            f"{path}: no header line found; expected 'NAME DIAMETER_MM LENGTH_MM DELAYS "
            "PROPELLANT_KG TOTAL_KG MAKER' after the ';' comments"
        )
    return entries


def read_eng(path: str | os.PathLike[str]) -> Motor:
    """Read a single-motor RASP ``.eng`` file (header masses in kg, dimensions in mm) (S0-RUN-2)."""
    path = Path(path)
    ((header, rows),) = _eng_entries(path, single=True)
    return _eng_motor(path, header, rows)


def _eng_motor(path: Path, header: tuple[int, list[str]], rows: list[_EngRow]) -> Motor:
    """One RASP entry (its header line and data rows) checked and built into a :class:`Motor`."""
    hline, fields_ = header
    if len(fields_) != 7:
        raise MotorFileError(
            f"{path} line {hline}: header {' '.join(fields_)!r} has {len(fields_)} fields; exactly 7 are "
            "required: NAME DIAMETER_MM LENGTH_MM DELAYS PROPELLANT_KG TOTAL_KG MAKER"
        )
    name, dia_tok, len_tok, delays, prop_tok, total_tok, maker = fields_

    def dim(tok: str, what: str) -> float:
        if tok == _UNKNOWN:
            return 0.0
        value = _number(tok, path, hline, what, "mm")
        if value < 0.0:
            raise MotorFileError(f"{path} line {hline}: {what} {tok} mm is negative; it must be >= 0")
        top = PLAUSIBLE[f"motor_{what}_m"][1] * 1000.0
        if value > top:
            raise MotorFileError(f"{path} line {hline}: {what} {tok} mm is out of range; allowed: 0 to {top:g} mm")
        return value / 1000.0

    def mass(tok: str, what: str) -> float | None:
        if tok == _UNKNOWN:
            return None
        value = _number(tok, path, hline, what, "kg")
        if value < 0.0:
            raise MotorFileError(f"{path} line {hline}: {what} {tok} kg is negative; it must be >= 0")
        top = PLAUSIBLE["motor_mass_kg"][1]
        if value > top:
            raise MotorFileError(f"{path} line {hline}: {what} {tok} kg is out of range; allowed: 0 to {top:g} kg")
        return value

    diameter_m = dim(dia_tok, "diameter")
    length_m = dim(len_tok, "length")
    if delays == _UNKNOWN:
        delays = ""
    elif not _DELAYS_RE.match(delays):
        raise MotorFileError(
            f"{path} line {hline}: delays {delays!r} not understood; allowed: dash-separated seconds "
            "such as 3-5-7, 0, P (plugged) or - (unknown)"
        )
    prop = mass(prop_tok, "propellant mass")
    total = mass(total_tok, "total mass")
    if prop is not None and total is not None and prop > total:
        raise MotorFileError(
            f"{path} line {hline}: propellant mass {prop_tok} kg exceeds total mass {total_tok} kg; "
            "propellant must be <= total"
        )
    times, thrusts = _check_rows(rows, path, hline)
    return Motor(
        name=name,
        manufacturer=maker,
        diameter_m=diameter_m,
        length_m=length_m,
        delays=delays,
        propellant_mass_kg=prop,
        total_mass_kg=total,
        time_s=np.array(times),
        thrust_n=np.array(thrusts),
        source=str(path),
    )


def read_eng_all(path: str | os.PathLike[str], errors: list[str] | None = None) -> list[Motor]:
    """Read every motor of a RASP ``.eng`` file holding one or more entries (S0-RUN-2).

    An entry is a 7-field header line followed by ``time thrust`` rows; ``;`` comment lines may
    stand anywhere between entries (a motor library such as OpenRocket's RASAero list holds
    hundreds). Each entry is checked as :func:`read_eng` checks a single-motor file; a bad entry
    raises, or, when an ``errors`` list is given, is left out with its one-line message appended
    there (a library file with one faulty curve still serves its other motors).
    """
    path = Path(path)
    entries = _eng_entries(path, single=False)
    motors = []
    for header, rows in entries:
        try:
            motors.append(_eng_motor(path, header, rows))
        except MotorFileError as exc:
            if errors is None:
                raise
            errors.append(str(exc))
    return motors


def eng_text(motor: Motor, comment: str = "") -> str:
    """A single-motor RASP ``.eng`` text of ``motor`` that :func:`read_eng` reads back to the same
    thrust table and header figures (numbers written with ``repr``; unknown figures as ``-``)."""
    def fig(value: float | None, scale: float = 1.0) -> str:
        return "-" if value is None or (scale != 1.0 and value == 0.0) else repr(value * scale)
    lines = [f"; {c}" for c in comment.splitlines()] if comment else []
    name = "_".join(motor.name.split()) or "motor"
    maker = "_".join(motor.manufacturer.split()) or "-"
    lines.append(f"{name} {fig(motor.diameter_m, 1000.0)} {fig(motor.length_m, 1000.0)} {motor.delays or '-'} "
                 f"{fig(motor.propellant_mass_kg)} {fig(motor.total_mass_kg)} {maker}")
    t, f = motor.time_s, motor.thrust_n
    start = 1 if t.size > 1 and t[0] == 0.0 and f[0] == 0.0 else 0  # the prepended (0, 0) point
    lines.extend(f"{float(a)!r} {float(b)!r}" for a, b in zip(t[start:], f[start:], strict=True))
    lines.append(";")
    return "\n".join(lines) + "\n"


MANUFACTURER_ALIASES: dict[str, tuple[str, ...]] = {
    "aerotech": ("at", "aerotech", "aerotech/rcs", "rcs", "aerotech rcs"),
    "estes": ("es", "estes", "estes industries"),
    "cesaroni": ("cti", "cesaroni", "cesaroni technology", "cesaroni technology inc"),
    "apogee": ("ap", "apogee", "apogee components"),
    "quest": ("qu", "quest", "quest aerospace"),
    "loki": ("lr", "loki", "loki research"),
    "animal motor works": ("amw", "animal motor works", "amw/prox"),
    "hypertek": ("ht", "hypertek"),
    "gorilla": ("gm", "gorilla", "gorilla rocket motors"),
    "kosdon": ("kba", "kosdon", "kosdon by aerotech"),
    "contrail": ("contrail", "contrail rockets"),
}
"""Spellings of one motor maker (lower case): RASP files abbreviate (``AT``, ``ES``, ``CTI``),
OpenRocket designs spell the name out (``AeroTech``, ``Estes``, ``Estes Industries``)."""


def _maker_key(name: str) -> str:
    n = " ".join(name.strip().lower().replace("-", " ").split())
    for key, spellings in MANUFACTURER_ALIASES.items():
        if n in spellings or n == key:
            return key
    return n


def _designation_keys(name: str) -> list[str]:
    """Three lookup keys of a motor designation, most specific first: as written (``I59WN-P``),
    without a delay suffix (``I59WN``, ``B6`` for ``B6-0``), the common name (``F50`` for ``F50T``)."""
    n = name.strip().upper().replace(" ", "")
    keys = [n]
    stripped = re.sub(r"-(\d+(\.\d+)?|P)$", "", n)
    keys.append(stripped)
    m = _COMMON_NAME_RE.match(stripped)
    keys.append(m.group(0).upper() if m else stripped)
    return keys


_LIBRARY_CACHE: dict[tuple[str, int, int], tuple[list[Motor], list[str]]] = {}


def _library(path: Path) -> tuple[list[Motor], list[str]]:
    """:func:`read_eng_all` of a library file (faulty entries skipped), kept while the file is
    unchanged (same size and modification time): a lookup reads a 900-motor list once."""
    try:
        st = path.stat()
    except OSError:
        return read_eng_all(path, []), []  # raises the reader's own "not found" error
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _LIBRARY_CACHE:
        errors: list[str] = []
        _LIBRARY_CACHE[key] = (read_eng_all(path, errors), errors)
        while len(_LIBRARY_CACHE) > 8:
            _LIBRARY_CACHE.pop(next(iter(_LIBRARY_CACHE)))
    motors, errors = _LIBRARY_CACHE[key]
    return list(motors), list(errors)


def find_motor(manufacturer: str, designation: str, files: tuple[str | os.PathLike[str], ...] = (),
               builtin: bool = True) -> Motor:
    """The motor ``designation`` of ``manufacturer`` from the given RASP / CSV ``files`` (several
    motors per ``.eng``), then from the built-in motors (S0-RUN-2).

    Makers match by :data:`MANUFACTURER_ALIASES` (``Estes`` = ``ES``), designations by
    :func:`_designation_keys` order: the exact name first, then without the delay suffix
    (``B6-0`` is a ``B6``), then the common name (``F50T`` finds ``F50``) when only one motor of
    the maker has it. Faulty entries of a library file are skipped. A motor found nowhere raises
    :class:`MotorFileError` naming what was searched.
    """
    want_maker = _maker_key(manufacturer)
    candidates: list[Motor] = []
    skipped: list[str] = []
    for f in files:
        p = Path(f)
        if p.suffix.lower() == ".eng":
            motors, errors = _library(p)
            candidates.extend(motors)
            skipped.extend(errors)
        else:
            candidates.append(read_motor(p))
    if builtin:
        candidates.extend(read_motor(p) for p in _builtin_files().values())
    mine = [m for m in candidates if _maker_key(m.manufacturer) == want_maker or not m.manufacturer]
    want = _designation_keys(designation)
    for level in range(3):
        hits = [m for m in mine if want[level] in _designation_keys(m.name)[: level + 1]]
        if hits and (level < 2 or len({m.name.upper() for m in hits}) == 1):
            return hits[0]
    searched = ", ".join(str(f) for f in files) + (", " if files else "") + ("the built-in motors" if builtin else "")
    raise MotorFileError(
        f"motor {manufacturer} {designation} not found in {searched or 'no motor files'}"
        f"{f' ({len(skipped)} faulty entries skipped, the first: {skipped[0]})' if skipped else ''}; "
        "give the RASP file holding it with --motor FILE.eng"
    )


def read_thrustcurve_csv(path: str | os.PathLike[str]) -> Motor:
    """Read a thrustcurve.org simulator-file CSV export (S0-RUN-2).

    The file carries no dimensions, delays or masses: diameter and length are 0.0 (unknown),
    delays ``""`` and masses ``None``. The ``"motor:"`` line gives manufacturer (first word) and name.
    """
    path = Path(path)
    lines = _read_text(path)
    meta: dict[str, str] = {}
    header_line = 0
    rows: list[_EngRow] = []
    for lineno, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        cells = [c.strip() for c in next(csv.reader([line]))]
        if not header_line:
            if len(cells) == 2 and cells[0].endswith(":"):
                meta[cells[0][:-1].strip().lower()] = cells[1]
                continue
            if len(cells) == 2 and cells[0].lower().startswith("time") and "thrust" in cells[1].lower():
                header_line = lineno
                continue
            raise MotorFileError(
                f'{path} line {lineno}: {line!r} is neither a \'"key:","value"\' line nor the '
                '\'"Time (s)","Thrust (N)"\' column header'
            )
        if len(cells) != 2:
            raise MotorFileError(
                f"{path} line {lineno}: {line!r} does not parse as two numbers; "
                "a data row must be 'time_s,thrust_N'"
            )
        rows.append((lineno, line, cells[0], cells[1]))
    if not header_line:
        raise MotorFileError(
            f'{path}: no \'"Time (s)","Thrust (N)"\' column header found; '
            "expected a thrustcurve.org CSV export"
        )
    times, thrusts = _check_rows(rows, path, header_line)
    words = meta.get("motor", "").split(None, 1)
    if len(words) == 2:
        maker, name = words
    elif words:
        maker, name = "", words[0]
    else:
        maker, name = "", path.stem
    return Motor(
        name=name,
        manufacturer=maker,
        diameter_m=0.0,
        length_m=0.0,
        delays="",
        propellant_mass_kg=None,
        total_mass_kg=None,
        time_s=np.array(times),
        thrust_n=np.array(thrusts),
        source=str(path),
    )


def read_motor(path: str | os.PathLike[str]) -> Motor:
    """Read ``path`` with the reader its extension picks (``.eng`` or ``.csv``, any case)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".eng":
        return read_eng(path)
    if suffix == ".csv":
        return read_thrustcurve_csv(path)
    raise MotorFileError(
        f"{path}: extension {path.suffix!r} not supported; allowed: .eng (RASP) or .csv (thrustcurve.org)"
    )


# ---------------------------------------------------------------------------------------------
# Built-in motors and name resolution
# ---------------------------------------------------------------------------------------------


def _builtin_files() -> dict[str, Path]:
    """Built-in motor files by stem; a ``.eng`` file wins over a ``.csv`` of the same stem."""
    found: dict[str, Path] = {}
    if BUILTIN_MOTOR_DIR.is_dir():
        for p in sorted(BUILTIN_MOTOR_DIR.iterdir()):
            if p.is_file() and p.suffix.lower() in _READERS_BY_SUFFIX:
                if p.stem not in found or p.suffix.lower() == ".eng":
                    found[p.stem] = p
    return found


def builtin_motors() -> list[str]:
    """Names (file stems, e.g. ``Estes_F15``) of the motors shipped in ``rocket_env/data/motors``."""
    return sorted(_builtin_files(), key=str.lower)


def _norm(name: str) -> str:
    return "_".join(name.strip().lower().split())


def _aliases() -> dict[str, Path]:
    """Case-insensitive names for each built-in motor: the stem (``estes_f15``), the stem without
    the maker (``f15``), the common name (``O25000`` in ``30795O25000-P``) with and without the
    maker; a name two motors share is dropped, except a full stem."""
    files = _builtin_files()
    table: dict[str, set[str]] = {}
    for stem in files:
        maker, _, rest = stem.partition("_")
        keys = {_norm(rest)} if rest else set()
        m = _COMMON_NAME_RE.search(rest or stem)
        if m:
            keys |= {_norm(m.group(0)), _norm(f"{maker}_{m.group(0)}")}
        for key in keys:
            table.setdefault(key, set()).add(stem)
    out = {k: files[next(iter(v))] for k, v in table.items() if len(v) == 1}
    out.update({_norm(stem): p for stem, p in files.items()})
    return out


def _short(text: str) -> str:
    """``repr(text)``, cut to 60 characters (a 300-character file name in a message)."""
    r = repr(text)
    return r if len(r) <= 60 else f"{r[:40]}...({len(text)} characters)"


def load_motor(spec: str | os.PathLike[str], base_dir: str | os.PathLike[str] | None = None) -> Motor:
    """Load a motor from a path or a built-in name (S0-RUN-2).

    ``spec`` may be an absolute path, a path relative to ``base_dir`` (e.g. the rocket file's
    folder; the current directory when ``base_dir`` is None), a file name in
    ``rocket_env/data/motors``, or a built-in name such as ``Estes_F15``, ``Estes F15`` or ``F15``
    (case-insensitive). The extension picks the reader (``.eng`` or ``.csv``); a name without one
    takes the ``.eng`` file. A spec that matches nothing raises :class:`MotorFileError` naming the
    paths tried and listing the built-in names.
    """
    text = os.fspath(spec)
    if not text.strip():
        raise MotorFileError(
            f"motor file {text!r} is empty; give a path or one of: {', '.join(builtin_motors())}"
        )
    p = Path(text).expanduser()
    tried: list[Path] = []
    if p.is_absolute():
        tried.append(p)
    else:
        tried.append((Path(base_dir) if base_dir is not None else Path.cwd()) / p)
        tried.append(BUILTIN_MOTOR_DIR / p)
    for cand in tried:
        try:
            found = cand.is_file()
        except (OSError, ValueError) as exc:  # a name too long for the file system, a NUL byte
            raise MotorFileError(f"motor {_short(text)}: not a usable file name ({type(exc).__name__}: "
                                 f"{_short(str(exc))})") from None
        if found:
            return read_motor(cand)
    if not p.is_absolute() and len(p.parts) == 1:
        key = _norm(p.stem if p.suffix.lower() in _READERS_BY_SUFFIX else text)
        hit = _aliases().get(key)
        if hit is not None and (
            p.suffix.lower() not in _READERS_BY_SUFFIX or hit.suffix.lower() == p.suffix.lower()
        ):
            return read_motor(hit)
    raise MotorFileError(
        f"motor {text!r} not found: tried {', '.join(str(c) for c in tried)}; "
        f"built-in motors: {', '.join(builtin_motors())}"
    )
