"""The 2-D pitch-plane renderer (rocket_env.envs.drawing): geometry, frame contents, video files, human viewer."""

from __future__ import annotations

import math
import os
import shutil
import sys
import warnings
from dataclasses import replace

import matplotlib
import numpy as np
import pytest
from PIL import Image

from rocket_env.config import load_rocket
from rocket_env.envs import drawing
from rocket_env.envs.drawing import (
    ROCKET_FRACTION,
    FrameState,
    HumanViewer,
    draw_frame,
    rocket_outline,
    write_video,
)

W = H = 400


@pytest.fixture(scope="module")
def outlines():
    return {name: rocket_outline(load_rocket(name)) for name in ("tvc", "active_fins", "passive")}


def _state(**kw) -> FrameState:
    base = dict(
        t_s=1.0, theta_rad=0.0, setpoint_rad=0.0, actuator_rad=0.0, cg_m=0.55, cp_m=0.7, thrust_n=15.0,
        max_thrust_n=25.0, normal_force_n=0.0, force_point_m=0.8, altitude_m=10.0, airspeed_m_s=12.0,
        alpha_rad=0.02, wind_m_s=2.0, label="test",
    )
    base.update(kw)
    return FrameState(**base)


def _pixel(outline, state: FrameState, x_m: float, width: int = W, height: int = H) -> tuple[int, int]:
    """(column, row) of station x_m on the axis, from the documented view (CG at the centre)."""
    ppm = ROCKET_FRACTION * min(width, height) / outline.length_m
    aft = (x_m - state.cg_m) * ppm
    # aft on screen (right, up) is (sin theta, -cos theta); rows grow downward
    col = width / 2 + aft * math.sin(state.theta_rad)
    row = height / 2 + aft * math.cos(state.theta_rad)
    return int(round(col)), int(round(row))


def _count(frame: np.ndarray, colour: tuple[int, int, int]) -> int:
    return int(np.all(frame == np.array(colour, dtype=np.uint8), axis=-1).sum())


# --- geometry ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["tvc", "active_fins", "passive"])
def test_outline_matches_the_rocket_geometry(outlines, name):
    rocket = load_rocket(name)
    o = outlines[name]
    assert o.body.ndim == 2 and o.body.shape[1] == 2
    np.testing.assert_allclose(o.body[0], o.body[-1])  # closed
    assert o.body[:, 0].min() == pytest.approx(0.0)
    assert o.body[:, 0].max() == pytest.approx(rocket.body.length_m)
    assert 2 * o.body[:, 1].max() == pytest.approx(rocket.body.max_diameter_m)
    assert 2 * -o.body[:, 1].min() == pytest.approx(rocket.body.max_diameter_m)
    assert o.length_m == pytest.approx(rocket.body.length_m)
    assert o.diameter_m == pytest.approx(rocket.body.max_diameter_m)
    assert o.mount_m == pytest.approx(rocket.motor.mount_m)
    assert o.actuator_kind == rocket.actuator.kind
    # profile radius follows Body.radius_at
    for x, y in o.body[1:-1]:
        if 0.0 < x < rocket.body.length_m:
            assert abs(y) == pytest.approx(rocket.body.radius_at(x), abs=1e-9)
    assert len(o.fins) == 2 * len(rocket.fins) == len(o.control_fin)
    for i, fs in enumerate(rocket.fins):
        for j, side in enumerate((1.0, -1.0)):
            poly = o.fins[2 * i + j]
            assert poly.shape == (4, 2)
            assert o.control_fin[2 * i + j] == (fs.role == "control")
            assert poly[0, 0] == pytest.approx(fs.root_le_m)
            assert poly[3, 0] - poly[0, 0] == pytest.approx(fs.root_chord_m)
            assert poly[2, 0] - poly[1, 0] == pytest.approx(fs.tip_chord_m)
            assert poly[1, 0] - poly[0, 0] == pytest.approx(fs.tip_le_offset_m)
            assert poly[0, 1] == pytest.approx(side * rocket.body.radius_at(fs.root_le_m))
            mid = fs.root_le_m + 0.5 * fs.root_chord_m
            assert poly[1, 1] == pytest.approx(side * (rocket.body.radius_at(mid) + fs.span_m))


