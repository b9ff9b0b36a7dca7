"""The Gymnasium envs: registration, checkers, seeding, vector/scalar/SB3 equality,
the PID flown through the env against the simulator, the cost, sensors and bad input."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import rocket_env  # noqa: F401  (registers the ids)
from rocket_env.envs import ENV_IDS, RocketEnv, RocketSB3VecEnv, RocketVectorEnv
from rocket_env.envs.core import OBS_NAMES
from rocket_env.envs.cost import COST_COMPONENTS, CostWeights, trajectory_cost
from rocket_env.flight_computer.controllers import SeedPID
from rocket_env.sim import SensedState, simulate

SHORT = dict(max_time_s=0.4)  # 40-step episodes, so autoresets happen within a test


def _run(env, actions):
    out = []
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        out.append((obs, r, te, tr, info))
        if te or tr:
            obs, info = env.reset()
            out.append((obs, 0.0, False, False, info))
    return out


def test_ids_registered_and_make_with_module_prefix():
    assert set(ENV_IDS) == {"RocketEnv/TVCHold-v0", "RocketEnv/TVCTrack-v0", "RocketEnv/FinsTrack-v0"}
    for env_id in ENV_IDS:
        env = gym.make(env_id)
        assert isinstance(env.unwrapped, RocketEnv)
        env.close()
    # without importing rocket_env first: gymnasium imports the module named before the colon
    code = ("import gymnasium as gym; e = gym.make('rocket_env:RocketEnv/TVCHold-v0'); o, _ = e.reset(seed=1); "
            "print(type(e.unwrapped).__name__, o.shape)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.split() == ["RocketEnv", "(10,)"]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_env_checker(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, render_mode="rgb_array", render_size=(96, 96), max_time_s=0.2).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning is expected from our envs, except:
        # the checker also makes the env with render_mode="human"; on a headless machine the viewer
        # says once that it cannot show frames (that is the intended headless-safe behaviour)
        warnings.filterwarnings("ignore", message="render_mode='human'", category=RuntimeWarning)
        check_env(env, skip_render_check=False)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_env_checker(env_id):
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(env_id, max_time_s=0.2).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, warn=True, skip_render_check=True)


def test_spaces_and_observation_names():
    env = gym.make("RocketEnv/TVCHold-v0")
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    assert env.observation_space.shape == (len(OBS_NAMES),)
    assert env.observation_space.dtype == np.float32
    assert np.all(np.isfinite(env.observation_space.low)) and np.all(np.isfinite(env.observation_space.high))
    assert "attitude_error_rad" in RocketEnv.__doc__ and "| 9   | accel_z_g" in RocketEnv.__doc__


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_actions_same_everything(env_id):
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1.2, 1.2, (150, 1)).astype(np.float32)
    kw = dict(SHORT, gyro_noise_sd_rad_s=0.01, accel_noise_sd_g=0.02, gyro_bias_sd_rad_s=0.005)
    runs = []
    for _ in range(2):
        env = gym.make(env_id, **kw)
        obs, info = env.reset(seed=42)
        runs.append([(obs, 0.0, False, False, info)] + _run(env, actions))
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4]
        assert a[4] == b[4]
    # and another seed gives another episode
    env = gym.make(env_id, **kw)
    obs, _ = env.reset(seed=43)
    assert not np.array_equal(obs, runs[0][0][0])


@pytest.mark.parametrize("env_id", ["RocketEnv/TVCTrack-v0", "RocketEnv/FinsTrack-v0"])
def test_vector_env_equals_scalar_envs_side_by_side(env_id, rng):
    n = 4
    venv = gym.make_vec(env_id, num_envs=n, **SHORT)
    assert isinstance(venv, RocketVectorEnv)
    assert venv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    envs = [gym.make(env_id, **SHORT) for _ in range(n)]
    vobs, vinfo = venv.reset(seed=7)
    sobs = [e.reset(seed=7 + i)[0] for i, e in enumerate(envs)]
    np.testing.assert_array_equal(vobs, np.stack(sobs))
    pending = [False] * n  # NEXT_STEP: the step after an episode ends resets it
    n_resets = 0
    for _ in range(100):
        act = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(act)
        for i, e in enumerate(envs):
            if pending[i]:
                obs, info = e.reset()
                rew, term, trunc = 0.0, False, False
                pending[i] = False
                n_resets += 1
            else:
                obs, rew, term, trunc, info = e.step(act[i])
                pending[i] = term or trunc
            np.testing.assert_array_equal(vobs[i], obs)
            assert vrew[i] == rew and vterm[i] == term and vtrunc[i] == trunc
            for key in ("cost", "theta_rad", "t_s", "episode_cost", "failure"):
                assert vinfo[key][i] == info[key], key
    assert n_resets >= n  # every sub-env went through at least one autoreset


def test_sb3_adapter_equals_vector_env_same_step():
    n = 3
    venv = RocketVectorEnv(num_envs=n, autoreset_mode="SameStep", **rocket_env.envs.ENV_KWARGS["TVCHold-v0"],
                           **SHORT)
    sb3 = RocketSB3VecEnv(num_envs=n, info_keys="all", **rocket_env.envs.ENV_KWARGS["TVCHold-v0"], **SHORT)
    sb3.seed(11)
    np.testing.assert_array_equal(sb3.reset(), venv.reset(seed=11)[0])
    rng = np.random.default_rng(5)
    ended = 0
    for _ in range(90):
        act = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(act)
        sobs, srew, sdone, sinfos = sb3.step(act)
        np.testing.assert_array_equal(sobs, vobs)
        np.testing.assert_array_equal(srew, vrew.astype(np.float32))
        np.testing.assert_array_equal(sdone, vterm | vtrunc)
        for i in np.flatnonzero(sdone):
            ended += 1
            np.testing.assert_array_equal(sinfos[i]["terminal_observation"], vinfo["final_obs"][i])
            assert sinfos[i]["TimeLimit.truncated"] == bool(vtrunc[i] and not vterm[i])
            assert sinfos[i]["episode_cost"] == vinfo["final_info"]["episode_cost"][i]
        for i in range(n):
            assert sinfos[i]["cost"] == vinfo["cost"][i] or sdone[i]
    assert ended >= n


def test_sb3_adapter_trains_with_ppo_briefly():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    env = VecMonitor(rocket_env.envs.make_sb3_vec_env("RocketEnv/TVCHold-v0", n_envs=4, seed=0, max_time_s=0.5))
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps >= 256


def _pid_through_env(rockets, rocket_name: str, setpoint: str, **kw):
    """Fly the seed PID through the scalar env on the built-in rocket ``rocket_name`` (``rockets``: the fixture)."""
    r = rockets[rocket_name]
    env = RocketEnv(rocket=rocket_name, task="track" if setpoint != "zero" else "hold", setpoint=setpoint,
                    wind_speed_m_s=r.environment.wind_speed_m_s, gust_sd_m_s=0.0, **kw)
    pid = SeedPID.for_rocket(r, setpoint=setpoint)
    pid.reset(1)
    obs, info = env.reset(seed=0)
    umax = r.actuator.max_angle_rad
    thetas, ts = [info["theta_rad"]], [info["t_s"]]
    while True:
        o = SensedState(t_s=info["t_s"], theta_rad=np.array([info["theta_rad"]]), q_rad_s=np.array([info["q_rad_s"]]),
                        actuator_rad=np.zeros(1), active=np.ones(1, dtype=bool))
        a = pid.act(o) / umax
        obs, rew, term, trunc, info = env.step(a.astype(np.float64))
        thetas.append(info["theta_rad"])
        ts.append(info["t_s"])
        if term or trunc:
            return r, np.array(ts), np.array(thetas), term


@pytest.mark.parametrize(("rocket_name", "setpoint"), [("tvc", "zero"), ("tvc", "step:10@0.5"),
                                                       ("active_fins", "ramp:5@0.5")])
def test_pid_through_env_equals_simulator(rockets, rocket_name, setpoint):
    kw = {"max_time_s": 3.0} if rocket_name == "active_fins" else {}
    r, t, theta_env, term = _pid_through_env(rockets, rocket_name, setpoint, **kw)
    assert not term  # no failure: the PID holds it
    flight = simulate(r, SeedPID.for_rocket(r, setpoint=setpoint), gust_sd_m_s=0.0, duration_s=t[-1] + 1e-9)
    theta_sim = flight.channel("theta_rad", 0)
    np.testing.assert_allclose(flight.channel("t_s", 0), t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(theta_env, theta_sim, rtol=0, atol=1e-9)


def test_cost_components_match_numpy_twin():
    env = RocketEnv(task="track", setpoint="step:8@0.3", max_time_s=1.0,
                    cost_weights={"actuator_rate": 0.5, "actuator": 0.2})
    obs, info = env.reset(seed=1)
    rng = np.random.default_rng(2)
    th, q, sp, acts, comps = [], [], [], [], {k: 0.0 for k in COST_COMPONENTS}
    while True:
        a = rng.uniform(-0.3, 0.3, 1)
        obs, rew, te, tr, info = env.step(a)
        th.append(info["theta_rad"])
        q.append(info["q_rad_s"])
        sp.append(info["setpoint_rad"])
        acts.append(a[0])
        for k in COST_COMPONENTS:
            comps[k] += info["cost_" + k]
        assert rew == pytest.approx(-info["cost"], abs=0, rel=0)
        if te or tr:
            break
    ref = trajectory_cost(np.array(th), np.array(q), np.array(sp), np.array(acts), 0.01, env.task.cost_weights)
    for k in COST_COMPONENTS:
        assert comps[k] == pytest.approx(ref[k], rel=1e-12, abs=1e-15), k
    assert info["episode_cost"] == pytest.approx(ref["total"], rel=1e-12)


def test_failure_terminates_with_bounded_penalty():
    env = gym.make("RocketEnv/TVCHold-v0")
    env.reset(seed=0)
    steps = 0
    while True:
        _, rew, te, tr, info = env.step(np.array([1.0], dtype=np.float32))  # full deflection: tumbles
        steps += 1
        if te or tr:
            break
    assert te and not tr and info["failure"]
    w = CostWeights()
    limit = env.unwrapped.task.episode_ticks
    expected = w.failure * (1.0 + (limit - steps) / limit)
    assert info["cost_failure"] == pytest.approx(expected, rel=1e-12)
    assert w.failure < info["cost_failure"] <= 2 * w.failure
    assert abs(info["theta_rad"]) > math.radians(90)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([0.0], dtype=np.float32))


def test_hold_truncates_at_burnout_plus_half_second(rockets):
    r, t, theta, term = _pid_through_env(rockets, "tvc", "zero")
    burn = r.motor.motor.burn_time_s
    assert not term
    assert t[-1] == pytest.approx(round((burn + 0.5) / 0.01) * 0.01, abs=1e-9)


def test_fins_track_ends_at_apogee_without_penalty(fins_rocket):
    # calm air, no tilt, fins at zero: the low-thrust (T/W ~ 1.3) stable rocket gravity-turns
    # from the 0.1 deg misalignment and reaches apogee well before burnout, without tumbling
    env = gym.make("RocketEnv/FinsTrack-v0", setpoint="zero", wind_speed_m_s=0.0, gust_sd_m_s=0.0, randomize={})
    env.reset(seed=0)
    while True:
        _, _, te, tr, info = env.step(np.array([0.0], dtype=np.float32))
        if te or tr:
            break
    assert te and not tr and not info["failure"] and info["cost_failure"] == 0.0
    flight = simulate(fins_rocket, None, gust_sd_m_s=0.0, params={"wind_speed_m_s": 0.0})
    assert info["t_s"] == pytest.approx(flight.event_times(0)["apogee"], abs=0.0101)


def test_sensor_latency_delays_the_gyro():
    lat = 3
    env = RocketEnv(task="track", setpoint="step:10@0.1", sensor_latency_steps=lat, max_time_s=1.0, gust_sd_m_s=0.0)
    obs, info = env.reset(seed=0)
    qs, gyro = [info["q_rad_s"]], [obs[1]]
    for _ in range(60):
        obs, _, _, _, info = env.step(np.array([0.3]))
        qs.append(info["q_rad_s"])
        gyro.append(obs[1])
    qs, gyro = np.array(qs), np.array(gyro)
    np.testing.assert_allclose(gyro[lat:], qs[:-lat].astype(np.float32), rtol=0, atol=1e-7)
    np.testing.assert_allclose(gyro[:lat], np.float32(qs[0]), rtol=0, atol=1e-7)


def test_sensor_noise_has_the_stated_sd():
    sd = 0.02
    env = RocketEnv(gyro_noise_sd_rad_s=sd, max_time_s=3.0)
    diffs = []
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        while True:
            obs, _, te, tr, info = env.step(np.array([0.0]))
            diffs.append(obs[1] - info["q_rad_s"])
            if te or tr:
                break
    assert np.std(diffs) == pytest.approx(sd, rel=0.1)
    assert abs(np.mean(diffs)) < 3 * sd / math.sqrt(len(diffs))


def test_randomisation_draws_from_the_stated_ranges():
    env = RocketEnv(randomize={"mass_scale": (0.9, 1.1), "thrust_scale": (0.8, 0.8), "cg_offset_m": (-0.02, 0.02)},
                    wind_speed_m_s=(1.0, 3.0))
    from rocket_env.physics.params import P_CG0, P_M0, P_THRUST_SCALE, P_WIND

    base = env.task.model.params
    masses, winds = [], []
    for seed in range(30):
        env.reset(seed=seed)
        p = env.batch.params[0]
        masses.append(p[P_M0] / base[P_M0])
        winds.append(p[P_WIND])
        assert p[P_THRUST_SCALE] == pytest.approx(0.8 * base[P_THRUST_SCALE])
        assert abs(p[P_CG0] - base[P_CG0]) <= 0.02
    assert 0.9 <= min(masses) < 0.95 and 1.05 < max(masses) <= 1.1
    assert 1.0 <= min(winds) and max(winds) <= 3.0 and np.std(winds) > 0.3


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"task": "loiter"}, "task = 'loiter'; allowed: hold, track"),
        ({"setpoint": "jump:3"}, "setpoint = 'jump:3'"),
        ({"task": "hold", "setpoint": "step:5@1"}, "use task='track'"),
        ({"wind_speed_m_s": (3.0, 1.0)}, "wind_speed_m_s = \\(3.0, 1.0\\); allowed: finite numbers with low <= high"),
        ({"gust_sd_m_s": -1.0}, "gust_sd_m_s = -1.0; allowed: values in \\[0, 20\\]"),
        ({"randomize": {"mass": (0.9, 1.1)}}, "randomize key 'mass'; allowed: mass_scale"),
        ({"randomize": {"mass_scale": (0.0, 1.1)}}, "randomize\\['mass_scale'\\]"),
        ({"sensor_latency_steps": 1.5}, "sensor_latency_steps = 1.5"),
        ({"gyro_noise_sd_rad_s": float("nan")}, "gyro_noise_sd_rad_s = nan"),
        ({"controller_dt_s": 0.0105}, "whole multiple of physics_dt_s"),
        ({"cost_weights": {"attitude": -1.0}}, "CostWeights.attitude = -1.0"),
        ({"cost_weights": {"angle": 1.0}}, "unknown field"),
        ({"rocket": "no_such_rocket"}, "rocket file not found"),
        ({"rocket": "passive"}, "no actuator"),
        ({"motor": "NoSuchMotor"}, "NoSuchMotor"),
        ({"render_mode": "ascii"}, "render_mode = 'ascii'"),
    ],
)
def test_bad_kwargs_name_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RocketEnv(**kwargs)


def test_bad_actions_name_the_value():
    env = RocketEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"non-finite values \[nan\]"):
        env.step(np.array([np.nan], dtype=np.float32))
    with pytest.raises(ValueError, match="expected 1"):
        env.step(np.array([0.1, 0.2]))
    venv = RocketVectorEnv(num_envs=3)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"non-finite values \[inf\] at index \[1\]"):
        venv.step(np.array([[0.0], [np.inf], [0.0]]))
    # out-of-range actions are clipped, not rejected
    env.step(np.array([5.0]))
    assert env.batch.ep[0, 6] == 1.0  # EP_LAST: the clipped action


@pytest.mark.parametrize("mode", ["SameStep", "Disabled"])
def test_vector_env_autoreset_modes(mode):
    kw = dict(rocket_env.envs.ENV_KWARGS["TVCHold-v0"], max_time_s=0.05)  # 5-step episodes
    venv = RocketVectorEnv(num_envs=2, autoreset_mode=mode, **kw)
    assert venv.metadata["autoreset_mode"].value == mode
    venv.reset(seed=0)
    for _ in range(5):
        obs, rew, term, trunc, info = venv.step(np.zeros((2, 1)))
    assert np.all(trunc)
    if mode == "SameStep":
        assert np.all(info["_final_obs"]) and info["final_info"]["t_s"][0] == pytest.approx(0.05)
        assert info["t_s"][0] == 0.0  # already the new episode
    else:
        obs, rew, term, trunc, info = venv.step(np.zeros((2, 1)))
        assert np.all(rew == 0.0) and info["t_s"][0] == pytest.approx(0.05)  # stays ended
        obs, info = venv.reset(options={"reset_mask": np.array([True, False])})
        assert info["t_s"][0] == 0.0 and info["t_s"][1] == pytest.approx(0.05)


def test_unknown_autoreset_mode_is_an_error():
    with pytest.raises(ValueError, match="autoreset_mode = 'Sometimes'"):
        RocketVectorEnv(num_envs=2, autoreset_mode="Sometimes")


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_rgb_array_frames_have_the_shape_and_move(env_id):
    env = gym.make(env_id, render_mode="rgb_array", render_size=(160, 120))
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (120, 160, 3) and first.dtype == np.uint8
    for _ in range(60):
        env.step(np.array([1.0], dtype=np.float32))
    later = env.render()
    assert later.shape == first.shape
    assert np.mean(np.any(later != first, axis=-1)) > 0.01  # the rocket has tilted: many pixels changed


def test_vector_env_renders_one_frame_per_sub_env():
    venv = gym.make_vec("RocketEnv/TVCHold-v0", num_envs=2, render_mode="rgb_array", render_size=(64, 64))
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and all(f.shape == (64, 64, 3) for f in frames)


def test_episode_gif_export_headless(tmp_path):
    from PIL import Image

    from rocket_env.envs import record_episode

    env = gym.make("RocketEnv/TVCTrack-v0", render_mode="rgb_array", render_size=(96, 96), max_time_s=0.3)
    res = record_episode(env, tmp_path / "ep.gif", policy=lambda obs: np.array([0.5], dtype=np.float32), seed=0)
    assert res["frames"] == 31  # t = 0 to 0.3 s every 10 ms
    with Image.open(res["path"]) as im:
        # at 100 frames/s every other frame is kept, 20 ms each: the GIF plays in real time
        assert im.n_frames == 16 and im.size == (96, 96)
        delays = []
        for k in range(im.n_frames):
            im.seek(k)
            delays.append(im.info["duration"])
    assert set(delays) == {20}
    assert abs(sum(delays) - 300) <= 20  # the episode's 0.3 s, to one frame
    with pytest.raises(ValueError, match="render_mode='rgb_array'"):
        record_episode(gym.make("RocketEnv/TVCHold-v0"), tmp_path / "x.gif")


@pytest.mark.parametrize("estimator", ["gyro", "complementary", "kalman"])
def test_attitude_estimators_feed_the_observation_from_sensed_gyro_and_accel(estimator):
    # a gyro bias drawn per episode; the rocket sits still on the pad until the thrust lifts it
    # (no initial rate: the filters take the bias from the pad samples, as a flight computer does)
    kw = dict(rocket_env.envs.ENV_KWARGS["TVCHold-v0"], gyro_noise_sd_rad_s=0.002, accel_noise_sd_g=0.002,
              gyro_bias_sd_rad_s=math.radians(0.5), attitude_estimator=estimator,
              randomize={"theta0_rad": (-0.03, 0.03)})
    env = RocketEnv(**kw)
    assert env.task.estimator > 0
    obs, info = env.reset(seed=4)
    bias = env.batch.ep[0, 5]  # EP_BIAS: this episode's gyro bias
    assert abs(bias) > math.radians(0.1)
    pid = SeedPID.for_rocket(env.task.rocket)
    pid.reset(1)
    errors = []
    k = 0
    while True:
        sp = obs[2]
        theta_fc = sp - obs[0]  # what the flight computer believes
        errors.append(theta_fc - info["theta_rad"])
        o = SensedState(t_s=k * 0.01, theta_rad=np.array([theta_fc], dtype=float), q_rad_s=np.array([obs[1]], float),
                        actuator_rad=None, active=None)
        obs, _, te, tr, info = env.step(pid.act(o) / env.task.rocket.actuator.max_angle_rad)
        k += 1
        if te or tr:
            break
    err = np.array(errors, dtype=float)
    burn = int(env.task.rocket.motor.motor.burn_time_s / 0.01)
    if estimator == "gyro":  # integration drifts with the bias: bias x time over the burn
        assert err[burn] - err[20] == pytest.approx(bias * (burn - 20) * 0.01, rel=0.1)
    else:  # the bias is taken out on the pad (complementary) or estimated (Kalman): within a degree
        assert np.max(np.abs(err[:burn])) < math.radians(1.0)
    with pytest.raises(ValueError, match="attitude_estimator = 'sextant'"):
        RocketEnv(attitude_estimator="sextant")


@pytest.mark.parametrize("estimator", ["true", "complementary"])
def test_batch_core_parallel_kernel_equals_serial(estimator):
    from rocket_env.envs.core import RocketBatch
    from rocket_env.envs.task import make_task

    task = make_task(**rocket_env.envs.ENV_KWARGS["TVCHold-v0"], attitude_estimator=estimator,
                     gyro_noise_sd_rad_s=0.001, sensor_latency_steps=1)
    n = 9
    batches = [RocketBatch(task, n, parallel=parallel) for parallel in (False, True)]
    actions = np.linspace(-0.5, 0.5, n)
    for b in batches:
        b.reset_rows(np.arange(n), [np.random.default_rng(i) for i in range(n)])
        for _ in range(20):
            b.step(actions)
    serial, parallel = batches
    for name in ("obs", "out", "states", "events", "ep", "est"):
        np.testing.assert_array_equal(getattr(parallel, name), getattr(serial, name), err_msg=name)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"wnd_speed_m_s": 1.0},
         r"^make_task: unknown keyword argument 'wnd_speed_m_s' \(did you mean 'wind_speed_m_s'\?\); allowed: name, "),
        ({"wind_speed_m_s": -100.0}, r"wind_speed_m_s = -100.0; allowed: values in \[-30, 30\]"),
        ({"overrides": "a=b"}, r"overrides = 'a=b'; allowed: a list of 'SECTION.FIELD=VALUE' strings"),
        ({"overrides": ["motor.ignition_delay_s=1e39"]}, r"ignition_delay_s = 1e\+39: out of range"),
        ({"randomize": {"cg_offset_m": (-10.0, 10.0)}},
         r"randomize\['cg_offset_m'\] = \(-10.0, 10.0\); allowed: offsets keeping the CG inside the body, "
         r"\(-0.51, 0.45\) m"),
        ({"randomize": {"inertia_scale": (0.5, 10.0)}}, r"randomize\['inertia_scale'\] \(x high pitch inertia\)"),
        ({"randomize": {"mass_scale": (0.1, 10.0)}, "rocket": "tvc", "motor": "Cesaroni_30795O25000-P"}, None),
    ],
)
def test_make_task_refuses_implausible_kwargs(kwargs, match):
    from rocket_env.envs.task import make_task

    if match is None:  # within the limits: accepted
        make_task(**kwargs)
        return
    with pytest.raises(ValueError, match=match) as info:
        make_task(**kwargs)
    assert "\n" not in str(info.value)


def test_gust_sequence_length_has_one_owner():
    """The env's episodes, simulate's draws and the sweep's chunks share one gust-sequence length:
    one value per gust period from t = 0, and two more."""
    from rocket_env.envs.task import gust_samples, make_task
    from rocket_env.sim import draw_gusts, gust_sample_count

    assert gust_sample_count(1.0, 0.1) == 12 and gust_sample_count(1.05, 0.1) == 13
    task = make_task()
    assert gust_samples(task) == gust_sample_count(task.episode_time_s, task.gust_period_s)
    drawn = draw_gusts(np.random.default_rng(0), 3, 2.0, 0.25, 0.5)
    assert drawn.shape == (3, gust_sample_count(2.0, 0.25)) == (3, 10)
