"""Training-side wrappers of the SB3 adapter. (Imports SB3: import only where SB3 is used.)"""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.vec_env import VecEnvWrapper


class TimeLimitIsTerminal(VecEnvWrapper):
    """Episodes that end at their time limit end the task: the flag ``TimeLimit.truncated`` is
    cleared, so PPO does not bootstrap the return past the end (``[run] bootstrap_time_limit = false``).

    The rocket tasks have a fixed horizon (burnout, or burnout + 0.5 s) and the observation holds
    the time since ignition, so the end is part of the state, not an outside interruption. SB3's
    default bootstrap adds the value of the final observation, a state the critic never trains on
    beyond the horizon; on the scenario mixture that extrapolated value made PPO's policy drift
    after its first improvements (measured while choosing the defaults, one seed each, plain mirror
    PPO on tvc_default's first five scenarios: the tuning-episode cost fell to 1.77 at 0.3M steps
    and rose to 4.0 by 0.8M with the bootstrap, and fell to 1.61 by 0.7M without; rerun with
    ``[run] bootstrap_time_limit = true`` to compare)."""

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> Any:
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            if info.get("TimeLimit.truncated"):
                info["TimeLimit.truncated"] = False
        return obs, rewards, dones, infos


__all__ = ["TimeLimitIsTerminal"]
