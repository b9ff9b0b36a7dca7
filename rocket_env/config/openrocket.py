"""OpenRocket design files (``.ork``, format 1.x) read into a rocket description.

An ``.ork`` file is a zip archive holding one ``rocket.ork`` XML document (plain or gzip'd XML
is read too). :func:`import_ork` maps it onto the description :func:`rocket_from_dict` takes,
:func:`rocket_from_ork` returns the validated :class:`Rocket`, and :func:`write_rocket_toml`
writes a commented TOML file (and the motor's single-motor ``.eng`` beside it) that
:func:`load_rocket` reads back to the same rocket.

What is mapped, and how (each written into the TOML's comments):

* the nose exactly (every OpenRocket shape and shape parameter, :func:`nose_radius`); body
  tubes (``auto`` radii resolved from the neighbours); transitions as conical frustums between
  stations (their shape and shoulders are left out of the aerodynamics, their mass kept); a
  radius step between components as a 1 mm frustum;
* trapezoidal fin sets exactly (their mass: area plus root tab, x thickness x OpenRocket's
  cross-section factor, square 1, rounded 0.99, airfoil 0.85; fillets left out, noted);
  elliptical and free-form fin sets as the trapezoid with the same area, span and area
  centroid (the physics is trapezoid-based); fin sets identical but for their roll angle merged
  into one set of their total count; fin cant ignored (the pitch-plane model has no roll);
* launch lugs and rail buttons as drag items (``[[protuberance]]``), written as real tables where
  the rocket reader takes them and as comments otherwise;
* the mass of every component: material density x the volume of its shape (shell walls of the
  nose and transitions normal to the surface), or the given mass
  (mass components; parachutes by canopy area x surface density + lines; streamers; shock
  cords), each component's mass and CG overrides honoured, with their subcomponents or not;
  the pitch inertia is the sum of each component's own inertia as the shape it is plus the
  parallel-axis term; the motor (from the configuration's manufacturer and designation) is a
  cylinder at its mount (mount aft end + overhang), its propellant burning away linearly;
* no launch conditions (a design carries none): OpenRocket's new-simulation defaults, read from
  ``SimulationOptions`` / ``Preferences`` (core/simulation/SimulationOptions.java): launch rod
  1 m, rod angle 0, wind average 2 m/s with turbulence intensity 0.1 (0.2 m/s), launch altitude
  0 m, ISA atmosphere.

What the pitch-plane model cannot represent raises :class:`OrkFileError` naming the component:
pods, parallel boosters, tube fins, clustered inner tubes, several motors, and a design whose
motors sit in more than one stage unless ``stage`` picks the stack to fly.

The XML is read by ``xml.etree`` with a 16 MB cap, after refusing any ``DOCTYPE`` / ``ENTITY``
declaration (no entity expansion can happen).
"""

from __future__ import annotations

import gzip
import io
import math
import os
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rocket_env.config.motor import Motor, MotorFileError, eng_text, find_motor
from rocket_env.config.rocket import (
    NOSE_PARAMETER_RANGE,
    Body,
    Rocket,
    RocketFileError,
    nose_radius,
    rocket_from_dict,
)
from rocket_env.jsonio import write_atomic

__all__ = [
    "OPENROCKET_DEFAULTS",
    "MassPart",
    "OrkFileError",
    "OrkImport",
    "import_ork",
    "rocket_from_ork",
    "write_rocket_toml",
]

MAX_XML_BYTES = 16 * 1024 * 1024
ORK_ALLOWED = "allowed: an OpenRocket .ork file (a zip or gzip archive holding the rocket.ork XML, or that XML)"
"""Largest ``rocket.ork`` document read (bytes, after decompression)."""

OPENROCKET_DEFAULTS = {
    "rail_length_m": 1.0,  # Preferences.LAUNCH_ROD_LENGTH default 1
    "rail_angle_rad": 0.0,  # Preferences.LAUNCH_ROD_ANGLE default 0
    "wind_speed_m_s": 2.0,  # Preferences.WIND_AVERAGE default 2.0
    "gust_sd_m_s": 0.2,  # WIND_TURBULENCE 0.1 x the average (getWindSpeedDeviation)
    "site_altitude_m": 0.0,  # Preferences.getLaunchAltitude default 0
}
"""Launch conditions of a new OpenRocket simulation (SimulationOptions.java, Preferences.java)."""

_SHAPES = {"conical": "cone", "ogive": "ogive", "ellipsoid": "ellipsoid", "power": "power",
           "parabolic": "parabolic", "haack": "haack"}
_UNSUPPORTED = {
    "podset": "pods", "parallelstage": "parallel boosters", "tubefinset": "tube fins",
}
_SUPPORTED = ("stage", "nosecone", "bodytube", "transition", "trapezoidfinset", "ellipticalfinset",
              "freeformfinset", "innertube", "tubecoupler", "launchlug", "railbutton", "parachute", "streamer",
              "shockcord", "masscomponent", "centeringring", "bulkhead", "engineblock")
_CROSS_SECTION_VOLUME = {"square": 1.0, "rounded": 0.99, "airfoil": 0.85}
"""A fin's volume over area x thickness by cross-section (OpenRocket's FinSet.CrossSection)."""
_STEP_M = 1e-3  # a radius step between body components becomes a frustum this long


class OrkFileError(RocketFileError):
    """An OpenRocket design that cannot be read or that the pitch-plane model cannot fly.

    The message is one line whatever the design holds: control characters from the file (a name
    with a newline) are shown escaped.
    """

    def __init__(self, message: str):
        super().__init__("".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in str(message)))


@dataclass
class MassPart:
    """One mass item of an imported design: its component's name, mass (kg), CG station (m from
    the nose tip) and pitch inertia about its own CG (kg m^2)."""

    name: str
    mass_kg: float
    x_m: float
    iy_kg_m2: float


@dataclass
class OrkImport:
    """An imported design: the raw tables for :func:`rocket_from_dict`, the motor, and notes."""

    source: str
    raw: dict[str, Any]
    motor: Motor
    notes: list[str] = field(default_factory=list)
    protuberances: list[dict[str, Any]] = field(default_factory=list)
    parts: list[MassPart] = field(default_factory=list)
    dry_mass_kg: float = 0.0
    dry_cg_m: float = 0.0

    def rocket(self) -> Rocket:
        """The validated :class:`Rocket` of this design."""
        return rocket_from_dict(self.raw, source=self.source, motor=self.motor)


# ---------------------------------------------------------------------------------------------
# Reading the document
# ---------------------------------------------------------------------------------------------


