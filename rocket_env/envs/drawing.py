"""Headless-safe 2-D renderer of the pitch plane, for ``render_mode="rgb_array"`` and ``"human"``.

:func:`rocket_outline` turns a :class:`~rocket_env.config.Rocket` into polygons once;
:func:`draw_frame` draws one :class:`FrameState` with Pillow (no matplotlib, about a millisecond at
400 x 400); :func:`write_video` saves frames as ``.gif`` (Pillow) or ``.mp4`` (``ffmpeg``);
:class:`HumanViewer` shows frames in a matplotlib window and does nothing (after one warning) where
there is no display.

Screen conventions: right is global +Z (downrange), up is global +X (altitude). With pitch angle
theta (S0-CONV-3) the nose points along (-sin theta, cos theta) on screen and body +z along
(cos theta, sin theta). The view is fixed and centred on the CG; the rocket spans
:data:`ROCKET_FRACTION` of the frame's smaller side, so a station ``x_m`` aft of the nose tip lies
``(x_m - cg_m) * ROCKET_FRACTION * min(width, height) / length_m`` pixels aft of the frame centre.

The force application point is red when the total normal force is negative on body z and green when
it is positive (S0-GFX-1), grey when it is about zero. Angles are radians everywhere except the text
overlay, which shows degrees.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from rocket_env.config import Rocket
from rocket_env.validate import integer

ROCKET_FRACTION = 0.7
"""Rocket length as a fraction of the frame's smaller side."""
FORCE_ZERO_N = 1e-3
"""Normal forces with ``|F| <=`` this (N) count as zero: the force point is drawn grey."""
MIN_FRAME_PX = 64
_COMPACT_BELOW_PX = 240
VIDEO_SUFFIXES = (".gif", ".mp4")
GIF_MAX_FPS = 50.0  # 20 ms a frame: browsers stretch shorter GIF delays to about 100 ms

# colours (RGB)
SKY_TOP = (196, 224, 250)
SKY_BOTTOM = (255, 255, 255)
BODY_FILL = (205, 208, 214)
BODY_EDGE = (60, 60, 70)
FIN_FILL = (120, 124, 136)
CONTROL_FIN_FILL = (70, 90, 170)
NOZZLE_FILL = (45, 45, 50)
THRUST = (255, 140, 0)
AXIS = (90, 90, 90)
SETPOINT = (0, 110, 255)
CP_RING = (0, 0, 190)
FORCE_NEGATIVE = (220, 0, 0)
FORCE_POSITIVE = (0, 170, 0)
FORCE_ZERO = (140, 140, 140)
WIND = (40, 40, 40)
TEXT = (0, 0, 0)

_NOSE_POINTS = 24
_NON_INTERACTIVE_BACKENDS = frozenset({"agg", "pdf", "svg", "ps", "cairo", "template"})


# ---------------------------------------------------------------------------------------------
# Geometry, built once per rocket
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RocketOutline:
    """Polygons of one rocket in body coordinates: ``x_m`` aft of the nose tip, ``y_m`` lateral (body z).

    ``body`` is the (K, 2) profile of the body of revolution, both sides, from the nose tip down the
    +y side, across the base and back up the -y side; its last point repeats the first. ``fins``
    holds one (4, 2) polygon (root LE, tip LE, tip TE, root TE) per side (+y, then -y) per fin set,
    in the order of ``rocket.fins``; ``control_fin`` flags the polygons of the control fin set,
    which :func:`draw_frame` rotates by the fin angle about their root-chord mid point.
    """

    body: np.ndarray
    fins: tuple[np.ndarray, ...]
    control_fin: tuple[bool, ...]
    length_m: float
    diameter_m: float
    mount_m: float
    actuator_kind: str


