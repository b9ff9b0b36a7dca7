"""From the env core's state to frames (rgb_array / human) and episode videos (GIF / MP4).

The drawing itself is :mod:`rocket_env.envs.drawing`; this module computes what it draws from the same
compiled force model the simulator integrates: CG, CP, thrust and the total normal force with its
point of application (S0-GFX-1).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from rocket_env.envs.core import EP_TICK, OBS_NAMES, OUT_SP, RocketBatch
from rocket_env.envs.drawing import FrameState, HumanViewer, draw_frame, rocket_outline, write_video
from rocket_env.physics.params import MODE_FIN, P_AREF, P_MISALIGN, P_MODE, P_WIND, P_XT
from rocket_env.sim.kernel import actuator_angle, state_forces, wind_at
from rocket_env.sim.state import S_TH, S_VX, S_VZ, S_X


def frame_state(batch: RocketBatch, i: int) -> FrameState:
    """What the renderer draws for row ``i`` of the batch, at the row's current time."""
    st, p = batch.states[i], batch.params[i]
    t = batch.ep[i, EP_TICK] * batch.opts.substeps * batch.opts.dt_s
    act = float(actuator_angle(st, p))
    wind = float(wind_at(t, p, batch.gusts[i], p[P_WIND]))
    r = state_forces(t, st, p, wind, batch.model.tables)
    cn, x_cp, alpha, thrust, x_cg, qdyn = r.cn, r.x_cp_m, r.alpha_rad, r.thrust_n, r.x_cg_m, r.q_dyn_pa
    delta_thrust = p[P_MISALIGN] + (0.0 if p[P_MODE] == MODE_FIN else act)
    f_aero = qdyn * p[P_AREF] * cn
    f_tvc = thrust * math.sin(delta_thrust)
    f_total = f_aero + f_tvc
    point = (f_aero * x_cp + f_tvc * p[P_XT]) / f_total if abs(f_total) > 1e-9 else x_cp
    b = batch.out[i]

    return FrameState(
        t_s=float(t), theta_rad=float(st[S_TH]), setpoint_rad=float(b[OUT_SP]), actuator_rad=act,
        cg_m=float(x_cg), cp_m=float(x_cp), thrust_n=float(thrust), max_thrust_n=batch.max_thrust_n,
        normal_force_n=float(f_total), force_point_m=float(point), altitude_m=float(st[S_X]),
        airspeed_m_s=float(math.hypot(st[S_VX], st[S_VZ] - wind)), alpha_rad=float(alpha), wind_m_s=wind,
        label=batch.task.name,
    )


class BatchRenderer:
    """Frames of a batch's rows, and a human viewer for ``render_mode="human"``."""

    def __init__(self, batch: RocketBatch, size: tuple[int, int], fps: float):
        try:
            width, height = (int(v) for v in size)
        except (TypeError, ValueError):
            raise ValueError(f"render_size = {size!r}; allowed: (width, height) in pixels") from None
        self.batch = batch
        self.width, self.height = width, height
        self.outline = rocket_outline(batch.task.rocket)
        self.fps = fps
        self._viewer: HumanViewer | None = None

    def frame(self, i: int) -> np.ndarray:
        return draw_frame(self.outline, frame_state(self.batch, i), self.width, self.height)

    def show(self, frame: np.ndarray) -> None:
        if self._viewer is None:
            self._viewer = HumanViewer(self.fps)
        self._viewer.show(frame)

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def record_episode(
    env: Any,
    path: str | Path,
    policy: Callable[[np.ndarray], Any] | None = None,
    seed: int | None = None,
    fps: float | None = None,
    max_steps: int = 100_000,
) -> dict[str, Any]:
    """Fly one episode of an ``rgb_array`` env under ``policy(obs) -> action`` (zero action when
    None) and write it to ``path`` (``.gif``, or ``.mp4`` when ffmpeg is installed); headless.

    Returns the path, the number of frames and the episode cost.
    """
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError(f"record_episode needs an env made with render_mode='rgb_array', got "
                         f"{getattr(env, 'render_mode', None)!r}")
    obs, info = env.reset(seed=seed)
    frames = [env.render()]
    shape = env.action_space.shape
    total = 0.0
    for _ in range(max_steps):
        action = np.zeros(shape, dtype=np.float32) if policy is None else policy(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        total -= float(reward)
        frames.append(env.render())
        if terminated or truncated:
            break
    rate = fps if fps is not None else env.metadata.get("render_fps", 50)
    out = write_video(frames, path, fps=rate)
    return {"path": str(out), "frames": len(frames), "episode_cost": total, "obs_names": OBS_NAMES}