def _read_document(path: Path) -> ET.Element:
    name = path.name
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise OrkFileError(f"{name}: cannot be read ({type(exc).__name__}: {exc.strerror or exc})") from None
    if data[:2] == b"PK":
        try:
            with zipfile.ZipFile(io.BytesIO(data)) as zf:
                names = [n for n in zf.namelist() if n.lower().endswith(".ork")]
                if not names:
                    raise OrkFileError(f"{name}: the zip holds no rocket.ork document; "
                                       "allowed: an OpenRocket .ork file")
                info = zf.getinfo("rocket.ork" if "rocket.ork" in names else names[0])
                if info.file_size > MAX_XML_BYTES:
                    raise OrkFileError(f"{name}: rocket.ork is {info.file_size} bytes; "
                                       f"allowed: at most {MAX_XML_BYTES}")
                with zf.open(info) as fh:
                    xml = fh.read(MAX_XML_BYTES + 1)
        except (zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError, EOFError, OSError, KeyError) as exc:
            raise OrkFileError(f"{name}: not a readable zip archive ({type(exc).__name__}: {exc}); "
                               f"{ORK_ALLOWED}") from None
    elif data[:2] == b"\x1f\x8b":
        try:
            with gzip.GzipFile(fileobj=io.BytesIO(data)) as gz:
                xml = gz.read(MAX_XML_BYTES + 1)
        except (OSError, EOFError) as exc:
            raise OrkFileError(f"{name}: not readable gzip data ({exc}); {ORK_ALLOWED}") from None
    else:
        xml = data
    archived = xml is not data
    if len(xml) > MAX_XML_BYTES:
        raise OrkFileError(f"{name}: the XML document is over {MAX_XML_BYTES} bytes; allowed: at most that")
    upper = xml.upper()
    if b"<!DOCTYPE" in upper or b"<!ENTITY" in upper:
        raise OrkFileError(f"{name}: the XML holds a DOCTYPE or ENTITY declaration; allowed: none (OpenRocket "
                           "writes none, and entity expansion is refused)")
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        what = ("not well-formed XML" if archived or xml.lstrip()[:1] == b"<"
                else "neither a zip or gzip archive nor XML")
        raise OrkFileError(f"{name}: {what} ({exc}); {ORK_ALLOWED}") from None
    if root.tag != "openrocket":
        raise OrkFileError(f"{name}: root element <{root.tag}>; allowed: <openrocket> (an OpenRocket design)")
    version = root.get("version", "")
    if not version.startswith("1."):
        raise OrkFileError(f"{name}: <openrocket version={version!r}>; allowed: format 1.x")
    return root


class _Ctx:
    """Reading context: the file name for messages, and the notes collected on the way."""

    def __init__(self, name: str):
        self.name = name
        self.notes: list[str] = []

    def fail(self, el: ET.Element | None, problem: str) -> OrkFileError:
        where = f"component {_cname(el)!r} ({el.tag})" if el is not None else "design"
        return OrkFileError(f"{self.name}: {where}: {problem}")

    def num(self, el: ET.Element, tag: str, default: float | None = None, lo: float | None = 0.0) -> float:
        """A number child (``auto R`` reads as R); missing gives ``default`` or an error."""
        text = el.findtext(tag)
        if text is None or not text.strip() or text.strip() == "auto":
            if default is None:
                raise self.fail(el, f"<{tag}> is missing or 'auto' without a value; allowed: a number")
            return default
        t = text.strip()
        if t.startswith("auto"):
            t = t[4:].strip()
        try:
            v = float(t)
        except ValueError:
            raise self.fail(el, f"<{tag}> = {_short(text)!r} is not a number; allowed: a number") from None
        if not math.isfinite(v) or abs(v) > 1e4 or (lo is not None and v < lo):
            raise self.fail(el, f"<{tag}> = {_short(text)!r} out of range; allowed: a finite number"
                            f"{f' >= {lo:g}' if lo is not None else ''} below 1e4")
        return v

    def is_auto(self, el: ET.Element, tag: str) -> bool:
        text = el.findtext(tag)
        return text is not None and text.strip() == "auto"


def _cname(el: ET.Element | None) -> str:
    return ((el.findtext("name") or "").strip() or (el.tag if el is not None else "")) if el is not None else ""


def _short(text: Any) -> str:
    s = str(text)
    return s if len(s) <= 40 else s[:40] + "..."


def _children(el: ET.Element) -> list[ET.Element]:
    sub = el.find("subcomponents")
    return list(sub) if sub is not None else []


def _check_supported(ctx: _Ctx, el: ET.Element) -> None:
    for c in el.iter():
        if c.tag in _UNSUPPORTED:
            raise ctx.fail(c, f"{_UNSUPPORTED[c.tag]} are not supported by the pitch-plane model; allowed: "
                           + ", ".join(_SUPPORTED))
    for c in _children(el):
        if c.tag not in _SUPPORTED:
            raise ctx.fail(c, f"component kind <{c.tag}> is not supported; allowed: " + ", ".join(_SUPPORTED))
        if c.tag == "innertube" and (c.findtext("clusterconfiguration") or "single").strip() != "single":
            raise ctx.fail(c, f"a clustered inner tube ({_short(c.findtext('clusterconfiguration'))!r}) is not "
                           "supported by "
                           "the pitch-plane model; allowed: clusterconfiguration 'single'")
        _check_supported(ctx, c)


# ---------------------------------------------------------------------------------------------
# Shapes: volumes and inertias
# ---------------------------------------------------------------------------------------------


def _density(ctx: _Ctx, el: ET.Element, tag: str = "material") -> float:
    m = el.find(tag)
    if m is None:
        return 0.0
    try:
        d = float(m.get("density", "0"))
    except ValueError:
        raise ctx.fail(el, f"<{tag} density={_short(m.get('density'))!r}> is not a number") from None
    if not math.isfinite(d) or d < 0.0 or d > 1e5:
        raise ctx.fail(el, f"<{tag} density={d!r}> out of range; allowed: 0 to 1e5")
    return d


def _tube(name: str, density: float, x0: float, length: float, r_out: float, r_in: float) -> MassPart:
    """A tube (or a disk / ring / solid cylinder with r_in = 0) as a thick-walled cylinder."""
    r_in = min(max(r_in, 0.0), r_out)
    m = density * math.pi * (r_out ** 2 - r_in ** 2) * length
    return MassPart(name, m, x0 + 0.5 * length, m * ((r_out ** 2 + r_in ** 2) / 4.0 + length ** 2 / 12.0))


def _solid(name: str, mass: float, x0: float, length: float, radius: float) -> MassPart:
    return MassPart(name, mass, x0 + 0.5 * length, mass * (radius ** 2 / 4.0 + length ** 2 / 12.0))


def _combined(parts: Sequence[MassPart], cg_if_massless_m: float = 0.0) -> tuple[float, float, float]:
    """Total mass (kg), CG station (m) and pitch inertia about that CG (kg m^2) of ``parts``: each
    part's own inertia plus its parallel-axis term; ``cg_if_massless_m`` is the CG when they weigh nothing."""
    m = sum(p.mass_kg for p in parts)
    xc = sum(p.mass_kg * p.x_m for p in parts) / m if m > 0 else cg_if_massless_m
    return m, xc, sum(p.iy_kg_m2 + p.mass_kg * (p.x_m - xc) ** 2 for p in parts)


def _revolved(name: str, density: float, x0: float, xs: np.ndarray, r_out: np.ndarray,
              r_in: np.ndarray) -> MassPart:
    """A solid of revolution sampled at ``xs`` (relative to ``x0``): slices summed (trapezoid rule)."""
    area = math.pi * (r_out ** 2 - r_in ** 2)
    dx = np.diff(xs)
    mid = 0.5 * (area[1:] + area[:-1]) * dx
    m = density * float(np.sum(mid))
    if m <= 0.0:
        return MassPart(name, 0.0, x0 + float(xs[-1]) / 2.0, 0.0)
    xm = 0.5 * (xs[1:] + xs[:-1])
    xc = float(np.sum(mid * xm)) / float(np.sum(mid))
    rr = 0.5 * ((r_out ** 2 + r_in ** 2)[1:] + (r_out ** 2 + r_in ** 2)[:-1]) / 4.0
    iy = density * float(np.sum(mid * (rr + (xm - xc) ** 2)))
    return MassPart(name, m, x0 + xc, iy)