def rocket_outline(rocket: Rocket) -> RocketOutline:
    """Outline polygons of ``rocket`` (S0-GEO-1, S0-GEO-3) for :func:`draw_frame`.

    The nose is sampled at ``_NOSE_POINTS`` stations (tangent ogive or cone); aft of the shoulder
    the profile is piecewise linear through ``rocket.body.stations_m``. Fins are drawn in the
    pitch plane on both sides, root on the body surface, whatever their count.
    """
    body = rocket.body
    ln = body.nose_length_m
    xs = [ln * (i / _NOSE_POINTS) ** 1.5 for i in range(1, _NOSE_POINTS)]  # denser near the tip
    upper = [(0.0, 0.0)] + [(x, body.radius_at(x)) for x in xs]
    upper += [(x, d / 2.0) for x, d in body.stations_m]
    lower = [(x, -r) for x, r in reversed(upper[1:])]
    profile = np.array(upper + lower + [(0.0, 0.0)], dtype=float)

    fins: list[np.ndarray] = []
    control: list[bool] = []
    for fs in rocket.fins:
        x_le = fs.root_le_m
        x_te = fs.root_le_m + fs.root_chord_m
        r_le = body.radius_at(min(max(x_le, 1e-9), body.length_m))
        r_te = body.radius_at(min(max(x_te, 1e-9), body.length_m))
        r_tip = body.radius_at(min(max(x_le + 0.5 * fs.root_chord_m, 1e-9), body.length_m)) + fs.span_m
        x_tip_le = x_le + fs.tip_le_offset_m
        for side in (1.0, -1.0):
            fins.append(np.array([
                (x_le, side * r_le), (x_tip_le, side * r_tip), (x_tip_le + fs.tip_chord_m, side * r_tip),
                (x_te, side * r_te),
            ], dtype=float))
            control.append(fs.role == "control")
    return RocketOutline(
        body=profile, fins=tuple(fins), control_fin=tuple(control), length_m=float(body.length_m),
        diameter_m=float(body.max_diameter_m), mount_m=float(rocket.motor.mount_m),
        actuator_kind=rocket.actuator.kind,
    )


# ---------------------------------------------------------------------------------------------
# One frame
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FrameState:
    """What one frame shows (SI units, radians; stations in m aft of the nose tip).

    ``normal_force_n`` is the total normal force on body z (aerodynamic plus TVC side force) and
    ``force_point_m`` the station where it acts; its sign sets the force point's colour (S0-GFX-1).
    ``wind_m_s`` is the horizontal wind toward +Z.
    """

    t_s: float
    theta_rad: float
    setpoint_rad: float
    actuator_rad: float
    cg_m: float
    cp_m: float
    thrust_n: float
    max_thrust_n: float
    normal_force_n: float
    force_point_m: float
    altitude_m: float
    airspeed_m_s: float
    alpha_rad: float
    wind_m_s: float
    label: str = ""


def _finite(*values: float) -> bool:
    try:
        return all(math.isfinite(v) for v in values)
    except (TypeError, ValueError):
        return False


@lru_cache(maxsize=8)
def _background(width: int, height: int) -> Image.Image:
    """Sky gradient, light blue at the top to white at the bottom (cached per size)."""
    s = np.linspace(0.0, 1.0, height)[:, None]
    top, bottom = np.array(SKY_TOP, dtype=float), np.array(SKY_BOTTOM, dtype=float)
    column = (top + (bottom - top) * s).round().astype(np.uint8)  # (height, 3)
    rgb = np.ascontiguousarray(np.broadcast_to(column[:, None, :], (height, width, 3)))
    return Image.fromarray(rgb, "RGB")