def test_active_fins_outline_flags_only_the_canards(outlines):
    assert outlines["active_fins"].control_fin == (False, False, True, True)
    assert outlines["tvc"].fins == () and outlines["tvc"].control_fin == ()


def test_control_fin_rotation_sense():
    """A fin deflection delta points the chord forward along body (cos d, sin d): the LE moves toward +y."""
    d = math.radians(10)
    poly = np.array([(0.2, 0.033), (0.24, 0.07), (0.25, 0.07), (0.255, 0.033)])
    mid = 0.5 * (poly[0] + poly[3])
    rot = drawing.rotate(poly, mid, d)
    half = 0.5 * (poly[3, 0] - poly[0, 0])
    np.testing.assert_allclose(rot[0], mid + half * np.array([-math.cos(d), math.sin(d)]), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(rot - mid, axis=1), np.linalg.norm(poly - mid, axis=1))


# --- frames -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["tvc", "active_fins", "passive"])
@pytest.mark.parametrize("size", [(400, 400), (320, 240), (64, 100)])
def test_frame_shape_and_dtype(outlines, name, size):
    w, h = size
    f = draw_frame(outlines[name], _state(), width=w, height=h)
    assert f.shape == (h, w, 3) and f.dtype == np.uint8
    assert f.flags.writeable


def test_default_size_is_400(outlines):
    assert draw_frame(outlines["tvc"], _state()).shape == (400, 400, 3)


@pytest.mark.parametrize("name", ["tvc", "active_fins"])
def test_frames_change_with_theta_and_actuator(outlines, name):
    o = outlines[name]
    base = draw_frame(o, _state())
    tilted = draw_frame(o, _state(theta_rad=math.radians(15)))
    deflected = draw_frame(o, _state(actuator_rad=math.radians(8)))
    assert (base != tilted).any(axis=-1).sum() > 500
    assert (base != deflected).any(axis=-1).sum() > 20
    assert not np.array_equal(draw_frame(o, _state(setpoint_rad=0.3)), base)


def test_passive_rocket_ignores_the_actuator_angle(outlines):
    o = outlines["passive"]
    a = draw_frame(o, _state(label=""))
    b = draw_frame(o, _state(actuator_rad=0.2, label=""))
    np.testing.assert_array_equal(a[100:], b[100:])  # below the text overlay, which shows the angle


def test_rocket_is_centred_on_the_cg_and_pitch_tilts_the_nose_toward_minus_z(outlines):
    o = outlines["tvc"]
    for theta in (0.0, math.pi / 2, -math.pi / 4):
        s = _state(theta_rad=theta, normal_force_n=-5.0, force_point_m=0.85)
        f = draw_frame(o, s)
        col, row = _pixel(o, s, 0.85)
        assert tuple(f[row, col]) == drawing.FORCE_NEGATIVE, theta
    # theta = +90 deg: the nose points screen-left (global -Z), so the aft force point is right of centre
    s = _state(theta_rad=math.pi / 2, normal_force_n=-5.0, force_point_m=0.85)
    col, row = _pixel(o, s, 0.85)
    assert col > W / 2 + 50 and row == H // 2


@pytest.mark.parametrize("name", ["tvc", "active_fins"])
def test_force_point_colour_follows_the_sign_of_the_normal_force(outlines, name):
    """S0-GFX-1: red for a negative total normal force on body z, green for positive, grey for zero."""
    o = outlines[name]
    for theta in (0.0, 0.4):
        neg = _state(theta_rad=theta, normal_force_n=-3.0, force_point_m=0.8)
        pos = replace(neg, normal_force_n=3.0)
        zero = replace(neg, normal_force_n=0.0)
        f_neg, f_pos, f_zero = draw_frame(o, neg), draw_frame(o, pos), draw_frame(o, zero)
        col, row = _pixel(o, neg, 0.8)
        assert tuple(f_neg[row, col]) == drawing.FORCE_NEGATIVE
        assert tuple(f_pos[row, col]) == drawing.FORCE_POSITIVE
        assert tuple(f_zero[row, col]) == drawing.FORCE_ZERO
        red, green = drawing.FORCE_NEGATIVE, drawing.FORCE_POSITIVE
        assert _count(f_neg, red) > 30 and _count(f_neg, green) == 0
        assert _count(f_pos, green) > 30 and _count(f_pos, red) == 0
        assert _count(f_zero, red) == 0 and _count(f_zero, green) == 0