def _fin_outline(ctx: _Ctx, el: ET.Element) -> tuple[np.ndarray, float, str]:
    """The fin outline as a polygon (x from the root LE aft, y outward), its root chord and a note."""
    if el.tag == "trapezoidfinset":
        cr, ct = ctx.num(el, "rootchord"), ctx.num(el, "tipchord")
        s, h = ctx.num(el, "sweeplength", lo=None), ctx.num(el, "height")
        pts = np.array([[0.0, 0.0], [s, h], [s + ct, h], [cr, 0.0]])
        return pts, cr, "trapezoidal: exact"
    if el.tag == "ellipticalfinset":
        cr, h = ctx.num(el, "rootchord"), ctx.num(el, "height")
        t = np.linspace(0.0, 0.5 * math.pi, 1001)  # the ellipse by its parametric angle
        eta, c = np.sin(t), cr * np.cos(t)
        le = 0.5 * (cr - c)
        pts = np.vstack([np.column_stack([le, eta * h]), np.column_stack([(le + c)[::-1], (eta * h)[::-1]])])
        return pts, cr, "elliptical: the trapezoid of the same area, span and area centroid"
    pts_el = el.find("finpoints")
    pts_l = []
    for p in (pts_el if pts_el is not None else []):
        try:
            pts_l.append([float(p.get("x", "")), float(p.get("y", ""))])
        except ValueError:
            raise ctx.fail(el, f"<point x={_short(p.get('x'))!r} y={_short(p.get('y'))!r}> is not a pair of "
                           "numbers; allowed: numbers in metres") from None
    pts = np.array(pts_l, dtype=float).reshape(-1, 2)
    if pts.shape[0] < 3 or not np.all(np.isfinite(pts)) or np.abs(pts).max() > 100.0:
        raise ctx.fail(el, f"free-form fin with {pts.shape[0]} finite points; allowed: at least 3 points "
                       "within 100 m")
    cr = float(pts[-1, 0] - pts[0, 0])
    return pts, cr, "free-form: the trapezoid of the same area, span and area centroid"