class _Glyphs:
    """Text with Pillow's default font, glyph masks rendered once and cached.

    FreeType renders a line in about 0.2 ms, most of a frame's budget; pasting cached glyph masks
    (no kerning) takes a few microseconds per line.
    """

    def __init__(self, size: int):
        try:
            self.font: Any = ImageFont.load_default(size=size)
        except TypeError:  # Pillow < 10.1: the fixed bitmap font
            self.font = ImageFont.load_default()
        try:
            ascent, descent = self.font.getmetrics()
            self.height = int(ascent + descent)
        except AttributeError:
            self.height = int(self.font.getbbox("Ag")[3]) + 2
        self._cache: dict[str, np.ndarray] = {}

    def glyph(self, ch: str) -> np.ndarray:
        cell = self._cache.get(ch)
        if cell is None:
            advance = max(1, int(round(self.font.getlength(ch))))
            im = Image.new("L", (advance, self.height), 0)
            ImageDraw.Draw(im).text((0, 0), ch, fill=255, font=self.font)
            cell = self._cache[ch] = np.asarray(im, dtype=np.uint8)
        return cell

    def mask(self, lines: Sequence[str], spacing: int = 2) -> np.ndarray:
        """(H, W) uint8 coverage of ``lines``, left-aligned."""
        rows = [np.concatenate([self.glyph(ch) for ch in line], axis=1) if line else
                np.zeros((self.height, 1), np.uint8) for line in lines]
        width = max(r.shape[1] for r in rows)
        step = self.height + spacing
        out = np.zeros((step * len(rows) - spacing, width), np.uint8)
        for i, r in enumerate(rows):
            out[i * step:i * step + self.height, :r.shape[1]] = r
        return out


@lru_cache(maxsize=8)
def _glyphs(size: int) -> _Glyphs:
    return _Glyphs(size)


def _paste_text(img: Image.Image, mask: np.ndarray, x: int, y: int, panel: bool) -> None:
    """Paste text coverage ``mask`` at pixel (x, y), over a whitened panel if ``panel``."""
    h, w = mask.shape
    if panel:
        box = (max(x - 3, 0), max(y - 2, 0), min(x + w + 3, img.width), min(y + h + 2, img.height))
        if box[2] > box[0] and box[3] > box[1]:
            region = img.crop(box)
            img.paste(Image.blend(region, Image.new("RGB", region.size, (255, 255, 255)), 0.65), box)
    img.paste(TEXT, (x, y), Image.fromarray(mask, "L"))


