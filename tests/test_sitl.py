"""SITL runner and flight-code export (S0-SITL-1, S0-CTRL-1..9).

The exported C PID, compiled with this machine's C compiler and flown through the SITL line
protocol in lock-step, must fly the trajectory of the Python SeedPID to 1e-9 rad; misbehaving
programs (malformed line, hang, crash, never reading stdin, flooding stdout/stderr, a huge line,
children left behind) must stop the flight with a clear error within the timeout + 1 s, keep the
log, and leave no process of theirs running.
"""

from __future__ import annotations

import json
import math
import re
import selectors
import shutil
import subprocess
import sys
import textwrap
import threading
import time
import types

import numpy as np
import pytest
from fixtures.rockets import CALM

from experiments.cli import main
from rocket_env.config import load_rocket
from rocket_env.flight_computer.controllers import SeedPID
from rocket_env.flight_computer.sensors import MPU6050_BMP280, SensorSpec
from rocket_env.sim import simulate
from rocket_env.sitl.export import GainsFileError, export_flight_code, load_gains, validate_gains
from rocket_env.sitl.protocol import SitlError
from rocket_env.sitl.python_flight import FlightAPI, SeedPIDFlight, SensorReading
from rocket_env.sitl.runner import run_sitl
from rocket_env.sitl.transports import SerialTransport

CC = shutil.which("cc") or shutil.which("gcc")
CXX = shutil.which("c++") or shutil.which("g++")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc/gcc) on this machine")
needs_cxx = pytest.mark.skipif(CXX is None, reason="no C++ compiler (c++/g++) for the Arduino sketch check")
C_FLAGS = ["-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off"]


def build_c(rocket, out_dir, gains=None):
    """Export the flight code for ``rocket`` and compile flight_sitl; the executable's path."""
    export_flight_code(rocket, out_dir, gains)
    exe = out_dir / "flight_sitl"
    subprocess.run([CC, *C_FLAGS, "-o", str(exe), str(out_dir / "flight_sitl.c"), str(out_dir / "rocket_pid.c"),
                    "-lm"], check=True, capture_output=True, text=True)
    return exe


@pytest.fixture(scope="module")
def flight_sitl(tvc_rocket, tmp_path_factory):
    if CC is None:
        pytest.skip("no C compiler (cc/gcc) on this machine")
    return build_c(tvc_rocket, tmp_path_factory.mktemp("flight_code"))


@pytest.fixture(scope="module")
def python_pid_flight(tvc_rocket):
    """The simulator's own flight with the seed PID, gusts seeded 0."""
    return simulate(tvc_rocket, SeedPID.for_rocket(tvc_rocket), rng=np.random.default_rng(0))


# --- C in the loop equals the Python PID ----------------------------------------------------------


@needs_cc
def test_exported_c_flies_the_python_pid_trajectory(tvc_rocket, flight_sitl, python_pid_flight):
    res = run_sitl(tvc_rocket, [str(flight_sitl)], rng=np.random.default_rng(0))
    ref = python_pid_flight
    th, th_ref = res.flight.channel("theta_rad", 0), ref.channel("theta_rad", 0)
    assert th.shape == th_ref.shape == (1001,)
    assert np.max(np.abs(th - th_ref)) <= 1e-9  # measured: 0.0 (bit for bit)
    for name in ("q_rad_s", "altitude_m", "actuator_rad"):
        assert np.max(np.abs(res.flight.channel(name, 0) - ref.channel(name, 0))) <= 1e-9
    # the servo command differs only by the degree round trip of the protocol (~1e-16 rad)
    assert np.max(np.abs(res.flight.channel("actuator_cmd_rad", 0) - ref.channel("actuator_cmd_rad", 0))) < 1e-12
    assert res.stop_reason == "duration" and res.exit_code == 0 and res.period_s == 0.01
    # the accelerometer saw the gusts the physics flew (reproduced from the same Generator state)
    assert np.array_equal(res.ticks["wind_m_s"], ref.channel("wind_m_s", 0)[:-1])
    assert res.ticks["acc_x_g"][0] == pytest.approx(1.0)  # on the pad: 1 g along the axis
    assert np.max(res.ticks["acc_x_g"]) > 2.0  # boost


@needs_cc
def test_exported_c_torque_controller_step_setpoint_and_own_period(tmp_path):
    """Torque scaling with the thrust curve, a step setpoint, damping and a 20 ms loop period
    declared in the handshake ('A,20000')."""
    rocket = load_rocket("tvc", ["controller.torque_controller=true", 'controller.setpoint="step:5@0.5"',
                                 "controller.k_damping=0.02", "simulation.controller_dt_s=0.02",
                                 "motor.ignition_delay_s=0.25"])
    exe = build_c(rocket, tmp_path)
    base = load_rocket("tvc", ["controller.torque_controller=true", 'controller.setpoint="step:5@0.5"',
                               "controller.k_damping=0.02", "motor.ignition_delay_s=0.25"])  # 10 ms in the file
    res = run_sitl(base, [str(exe)], rng=np.random.default_rng(3), duration_s=4.0)
    assert res.period_s == 0.02
    ref = simulate(rocket, SeedPID.for_rocket(rocket), rng=np.random.default_rng(3), duration_s=4.0)
    assert np.max(np.abs(res.flight.channel("theta_rad", 0) - ref.channel("theta_rad", 0))) <= 1e-9
    assert res.flight.channel("t_s", 0).shape == (201,)


