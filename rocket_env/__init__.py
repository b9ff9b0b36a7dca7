"""rocket-env: model-rocket attitude-control simulator, Gymnasium envs, tuners and baselines."""

__version__ = "0.1.0"