def _fmt(value: float, decimals: int) -> str:
    """Fixed-point text for a number, short even for huge or non-finite values."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "?"
    if not math.isfinite(v) or abs(v) >= 1e6:
        return f"{v:.3g}"
    return f"{v:.{decimals}f}"


def _deg(value: float) -> float:
    try:
        return math.degrees(float(value))
    except (TypeError, ValueError, OverflowError):
        return math.nan


class _View:
    """Maps body coordinates (x aft of the nose tip, y on body z) to pixels for one frame."""

    def __init__(self, width: int, height: int, length_m: float, cg_m: float, theta_rad: float):
        self.cx, self.cy = 0.5 * width, 0.5 * height
        self.ppm = ROCKET_FRACTION * min(width, height) / length_m
        self.cg_m = cg_m
        self.limit = 4.0 * max(width, height)  # clip pixel coordinates far off the frame
        s, c = math.sin(theta_rad), math.cos(theta_rad)
        self.nose = (-s, c)  # screen (right, up) of the nose direction
        self.zdir = (c, s)  # screen (right, up) of body +z

    def points(self, xy: np.ndarray) -> list[float]:
        """Flat pixel list [px0, py0, px1, ...] of body points ``xy`` (N, 2)."""
        fwd = self.cg_m - xy[:, 0]
        lat = xy[:, 1]
        px = self.cx + self.ppm * (fwd * self.nose[0] + lat * self.zdir[0])
        py = self.cy - self.ppm * (fwd * self.nose[1] + lat * self.zdir[1])
        out = np.empty(2 * len(xy))
        out[0::2] = np.clip(px, -self.limit, self.limit)
        out[1::2] = np.clip(py, -self.limit, self.limit)
        return out.tolist()

    def point(self, x_m: float, y_m: float = 0.0) -> tuple[float, float]:
        px, py = self.points(np.array([[x_m, y_m]]))
        return px, py

    def direction(self, fwd: float, lat: float) -> tuple[float, float]:
        """Pixel-space unit-ish vector (right, down) of the body direction (forward, body z)."""
        return (fwd * self.nose[0] + lat * self.zdir[0], -(fwd * self.nose[1] + lat * self.zdir[1]))


def rotate(poly: np.ndarray, centre: np.ndarray, delta_rad: float) -> np.ndarray:
    """Rotate a body-coordinate polygon so that its forward direction (-x) turns toward +y by delta.

    A deflection delta points the chord forward along body (cos delta, sin delta) in (x forward, z),
    which is the sense of S0-CONV-8 (alpha_fin = alpha - delta).
    """
    c, s = math.cos(delta_rad), math.sin(delta_rad)
    d = poly - centre
    # in (x aft, y) coordinates the forward unit vector (-1, 0) must map to (-c, s): rotation by -delta
    rot = np.array([[c, s], [-s, c]])
    return centre + d @ rot.T


def _arrow(draw: ImageDraw.ImageDraw, tail: tuple[float, float], head: tuple[float, float],
           colour: tuple[int, int, int], width: int, head_px: float) -> None:
    dx, dy = head[0] - tail[0], head[1] - tail[1]
    n = math.hypot(dx, dy)
    if n < 1.0:
        return
    ux, uy = dx / n, dy / n
    h = min(head_px, 0.6 * n)
    base = (head[0] - h * ux, head[1] - h * uy)
    draw.line([tail, base], fill=colour, width=width)
    w = 0.5 * h
    draw.polygon([head, (base[0] - w * uy, base[1] + w * ux), (base[0] + w * uy, base[1] - w * ux)], fill=colour)


def _dashed(draw: ImageDraw.ImageDraw, start: tuple[float, float], direction: tuple[float, float], length: float,
            colour: tuple[int, int, int], width: int, dash: float, gap: float) -> None:
    pos = 0.0
    while pos < length:
        end = min(pos + dash, length)
        draw.line([(start[0] + pos * direction[0], start[1] + pos * direction[1]),
                   (start[0] + end * direction[0], start[1] + end * direction[1])], fill=colour, width=width)
        pos = end + gap


def draw_frame(outline: RocketOutline, state: FrameState, width: int = 400, height: int = 400) -> np.ndarray:
    """Draw one frame of the pitch plane as a (height, width, 3) uint8 RGB array.

    Elements whose state values are not finite are skipped (a non-finite theta skips the rocket
    and its marks; a non-finite actuator angle draws the fins and nozzle undeflected); stations are
    clipped to [-L, 2L] and the thrust fraction to [0, 1].
    """
    width = integer("width", width, lo=MIN_FRAME_PX, allowed=f"an integer >= {MIN_FRAME_PX} (pixels)")
    height = integer("height", height, lo=MIN_FRAME_PX, allowed=f"an integer >= {MIN_FRAME_PX} (pixels)")
    img = _background(width, height).copy()
    draw = ImageDraw.Draw(img)
    side = min(width, height)
    length = outline.length_m
    diameter = outline.diameter_m

    def station(value: float) -> float:
        return min(max(float(value), -length), 2.0 * length)

    cg = station(state.cg_m) if _finite(state.cg_m) else 0.5 * length
    theta = float(state.theta_rad) if _finite(state.theta_rad) else None
    view = _View(width, height, length, cg, theta if theta is not None else 0.0)
    centre = (view.cx, view.cy)
    ray_px = 0.47 * side

    # setpoint direction (dashed) and the current axis (thin), both from the CG
    if _finite(state.setpoint_rad):
        sp = float(state.setpoint_rad)
        _dashed(draw, centre, (-math.sin(sp), -math.cos(sp)), ray_px, SETPOINT, max(1, side // 200), 0.02 * side,
                0.0125 * side)

    if theta is not None:
        act = float(state.actuator_rad) if _finite(state.actuator_rad) else 0.0
        act = min(max(act, -math.pi), math.pi)
        fin_angle = act if outline.actuator_kind == "fin" else 0.0
        tvc_angle = act if outline.actuator_kind == "tvc" else 0.0

        for poly, is_control in zip(outline.fins, outline.control_fin, strict=True):
            if is_control and fin_angle != 0.0:
                poly = rotate(poly, 0.5 * (poly[0] + poly[3]), fin_angle)
            draw.polygon(view.points(poly), fill=CONTROL_FIN_FILL if is_control else FIN_FILL, outline=BODY_EDGE)
        draw.polygon(view.points(outline.body), fill=BODY_FILL, outline=BODY_EDGE)

        # nozzle at the mount, exhaust along -(cos d, sin d) in (forward, body z)
        c, s = math.cos(tvc_angle), math.sin(tvc_angle)
        n_len = max(length - outline.mount_m, 0.0) + 0.6 * diameter
        throat, exit_ = 0.15 * diameter, 0.3 * diameter
        m = outline.mount_m
        # body coordinates (x aft, y): exhaust direction is (c, -s), its normal (s, c)
        ex, ey = c, -s
        nx, ny = s, c
        nozzle = np.array([
            (m + throat * nx, throat * ny), (m + n_len * ex + exit_ * nx, n_len * ey + exit_ * ny),
            (m + n_len * ex - exit_ * nx, n_len * ey - exit_ * ny), (m - throat * nx, -throat * ny),
        ])
        draw.polygon(view.points(nozzle), fill=NOZZLE_FILL)

        # thrust arrow: head at the nozzle exit, pointing along the force on the rocket
        if _finite(state.thrust_n, state.max_thrust_n) and state.max_thrust_n > 0.0 and state.thrust_n > 0.0:
            frac = min(max(float(state.thrust_n) / float(state.max_thrust_n), 0.0), 1.0)
            a_len = frac * 0.2 * length
            head = view.point(m + n_len * ex, n_len * ey)
            tail = view.point(m + (n_len + a_len) * ex, (n_len + a_len) * ey)
            _arrow(draw, tail, head, THRUST, max(2, side // 130), 0.03 * side)

        # current axis, thin, from the CG past the nose
        nose_dir = view.direction(1.0, 0.0)
        draw.line([centre, (centre[0] + ray_px * nose_dir[0], centre[1] + ray_px * nose_dir[1])], fill=AXIS,
                  width=1)

        r_mark = max(4.0, side / 60.0)
        if _finite(state.cp_m):
            px, py = view.point(station(state.cp_m))
            r = 1.25 * r_mark
            draw.ellipse([px - r, py - r, px + r, py + r], outline=CP_RING, width=max(2, side // 160))
        if _finite(state.cg_m):
            px, py = view.point(cg)
            box = [px - r_mark, py - r_mark, px + r_mark, py + r_mark]
            draw.ellipse(box, fill=(255, 255, 255), outline=(0, 0, 0))
            draw.pieslice(box, 0, 90, fill=(0, 0, 0))
            draw.pieslice(box, 180, 270, fill=(0, 0, 0))
        if _finite(state.force_point_m, state.normal_force_n):
            f = float(state.normal_force_n)
            colour = FORCE_ZERO if abs(f) <= FORCE_ZERO_N else (FORCE_NEGATIVE if f < 0.0 else FORCE_POSITIVE)
            px, py = view.point(station(state.force_point_m))
            r = 0.75 * r_mark
            draw.ellipse([px - r, py - r, px + r, py + r], fill=colour)

    # wind arrow, bottom right: length ~ wind speed, pointing toward +Z (right) for positive wind
    compact = side < _COMPACT_BELOW_PX  # small frames: fewer, shorter lines
    glyphs = _glyphs(8 if compact else max(10, round(side / 36)))
    wx, wy = width - 0.16 * side, height - 0.06 * side
    if _finite(state.wind_m_s):
        w_px = min(max(float(state.wind_m_s) * 0.02 * side, -0.13 * side), 0.13 * side)
        _arrow(draw, (wx - 0.5 * w_px, wy), (wx + 0.5 * w_px, wy), WIND, max(1, side // 200), 0.025 * side)
    wind_text = glyphs.mask([f"{'' if compact else 'wind '}{_fmt(state.wind_m_s, 1)} m/s"])
    _paste_text(img, wind_text, min(int(wx - wind_text.shape[1] / 2), width - wind_text.shape[1] - 2),
                int(wy - 0.025 * side - wind_text.shape[0]), False)

    kind = {"tvc": "TVC", "fin": "fin"}.get(outline.actuator_kind, "actuator")
    theta_deg, sp_deg, act_deg = _deg(state.theta_rad), _deg(state.setpoint_rad), _deg(state.actuator_rad)
    if compact:
        lines = [f"t {_fmt(state.t_s, 2)} s", f"pitch {_fmt(theta_deg, 1)} deg", f"sp {_fmt(sp_deg, 1)} deg"]
    else:
        lines = [
            f"t {_fmt(state.t_s, 2)} s",
            f"pitch {_fmt(theta_deg, 1)} deg   setpoint {_fmt(sp_deg, 1)} deg",
            f"{kind} {_fmt(act_deg, 1)} deg   alpha {_fmt(_deg(state.alpha_rad), 1)} deg",
            f"alt {_fmt(state.altitude_m, 1)} m   V {_fmt(state.airspeed_m_s, 1)} m/s   T {_fmt(state.thrust_n, 1)} N",
        ]
    if state.label:
        lines.insert(0, str(state.label)[: 20 if compact else 80])
    _paste_text(img, glyphs.mask(lines), 3 if compact else 4, 2 if compact else 3, True)
    return np.array(img, dtype=np.uint8)


# ---------------------------------------------------------------------------------------------
# Video files
# ---------------------------------------------------------------------------------------------


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: float = 50.0) -> Path:
    """Write RGB frames (each (H, W, 3) uint8, all the same shape) to ``path`` and return it.

    ``.gif`` uses Pillow and plays in real time at ``fps`` up to :data:`GIF_MAX_FPS`, above it
    with every k-th frame (:func:`gif_timing`); ``.mp4`` pipes raw frames to ``ffmpeg`` at ``fps``
    (RuntimeError if it is not on PATH). Parent folders are created.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"video path {str(path)!r}: suffix {path.suffix!r} is not supported; use one of "
                         + ", ".join(VIDEO_SUFFIXES))
    if not _finite(fps) or fps <= 0.0:
        raise ValueError(f"fps = {fps!r}: must be a finite number > 0")
    arrays = [np.asarray(f) for f in frames]
    if not arrays:
        raise ValueError("frames is empty: need at least one frame to write a video")
    shape = arrays[0].shape
    for i, a in enumerate(arrays):
        if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
            raise ValueError(f"frame {i}: must be an (H, W, 3) uint8 RGB array, got shape {a.shape} dtype {a.dtype}")
        if a.shape != shape:
            raise ValueError(f"frame {i}: shape {a.shape} differs from frame 0's {shape}; all frames must match")

    if suffix == ".mp4":
        ffmpeg = shutil.which("ffmpeg")
        if ffmpeg is None:
            raise RuntimeError("ffmpeg was not found on PATH, so .mp4 cannot be written; install ffmpeg, "
                               "or write a .gif, which needs only Pillow")
        path.parent.mkdir(parents=True, exist_ok=True)
        _pipe_to_ffmpeg(ffmpeg, arrays, path, fps)
        return path

    path.parent.mkdir(parents=True, exist_ok=True)
    step, durations_ms = gif_timing(len(arrays), fps)
    images = [Image.fromarray(a, "RGB") for a in arrays[::step]]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=durations_ms, loop=0)
    return path