def test_tvc_thrust_arrow_leans_with_the_mount_angle(outlines):
    """Thrust on the rocket is along body (cos d, sin d); at theta = 0 body +z is screen-right, so for
    d > 0 the arrow, drawn behind the nozzle and pointing at it, lies left of the axis (-z side)."""
    o = outlines["tvc"]
    orange = np.array(drawing.THRUST, dtype=np.uint8)

    def arrow_col(delta: float) -> float:
        f = draw_frame(o, _state(actuator_rad=delta, thrust_n=25.0))
        rows, cols = np.nonzero(np.all(f == orange, axis=-1))
        assert rows.size > 50
        assert rows.min() > H / 2  # behind the tail, below the CG
        return float(cols.mean())

    assert arrow_col(math.radians(10)) < W / 2 - 3
    assert arrow_col(math.radians(-10)) > W / 2 + 3
    assert abs(arrow_col(0.0) - W / 2) < 2

    # theta = +90 deg: nose screen-left, body +z screen-up, so for d > 0 the arrow lies below the axis
    f = draw_frame(o, _state(theta_rad=math.pi / 2, actuator_rad=math.radians(10), thrust_n=25.0))
    rows, cols = np.nonzero(np.all(f == orange, axis=-1))
    assert cols.min() > W / 2 and rows.mean() > H / 2 + 3


def test_thrust_arrow_scales_with_thrust(outlines):
    o = outlines["tvc"]
    n = [_count(draw_frame(o, _state(thrust_n=t)), drawing.THRUST) for t in (0.0, 5.0, 25.0)]
    assert n[0] == 0 and 0 < n[1] < n[2]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e300, -1e300])
def test_non_finite_or_huge_values_do_not_crash(outlines, bad):
    fields = [
        "t_s", "theta_rad", "setpoint_rad", "actuator_rad", "cg_m", "cp_m", "thrust_n", "max_thrust_n",
        "normal_force_n", "force_point_m", "altitude_m", "airspeed_m_s", "alpha_rad", "wind_m_s",
    ]
    for o in outlines.values():
        for name in fields:
            f = draw_frame(o, _state(**{name: bad}))
            assert f.shape == (H, W, 3) and f.dtype == np.uint8
        f = draw_frame(o, _state(**dict.fromkeys(fields, bad)))
        assert f.shape == (H, W, 3)


def test_nan_normal_force_draws_no_force_point(outlines):
    f = draw_frame(outlines["tvc"], _state(normal_force_n=math.nan))
    for colour in (drawing.FORCE_NEGATIVE, drawing.FORCE_POSITIVE, drawing.FORCE_ZERO):
        assert _count(f, colour) == 0


@pytest.mark.parametrize("field", ["width", "height"])
@pytest.mark.parametrize("value", [0, -5, 63, 400.0, True, "400", None])
def test_bad_frame_size_names_the_field(outlines, field, value):
    with pytest.raises(ValueError, match=field):
        draw_frame(outlines["tvc"], _state(), **{field: value})


def test_numpy_int_sizes_are_accepted(outlines):
    assert draw_frame(outlines["tvc"], _state(), width=np.int64(128), height=np.int32(96)).shape == (96, 128, 3)


def test_label_and_overlay_text_are_drawn(outlines):
    o = outlines["tvc"]
    a = draw_frame(o, _state(label=""))
    b = draw_frame(o, _state(label="task: step 20 deg"))
    assert (a != b).any()
    c = draw_frame(o, _state(label="", t_s=2.0))
    assert (a[:60, :200] != c[:60, :200]).any()  # the time in the top-left overlay


