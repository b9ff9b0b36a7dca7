"""The scalar Gymnasium env (one rocket): ``gymnasium.make("RocketEnv/TVCHold-v0")`` and friends."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rocket_env.envs.core import EP_TERM, EP_TRUNC, OBS_DIM, OUT_COST, RocketBatch, check_actions, info_dict
from rocket_env.envs.registration import TASK_SPEC
from rocket_env.envs.task import make_task


class RocketEnv(gym.Env):
    """Pitch-plane attitude control of a model rocket with TVC or active fins.

    One step is one flight-computer period (``controller_dt_s``, 10 ms by default) that holds
    the physics substeps (1 ms RK4) and the hobby-servo latch (S0-INT-2, S0-CTRL-8, S0-ACT-7),
    exactly as :func:`rocket_env.sim.simulate` flies a controller.

    ## Action space

    ``Box(-1, 1, (1,), float32)``: the actuator command a; the mount (TVC) or fin angle
    commanded is ``a * max_angle_rad`` before the reduction ratio and the servo. Values outside
    [-1, 1] are clipped; NaN or inf raise ``ValueError``.

    ## Observation space

    ``Box(low, high, (10,), float32)``, values clipped to the bounds. "sensed" values come from
    the flight computer's sensors (noise, bias, latency and full scale as configured); "known"
    values are what the flight code itself holds.

    | idx | name                   | unit  | bounds          | source                                   |
    |-----|------------------------|-------|-----------------|------------------------------------------|
    | 0   | attitude_error_rad     | rad   | +-2 pi          | sensed: setpoint - (theta + noise)       |
    | 1   | gyro_rad_s             | rad/s | +-2000 deg/s    | sensed: Q + bias + noise, saturating     |
    | 2   | setpoint_rad           | rad   | +-2 pi          | known: the setpoint program              |
    | 3   | setpoint_rate_rad_s    | rad/s | +-2 pi          | known                                    |
    | 4   | error_integral_rad_s   | rad s | +-1             | known: trapezoidal integral of obs 0     |
    | 5   | last_action            | -     | +-1             | known                                    |
    | 6   | time_since_ignition_s  | s     | [-delay, T+1]   | known: the flight computer's clock       |
    | 7   | thrust_fraction        | -     | [0, 1]          | known: nominal thrust curve / its peak   |
    | 8   | accel_x_g              | g     | +-16            | sensed: specific force, body x           |
    | 9   | accel_z_g              | g     | +-16            | sensed: specific force, body z           |

    The attitude itself is the true pitch angle plus white noise (``attitude_noise_sd_rad``)
    with ``attitude_estimator = "true"`` (the default); with the default zero noise it is the true state.

    ## Rewards

    ``reward = -cost`` of the shared cost (:mod:`rocket_env.envs.cost`): attitude error, pitch rate,
    actuator use and change, and a bounded failure penalty on tumble, crash or non-finite state.
    ``info`` holds the components (``cost_attitude``, ``cost_rate``, ``cost_actuator``,
    ``cost_actuator_rate``, ``cost_failure``), their sum ``cost``, the running ``episode_cost``,
    ``failure``, and the true state ``t_s``, ``theta_rad``, ``q_rad_s``, ``setpoint_rad``,
    ``actuator_rad``, ``altitude_m``, ``airspeed_m_s`` (for analysis, not for policies).

    ## Episode end

    ``terminated``: tumble (|theta| past the rocket's tumble angle before apogee), crash or a
    state that is non-finite or leaves the physical range (failures; the range,
    :data:`rocket_env.sim.state.RANGE_POSITION_M` and its siblings, lies far outside any real
    flight: such a row has diverged numerically, and its last step costs the failure penalty
    alone), or apogee for ``episode_end="apogee"`` tasks (the task's natural end, no penalty).
    ``truncated``: the time limit (burnout + ``after_burnout_s`` for ``episode_end="burnout"``,
    ``max_time_s`` otherwise). Observations, rewards and info values are always finite.

    ## Arguments

    ``render_mode`` (``"rgb_array"`` or ``"human"``), ``render_size`` (width, height) in pixels,
    and every keyword of :func:`rocket_env.envs.task.make_task`: rocket, overrides, motor, task,
    setpoint and its distribution, wind and gusts, domain randomisation, sensor noise and latency,
    physics step, controller period, cost weights.

    ## Seeding

    ``reset(seed=...)`` seeds ``self.np_random``; every random draw of an episode (randomised
    parameters, initial tilt and rate, wind, setpoint, gusts, sensor noise) comes from it.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}
    spec = TASK_SPEC  # what Gymnasium gave, with the task's own time limit in steps

    def __init__(self, render_mode: str | None = None, render_size: tuple[int, int] = (400, 400),
                 **task_kwargs: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}; allowed: None, 'human', 'rgb_array'")
        self.task = make_task(task_kwargs.pop("name", "custom"), **task_kwargs)
        self.batch = RocketBatch(self.task, 1, parallel=False)
        lo, hi = self.batch.low.astype(np.float32), self.batch.high.astype(np.float32)
        self.observation_space = spaces.Box(lo, hi, shape=(OBS_DIM,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.render_mode = render_mode
        self.render_size = render_size
        self.metadata = dict(self.metadata, render_fps=round(1.0 / self.task.controller_dt_s))
        self._needs_reset = True
        self._renderer = None
        self._action = np.zeros(1)
        self._ep = self.batch.ep[0]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.batch.reset_rows([0], [self.np_random])
        self._needs_reset = False
        if self.render_mode == "human":
            self.render()
        return self.batch.obs[0].copy(), info_dict(self.batch, 0)

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("RocketEnv.step() called before reset() or after the episode ended; call reset()")
        a = self._action
        if type(action) is np.ndarray and action.shape == (1,) and math.isfinite(v := float(action[0])):
            a[0] = v  # the fast path; anything else gets the full check and its error message
        else:
            a[:] = check_actions(action, 1)
        b = self.batch
        b.step_rows(a)
        ep = self._ep
        terminated = bool(ep[EP_TERM] > 0.0)
        truncated = bool(ep[EP_TRUNC] > 0.0)
        self._needs_reset = terminated or truncated
        if self.render_mode == "human":
            self.render()
        return b.obs64[0].astype(np.float32), -float(b.out[0, OUT_COST]), terminated, truncated, info_dict(b, 0)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("RocketEnv.render() without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        from rocket_env.envs.rendering import BatchRenderer

        if self._renderer is None:
            self._renderer = BatchRenderer(self.batch, self.render_size, self.metadata["render_fps"])
        frame = self._renderer.frame(0)
        if self.render_mode == "human":
            self._renderer.show(frame)
            return None
        return frame

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