def gif_timing(n_frames: int, fps: float) -> tuple[int, list[int]]:
    """(keep every ``step``-th frame, each kept frame's delay in ms) that plays ``n_frames`` at
    ``fps`` in real time as a GIF.

    GIF delays are whole centiseconds and browsers show delays under 20 ms as about 100 ms, so a
    rate above :data:`GIF_MAX_FPS` keeps every ``ceil(fps / GIF_MAX_FPS)``-th frame; the delays are
    whole centiseconds chosen so that the running total stays on the real clock (30 fps: 30, 40, 30
    ms, ...), and the whole GIF lasts the kept frames' real time.
    """
    step = max(1, math.ceil(fps / GIF_MAX_FPS - 1e-9))
    kept = len(range(0, n_frames, step))
    interval_cs = 100.0 * step / fps
    ends = [round((i + 1) * interval_cs) for i in range(kept)]
    return step, [10 * (b - a) for a, b in zip([0, *ends[:-1]], ends, strict=True)]


def _pipe_to_ffmpeg(ffmpeg: str, frames: list[np.ndarray], path: Path, fps: float) -> None:
    h, w = frames[0].shape[:2]
    cmd = [
        ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
        "-r", f"{fps:g}", "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p", str(path),
    ]
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=err)
        assert proc.stdin is not None
        try:
            for a in frames:
                proc.stdin.write(np.ascontiguousarray(a).tobytes())
        except BrokenPipeError:
            pass  # ffmpeg quit early; its exit status and message are reported below
        finally:
            try:
                proc.stdin.close()
            except BrokenPipeError:
                pass
        rc = proc.wait()
        if rc != 0:
            err.seek(0)
            message = err.read().decode(errors="replace").strip()
            raise RuntimeError(f"ffmpeg failed (exit status {rc}) writing {str(path)!r}: {message}")