def _polygon(pts: np.ndarray) -> tuple[float, float, float]:
    """Area (m^2) and area centroid (x, y) of a closed polygon (shoelace)."""
    x, y = pts[:, 0], pts[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    a = 0.5 * float(np.sum(cross))
    if abs(a) < 1e-12:
        return 0.0, 0.0, 0.0
    cx = float(np.sum((x + x1) * cross)) / (6.0 * a)
    cy = float(np.sum((y + y1) * cross)) / (6.0 * a)
    return abs(a), cx, cy


def _equivalent_trapezoid(area: float, span: float, xc: float, yc: float) -> tuple[float, float, float, bool]:
    """Root chord, tip chord and tip LE offset (m) of the trapezoid of ``area``, ``span`` and area
    centroid (xc from the root LE, yc from the root); ``False`` when the tip chord had to be
    clipped at 0 (the centroid then sits lower than a triangle's)."""
    mean2 = 2.0 * area / span  # cr + ct
    ct = 3.0 * yc * mean2 / span - mean2
    exact = 0.0 <= ct <= mean2
    ct = min(max(ct, 0.0), mean2)
    cr = mean2 - ct
    s = (xc * area / span - (cr * cr + cr * ct + ct * ct) / 6.0) / ((cr + 2.0 * ct) / 6.0)
    return cr, ct, s, exact


# ---------------------------------------------------------------------------------------------
# The walk
# ---------------------------------------------------------------------------------------------


@dataclass
class _Placed:
    el: ET.Element
    x0: float
    length: float
    stage: int


class _Walker:
    """Places every component (m from the nose tip) and collects the body, fins, drag items and masses."""

    def __init__(self, ctx: _Ctx):
        self.ctx = ctx
        self.profile: list[tuple[float, float, float, float]] = []  # (x0, x1, r0, r1) external
        self.nose: tuple[str, float | None, float, float] | None = None
        self.body: Body | None = None  # the body profile (nose and stations), once the external stack is read
        self.fins: list[dict[str, Any]] = []
        self.protuberances: list[dict[str, Any]] = []
        self.cursor = 0.0
        self.meta: dict[int, dict[str, Any]] = {}  # per element (by id): resolved radii, sibling tubes

    # ------ placing
    def child_length(self, el: ET.Element) -> float:
        c = self.ctx
        tag = el.tag
        if tag in ("trapezoidfinset", "ellipticalfinset", "freeformfinset"):
            return _fin_outline(c, el)[1]  # the root chord (a free-form fin's last point), as OpenRocket places fins
        if tag == "railbutton":
            return c.num(el, "outerdiameter", 0.0)
        if tag in ("parachute", "streamer", "shockcord", "masscomponent"):
            return c.num(el, "packedlength", 0.0)
        return c.num(el, "length", 0.0)

    def place(self, el: ET.Element, parent_x0: float, parent_len: float, prev_end: float) -> tuple[float, float]:
        length = self.child_length(el)
        off_el = el.find("axialoffset")
        method = off_el.get("method") if off_el is not None else None
        if off_el is None:
            off_el = el.find("position")
            method = off_el.get("type") if off_el is not None else "after"
        off = self.ctx.num(el, off_el.tag, 0.0, lo=None) if off_el is not None else 0.0
        if method == "top":
            x0 = parent_x0 + off
        elif method == "bottom":
            x0 = parent_x0 + parent_len - length + off
        elif method == "middle":
            x0 = parent_x0 + 0.5 * (parent_len - length) + off
        elif method == "absolute":
            x0 = off
        elif method == "after":
            x0 = prev_end + off
        else:
            raise self.ctx.fail(el, f"position method {method!r}; allowed: top, bottom, middle, absolute, after")
        return x0, length

    # ------ body
    def external(self, el: ET.Element) -> tuple[float, float, float, float]:
        """(x0, length, fore radius, aft radius) of a nose, tube or transition, stacked after the last."""
        c = self.ctx
        x0 = self.cursor
        length = c.num(el, "length")
        if length <= 0.0:
            raise c.fail(el, f"<length> = {length!r}; allowed: > 0")
        prev_r = self.profile[-1][3] if self.profile else None
        if el.tag == "nosecone":
            if (el.findtext("isflipped") or "false").strip() == "true":
                raise c.fail(el, "a flipped nose cone (a tail cone) is not supported; allowed: a nose at the tip")
            if self.profile:
                raise c.fail(el, "a nose cone behind another body component is not supported; allowed: one nose "
                             "at the tip")
            r1 = c.num(el, "aftradius")
            r0 = 0.0
            shape_txt = (el.findtext("shape") or "ogive").strip()
            if shape_txt not in _SHAPES:
                raise c.fail(el, f"<shape> = {_short(shape_txt)!r}; allowed: {', '.join(_SHAPES)}")
            shape = _SHAPES[shape_txt]
            param = c.num(el, "shapeparameter", -1.0, lo=None)
            lo, hi = NOSE_PARAMETER_RANGE[shape]
            param_v: float | None = None if param < 0.0 or shape in ("cone", "ellipsoid") else param
            if param_v is not None and not lo <= param_v <= hi:
                raise c.fail(el, f"<shapeparameter> = {param_v!r} for a {shape_txt} nose; allowed: {lo:g} to {hi:.4g}")
            if shape == "power" and param_v is not None and param_v <= 0.0:
                raise c.fail(el, "a power nose with shape parameter 0 (a flat face) is not supported; allowed: > 0")
            if shape == "ogive" and param_v is not None and param_v < 0.001:
                shape, param_v = "cone", None  # OpenRocket draws an ogive of parameter < 0.001 as a cone
            self.nose = (shape, param_v, length, r1)
        elif el.tag == "bodytube":
            if c.is_auto(el, "radius"):
                r1 = r0 = prev_r if prev_r is not None else 0.0
                if r1 <= 0.0:
                    raise c.fail(el, "<radius> 'auto' with no component ahead to take it from; allowed: a number")
            else:
                r0 = r1 = c.num(el, "radius")
        else:  # transition
            r0 = (prev_r or 0.0) if c.is_auto(el, "foreradius") else c.num(el, "foreradius")
            r1 = c.num(el, "aftradius", -1.0)
            if r1 < 0.0:
                r1 = -1.0  # resolved from the next component by resolve_auto()
            if (el.findtext("shape") or "conical").strip() != "conical":
                c.notes.append(f"transition {_cname(el)!r}: its {el.findtext('shape')} shape flies as a conical "
                               "frustum between its end radii")
        if not self.profile and el.tag != "nosecone":
            raise c.fail(el, "the design does not start with a nose cone; allowed: a nose cone first")
        self.profile.append((x0, x0 + length, r0, r1))
        self.cursor = x0 + length
        return x0, length, r0, r1

    def stations(self) -> list[list[float]]:
        """``[x, diameter]`` stations of the external stack: the nose shoulder, then each component's
        aft end; a radius step between components becomes a :data:`_STEP_M` frustum."""
        prof = [list(p) for p in self.profile]
        for i, p in enumerate(prof):  # an 'auto' transition aft radius: the next component's fore radius
            if p[3] < 0.0:
                p[3] = prof[i + 1][2] if i + 1 < len(prof) else p[2]
        out = [[prof[0][1], 2.0 * prof[0][3]]]
        for x0, x1, r0, r1 in prof[1:]:
            if abs(2.0 * r0 - out[-1][1]) > 1e-9:
                if x1 - x0 <= 2 * _STEP_M:
                    raise OrkFileError(f"{self.ctx.name}: a radius step at x = {x0:g} m ahead of a component "
                                       f"shorter than {2 * _STEP_M * 1000:g} mm; allowed: longer components")
                out.append([x0 + _STEP_M, 2.0 * r0])
                self.ctx.notes.append(f"radius step at x = {x0:.4f} m: a {_STEP_M * 1000:g} mm frustum")
            out.append([x1, 2.0 * r1])
        merged: list[list[float]] = [out[0]]
        for x, d in out[1:]:  # one station for a straight run (a body of several tubes)
            if len(merged) >= 2 and abs(merged[-1][1] - d) < 1e-12 and abs(merged[-2][1] - d) < 1e-12:
                merged[-1][0] = x
            else:
                merged.append([x, d])
        return merged

    def radius_at(self, x: float) -> float:
        """Body radius (m) at station ``x`` (m), :meth:`Body.radius_at` of the imported body (the
        physics' fin root radius); a station past either end takes the radius at that end."""
        assert self.body is not None
        return self.body.radius_at(min(max(x, 0.0), self.body.length_m))

    # ------ components and their masses
    def walk(self, el: ET.Element, x0: float, length: float, inner_r: float) -> list[MassPart]:
        """Parts of ``el`` (placed at x0, length) and of its subcomponents, overrides applied."""
        c = self.ctx
        own = self.own_parts(el, x0, length, inner_r)
        kids: list[MassPart] = []
        prev_end = x0
        siblings = _children(el)
        tubes = [s for s in siblings if s.tag == "innertube"]
        tube_spans = []
        for t in tubes:
            tx, tl = self.place(t, x0, length, x0)
            tube_spans.append((tx, tx + tl, c.num(t, "outerradius", 0.0)))
        for ch in siblings:
            if ch.tag in ("nosecone", "bodytube", "transition", "stage"):
                raise c.fail(ch, "a body component inside another one is not supported; allowed: inner components")
            cx, cl = self.place(ch, x0, length, prev_end)
            prev_end = cx + cl
            own_inner = self.inner_radius(el, inner_r)
            kids.extend(self.walk_child(ch, cx, cl, own_inner, tube_spans))
        return self.overrides(el, x0, own, kids)

    def inner_radius(self, el: ET.Element, fallback: float) -> float:
        c = self.ctx
        if el.tag == "bodytube":
            r = self.profile_radius_of(el)
            return max(r - c.num(el, "thickness", 0.0), 0.0)
        if el.tag in ("innertube", "tubecoupler"):
            ro = c.num(el, "outerradius", fallback)
            return max(ro - c.num(el, "thickness", 0.0), 0.0)
        return fallback

    def profile_radius_of(self, el: ET.Element) -> float:
        return float(self.meta.get(id(el), {}).get("r", 0.0))

    def walk_child(self, el: ET.Element, x0: float, length: float, parent_inner: float,
                   tube_spans: list[tuple[float, float, float]]) -> list[MassPart]:
        self.meta.setdefault(id(el), {})["tube_spans"] = tube_spans
        return self.walk(el, x0, length, parent_inner)

    def own_parts(self, el: ET.Element, x0: float, length: float, parent_inner: float) -> list[MassPart]:
        c = self.ctx
        tag, name = el.tag, _cname(el)
        rho = _density(c, el)
        if tag == "nosecone":
            assert self.nose is not None
            shape, param, ln, rn = self.nose
            xs = np.linspace(0.0, ln, 801)
            r = nose_radius(shape, param, ln, rn, xs)
            th = el.findtext("thickness") or "filled"
            # the wall thickness is normal to the surface (as OpenRocket takes it): radially t sqrt(1 + r'^2)
            slope = np.gradient(r, xs)
            r_in = (np.zeros_like(r) if th.strip() == "filled"
                    else np.maximum(r - c.num(el, "thickness") * np.sqrt(1.0 + slope * slope), 0.0))
            parts = [_revolved(name, rho, x0, xs, r, r_in)]
            sl = c.num(el, "aftshoulderlength", 0.0)
            if sl > 0.0:
                sr = c.num(el, "aftshoulderradius", rn)
                stt = el.findtext("aftshoulderthickness") or "filled"
                st = sr if stt.strip() == "filled" else c.num(el, "aftshoulderthickness")
                parts.append(_tube(name + " shoulder", rho, x0 + ln, sl, sr, sr - st))
                if (el.findtext("aftshouldercapped") or "false").strip() == "true" and st < sr:
                    parts.append(_tube(name + " shoulder cap", rho, x0 + ln + sl - st, st, sr - st, 0.0))
            return parts
        if tag == "bodytube":
            rt = self.profile_radius_of(el)
            th = el.findtext("thickness") or "filled"
            return [_tube(name, rho, x0, length, rt, 0.0 if th.strip() == "filled" else rt - c.num(el, "thickness"))]
        if tag == "transition":
            r0, r1 = self.meta[id(el)]["r0"], self.meta[id(el)]["r1"]
            xs = np.linspace(0.0, length, 201)
            r = r0 + (r1 - r0) * xs / length
            th = el.findtext("thickness") or "filled"
            r_in = np.zeros_like(r) if th.strip() == "filled" else np.maximum(r - c.num(el, "thickness"), 0.0)
            parts = [_revolved(name, rho, x0, xs, r, r_in)]
            for end, sign in (("fore", -1.0), ("aft", 1.0)):
                sl = c.num(el, f"{end}shoulderlength", 0.0)
                if sl > 0.0:
                    sr = c.num(el, f"{end}shoulderradius", r0 if end == "fore" else r1)
                    st = c.num(el, f"{end}shoulderthickness", sr)
                    sx = x0 - sl if sign < 0 else x0 + length
                    parts.append(_tube(f"{name} {end} shoulder", rho, sx, sl, sr, sr - st))
            return parts
        if tag in ("trapezoidfinset", "ellipticalfinset", "freeformfinset"):
            return self.fin_set(el, x0)
        if tag in ("innertube", "tubecoupler"):
            ro = parent_inner if c.is_auto(el, "outerradius") else c.num(el, "outerradius")
            return [_tube(name, rho, x0, length, ro, ro - c.num(el, "thickness", ro))]
        if tag == "centeringring":
            ro = parent_inner if c.is_auto(el, "outerradius") else c.num(el, "outerradius")
            if c.is_auto(el, "innerradius"):
                spans = self.meta.get(id(el), {}).get("tube_spans", [])
                ri = max([r for a, b, r in spans if a < x0 + length and b > x0] or [0.0])
            else:
                ri = c.num(el, "innerradius", 0.0)
            return self.instances(el, _tube(name, rho, x0, length, ro, ri))
        if tag == "bulkhead":
            ro = parent_inner if c.is_auto(el, "outerradius") else c.num(el, "outerradius")
            return self.instances(el, _tube(name, rho, x0, length, ro, 0.0))
        if tag == "engineblock":
            ro = parent_inner if c.is_auto(el, "outerradius") else c.num(el, "outerradius")
            return [_tube(name, rho, x0, length, ro, ro - c.num(el, "thickness", ro))]
        if tag == "launchlug":
            ro = c.num(el, "radius")
            ri = ro - c.num(el, "thickness", ro)
            self.protuberance(el, "launch_lug", x0, length, 2.0 * ro, 2.0 * ri)
            return self.instances(el, _tube(name, rho, x0, length, ro, ri))
        if tag == "railbutton":
            do, h = c.num(el, "outerdiameter"), c.num(el, "height")
            self.protuberance(el, "rail_button", x0, h, do, 0.0)
            m = rho * math.pi * (do / 2.0) ** 2 * h  # a solid cylinder of the button's outer diameter
            return self.instances(el, MassPart(name, m, x0 + 0.5 * do, m * (do ** 2 / 16.0 + h ** 2 / 12.0)))
        if tag in ("parachute", "streamer", "shockcord", "masscomponent"):
            rp = c.num(el, "packedradius", parent_inner)
            if tag == "masscomponent":
                m = c.num(el, "mass", 0.0)
            elif tag == "shockcord":
                m = c.num(el, "cordlength", 0.0) * _density(c, el)
            elif tag == "parachute":
                d = c.num(el, "diameter", 0.0)
                m = (math.pi * d * d / 4.0 * _density(c, el)
                     + c.num(el, "linecount", 0.0) * c.num(el, "linelength", 0.0) * _density(c, el, "linematerial"))
            else:
                m = c.num(el, "striplength", 0.0) * c.num(el, "stripwidth", 0.0) * _density(c, el)
            return [_solid(name, m, x0, length, rp)]
        return []

    def instances(self, el: ET.Element, one: MassPart) -> list[MassPart]:
        n = int(self.ctx.num(el, "instancecount", 1.0))
        if not 1 <= n <= 100:
            raise self.ctx.fail(el, f"<instancecount> = {n}; allowed: 1 to 100")
        sep = self.ctx.num(el, "instanceseparation", 0.0, lo=None)
        return [MassPart(one.name, one.mass_kg, one.x_m + i * sep, one.iy_kg_m2) for i in range(n)]

    def protuberance(self, el: ET.Element, kind: str, x0: float, length: float, do: float, di: float) -> None:
        self.protuberances.append({
            "name": _cname(el), "kind": kind, "station_m": x0, "length_m": length,
            "outer_diameter_m": do, "inner_diameter_m": di,
            "count": int(self.ctx.num(el, "instancecount", 1.0)),
        })

    def fin_set(self, el: ET.Element, x0: float) -> list[MassPart]:
        c = self.ctx
        pts, _, how = _fin_outline(c, el)
        area, xc, yc = _polygon(pts)
        span = float(pts[:, 1].max())
        if area <= 0.0 or span <= 0.0:
            raise c.fail(el, "the fin outline has no area; allowed: a fin with positive area and span")
        x_le = float(pts[:, 0].min()) if el.tag == "freeformfinset" else 0.0
        root = pts[np.abs(pts[:, 1]) < 1e-12, 0]
        cr_outline = float(root.max() - root.min()) if root.size >= 2 else float(pts[:, 0].max() - x_le)
        cr, ct, s, exact = _equivalent_trapezoid(area, span, 0.0, yc)
        x_le += 0.5 * (cr_outline - cr)  # the equivalent root centred on the outline's root
        cr, ct, s, exact = _equivalent_trapezoid(area, span, xc - x_le, yc)
        if el.tag == "trapezoidfinset":
            cr, ct = c.num(el, "rootchord"), c.num(el, "tipchord")
            s, span = c.num(el, "sweeplength", lo=None), c.num(el, "height")
        elif not exact:
            how += " (tip chord clipped at 0: its centroid lies nearer the root than a triangle's)"
        n = int(c.num(el, "fincount", 1.0))
        if not 1 <= n <= 8:
            raise c.fail(el, f"<fincount> = {n}; allowed: 1 to 8")
        cant = c.num(el, "cant", 0.0, lo=None)
        if cant != 0.0:
            c.notes.append(f"fin set {_cname(el)!r}: cant {cant:g} deg ignored (the pitch-plane model has no roll)")
        thick = c.num(el, "thickness", 0.003)
        r_root = self.radius_at(x0 + 0.5 * cr)
        angle = c.num(el, "angleoffset", 0.0, lo=None)
        self.fins.append({
            "name": _cname(el), "role": "stabilisation", "root_le_m": x0 + x_le, "root_chord_m": cr,
            "tip_le_offset_m": s, "tip_chord_m": ct, "span_m": span, "thickness_m": thick, "count": n,
            "attached": True, "_how": how, "_angle": angle,
        })
        section = (el.findtext("crosssection") or "square").strip()
        if section not in _CROSS_SECTION_VOLUME:
            raise c.fail(el, f"<crosssection> = {_short(section)!r}; allowed: {', '.join(_CROSS_SECTION_VOLUME)}")
        if c.num(el, "filletradius", 0.0) > 0.0:
            c.notes.append(f"fin set {_cname(el)!r}: its fillets' mass is left out")
        rel = _CROSS_SECTION_VOLUME[section]
        rho = _density(c, el)
        m = rho * area * thick * n * rel
        rho_c = r_root + yc
        chord_eff = area / span
        # fins as flat plates: own chordwise spread, and their radial distance averaged over the roll
        # angle (sum of cos^2 = n/2 for n >= 3 evenly spaced fins)
        fin = MassPart(_cname(el), m, x0 + xc, m * (chord_eff ** 2 / 12.0 + rho_c ** 2 / 2.0 + span ** 2 / 36.0))
        th, tl = c.num(el, "tabheight", 0.0), c.num(el, "tablength", 0.0)
        if th <= 0.0 or tl <= 0.0:
            return [fin]
        tab_el = el.find("tabposition")
        where = tab_el.get("relativeto", "center") if tab_el is not None else "center"
        off = c.num(el, "tabposition", 0.0, lo=None)
        root_len = cr_outline  # the tab sits against the outline's root chord
        x_tab = {"front": x0 + off + 0.5 * tl, "top": x0 + off + 0.5 * tl,
                 "end": x0 + root_len - 0.5 * tl + off, "bottom": x0 + root_len - 0.5 * tl + off}.get(
            where, x0 + 0.5 * root_len + off)
        m_tab = rho * th * tl * thick * n * rel  # OpenRocket's fin volume holds the root tab (FinSet.java)
        tab = MassPart(_cname(el) + " tabs", m_tab, x_tab,
                       m_tab * (tl ** 2 / 12.0 + (r_root - 0.5 * th) ** 2 / 2.0))
        return [fin, tab]

    def overrides(self, el: ET.Element, x0: float, own: list[MassPart], kids: list[MassPart]) -> list[MassPart]:
        c = self.ctx
        has_m = el.find("overridemass") is not None
        has_cg = el.find("overridecg") is not None
        sub_m = (el.findtext("overridesubcomponentsmass") or "false").strip() == "true"
        sub_cg = (el.findtext("overridesubcomponentscg") or "false").strip() == "true"

        def retarget(parts: list[MassPart], mass: float | None, cg: float | None) -> list[MassPart]:
            total, xc, iy = _combined(parts, cg if cg is not None else x0)
            m_new = total if mass is None else mass
            scale = m_new / total if total > 0 else 0.0
            return [MassPart(_cname(el), m_new, xc if cg is None else cg, iy * scale)]

        cg = x0 + c.num(el, "overridecg", lo=None) if has_cg else None
        m = c.num(el, "overridemass") if has_m else None
        if has_m and sub_m:
            group = retarget(own + kids, m, cg if (has_cg and sub_cg) else None)
            if has_cg and not sub_cg:
                group = retarget(own + kids, m, None)
            return group
        own2 = retarget(own, m, cg if has_cg and not sub_cg else None) if (has_m or (has_cg and not sub_cg)) else own
        if has_cg and sub_cg:
            return retarget(own2 + kids, None, cg)
        return own2 + kids


def _motor_configs(root: ET.Element) -> tuple[list[str], str | None, dict[str, dict[int, bool]]]:
    rocket = root.find("rocket")
    ids, default = [], None
    active: dict[str, dict[int, bool]] = {}
    for mc in (rocket.findall("motorconfiguration") if rocket is not None else []):
        cid = mc.get("configid", "")
        ids.append(cid)
        if mc.get("default") == "true":
            default = cid
        st = {}
        for s in mc.findall("stage"):
            try:
                st[int(s.get("number", "-1"))] = s.get("active", "true") == "true"
            except ValueError:
                continue
        active[cid] = st
    return ids, default, active


def import_ork(path: str | os.PathLike[str], config: str | None = None,
               motor_files: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] = (),
               stage: int | None = None) -> OrkImport:
    """Read an OpenRocket design into an :class:`OrkImport` (the tables, the motor and notes).

    Parameters
    ----------
    path : the ``.ork`` file.
    config : motor configuration id (or its unique prefix); None: the design's default one.
    motor_files : RASP ``.eng`` (several motors each) or thrustcurve CSV files (one path or
        several) to find the configuration's motor in, before the built-in motors.
    stage : with a design whose motors sit in several stages, the index (0 = the top stage) of the
        lowest stage to fly: the stack of stages 0..stage flies on that stage's motor, the motors
        of the stages above carried unburnt as mass (their later ignition, and the staging, are not
        modelled). Without it such a design is refused.

    Raises
    ------
    OrkFileError : one line naming the file, the component and what is allowed.
    """
    p = Path(path)
    ctx = _Ctx(p.name)
    files = (motor_files,) if isinstance(motor_files, (str, os.PathLike)) else tuple(motor_files)
    try:
        return _import(ctx, p, config, tuple(str(f) for f in files), stage)
    except OrkFileError:
        raise
    except MotorFileError as exc:
        raise OrkFileError(f"{ctx.name}: {exc}") from None
    except RocketFileError as exc:
        raise OrkFileError(f"{ctx.name}: the imported rocket is not valid: {exc}") from None
    except (ValueError, TypeError, KeyError, IndexError, ArithmeticError, RecursionError, AttributeError) as exc:
        raise OrkFileError(f"{ctx.name}: cannot be imported ({type(exc).__name__}: {_short(exc)})") from None