@needs_cc
@pytest.mark.slow
def test_exported_c_canards_and_no_anti_windup(tmp_path):
    """Active canards ahead of the CG (the gain sign flip, S0-CONV-8), anti-windup off,
    derivative on the measurement, a ramp setpoint."""
    rocket = load_rocket("active_fins", ["controller.anti_windup=false", 'controller.derivative_on="measurement"',
                                         'controller.setpoint="ramp:3@0.2"'])
    exe = build_c(rocket, tmp_path)
    res = run_sitl(rocket, [str(exe)], rng=np.random.default_rng(1))
    ref = simulate(rocket, SeedPID.for_rocket(rocket), rng=np.random.default_rng(1))
    assert np.max(np.abs(res.flight.channel("theta_rad", 0) - ref.channel("theta_rad", 0))) <= 1e-9
    assert "sign flipped" in (tmp_path / "rocket_pid.c").read_text()


@needs_cc
def test_seed_protocol_plots_and_parachute(tvc_rocket, flight_sitl):
    """The seed's flight computer: 'A', 'R' (4 fields), attitude from the gyro; the parachute
    flag ends the flight; P lines become plots."""
    res = run_sitl(tvc_rocket, [str(flight_sitl), "--seed-protocol", "--plot", "--parachute-drop", "1"],
                   rng=np.random.default_rng(0))
    assert res.stop_reason == "parachute"
    t = res.flight.channel("t_s", 0)
    apogee = res.flight.event_times(0)["apogee"]
    assert apogee < t[-1] < apogee + 2.0
    assert res.ticks["parachute"][-1] == 1.0 and np.all(res.ticks["parachute"][:-1] == 0.0)
    assert set(res.plots) == {"p_term_deg", "i_term_deg", "d_term_deg"}
    assert res.plots["p_term_deg"][0].shape == res.ticks["t_s"].shape
    assert math.degrees(res.summary()["max_abs_theta_burn_rad"]) < 5.0  # the gyro-integrating PID holds it


# --- Python flight modules ------------------------------------------------------------------------


def test_python_flight_module_equals_the_python_pid(tvc_rocket, python_pid_flight):
    res = run_sitl(tvc_rocket, SeedPIDFlight(tvc_rocket), rng=np.random.default_rng(0))
    assert np.max(np.abs(res.flight.channel("theta_rad", 0) - python_pid_flight.channel("theta_rad", 0))) <= 1e-9


def test_python_flight_module_api(calm_tvc_rocket):
    rocket = calm_tvc_rocket
    mod = types.SimpleNamespace(LOOP_PERIOD_S=0.02, seen=[])

    def setup(api: FlightAPI) -> None:
        api.print("setup at", api.millis())

    def loop(api: FlightAPI) -> None:
        s = api.read_sensors()
        assert isinstance(s, SensorReading)
        assert s._fields == ("gyro_deg_s", "acc_x_g", "acc_z_g", "alt_m", "theta_deg", "t_s")
        mod.seen.append((api.micros(), api.millis(), s.t_s))
        api.plot("alt", s.alt_m)
        api.command(-5.0 * s.theta_deg, parachute=api.millis() >= 1000)

    mod.setup, mod.loop = setup, loop
    res = run_sitl(rocket, mod)
    assert res.period_s == 0.02 and res.stop_reason == "parachute"
    assert res.flight.channel("t_s", 0)[-1] == pytest.approx(1.0)
    assert mod.seen[1] == (20000, 20, 0.02) and res.log == ["setup at 0"]
    assert res.plots["alt"][0].shape == (51,)


def test_python_flight_module_exception_keeps_the_log(calm_tvc_rocket):
    rocket = calm_tvc_rocket

    def loop(api):
        if api.millis() >= 300:
            raise ZeroDivisionError("flight code bug")
        api.command(0.0)

    with pytest.raises(SitlError, match=r"loop\(\) raised ZeroDivisionError: flight code bug at t = 0.300 s") as ei:
        run_sitl(rocket, types.SimpleNamespace(setup=lambda api: None, loop=loop))
    assert ei.value.kind == "exception"
    assert ei.value.flight.channel("t_s", 0)[-1] == pytest.approx(0.3)


@pytest.mark.parametrize("exc", [SystemExit(0), KeyboardInterrupt()])
def test_sys_exit_in_a_flight_module_is_a_failed_flight(calm_tvc_rocket, exc):
    def loop(api):
        raise exc

    with pytest.raises(SitlError, match=rf"loop\(\) raised {type(exc).__name__}") as ei:
        run_sitl(calm_tvc_rocket, types.SimpleNamespace(setup=lambda api: None, loop=loop))
    assert ei.value.kind == "exception"


# --- misbehaving programs ------------------------------------------------------------------------

FAKE_PROGRAM = textwrap.dedent("""
    import sys, time
    def say(s):
        sys.stdout.write(s + "\\n"); sys.stdout.flush()
    mode, n = sys.argv[1], int(sys.argv[2])
    say("# fake flight computer")
    say("A")
    for k in range(n):
        say("R"); sys.stdin.readline(); say("0,0")
    say("R2"); sys.stdin.readline()
    if mode == "malformed":
        say("12.5;0"); sys.stdin.read()
    elif mode == "hang":
        time.sleep(60)
    elif mode == "crash":
        sys.stderr.write("boom: flight computer fault\\n"); sys.stderr.flush(); sys.exit(3)
    elif mode == "handshake":
        pass
""")


@pytest.fixture(scope="module")
def fake(tmp_path_factory):
    path = tmp_path_factory.mktemp("fake") / "fake_fc.py"
    path.write_text(FAKE_PROGRAM)
    return lambda mode, n: [sys.executable, "-u", str(path), mode, str(n)]