# ---------------------------------------------------------------------------------------------
# render_mode="human"
# ---------------------------------------------------------------------------------------------


class HumanViewer:
    """Shows frames in a matplotlib window (``render_mode="human"``).

    Headless-safe: with a non-interactive backend (Agg, pdf, ...) or no display on Linux, ``show``
    warns once and then does nothing; it never raises. matplotlib is imported on the first ``show``.
    """

    def __init__(self, fps: float):
        if not _finite(fps) or fps <= 0.0:
            raise ValueError(f"fps = {fps!r}: must be a finite number > 0")
        self.fps = float(fps)
        self._plt: Any = None
        self._fig: Any = None
        self._image: Any = None
        self._disabled = False

    def _headless_reason(self) -> str:
        import matplotlib

        backend = str(matplotlib.get_backend()).lower()
        if backend in _NON_INTERACTIVE_BACKENDS:
            return f"matplotlib backend {backend!r} is non-interactive"
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            return "no DISPLAY is set"
        return ""

    def _disable(self, reason: str) -> None:
        self._disabled = True
        warnings.warn(f"render_mode='human': {reason}; frames are not shown (use render_mode='rgb_array')",
                      RuntimeWarning, stacklevel=3)

    def show(self, frame: np.ndarray) -> None:
        """Show ``frame`` ((H, W, 3) uint8) and pause 1/fps s; a no-op where no window can open."""
        if self._disabled:
            return
        try:
            if self._plt is None:
                reason = self._headless_reason()
                if reason:
                    self._disable(reason)
                    return
                import matplotlib.pyplot as plt

                self._plt = plt
            plt = self._plt
            if self._fig is None or not plt.fignum_exists(self._fig.number):
                self._fig, ax = plt.subplots()
                ax.set_axis_off()
                self._fig.subplots_adjust(0, 0, 1, 1)
                self._image = ax.imshow(frame)
            elif self._image.get_array().shape != np.shape(frame):
                self._image.remove()
                self._image = self._fig.axes[0].imshow(frame)
            else:
                self._image.set_data(frame)
            plt.pause(1.0 / self.fps)
        except Exception as exc:  # a viewer must not take the simulation down
            self._disable(f"showing the frame failed ({type(exc).__name__}: {exc})")

    def close(self) -> None:
        """Close the window, if one is open (safe to call more than once)."""
        if self._fig is not None and self._plt is not None:
            try:
                self._plt.close(self._fig)
            except Exception:  # closing must not raise either
                pass
        self._fig = None
        self._image = None


__all__ = [
    "FORCE_ZERO_N", "GIF_MAX_FPS", "ROCKET_FRACTION", "FrameState", "HumanViewer", "RocketOutline", "draw_frame",
    "gif_timing", "rocket_outline", "write_video",
]