def _import(ctx: _Ctx, p: Path, config: str | None, motor_files: tuple[str, ...], stage: int | None) -> OrkImport:
    root = _read_document(p)
    rocket = root.find("rocket")
    if rocket is None:
        raise OrkFileError(f"{ctx.name}: no <rocket> element; allowed: an OpenRocket design")
    stages = [s for s in _children(rocket)]
    for s in stages:
        if s.tag != "stage":
            raise ctx.fail(s, f"<{s.tag}> at the top of the rocket; allowed: stages")
    if not stages:
        raise OrkFileError(f"{ctx.name}: the rocket has no stages; allowed: at least one stage")
    _check_supported(ctx, rocket)
    ids, default, active = _motor_configs(root)
    if config is None:
        cid = default or (ids[0] if ids else None)
        if cid is None:
            raise OrkFileError(f"{ctx.name}: the design has no motor configuration; allowed: a design with a motor")
    else:
        hits = [i for i in ids if i == config] or [i for i in ids if i.startswith(config)]
        if len(hits) != 1:
            raise OrkFileError(f"{ctx.name}: --config {_short(config)!r} matches {len(hits)} configurations; "
                               f"allowed: one of {', '.join(ids)}")
        cid = hits[0]
    # which stages hold a motor of this configuration
    motors_by_stage: dict[int, list[tuple[ET.Element, ET.Element]]] = {}
    for si, st in enumerate(stages):
        if not active.get(cid, {}).get(si, True):
            continue
        for comp in st.iter():
            mm = comp.find("motormount")
            if mm is None:
                continue
            for mo in mm.findall("motor"):
                if mo.get("configid") == cid and (mo.findtext("designation") or "").strip():
                    motors_by_stage.setdefault(si, []).append((comp, mo))
    if not motors_by_stage:
        raise OrkFileError(f"{ctx.name}: motor configuration {cid} holds no motor; allowed: a configuration "
                           "with one motor")
    motor_stages = sorted(motors_by_stage)
    if stage is None:
        if len(motor_stages) > 1:
            names = [_cname(stages[i]) for i in motor_stages]
            raise ctx.fail(stages[motor_stages[-1]],
                           f"motors in {len(motor_stages)} stages ({', '.join(names)}): extra stages are not "
                           f"supported by the pitch-plane model; allowed: --stage N to fly stages 0..N as one "
                           f"rigid rocket on stage N's motor (N in {motor_stages})")
        fly_stage = motor_stages[-1]
        keep = len(stages)
    else:
        if stage not in motor_stages:
            raise OrkFileError(f"{ctx.name}: --stage {stage}: that stage holds no motor; allowed: {motor_stages}")
        fly_stage = stage
        keep = stage + 1
        if keep < len(stages):
            ctx.notes.append(f"stages below {_cname(stages[stage])!r} left off (--stage {stage})")
        if any(s < stage for s in motor_stages):
            ctx.notes.append(f"--stage {stage}: the motors of the stages above fly unburnt, as mass (no staging)")
    mounts = motors_by_stage[fly_stage]
    if len(mounts) > 1:
        raise ctx.fail(mounts[1][0], f"{len(mounts)} motors in one stage: clusters are not supported by the "
                       "pitch-plane model; allowed: one motor")

    w = _Walker(ctx)
    # pass 1: the external stack (body profile), stage by stage
    externals: list[tuple[ET.Element, float, float, int]] = []
    for si, st in enumerate(stages[:keep]):
        for comp in _children(st):
            x0, length, r0, r1 = w.external(comp)
            externals.append((comp, x0, length, si))
    stations = w.stations()
    nose_shape, nose_param, _, _ = w.nose  # type: ignore[misc]
    w.body = Body(nose_shape, tuple((x, d) for x, d in stations), nose_param)
    # radii of each external component for its mass
    prof = w.profile
    for i, ((comp, _, _, _), (_, _, r0, r1)) in enumerate(zip(externals, prof, strict=True)):
        if r1 < 0.0:  # an 'auto' transition aft radius: the next component's fore radius
            r1 = prof[i + 1][2] if i + 1 < len(prof) else r0
        w.meta[id(comp)] = {"r": max(r0, r1), "r0": r0, "r1": r1}
    # pass 2: masses, fins and drag items of everything; a stage's (and the rocket's) own mass and
    # CG overrides act over all it holds
    parts: list[MassPart] = []
    for si, st in enumerate(stages[:keep]):
        mine = [q for comp, x0, length, s_ in externals if s_ == si for q in w.walk(comp, x0, length, 0.0)]
        xs0 = min((x0 for _, x0, _, s_ in externals if s_ == si), default=0.0)
        parts.extend(w.overrides(st, xs0, [], mine))
    parts = w.overrides(rocket, 0.0, [], parts)
    # the motor
    mount_el, motor_el = mounts[0]
    maker = (motor_el.findtext("manufacturer") or "").strip()
    designation = (motor_el.findtext("designation") or "").strip()
    motor = find_motor(maker, designation, motor_files)
    if motor.name.replace(" ", "").upper() != designation.replace(" ", "").upper():
        ctx.notes.append(f"motor {maker} {designation}: flown as {motor.manufacturer} {motor.name}, the nearest "
                         "designation in the motor files (delay and propellant suffixes differ; the thrust curve "
                         "and masses are that motor's)")
    mount_x0 = next((x for c_, x, _, _ in externals if c_ is mount_el), None)
    if mount_x0 is None:
        mount_x0, mount_len = _find_placed(w, externals, mount_el)
    else:
        mount_len = ctx.num(mount_el, "length")
    overhang = ctx.num(mount_el.find("motormount"), "overhang", 0.0, lo=None)  # type: ignore[arg-type]
    motor_len = motor.length_m or ctx.num(motor_el, "length", 0.0)
    motor_dia = motor.diameter_m or ctx.num(motor_el, "diameter", 0.0)
    aft = mount_x0 + mount_len + overhang
    body_len = stations[-1][0]
    mount_m = min(aft, body_len)
    if aft > body_len + 1e-9:
        ctx.notes.append(f"motor nozzle {aft - body_len:.4f} m aft of the body end: the thrust point is put at the "
                         "body end")
    if motor.total_mass_kg is None or motor.propellant_mass_kg is None:
        raise OrkFileError(f"{ctx.name}: motor {maker} {designation} ({motor.source}) gives no masses; allowed: a "
                           "RASP file with its propellant and total mass")
    # unburnt motors of the stages above (--stage)
    for above in motor_stages:
        if above < fly_stage:
            for m_el, mo in motors_by_stage[above]:
                um = find_motor((mo.findtext("manufacturer") or "").strip(),
                                (mo.findtext("designation") or "").strip(), motor_files)
                ux0, ul = _find_placed(w, externals, m_el)
                u_aft = ux0 + ul + ctx.num(m_el.find("motormount"), "overhang", 0.0, lo=None)  # type: ignore[arg-type]
                parts.append(_solid(f"unburnt motor {um.name}", um.total_mass_kg or 0.0, u_aft - um.length_m,
                                    um.length_m, um.diameter_m / 2.0))
    dry_m, dry_xc, _ = _combined(parts)
    if dry_m <= 0.0:
        raise OrkFileError(f"{ctx.name}: the design's components weigh nothing; allowed: materials with a density")
    m_case = motor.total_mass_kg - motor.propellant_mass_kg
    # the motor: propellant a solid cylinder of 0.8 x its radius, the case a shell of radii 0.9 to 1,
    # both over the motor's length
    rm = motor_dia / 2.0
    prop = _solid("propellant", motor.propellant_mass_kg, aft - motor_len, motor_len, 0.8 * rm)
    case = MassPart("motor case", m_case, aft - 0.5 * motor_len,
                 m_case * ((rm ** 2 + (0.9 * rm) ** 2) / 4.0 + motor_len ** 2 / 12.0))
    m0, x0c, i0 = _combined(parts + [case, prop])
    m1, x1c, i1 = _combined(parts + [case])
    # fins: an equivalent trapezoid running past the body end moves forward onto it; identical
    # sets but for their roll angle make one set
    fins: list[dict[str, Any]] = []
    for f in w.fins:
        over = f["root_le_m"] + f["root_chord_m"] - body_len
        if over > 1e-12:
            if f["root_le_m"] - over < 0.0:
                raise OrkFileError(f"{ctx.name}: fin set {f['name']!r} is longer than the body; allowed: fins on "
                                   "the body")
            f["root_le_m"] -= over
            f["_how"] += f" (moved {over * 1000:.1f} mm forward to end at the body end: its centroid with it)"
        key = tuple(round(float(f[k]), 9) for k in ("root_le_m", "root_chord_m", "tip_le_offset_m", "tip_chord_m",
                                                    "span_m", "thickness_m"))
        twin = next((g for g in fins if g["_key"] == key), None)
        if twin is not None:
            twin["count"] += f["count"]
            twin["_how"] += f"; merged with {f['name']!r} (same fin at another roll angle)"
            if twin["count"] > 8:
                raise OrkFileError(f"{ctx.name}: fin sets {twin['name']!r} and {f['name']!r} make {twin['count']} "
                                   "fins at one station; allowed: at most 8")
        else:
            fins.append(dict(f, _key=key))
    fin_names: set[str] = set()
    for f in fins:
        base, k = f["name"] or "fins", 2
        while f["name"] in fin_names or not f["name"]:
            f["name"] = f"{base} {k}"
            k += 1
        fin_names.add(f["name"])
    name = (rocket.findtext("name") or p.stem).strip() or p.stem
    body: dict[str, Any] = {"nose_shape": nose_shape, "stations_m": stations}
    if nose_param is not None:
        body["nose_parameter"] = nose_param
    raw: dict[str, Any] = {
        "rocket": {"name": f"{name} ({maker} {designation})"},
        "body": body,
        "mass": {"liftoff_kg": m0, "burnout_kg": m1, "iy_liftoff_kg_m2": i0, "iy_burnout_kg_m2": i1,
                 "cg_liftoff_m": x0c, "cg_burnout_m": x1c},
        "motor": {"file": f"{motor.manufacturer}_{motor.name}.eng", "mount_m": mount_m},
        "fins": [{k: v for k, v in f.items() if not k.startswith("_")} for f in fins],
        "actuator": {"kind": "none"},
        "environment": dict(OPENROCKET_DEFAULTS),
        "simulation": {"duration_s": 60.0, "stop_at_apogee": True},
    }
    notes = ctx.notes + [f"fin set {f['name']!r}: {f['_how']}" for f in fins]
    imp = OrkImport(source=str(p), raw=raw, motor=motor, notes=notes, protuberances=w.protuberances,
                    parts=parts, dry_mass_kg=dry_m, dry_cg_m=dry_xc)
    if w.protuberances:
        imp.raw = dict(raw, protuberance=w.protuberances)
    imp.rocket()  # validate now: every problem is the import's
    return imp