# --- video files ------------------------------------------------------------------------------


def _frames(outline, n: int = 5) -> list[np.ndarray]:
    return [draw_frame(outline, _state(theta_rad=0.1 * i, t_s=0.02 * i), 96, 96) for i in range(n)]


def _gif_delays(path) -> list[int]:
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(im.info["duration"])
    return out


@pytest.mark.parametrize("fps, n, step", [(100.0, 101, 2), (50.0, 50, 1), (30.0, 30, 1), (250.0, 100, 5),
                                           (60.0, 61, 2), (2.0, 3, 1)])
def test_gif_timing_plays_in_real_time_at_most_50_fps(fps, n, step):
    got_step, delays = drawing.gif_timing(n, fps)
    assert got_step == step
    assert len(delays) == len(range(0, n, step))
    assert all(d % 10 == 0 and d >= 20 for d in delays)  # whole centiseconds, none a browser stretches
    real_ms = 1000.0 * len(delays) * step / fps
    assert abs(sum(delays) - real_ms) <= 5.0


def test_gif_at_100_fps_keeps_every_other_frame_at_20_ms(outlines, tmp_path):
    frames = [draw_frame(outlines["tvc"], _state(theta_rad=0.01 * i, t_s=0.01 * i), 64, 64) for i in range(101)]
    path = write_video(frames, tmp_path / "v.gif", fps=100.0)  # 1 s of a 10 ms controller
    delays = _gif_delays(path)
    assert len(delays) == 51 and set(delays) == {20}
    assert abs(sum(delays) - 1000) <= 20  # the episode's 1 s, to one frame


def test_gif_at_30_fps_keeps_the_real_clock(outlines, tmp_path):
    path = write_video(_frames(outlines["tvc"], 30), tmp_path / "v.gif", fps=30.0)
    delays = _gif_delays(path)
    assert len(delays) == 30 and set(delays) <= {30, 40} and sum(delays) == 1000


def test_gif_export_is_a_readable_multi_frame_gif(outlines, tmp_path):
    frames = _frames(outlines["active_fins"])
    path = tmp_path / "sub" / "dir" / "flight.gif"
    out = write_video(frames, str(path), fps=50.0)
    assert out == path and path.is_file()
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames == len(frames)
        assert im.size == (96, 96)
        assert im.info.get("duration") == 20
        assert im.info.get("loop") == 0


@pytest.mark.parametrize("suffix", [".avi", ".png", ""])
def test_bad_suffix_names_it_and_the_allowed_ones(outlines, tmp_path, suffix):
    with pytest.raises(ValueError, match=r"\.gif.*\.mp4") as exc:
        write_video(_frames(outlines["tvc"], 2), tmp_path / f"v{suffix}")
    assert repr(suffix) in str(exc.value)


def test_empty_or_mismatched_frames_raise(outlines, tmp_path):
    with pytest.raises(ValueError, match="empty"):
        write_video([], tmp_path / "v.gif")
    frames = _frames(outlines["tvc"], 2) + [np.zeros((80, 96, 3), np.uint8)]
    with pytest.raises(ValueError, match="shape"):
        write_video(frames, tmp_path / "v.gif")
    with pytest.raises(ValueError, match="uint8"):
        write_video([np.zeros((80, 96, 3), np.float32)], tmp_path / "v.gif")
    with pytest.raises(ValueError, match="fps"):
        write_video(_frames(outlines["tvc"], 2), tmp_path / "v.gif", fps=0.0)
    assert not (tmp_path / "v.gif").exists()