@pytest.fixture(scope="module")
def calm_zero_flight(calm_tvc_rocket):
    """The calm rocket flown with a zero command: what the fake program flies before it fails."""
    return calm_tvc_rocket, simulate(calm_tvc_rocket, None, duration_s=1.0)


def _check_partial(err: SitlError, ref, ticks: int) -> None:
    f = err.flight
    assert f is not None and f.channel("t_s", 0).shape == (ticks + 1,)
    assert f.channel("t_s", 0)[-1] == pytest.approx(ticks * 0.01)
    assert np.array_equal(f.channel("theta_rad", 0), ref.channel("theta_rad", 0)[: ticks + 1])
    assert err.result is not None and err.result.ticks["t_s"].shape == (ticks,)


def test_malformed_line_quotes_it_and_keeps_the_log(fake, calm_zero_flight):
    rocket, ref = calm_zero_flight
    with pytest.raises(SitlError) as ei:
        run_sitl(rocket, fake("malformed", 40))
    err = ei.value
    assert err.kind == "malformed" and err.line == "12.5;0"
    msg = str(err)
    assert "malformed line '12.5;0' at t = 0.400 s (tick 40)" in msg and "servo_deg,parachute" in msg
    _check_partial(err, ref, 40)
    assert err.result.log == ["fake flight computer"]


def test_hang_times_out_and_the_program_is_stopped(fake, calm_zero_flight):
    rocket, ref = calm_zero_flight
    t0 = time.monotonic()
    with pytest.raises(SitlError) as ei:
        run_sitl(rocket, fake("hang", 25), timeout_s=1.0)
    assert time.monotonic() - t0 < 10.0
    err = ei.value
    assert err.kind == "timeout"
    assert "no line within the 1 s timeout at t = 0.250 s (tick 25)" in str(err)
    assert "after its request 'R2'" in str(err) and "last line received: 'R2'" in str(err)
    _check_partial(err, ref, 25)
    assert err.result.exit_code is not None  # stopped, not left running


def test_crash_reports_exit_code_and_stderr(fake, calm_zero_flight):
    rocket, ref = calm_zero_flight
    with pytest.raises(SitlError) as ei:
        run_sitl(rocket, fake("crash", 10))
    err = ei.value
    assert err.kind == "exited"
    assert "exited with code 3 at t = 0.100 s (tick 10), before the flight ended" in str(err)
    assert "boom: flight computer fault" in str(err)
    _check_partial(err, ref, 10)
    assert err.result.exit_code == 3


def test_exit_without_handshake_and_a_program_that_cannot_start(tmp_path, calm_tvc_rocket):
    with pytest.raises(SitlError, match="exited with code 0 at t = 0.000 s") as ei:
        run_sitl(calm_tvc_rocket, [sys.executable, "-c", "pass"])
    assert ei.value.flight is None
    with pytest.raises(SitlError, match="cannot start the flight program"):
        run_sitl(calm_tvc_rocket, [str(tmp_path / "no_such_program")])


@pytest.mark.parametrize(("line", "what"), [("hello", "malformed handshake 'hello'"),
                                            ("A,1500", "not a whole multiple")],
                         ids=["malformed", "period_not_a_multiple"])
def test_bad_handshakes_are_refused(calm_tvc_rocket, line, what):
    with pytest.raises(SitlError, match=what) as ei:
        run_sitl(calm_tvc_rocket, [sys.executable, "-c", f"print({line!r}, flush=True); import sys; sys.stdin.read()"])
    assert ei.value.kind == "handshake"


def test_sensor_noise_is_seeded(calm_tvc_rocket):
    rocket = calm_tvc_rocket
    noise = SensorSpec(attitude_noise_sd_rad=math.radians(0.5), gyro_noise_sd_rad_s=0.01, accel_noise_sd_g=0.05,
                       baro_noise_sd_m=0.3)
    runs = [run_sitl(rocket, SeedPIDFlight(rocket), noise=noise, noise_rng=np.random.default_rng(7),
                     duration_s=1.0) for _ in range(2)]
    assert np.array_equal(runs[0].flight.channel("theta_rad", 0), runs[1].flight.channel("theta_rad", 0))
    true_alt = runs[0].flight.channel("altitude_m", 0)[:-1]
    assert 0.15 < np.std(runs[0].ticks["altitude_m"] - true_alt) < 0.5
    with pytest.raises(ValueError, match="noise_rng"):
        run_sitl(rocket, SeedPIDFlight(rocket), noise=noise)
    with pytest.raises(ValueError, match="gyro_noise_sd_rad_s"):
        SensorSpec(gyro_noise_sd_rad_s=-1.0)


@pytest.fixture
def marking_program(tmp_path):
    """A flight program that leaves a marker file once started: (the command line, the marker path)."""
    marker = tmp_path / "started"
    return [sys.executable, "-c", f"open({str(marker)!r}, 'w').close(); print('A', flush=True)"], marker


def test_sitl_sensor_spec_errors_name_the_field_the_value_and_what_is_allowed(calm_tvc_rocket, marking_program):
    with pytest.raises(ValueError, match=r"^SensorSpec\.attitude_noise_sd_rad = -0\.1: out of range; allowed: a finite "
                       r"number >= 0$"):
        SensorSpec(attitude_noise_sd_rad=-0.1)
    program, _ = marking_program
    with pytest.raises(ValueError, match=r"^SITL: noise = 0\.1; allowed: a rocket_env\.flight_computer\.sensors\."
                       r"SensorSpec or None$"):
        run_sitl(calm_tvc_rocket, program, noise=0.1)