def _find_placed(w: _Walker, externals: list[tuple[ET.Element, float, float, int]],
                 target: ET.Element) -> tuple[float, float]:
    """Station (m) and length (m) of an inner component, placed as the walk places it."""
    def search(el: ET.Element, x0: float, length: float) -> tuple[float, float] | None:
        prev = x0
        for ch in _children(el):
            cx, cl = w.place(ch, x0, length, prev)
            prev = cx + cl
            if ch is target:
                return cx, cl
            hit = search(ch, cx, cl)
            if hit is not None:
                return hit
        return None

    for comp, x0, length, _ in externals:
        if comp is target:
            return x0, length
        hit = search(comp, x0, length)
        if hit is not None:
            return hit
    raise OrkFileError(f"{w.ctx.name}: component {_cname(target)!r}: motor mount not placed")


def rocket_from_ork(path: str | os.PathLike[str], config: str | None = None,
                    motor_files: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] = (),
                    stage: int | None = None) -> Rocket:
    """The :class:`Rocket` of an OpenRocket design (see :func:`import_ork`); it flies passively."""
    return import_ork(path, config, motor_files, stage).rocket()


# ---------------------------------------------------------------------------------------------
# Writing the TOML
# ---------------------------------------------------------------------------------------------


def _v(x: Any) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, str):  # a TOML basic string: backslash, quote and control characters escaped
        return '"' + "".join(ch if ch.isprintable() and ch not in '"\\' else
                             ("\\" + ch if ch in '"\\' else f"\\U{ord(ch):08x}") for ch in x) + '"'
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return repr(x)
    if isinstance(x, list | tuple):
        return "[" + ", ".join(_v(i) for i in x) + "]"
    raise TypeError(type(x).__name__)