def test_mp4_without_ffmpeg_says_so_and_points_to_gif(outlines, tmp_path, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(RuntimeError, match="ffmpeg") as exc:
        write_video(_frames(outlines["tvc"], 2), tmp_path / "v.mp4")
    assert ".gif" in str(exc.value)


@pytest.mark.skipif(sys.platform.startswith("win"), reason="uses a POSIX shell script as a stand-in ffmpeg")
def test_mp4_pipes_raw_rgb_frames_to_ffmpeg(outlines, tmp_path, monkeypatch):
    fake = tmp_path / "ffmpeg"
    fake.write_text('#!/bin/sh\nfor last; do :; done\necho "$@" > "$last.args"\ncat > "$last"\n')
    fake.chmod(0o755)
    monkeypatch.setattr(shutil, "which", lambda name: str(fake) if name == "ffmpeg" else None)
    frames = _frames(outlines["tvc"], 3)
    out = write_video(frames, tmp_path / "out" / "v.mp4", fps=25)
    assert out.read_bytes() == b"".join(f.tobytes() for f in frames)
    args = (tmp_path / "out" / "v.mp4.args").read_text()
    assert "rawvideo" in args and "rgb24" in args and "96x96" in args and "-r 25" in args


def test_mp4_reports_ffmpeg_failure(outlines, tmp_path, monkeypatch):
    if sys.platform.startswith("win"):
        pytest.skip("POSIX shell script stand-in")
    fake = tmp_path / "ffmpeg"
    fake.write_text('#!/bin/sh\necho "codec exploded" >&2\nexit 3\n')
    fake.chmod(0o755)
    monkeypatch.setattr(shutil, "which", lambda name: str(fake))
    with pytest.raises(RuntimeError, match="codec exploded"):
        write_video(_frames(outlines["tvc"], 3), tmp_path / "v.mp4")


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg not installed")
def test_mp4_with_real_ffmpeg(outlines, tmp_path):
    path = write_video(_frames(outlines["tvc"], 4), tmp_path / "v.mp4")
    assert path.stat().st_size > 0


# --- human viewer -----------------------------------------------------------------------------


def test_human_viewer_under_agg_warns_once_and_never_raises(outlines):
    matplotlib.use("Agg", force=True)
    viewer = HumanViewer(fps=50.0)
    frame = draw_frame(outlines["tvc"], _state(), 96, 96)
    with pytest.warns(RuntimeWarning, match="non-interactive|DISPLAY"):
        viewer.show(frame)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        viewer.show(frame)
        viewer.show(np.zeros((10, 10, 3), np.uint8))
        viewer.close()
        viewer.close()


def test_human_viewer_without_display_is_a_no_op(outlines, monkeypatch):
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(matplotlib, "get_backend", lambda: "TkAgg")
    viewer = HumanViewer(fps=30.0)
    with pytest.warns(RuntimeWarning, match="DISPLAY"):
        viewer.show(draw_frame(outlines["tvc"], _state(), 96, 96))
    viewer.close()


def test_human_viewer_reuses_its_image_artist(outlines, monkeypatch):
    """The drawing path, exercised under Agg by pretending a display is there."""
    matplotlib.use("Agg", force=True)
    monkeypatch.setattr(HumanViewer, "_headless_reason", lambda self: "")
    viewer = HumanViewer(fps=1000.0)
    a = draw_frame(outlines["tvc"], _state(), 96, 96)
    b = draw_frame(outlines["tvc"], _state(theta_rad=0.5), 96, 96)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        viewer.show(a)
        artist = viewer._image
        viewer.show(b)
        assert viewer._image is artist
        np.testing.assert_array_equal(np.asarray(artist.get_array()), b)
        viewer.show(draw_frame(outlines["tvc"], _state(), 128, 64))  # a new size gets a new artist
        assert viewer._image.get_array().shape == (64, 128, 3)
    number = viewer._fig.number
    viewer.close()
    import matplotlib.pyplot as plt

    assert number not in plt.get_fignums()


@pytest.mark.parametrize("fps", [0.0, -1.0, math.nan])
def test_human_viewer_rejects_bad_fps(fps):
    with pytest.raises(ValueError, match="fps"):
        HumanViewer(fps)


def test_import_does_not_pull_in_pyplot():
    code = "import sys, rocket_env.envs.drawing; sys.exit('matplotlib.pyplot' in sys.modules)"
    import subprocess

    assert subprocess.run([sys.executable, "-c", code], env={**os.environ, "MPLBACKEND": "Agg"}).returncode == 0