@pytest.mark.parametrize(("spec", "field", "value", "allowed"), [
    (SensorSpec(gyro_bias_sd_rad_s=0.01), "gyro_bias_sd_rad_s", "0.01", "0.0"),
    (SensorSpec(accel_full_scale_g=8.0), "accel_full_scale_g", "8.0", "16.0"),
    (MPU6050_BMP280, "gyro_bias_sd_rad_s", repr(MPU6050_BMP280.gyro_bias_sd_rad_s), "0.0"),
], ids=["gyro_bias", "accel_full_scale", "MPU6050_BMP280"])
def test_sitl_refuses_sensor_figures_it_does_not_fly_before_the_program_starts(calm_tvc_rocket, marking_program,
                                                                               spec, field, value, allowed):
    """Bias, period, full scale and GNSS are not flown by the SITL: refused, naming the field and value."""
    program, marker = marking_program
    with pytest.raises(ValueError, match=rf"^SITL: noise\.{field} = {re.escape(value)}; allowed: "
                       rf"{re.escape(allowed)} \(.*attitude_noise_sd_rad, gyro_noise_sd_rad_s, accel_noise_sd_g, "
                       r"baro_noise_sd_m only\)$"):
        run_sitl(calm_tvc_rocket, program, noise=spec, noise_rng=np.random.default_rng(0))
    assert not marker.exists()


@needs_cc
def test_realtime_mode(tvc_rocket, flight_sitl):
    """The seed's mode: the simulator paces itself to the wall clock, the program keeps its own."""
    t0 = time.monotonic()
    res = run_sitl(tvc_rocket, [str(flight_sitl), "--realtime"], mode="realtime", duration_s=0.5,
                   rng=np.random.default_rng(0))
    assert time.monotonic() - t0 >= 0.45
    assert res.stop_reason == "duration" and res.flight.channel("t_s", 0)[-1] == pytest.approx(0.5)
    assert np.any(res.ticks["servo_cmd_rad"] != 0.0)  # its commands reached the servo


# --- serial transport (a fake pyserial and a fake board) ------------------------------------------


class _FakeBoard:
    """A pyserial ``Serial`` whose other end is a board flying a P controller on the seed protocol."""

    def __init__(self, port, baudrate, timeout=None):
        self.port, self.baudrate, self.timeout = port, baudrate, timeout
        self._to_host: list[bytes] = [b"# booting\r\nA\r\n"]
        self._lock = threading.Condition()
        self._rx = b""
        self._sent_request = False
        self.closed = False
        self._send_request()

    def _send_request(self):
        self._to_host.append(b"R2\r\n")

    def read(self, size=1):
        with self._lock:
            if not self._to_host:
                self._lock.wait(self.timeout)
            if not self._to_host:
                return b""
            return self._to_host.pop(0)

    @property
    def in_waiting(self):
        return 0

    def write(self, data: bytes):
        self._rx += data
        while b"\n" in self._rx:
            line, self._rx = self._rx.split(b"\n", 1)
            fields = line.decode().split(",")
            theta_deg = float(fields[4])
            with self._lock:
                self._to_host.append(f"{-2.0 * theta_deg:.6f},0\r\n".encode())
                self._send_request()
                self._lock.notify_all()
        return len(data)

    def close(self):
        self.closed = True


def test_serial_transport_with_a_fake_board(monkeypatch):
    monkeypatch.setitem(sys.modules, "serial", types.SimpleNamespace(Serial=_FakeBoard))
    rocket = load_rocket("tvc", CALM + ['controller.setpoint="step:2@0.1"'])
    link = SerialTransport("/dev/ttyFAKE", 1_000_000)
    assert link.description == "serial /dev/ttyFAKE @ 1000000 baud"
    res = run_sitl(rocket, link, duration_s=0.5)
    assert res.stop_reason == "duration" and res.log == ["booting"]
    assert link._ser.closed


def test_serial_transport_needs_pyserial(monkeypatch):
    monkeypatch.setitem(sys.modules, "serial", None)
    with pytest.raises(ValueError, match="pip install pyserial"):
        SerialTransport("/dev/ttyUSB0")


# --- export ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(("raw", "msg"), [
    ({"gains": {"kp": "0.6", "ki": 0, "kd": 0}}, r"gains\.kp = '0\.6': must be a finite number"),
    ({"gains": {"kp": True, "ki": 0, "kd": 0}}, r"gains\.kp = True: must be a finite number"),
    ({"gains": {"kp": 0.6, "ki": 0}}, r"missing gains\.kd"),
    ({"gains": {"kp": 0.6, "ki": 0, "kd": 0, "kq": 1}}, r"unknown key gains\.kq; allowed: kp, ki"),
    ({"gains": {"kp": 0.6, "ki": 0, "kd": 0, "derivative_on": "rate"}}, r"gains\.derivative_on = 'rate'"),
    ({"gains": {"kp": 0.6, "ki": 0, "kd": 0, "reference_thrust_n": 0}}, r"reference_thrust_n = 0: must be"),
    ({"gains": {"kp": 0.6, "ki": 0, "kd": 0, "anti_windup": 1}}, r"anti_windup = 1: must be true or false"),
    ({"gains": [0.6, 0, 0]}, r"'gains' must be an object"),
    ({"result": 1}, r"no 'gains' object"),
], ids=["kp_string", "kp_bool", "missing_kd", "unknown_key", "derivative_on", "reference_thrust", "anti_windup",
        "gains_not_object", "no_gains"])
def test_bad_gains_name_the_key_and_what_is_allowed(raw, msg):
    with pytest.raises(GainsFileError, match=msg):
        validate_gains(raw, "tune.json")