def write_rocket_toml(imp: OrkImport, out: str | os.PathLike[str]) -> tuple[Path, Path]:
    """Write the imported rocket as a commented TOML file and its motor as a single-motor RASP
    file beside it; return both paths. Each file is written to a temporary name, synced and
    moved into place, so a killed run leaves no half-written file."""
    out = Path(out)
    raw = imp.raw
    L: list[str] = []

    def add(line: str) -> None:  # a comment or a table line: no control character may break the TOML
        L.append("".join(ch if ch.isprintable() else " " for ch in line))

    motor_path = out.with_name(f"{out.stem}.{_safe(imp.motor.manufacturer)}_{_safe(imp.motor.name)}.eng")
    add(f"# Imported by `rocket-env import` from the OpenRocket design {Path(imp.source).name}.")
    add("# Units by suffix (_m, _kg, _deg); stations in m from the nose tip, aft positive.")
    add("# The design carries no launch conditions: [environment] holds OpenRocket's new-simulation defaults")
    add("# (core/simulation/SimulationOptions.java, Preferences.java). The rocket flies passively; to add")
    add("# control see docs/openrocket.md ([actuator] kind = \"tvc\", or a [[fins]] set with role = \"control\").")
    for n in imp.notes:
        add(f"# note: {n}")
    add("")
    add("[rocket]")
    add(f"name = {_v(raw['rocket']['name'])}")
    add("")
    b = raw["body"]
    add("[body]                                    # nose exact (OpenRocket Transition.Shape); transitions conical")
    add(f"nose_shape = {_v(b['nose_shape'])}")
    if "nose_parameter" in b:
        add(f"nose_parameter = {_v(float(b['nose_parameter']))}            # OpenRocket shapeparameter")
    add("# [x, diameter]: the first is the nose shoulder; tubes and transitions follow")
    add(f"stations_m = {_v([[float(x), float(d)] for x, d in b['stations_m']])}")
    add("")
    m = raw["mass"]
    mo = imp.motor
    add("[mass]                                    # components (density x shape volume, or the file's mass")
    add(f"# and overrides) = {imp.dry_mass_kg:.6g} kg at {imp.dry_cg_m:.6g} m, plus the motor; burnout = without "
        "the propellant")
    if len(imp.parts) <= 80:
        add("#   component                                   mass g     x_cg mm")
        for q in imp.parts:
            add(f"#   {q.name[:42]:<42} {q.mass_kg * 1000:9.3f} {q.x_m * 1000:10.1f}")
        add(f"#   motor {mo.manufacturer} {mo.name}: {mo.total_mass_kg * 1000:.1f} g loaded, "
            f"{(mo.propellant_mass_kg or 0.0) * 1000:.1f} g propellant" if mo.total_mass_kg is not None else "#")
    for k in ("liftoff_kg", "burnout_kg", "iy_liftoff_kg_m2", "iy_burnout_kg_m2", "cg_liftoff_m", "cg_burnout_m"):
        add(f"{k} = {_v(float(m[k]))}")
    add("")
    add("[motor]                                   # the configuration's motor, found in "
        f"{Path(mo.source).name}")
    add(f"file = {_v(motor_path.name)}   # {mo.manufacturer} {mo.name}, {mo.total_impulse_ns:.1f} N s")
    add(f"mount_m = {_v(float(raw['motor']['mount_m']))}             # nozzle: mount aft end + overhang")
    for f in raw["fins"]:
        add("")
        add("[[fins]]")
        for k, val in f.items():
            add(f"{k} = {_v(val)}")
    for pr in imp.protuberances:
        add("")
        add("[[protuberance]]            # launch lugs / rail buttons: drag only (\"extended\" aero)")
        for k, val in pr.items():
            add(f"{k} = {_v(val)}")
    add("")
    add("[actuator]")
    add('kind = "none"                             # passive, as designed')
    add("")
    e = raw["environment"]
    add("[environment]                             # OpenRocket new-simulation defaults")
    add(f"rail_length_m = {_v(e['rail_length_m'])}                      # launch rod length 1 m")
    add(f"rail_angle_deg = {_v(math.degrees(e['rail_angle_rad']))}                    # rod angle 0")
    add(f"wind_speed_m_s = {_v(e['wind_speed_m_s'])}                     # wind average 2 m/s")
    add(f"gust_sd_m_s = {_v(e['gust_sd_m_s'])}                        # turbulence intensity 10 % of the average")
    add(f"site_altitude_m = {_v(e['site_altitude_m'])}                    # launch altitude 0 m, ISA atmosphere")
    add("")
    add("[simulation]")
    add(f"duration_s = {_v(raw['simulation']['duration_s'])}")
    add("stop_at_apogee = true")
    text = "\n".join(L) + "\n"
    _atomic_write(motor_path, eng_text(mo, f"{mo.manufacturer} {mo.name} from {Path(mo.source).name}"))
    _atomic_write(out, text)
    return out, motor_path


def _safe(s: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in s) or "motor"


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    data = text.encode("utf-8")
    write_atomic(path, lambda fh: fh.write(data))
