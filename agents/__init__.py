"""RL agents: stable-baselines3 PPO / SAC on the rocket envs.

``agents.config`` (per algo x env TOML configs, merged and validated), ``agents.train`` (``train``:
checkpoints, resume), ``agents.callbacks`` (its SB3-style callbacks), ``agents.run_dir`` (the run
folder's layout and saved policy folders: data only, no pickle), ``agents.actor`` (the
deterministic actor and its observation normaliser, exported from SB3 and rebuilt in plain torch),
``agents.train_state`` (the training state a resume continues from), ``agents.policy``
(``PolicyController``: a policy as a Controller; the shipped reference policy), ``agents.residual``
(residual policies: the base controller a policy corrects), ``agents.mirror`` (mirror-symmetric
policies and their observation statistics), ``agents.wrappers`` (training-side env wrappers),
``agents.evaluate`` (mean cost and the standard metrics on a scenario set).
Nothing is imported here, so ``import agents`` stays light (torch and SB3 load when training; a
saved policy loads with torch alone).
"""