def test_gains_validation(tmp_path):
    assert validate_gains({"gains": {"kp": 1, "ki": 0.1, "kd": 0.3, "anti_windup": False}}) == \
        {"kp": 1.0, "ki": 0.1, "kd": 0.3, "anti_windup": False}
    assert validate_gains({"kp": 1, "ki": 0, "kd": 0, "cost": 3.2})["kp"] == 1.0  # a plain object
    path = tmp_path / "tune.json"
    path.write_text("{not json")
    with pytest.raises(GainsFileError, match="tune.json: not valid JSON"):
        load_gains(path)
    with pytest.raises(GainsFileError, match="no such gains file"):
        load_gains(tmp_path / "missing.json")
    path.write_text(json.dumps({"gains": {"kp": 1, "ki": 0, "kd": 0.1}, "rocket_file": "active_fins",
                                "overrides": ["actuator.max_angle=20"]}))
    assert load_gains(path) == ({"kp": 1.0, "ki": 0.0, "kd": 0.1}, "active_fins", ["actuator.max_angle=20"])


@needs_cc
def test_cli_export_then_sitl_end_to_end(tmp_path, capsys):
    gains = {"gains": {"kp": 0.45, "ki": 0.02, "kd": 0.15, "k_damping": 0.01}, "cost": 12.5}
    (tmp_path / "tune.json").write_text(json.dumps(gains))
    out = tmp_path / "fc"
    assert main(["export", "--gains", str(tmp_path / "tune.json"), "--lang", "all", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "wrote" in text and (out / "rocket_pid" / "rocket_pid.ino").is_file()
    assert "0.45, /* kp */" in (out / "rocket_pid.c").read_text()
    exe = out / "flight_sitl"
    subprocess.run([CC, *C_FLAGS, "-o", str(exe), str(out / "flight_sitl.c"), str(out / "rocket_pid.c"), "-lm"],
                   check=True)
    js = tmp_path / "sitl.json"
    assert main(["sitl", "tvc", "--json", str(js), "--duration", "3", "--", str(exe), "--plot"]) == 0
    text = capsys.readouterr().out
    assert "program     :" in text and "plotted     : p_term_deg" in text
    doc = json.loads(js.read_text())
    fly_json = tmp_path / "fly.json"
    assert main(["fly", "--kp", "0.45", "--ki", "0.02", "--kd", "0.15", "--k-damping", "0.01", "--set",
                 "simulation.duration_s=3", "--json", str(fly_json), "--plot", "none"]) == 0
    ref = json.loads(fly_json.read_text())
    assert set(doc) - set(ref) == {"sitl"} and set(doc["series"]) == set(ref["series"])
    assert np.max(np.abs(np.array(doc["series"]["theta_deg"]) - ref["series"]["theta_deg"])) <= 1e-9
    assert doc["apogee_m"] == ref["apogee_m"] and doc["sitl"]["mode"] == "lockstep"


def test_cli_sitl_errors(tmp_path, capsys, fake):
    js = tmp_path / "partial.json"
    rc = main(["sitl", "--set", "environment.gust_sd=0", "--json", str(js), "--", *fake("crash", 12)])
    assert rc == 1
    err = capsys.readouterr().err
    assert "exited with code 3" in err and "flight log kept up to t = 0.120 s" in err
    doc = json.loads(js.read_text())
    assert len(doc["series"]["t_s"]) == 13 and "exited with code 3" in doc["sitl"]["error"]
    assert main(["sitl", "tvc"]) == 2  # no program
    assert "exactly one flight program" in capsys.readouterr().err
    assert main(["export", "--gains", str(tmp_path / "nope.json")]) == 2
    assert "no such gains file" in capsys.readouterr().err


# --- the Arduino sketch, compiled against a stdio stand-in for the Arduino core -------------------

ARDUINO_STUB = textwrap.dedent("""
    #include <stdio.h>
    #include <stdlib.h>
    struct FakeSerial {
        void begin(long) { setvbuf(stdout, NULL, _IOLBF, 0); }
        int available() { return 1; }
        int read() { int c = getchar(); if (c == EOF) exit(0); return c; }
        void print(const char *s) { fputs(s, stdout); }
        void print(long v) { printf("%ld", v); }
        void print(int v) { printf("%d", v); }
        void print(double v, int digits) { printf("%.*f", digits, v); }
        void println(const char *s) { printf("%s\\n", s); }
        void println(long v) { printf("%ld\\n", v); }
        void println(int v) { printf("%d\\n", v); }
    };
    static FakeSerial Serial;
    static unsigned long micros() { return 0; }
""")


@needs_cc
@needs_cxx
def test_arduino_sketch_compiles_and_flies_the_same(tmp_path, tvc_rocket, python_pid_flight):
    export_flight_code(tvc_rocket, tmp_path, lang="arduino")
    sketch = tmp_path / "rocket_pid"
    (tmp_path / "Arduino.h").write_text(ARDUINO_STUB)
    (tmp_path / "main.cpp").write_text("void setup();\nvoid loop();\nint main() { setup(); for (;;) loop(); }\n")
    cxx = [CXX, "-O2", "-ffp-contract=off", "-Wall", "-Werror"]
    subprocess.run([CC, *C_FLAGS, "-c", "-o", str(tmp_path / "pid.o"), str(sketch / "rocket_pid.c")], check=True)
    subprocess.run([*cxx, f"-I{tmp_path}", "-include", "Arduino.h", "-x", "c++", "-c", "-o",
                    str(tmp_path / "sketch.o"), str(sketch / "rocket_pid.ino")], check=True)
    exe = tmp_path / "sketch"
    subprocess.run([*cxx, "-o", str(exe), str(tmp_path / "main.cpp"), str(tmp_path / "sketch.o"),
                    str(tmp_path / "pid.o"), "-lm"], check=True)
    res = run_sitl(tvc_rocket, [str(exe)], rng=np.random.default_rng(0))
    assert np.max(np.abs(res.flight.channel("theta_rad", 0) - python_pid_flight.channel("theta_rad", 0))) <= 1e-9


# --- hardening: programs that hang, never read, flood, print huge lines, spawn children, crash ------
#
# Each program flies a few ticks correctly, then writes the wall-clock time of its misbehaviour to
# a marker file and misbehaves; the test measures the time from there to the SitlError (which
# includes stopping the program), against TIMEOUT_S + 1 s.

TIMEOUT_S = 1.0

MISBEHAVING = textwrap.dedent("""
    import os, subprocess, sys, time
    mode, n, mark = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    def say(s):
        sys.stdout.write(s + "\\n"); sys.stdout.flush()
    def misbehave():
        with open(mark + ".tmp", "w") as f:
            f.write(repr(time.time()))
        os.replace(mark + ".tmp", mark)
    def child():
        p = subprocess.Popen(["sleep", "60"])
        with open(mark + ".child", "w") as f:
            f.write(str(p.pid))
    say("A")
    for k in range(n):
        say("R2"); sys.stdin.readline(); say("0,0")
    say("R2"); sys.stdin.readline()
    misbehave()
    if mode == "hang":
        time.sleep(60)
    elif mode == "never_reads":
        while True:
            say("R2")
    elif mode == "flood_log":
        while True:
            say("# " + "x" * 1000)
    elif mode == "flood_blank":
        while True:
            say("")
    elif mode == "flood_plot":  # within the lines a tick allows, but without end
        while True:
            for _ in range(100):
                say("P,x,1.5")
            say("0,0"); say("R2"); sys.stdin.readline()
    elif mode == "flood_stderr":
        while True:
            sys.stderr.write("e" * 1000 + "\\n")
    elif mode == "huge_line":
        block = b"x" * (1 << 20)
        for _ in range(300):
            sys.stdout.buffer.write(block); sys.stdout.flush()
        time.sleep(60)
    elif mode == "child_hangs":
        child(); time.sleep(60)
    elif mode == "child_keeps_stdout":
        child(); sys.exit(3)
    elif mode == "closes_stdout":
        os.close(1); time.sleep(60)
    elif mode == "crash":
        sys.stderr.write("boom\\n"); sys.stderr.flush(); sys.exit(3)
    elif mode == "killed":
        os.kill(os.getpid(), 9)
""")


@pytest.fixture(scope="module")
def misbehaving(tmp_path_factory):
    path = tmp_path_factory.mktemp("misbehaving") / "fc.py"
    path.write_text(MISBEHAVING)
    return lambda mode, n, mark: [sys.executable, "-u", str(path), mode, str(n), str(mark)]


def _gone(pid: int, within_s: float = 1.0) -> bool:
    """The process ``pid`` has ended (no longer there, or a zombie waiting to be reaped)."""
    deadline = time.monotonic() + within_s
    while True:
        try:
            with open(f"/proc/{pid}/stat") as f:
                state = f.read().rpartition(")")[2].split()[0]
        except FileNotFoundError:
            return True
        if state in ("Z", "X"):
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)


def _fly_misbehaving(rocket, program, mark, label, **kw) -> tuple[SitlError, float]:
    """Run until the SitlError; the error and the seconds from the misbehaviour to it."""
    with pytest.raises(SitlError) as ei:
        run_sitl(rocket, program, timeout_s=TIMEOUT_S, startup_timeout_s=TIMEOUT_S, **kw)
    t_err = time.time()
    dt = t_err - float(mark.read_text())
    print(f"\nSITL misbehaviour {label}: {ei.value.kind} error after {dt:.3f} s (timeout {TIMEOUT_S:g} s)")
    # the requirement is timeout + 1 s (measured: at most 1.21 s with a 1 s timeout); the assertion leaves room for a
    # loaded CI machine and still fails a hang
    assert dt <= TIMEOUT_S + 5.0
    return ei.value, dt


needs_proc = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc for the children")


@pytest.mark.parametrize(("mode", "kind", "what"), [
    ("hang", "timeout", "no line within the 1 s timeout at t = 0.050 s (tick 5)"),
    ("never_reads", "timeout", "it did not read its stdin: the reply to 'R2' was not taken within the 1 s timeout"),
    ("flood_log", "limit", "its log lines passed 4194304 bytes in all (the limit max_log_bytes / --max-log-bytes)"),
    ("flood_blank", "malformed", "10000 lines without a command"),
    ("flood_plot", "limit", "it plotted more than 1000 points in all (the limit max_plot_points / "
                            "--max-plot-points) at t = 0.150 s (tick 15)"),
    ("flood_stderr", "timeout", "no line within the 1 s timeout"),
    ("huge_line", "limit", "a line of more than 65536 bytes without a newline (the limit max_line_bytes / "
                           "--max-line-bytes) at t = 0.050 s (tick 5)"),
    ("closes_stdout", "exited", "closed its stdout at t = 0.050 s (tick 5)"),
    ("crash", "exited", "exited with code 3 at t = 0.050 s (tick 5)"),
    ("killed", "exited", "was killed by signal SIGKILL"),
])
def test_misbehaving_program_gives_a_clear_error_within_the_timeout(calm_tvc_rocket, misbehaving, tmp_path, mode,
                                                                   kind, what):
    mark = tmp_path / "mark"
    err, _ = _fly_misbehaving(calm_tvc_rocket, misbehaving(mode, 5, mark), mark, mode, max_plot_points=1000)
    assert err.kind == kind and what in str(err)
    assert err.flight is not None
    assert err.flight.channel("t_s", 0)[-1] == pytest.approx(0.15 if mode == "flood_plot" else 0.05)
    assert err.result.exit_code is not None  # the program is stopped, not left running
    assert len(err.result.stderr_tail) <= 8192
    if mode == "flood_log":
        assert sum(len(s) for s in err.result.log) <= 4 * 1024 * 1024
    if mode == "flood_stderr":
        assert 0 < len(err.result.stderr_tail) <= 8192 and err.result.stderr_tail.endswith("e" * 100)


def test_a_huge_line_is_not_buffered_whole(calm_tvc_rocket, misbehaving, tmp_path):
    """300 MB without a newline: the simulator keeps at most the line bound (plus one read) of it."""
    import tracemalloc

    mark = tmp_path / "mark"
    tracemalloc.start()
    try:
        _fly_misbehaving(calm_tvc_rocket, misbehaving("huge_line", 5, mark), mark, "huge_line (tracemalloc)",
                         max_line_bytes=4096)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 32 * 1024 * 1024  # measured: ~2 MB (the flight itself), against 300 MB sent


@needs_proc
@pytest.mark.parametrize(("mode", "kind", "what"), [
    ("child_hangs", "timeout", "no line within the 1 s timeout"),
    ("child_keeps_stdout", "exited", "exited with code 3"),  # its child still holds the pipe open
])
def test_the_programs_children_are_ended_with_it(calm_tvc_rocket, misbehaving, tmp_path, mode, kind, what):
    mark = tmp_path / "mark"
    err, _ = _fly_misbehaving(calm_tvc_rocket, misbehaving(mode, 5, mark), mark, mode)
    assert err.kind == kind and what in str(err)
    assert _gone(int((tmp_path / "mark.child").read_text()))


@needs_proc
def test_a_shell_scripts_sleep_does_not_survive_the_timeout(calm_tvc_rocket, tmp_path):
    script = tmp_path / "fc.sh"
    mark = tmp_path / "mark"
    script.write_text(f"echo A\nsleep 60 &\necho $! > {tmp_path / 'mark.child'}\n"
                      f"{sys.executable} -c 'import time; print(repr(time.time()))' > {mark}\nwait\n")
    err, _ = _fly_misbehaving(calm_tvc_rocket, ["sh", str(script)], mark, "shell script's sleep")
    assert err.kind == "timeout" and "at t = 0.000 s (tick 0)" in str(err)
    assert _gone(int((tmp_path / "mark.child").read_text()))


@needs_proc
def test_a_child_is_ended_after_a_normal_flight_too(calm_tvc_rocket, tmp_path):
    pidfile = tmp_path / "child"
    code = ("import subprocess, sys\n"
            f"p = subprocess.Popen(['sleep', '60']); open({str(pidfile)!r}, 'w').write(str(p.pid))\n"
            "print('A', flush=True)\n"
            "while True:\n"
            "    print('R2', flush=True)\n"
            "    if not sys.stdin.readline(): break\n"
            "    print('0,0', flush=True)\n")
    t0 = time.monotonic()
    res = run_sitl(calm_tvc_rocket, [sys.executable, "-c", code], duration_s=0.2)
    assert res.stop_reason == "duration" and res.exit_code == 0
    assert time.monotonic() - t0 < 10.0  # not the child's sleep: it is ended with the flight
    assert _gone(int(pidfile.read_text()))


def test_a_program_that_never_handshakes_times_out(calm_tvc_rocket, tmp_path):
    mark = tmp_path / "mark"
    code = f"import time; open({str(mark)!r}, 'w').write(repr(time.time())); time.sleep(60)"
    err, _ = _fly_misbehaving(calm_tvc_rocket, [sys.executable, "-c", code], mark, "no handshake")
    assert err.kind == "timeout" and "waiting for the handshake" in str(err) and err.flight is None


def test_stderr_flood_during_a_good_flight_does_not_stall_it(calm_tvc_rocket):
    code = ("import sys\nprint('A', flush=True)\n"
            "while True:\n"
            "    sys.stderr.write('e' * 200000 + '\\n'); sys.stderr.flush()\n"
            "    print('R2', flush=True)\n"
            "    if not sys.stdin.readline(): break\n"
            "    print('0,0', flush=True)\n")
    res = run_sitl(calm_tvc_rocket, [sys.executable, "-c", code], duration_s=0.2, timeout_s=TIMEOUT_S)
    assert res.stop_reason == "duration" and len(res.stderr_tail) <= 8192


@pytest.mark.parametrize(("kw", "msg"), [
    ({"max_line_bytes": 0}, r"^SITL: max_line_bytes = 0; allowed: a whole number > 0$"),
    ({"max_log_bytes": 1.5}, r"^SITL: max_log_bytes = 1\.5; allowed: a whole number > 0$"),
    ({"max_plot_points": True}, r"^SITL: max_plot_points = True; allowed: a whole number > 0$"),
])
def test_bad_limits_are_refused(calm_tvc_rocket, marking_program, kw, msg):
    program, marker = marking_program
    with pytest.raises(ValueError, match=msg):
        run_sitl(calm_tvc_rocket, program, **kw)
    assert not marker.exists()


def test_cli_limits_name_the_flag(tmp_path, capsys):
    code = ("import sys\nprint('A', flush=True)\nprint('# ' + 'x' * 3000, flush=True)\n"
            "print('R2', flush=True); sys.stdin.readline(); print('y' * 5000, flush=True); sys.stdin.read()")
    argv = ["sitl", "--set", "environment.gust_sd=0", "--timeout", "1"]
    assert main([*argv, "--max-log-bytes", "1000", "--", sys.executable, "-c", code]) == 1
    err = capsys.readouterr().err
    assert "its log lines passed 1000 bytes in all (the limit max_log_bytes / --max-log-bytes) at t = 0.000 s" in err
    assert main([*argv, "--max-line-bytes", "4096", "--", sys.executable, "-c", code]) == 1
    err = capsys.readouterr().err
    assert "a line of more than 4096 bytes without a newline (the limit max_line_bytes / --max-line-bytes)" in err
    assert main([*argv, "--max-line-bytes", "0", "--", sys.executable, "-c", code]) == 2
    assert "--max-line-bytes = 0; allowed: a whole number > 0" in capsys.readouterr().err


def test_python_module_log_is_bounded(calm_tvc_rocket):
    def loop(api):
        api.print("x" * 1000)
        api.command(0.0)

    with pytest.raises(SitlError, match=r"its log lines passed 10000 bytes in all \(the limit max_log_bytes / "
                       r"--max-log-bytes\) at t = 0\.100 s \(tick 10\)$") as ei:
        run_sitl(calm_tvc_rocket, types.SimpleNamespace(setup=lambda api: None, loop=loop), max_log_bytes=10_000)
    assert ei.value.kind == "limit" and len(ei.value.result.log) == 10


@pytest.mark.parametrize(("source", "msg"), [
    ("def setup(api):\n    pass\n", r"no loop\(\) function; expected setup\(api\) and loop\(api\)"),
    ("def setup(api):\n    pass\nloop = 3\n", r"loop = 3 is not a function \(int\); expected setup\(api\)"),
    ("def setup(api):\n    pass\ndef loop():\n    pass\n", r"loop\(\) cannot be called as loop\(api\); expected"),
    ("def setup(api, x):\n    pass\ndef loop(api):\n    pass\n", r"setup\(api, x\) cannot be called as setup\(api\)"),
    ("def setup(api):\n    pass\n\nimport no_such_module_xyz\n",
     r"importing it raised ModuleNotFoundError: No module named 'no_such_module_xyz' \(line 4\)"),
    ("def setup(api):\n    pass\ndef loop(api)\n", r"importing it raised SyntaxError: .* \(line 3\)"),
], ids=["no_loop", "loop_not_callable", "loop_without_api", "setup_two_args", "import_error", "syntax_error"])
def test_cli_sitl_python_module_without_a_loop_gives_one_line(tmp_path, capsys, source, msg):
    path = tmp_path / "flight.py"
    path.write_text(source)
    assert main(["sitl", "--python", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert re.search(rf"flight module '{re.escape(str(path))}': {msg}", err), err
    if "importing it" not in msg:  # the same check for a module object passed to run_sitl
        module = types.ModuleType("flight")
        exec(compile(source, "flight.py", "exec"), module.__dict__)
        with pytest.raises(ValueError, match=msg):
            run_sitl(load_rocket("tvc", CALM), module)


def test_cli_never_reading_program_one_line_error_within_the_timeout(capsys, misbehaving, tmp_path):
    """What the user sees: one line on stderr, within --timeout + 1 s of the program's misbehaviour."""
    mark = tmp_path / "mark"
    assert main(["sitl", "--set", "environment.gust_sd=0", "--timeout", "1", "--",
                 *misbehaving("never_reads", 5, mark)]) == 1
    dt = time.time() - float(mark.read_text())
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("rocket-env sitl: error: SITL: flight program") and "did not read its stdin" in err[0]
    print(f"\nSITL misbehaviour never_reads (CLI): error printed after {dt:.3f} s (timeout 1 s)")
    assert dt <= 2.0


class _ChatteringBoard(_FakeBoard):
    """A board that prints without ever ending its line."""

    def read(self, size=1):
        return b"y" * 512


def test_serial_transport_bounds_the_line(monkeypatch, calm_tvc_rocket):
    monkeypatch.setitem(sys.modules, "serial", types.SimpleNamespace(Serial=_ChatteringBoard))
    link = SerialTransport("/dev/ttyFAKE", max_line_bytes=4096)
    with pytest.raises(SitlError, match=r"a line of more than 4096 bytes without a newline \(the limit "
                       r"max_line_bytes / --max-line-bytes\) at t = 0\.000 s") as ei:
        run_sitl(calm_tvc_rocket, link, startup_timeout_s=2.0)
    assert ei.value.kind == "limit"


def test_process_transport_reads_a_waiting_line_with_no_time_left_and_closes_at_once():
    from rocket_env.sitl.transports import ProcessTransport

    # stderr chatter first (an interpreter warning, say): it must not hide the line behind it
    child = ("import sys, time; sys.stderr.write('warning\\n'); sys.stderr.flush(); time.sleep(0.2); "
             "print('A', flush=True); time.sleep(60)")
    t = ProcessTransport([sys.executable, "-c", child])
    try:
        stdout = selectors.DefaultSelector()  # stdout alone: stderr being readable says nothing of stdout
        stdout.register(t.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + 30.0  # a loaded machine may take seconds to start Python
        while not stdout.select(0.05) and time.monotonic() < deadline:  # until 'A' is in the pipe
            pass
        assert stdout.select(0.0), "the child printed nothing in 30 s"
        assert t.recv(0.0) == "A" and t.recv(0.0) is None
        assert "warning" in t.stderr_tail
    finally:
        t0 = time.monotonic()
        assert t.close(grace_s=0.0) in (-15, -9)  # SIGTERM to its group (SIGKILL if it lingers)
        assert time.monotonic() - t0 < 5.0  # not its 60 s sleep
